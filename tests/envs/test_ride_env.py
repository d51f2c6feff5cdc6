"""The design env on the ride problem: reward, info, penalty, vector env and SB3 adapter share one evaluation."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import qcar_gym
from qcar_gym.envs.spaces import action_to_design
from tests.support.sampling import face_or_inside

ENV_ID = "qcar_gym/SeatSuspension-v0"


@pytest.fixture(scope="module")
def prob():
    return qcar_gym.make_problem("ride")


def test_check_env_passes_on_ride():
    env = gym.make(ENV_ID, problem="ride", objective="AW_seat")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)


def test_reward_info_and_penalty(prob):
    env = gym.make(ENV_ID, problem="ride")  # objective defaults to AW_seat
    penalty = env.unwrapped.task.penalty
    assert penalty == prob.default_penalty("AW_seat") > 0
    env.reset(seed=0)
    for a in (np.array([-1, -1, -1, 1], np.float32), np.array([1, 1, 1, -1], np.float32)):
        _, reward, terminated, truncated, info = env.step(a)
        x = action_to_design(a, prob.bounds)
        m, g = prob.evaluate(x), prob.constraints(x)
        v = max(g["rattle"][0], 0) + max(g["road_holding"][0], 0)
        assert reward == pytest.approx(-(m["AW_seat"][0] + penalty * v), rel=1e-12)
        assert set(info) == {"x", *prob.metric_names, "rattle", "road_holding", "violation", "feasible"}
        assert info["feasible"] is bool(v == 0) and info["violation"] == pytest.approx(v, abs=1e-15)
        assert terminated and not truncated
        env.reset()
    # the first design is feasible, the second is not
    assert info["feasible"] is False


def test_default_penalty_makes_the_constrained_optimum_the_best_reward(prob):
    """No design of a dense seeded sample (each coordinate at its lower or upper bound or uniform inside, 1/3
    each: box optima sit on faces) scores a better penalised value than the best feasible design."""
    best = prob.reference("AW_seat")
    P = prob.default_penalty("AW_seat")
    # 10 000 designs (as tests/problems/test_penalty.py's denser sample): 4 infeasible ones beat f* without the penalty, the
    # best penalised infeasible one is 1.13 f* with it
    X = face_or_inside(prob.bounds, 10_000, np.random.default_rng(4))
    f, v = prob.objective("AW_seat")(X), prob.violation(X)  # each evaluated once, used by both checks
    assert (f + P * v).min() >= best.fun
    # and the penalty matters: some infeasible designs have a smaller objective than the optimum
    assert ((f < best.fun) & (v > 0)).any()


def test_ride_scenario_and_explicit_penalty_flow_through(prob):
    env = gym.make(ENV_ID, problem="ride", objective="SD_rms", road_class="B", speed=30.0, s_max=0.05,
                   penalty=2.0, m=70.0)
    obs, _ = env.reset(seed=1)
    p = env.unwrapped.problem
    assert (p.scenario.road_class, p.scenario.speed, p.scenario.s_max, p.params.m) == ("B", 30.0, 0.05, 70.0)
    assert obs[8] == 1.0 and obs[9] == pytest.approx(0.5) and obs[10] == pytest.approx(30.0 / 20.0)
    a = np.array([0.2, -0.3, 0.4, 0.1], np.float32)
    _, reward, _, _, info = env.step(a)
    x = action_to_design(a, p.bounds)
    assert reward == pytest.approx(-(p.evaluate(x)["SD_rms"][0] + 2.0 * p.violation(x)[0]), rel=1e-12)


@pytest.mark.parametrize("kwargs, match", [
    (dict(problem="ride", objective="mixed"), "unknown objective 'mixed' for problem 'ride'"),
    (dict(problem="ride", road="bump"), r"unknown keyword\(s\) \['road'\] for the ride problem"),
    (dict(problem="ride", mixed_info=False), "mixed_info"),
    (dict(problem="ride", penalty=-1.0), "penalty must be a finite number >= 0"),
    (dict(problem="ride", penalty=float("nan")), "penalty must be"),
    (dict(problem="ride", road_class="Q"), "road_class must be one of"),
    (dict(problem="ride", speed=0), "speed must be"),
    (dict(penalty=10.0), "penalty applies to problems with constraints only"),
    (dict(problem="rally"), "unknown problem 'rally'"),
])
def test_bad_ride_env_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make(ENV_ID, **kwargs)


def test_vector_env_matches_single_envs():
    # an explicit penalty: AW_head's default one costs a reference solve (~0.9 CPU-s); the default penalty's flow
    # into the reward is test_reward_info_and_penalty's
    n = 4
    rng = np.random.default_rng(2)
    actions = rng.uniform(-1, 1, (n, 4)).astype(np.float32)
    kw = dict(problem="ride", objective="AW_head", penalty=250.0)
    venv = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kw)
    venv.reset(seed=0)
    _, rewards, term, _, infos = venv.step(actions)
    assert term.all()
    assert not infos["final_info"]["feasible"].all()  # the penalty enters some of these rewards
    for i in range(n):
        env = gym.make(ENV_ID, **kw)
        env.reset(seed=i)
        _, r, _, _, info = env.step(actions[i])
        assert rewards[i] == pytest.approx(r, rel=1e-12)
        assert infos["final_info"]["feasible"][i] == info["feasible"]
        assert infos["final_info"]["rattle"][i] == pytest.approx(info["rattle"], rel=1e-12, abs=1e-15)


def test_sb3_adapter_on_ride():
    pytest.importorskip("stable_baselines3")
    from qcar_gym.envs.sb3 import make_sb3_vec_env

    venv = make_sb3_vec_env(num_envs=3, seed=0, problem="ride", objective="AW_seat")
    prob = qcar_gym.make_problem("ride")
    venv.reset()
    a = np.array([[-1, -1, -1, 1], [1, 1, 1, -1], [0, 0, 0, 0]], np.float32)
    venv.step_async(a)
    _, rewards, dones, infos = venv.step_wait()
    X = action_to_design(a, prob.bounds, batched=True)
    P = prob.default_penalty("AW_seat")
    expected = -(prob.objective("AW_seat")(X) + P * prob.violation(X))
    np.testing.assert_allclose(rewards, expected.astype(np.float32), rtol=1e-6)
    assert dones.all()


def test_ride_env_renders_rgb_array_of_the_last_design():
    # the ride problem's response is a WeightedResponse: the frame must still show the sampled response
    import gymnasium as gym

    env = gym.make("qcar_gym/SeatSuspension-v0", problem="ride", render_mode="rgb_array")
    env.reset(seed=0)
    blank = env.render()
    env.step(np.zeros(4, dtype=np.float32))
    frame = env.render()
    assert frame.shape == blank.shape == (320, 480, 3) and frame.dtype == np.uint8
    assert np.abs(frame.astype(int) - blank.astype(int)).sum() > 0  # a plot, not the empty frame
