"""The design env on the robust problem (one seat for a driver-mass distribution): Gymnasium's checker, the
reward -(f + P v) against the robust problem's own evaluation, the vector env and the SB3 adapter against single
envs, and the configuration errors."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import qcar_gym
from qcar_gym.envs.spaces import action_to_design
from qcar_gym.problems.robust.problem import MassDistribution

ID = "qcar_gym/SeatSuspension-v0"
# 2 Gauss-Legendre nodes and a 2-mass worst-case grid: 4 masses per design, so the reference solve (which the
# default penalty needs) costs about 2 s instead of 9 s; the env treats it like any robust problem.
CHEAP = MassDistribution(nodes=2, worst_points=2)
# designs on both sides of the rattle constraint (the first feasible for every driver, the second not)
ACTIONS = np.array([[-1, -0.8, -1, 0.9], [1, 1, 1, -1], [-0.3, 0.2, 0.5, -0.6], [0, 0, 0, 0]], dtype=np.float32)


@pytest.fixture(scope="module")
def prob():
    return qcar_gym.make_problem("robust", distribution=CHEAP)


def test_gymnasium_check_env():
    check_env(gym.make(ID, problem="robust", distribution=CHEAP, penalty=100.0).unwrapped)


def test_reward_is_minus_objective_plus_penalty_times_violation(prob):
    env = gym.make(ID, problem="robust", distribution=CHEAP)
    task = env.unwrapped.task
    assert task.objective == "AW_seat_mean" and task.penalty == prob.default_penalty("AW_seat") > 0
    feasible = []
    for a in ACTIONS:
        env.reset(seed=0)
        _, reward, terminated, truncated, info = env.step(a)
        x = action_to_design(a, prob.bounds)
        # computed from the robust problem's own evaluation, independently of the env's batch path
        f = prob.evaluate(x)["AW_seat_mean"][0]
        v = prob.violation(x)[0]
        assert reward == pytest.approx(-(f + task.penalty * v), rel=1e-12)
        assert terminated and not truncated
        np.testing.assert_array_equal(info["x"], x)
        assert info["violation"] == pytest.approx(v, abs=1e-15) and info["feasible"] is bool(v == 0)
        g = prob.constraints(x)
        assert info["rattle"] == g["rattle"][0] and info["road_holding"] == g["road_holding"][0]
        assert set(info) >= set(prob.metric_names)
        feasible.append(info["feasible"])
    assert True in feasible and False in feasible  # the penalty really enters some of these rewards


def test_objective_and_statistic_select_the_robust_objective(prob):
    env = gym.make(ID, problem="robust", distribution=CHEAP, objective="SD_rms", statistic="worst", penalty=7.0)
    env.reset(seed=0)
    _, reward, *_, info = env.step(ACTIONS[1])
    worst = qcar_gym.make_problem("robust", distribution=CHEAP, statistic="worst")
    x = info["x"]
    assert env.unwrapped.task.objective == "SD_rms_worst"
    assert reward == pytest.approx(-(worst.evaluate(x)["SD_rms_worst"][0] + 7.0 * worst.violation(x)[0]), rel=1e-12)


def test_vector_env_and_sb3_adapter_give_the_single_envs_rewards(prob):
    kw = dict(problem="robust", distribution=CHEAP)
    singles = []
    for a in ACTIONS:
        env = gym.make(ID, **kw)
        env.reset(seed=0)
        singles.append(env.step(a)[1])
    vec = gym.make_vec(ID, num_envs=len(ACTIONS), vectorization_mode="vector_entry_point", **kw)
    vec.reset(seed=0)
    _, rewards, terminated, _, infos = vec.step(ACTIONS)
    np.testing.assert_array_equal(rewards, np.array(singles))
    assert terminated.all()
    x = infos["final_info"]["x"]
    np.testing.assert_array_equal(infos["final_info"]["violation"], prob.violation(x))
    pytest.importorskip("stable_baselines3")
    from qcar_gym.envs.sb3 import make_sb3_vec_env

    venv = make_sb3_vec_env(num_envs=len(ACTIONS), seed=0, **kw)
    venv.reset()
    venv.step_async(ACTIONS)
    _, sb3_rewards, dones, _ = venv.step_wait()
    np.testing.assert_allclose(sb3_rewards, np.array(singles, dtype=np.float32), rtol=1e-6)
    assert dones.all()


def test_observation_is_the_base_context_at_the_mean_mass():
    obs, _ = gym.make(ID, problem="robust", distribution=CHEAP, penalty=1.0).reset(seed=0)
    ride = gym.make(ID, problem="ride", m=80.0, penalty=1.0).reset(seed=0)[0]
    np.testing.assert_array_equal(obs, ride)  # uniform 50-110 kg: mean 80 kg
    assert obs[0] == np.float32(80.0 / 65.0)


def test_robust_paper_base_has_no_penalty():
    env = gym.make(ID, problem="robust", base="paper", objective="HA", distribution=CHEAP)
    env.reset(seed=0)
    _, reward, *_, info = env.step(ACTIONS[0])
    p = qcar_gym.make_problem("robust", base="paper", objective="HA", distribution=CHEAP)
    assert env.unwrapped.task.penalty == 0.0
    assert reward == pytest.approx(-p.evaluate(info["x"])["HA_mean"][0], rel=1e-12)
    assert "violation" not in info and "feasible" not in info  # a box-bounded problem reports no violation


@pytest.mark.parametrize("kwargs, match", [
    (dict(mixed_info=True), r"unknown keyword\(s\) \['mixed_info'\] for the ride problem"),
    (dict(info_metrics=("J_mixed",)), r"unknown metric name\(s\) \['J_mixed'\] for problem 'robust'"),
    (dict(road="bump"), r"unknown keyword\(s\) \['road'\] for the ride problem"),
    (dict(m=80.0), "m is not a keyword of the robust problem"),
    (dict(statistic="median"), "statistic must be one of"),
    (dict(objective="CF"), "unknown objective 'CF' for problem 'robust'"),
    (dict(penalty=-1.0), "penalty must be a finite number >= 0"),
    (dict(base="paper", penalty=1.0), "penalty applies to problems with constraints only"),
    (dict(distribution="triangular"), "mass distribution kind must be"),
])
def test_bad_configuration_raises(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make(ID, problem="robust", **{"distribution": CHEAP, **kwargs})
