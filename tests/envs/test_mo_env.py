"""qcar_gym/SeatSuspensionMO-v0: MO-Gymnasium convention, vector reward -F(x)."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import qcar_gym

ENV_ID = "qcar_gym/SeatSuspensionMO-v0"


def test_gymnasium_check_env_passes_except_the_scalar_reward_warning():
    # MO-Gymnasium ships no env checker of its own (mo_gymnasium.make disables gymnasium's); gymnasium's checker
    # passes, its only complaint being the (intended) vector reward.
    env = gym.make(ENV_ID).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    others = [str(w.message) for w in caught if "reward returned by `step()` must be a float" not in str(w.message)]
    assert others == []


def test_vector_reward_is_minus_the_metrics():
    env = gym.make(ENV_ID, objectives=("HA", "SD", "CF"), disable_env_checker=True)  # as mo_gymnasium.make
    assert env.unwrapped.reward_space.shape == (3,)
    prob = qcar_gym.make_problem("paper")
    env.reset(seed=0)
    a = np.array([-0.5, 0.25, 1.0, -1.0], dtype=np.float32)
    obs, r, terminated, truncated, info = env.step(a)
    lo, hi = prob.bounds.T
    x = lo + (a.astype(np.float64) + 1) / 2 * (hi - lo)  # the documented affine map, written out
    m = prob.evaluate(x)
    np.testing.assert_allclose(r, -np.array([m["HA"][0], m["SD"][0], m["CF"][0]]), rtol=1e-12)
    assert r.dtype == np.float64 and env.unwrapped.reward_space.contains(r)
    assert terminated and not truncated and np.allclose(info["x"], x)


def test_mo_gymnasium_make_and_linear_scalarisation():
    mo_gym = pytest.importorskip("mo_gymnasium")
    from mo_gymnasium.wrappers import LinearReward

    env = LinearReward(mo_gym.make(ENV_ID, objectives=("HA", "SD")), weight=np.array([1.0, 1000.0]))
    env.reset(seed=1)
    _, r, *_, info = env.step(np.zeros(4, dtype=np.float32))
    assert r == pytest.approx(float(np.dot([1.0, 1000.0], info["vector_reward"])))
    assert info["vector_reward"][0] == pytest.approx(-info["HA"])


# "mixed" is an objective's name, not a metric's (J_mixed, a metric of the paper problem, is accepted since the
# env takes any metric names of its problem: test_any_metric_of_the_problem_is_an_objective)
@pytest.mark.parametrize("objectives", [(), ("HA", "HA"), ("mixed",), ("speed",)])
def test_bad_objectives(objectives):
    with pytest.raises(ValueError, match=r"objectives|unknown metric name\(s\)"):
        gym.make(ENV_ID, objectives=objectives)


def test_any_metric_of_the_problem_is_an_objective():
    env = gym.make(ENV_ID, objectives=("HA", "J_mixed"), disable_env_checker=True)
    env.reset(seed=0)
    a = np.zeros(4, dtype=np.float32)
    _, r, *_ = env.step(a)
    prob = qcar_gym.make_problem("paper")
    lo, hi = prob.bounds.T
    m = prob.evaluate(lo + (a.astype(np.float64) + 1) / 2 * (hi - lo))
    np.testing.assert_allclose(r, -np.array([m["HA"][0], m["J_mixed"][0]]), rtol=1e-12)


def test_constraints_are_not_objectives():
    import gymnasium as gym

    with pytest.raises(ValueError, match=r"constraints \['rattle', 'road_holding'\] are not objectives"):
        gym.make("qcar_gym/SeatSuspensionMO-v0", objectives=("AW_seat", "rattle"), problem="ride")
