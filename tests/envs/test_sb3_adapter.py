"""Tests of the stable-baselines3 adapter :class:`qcar_gym.envs.sb3.DesignVecEnv`."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.vec_env import VecCheckNan, VecEnv

import qcar_gym
from qcar_gym.envs.sb3 import DesignVecEnv, make_sb3_vec_env

ENV_ID = "qcar_gym/SeatSuspension-v0"
PAPER = qcar_gym.make_problem("paper")
BOX = np.array([[-2.0, 2.0], [0.0, 10.0], [5.0, 6.0]])
CENTRE = np.array([0.5, 3.0, 5.25])


@pytest.fixture(autouse=True)
def one_torch_thread():
    """Tiny networks on a shared 2-core machine: torch's intra-op threads only contend (1000 tanh on 64x64
    took 3.7 s with 2 threads under load vs 3 ms with 1), so these tests run torch on one thread."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def sphere(X):
    """Analytic batched objective: squared distance to CENTRE."""
    return ((np.asarray(X) - CENTRE) ** 2).sum(axis=1)


class CountingF:
    def __init__(self, f):
        self.f, self.shapes = f, []

    def __call__(self, X):
        self.shapes.append(np.shape(X))
        return self.f(X)


@pytest.mark.parametrize("objective", qcar_gym.OBJECTIVES)
def test_sb3_check_env_every_objective(objective):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_check_env(gym.make(ENV_ID, objective=objective).unwrapped, warn=True)


def test_step_contract_on_analytic_objective():
    f = CountingF(sphere)
    ctx = np.array([0.25, -4.0], np.float32)
    venv = DesignVecEnv(f, BOX, 5, observation=ctx, seed=0)
    assert isinstance(venv, VecEnv) and venv.num_envs == 5
    assert venv.action_space == gym.spaces.Box(-1, 1, (3,), np.float32)
    obs = venv.reset()
    np.testing.assert_array_equal(obs, np.tile(ctx, (5, 1)))
    assert obs in gym.vector.utils.batch_space(venv.observation_space, 5)
    A = np.random.default_rng(0).uniform(-1, 1, (5, 3)).astype(np.float32)
    obs, rewards, dones, infos = venv.step(A)
    X = BOX[:, 0] + (A.astype(np.float64) + 1) / 2 * (BOX[:, 1] - BOX[:, 0])
    assert f.shapes == [(5, 3)]  # one batched call per step
    assert rewards.dtype == np.float32 and dones.dtype == np.bool_ and dones.all()
    np.testing.assert_allclose(rewards, -sphere(X).astype(np.float32), rtol=1e-6)
    np.testing.assert_array_equal(obs, np.tile(ctx, (5, 1)))
    assert len(infos) == 5
    for i, info in enumerate(infos):
        assert set(info) == {"x", "f", "terminal_observation", "TimeLimit.truncated"}
        np.testing.assert_allclose(info["x"], X[i], rtol=1e-15)
        assert info["f"] == pytest.approx(sphere(X[i:i + 1])[0], rel=1e-15)
        np.testing.assert_array_equal(info["terminal_observation"], ctx)
        assert info["TimeLimit.truncated"] is False
    # The optimum's action gets the best possible reward, 0.
    a_star = 2 * (CENTRE - BOX[:, 0]) / (BOX[:, 1] - BOX[:, 0]) - 1
    _, r, _, _ = venv.step(np.tile(a_star, (5, 1)))
    np.testing.assert_allclose(r, 0.0, atol=1e-12)


def test_default_observation_is_zeros():
    venv = DesignVecEnv(sphere, BOX, 2)
    obs = venv.reset()
    assert obs.shape == (2, 1) and obs.dtype == np.float32 and not obs.any()


def test_from_problem_and_make_sb3_vec_env_match_the_problem():
    A = np.random.default_rng(3).uniform(-1, 1, (4, 4)).astype(np.float32)
    X = PAPER.bounds[:, 0] + (A.astype(np.float64) + 1) / 2 * (PAPER.bounds[:, 1] - PAPER.bounds[:, 0])
    for objective in ("mixed", "HA"):
        expected = -PAPER.evaluate(X)["J_mixed" if objective == "mixed" else objective].astype(np.float32)
        for venv in (DesignVecEnv.from_problem(PAPER, objective=objective, num_envs=4),
                     make_sb3_vec_env(ENV_ID, num_envs=4, objective=objective)):
            obs = venv.reset()
            np.testing.assert_array_equal(obs[0], PAPER.observation())
            _, rewards, _, _ = venv.step(A)
            np.testing.assert_allclose(rewards, expected, rtol=1e-6)
    # env kwargs flow through: a fixed ISO road with an individual objective.
    venv = make_sb3_vec_env(ENV_ID, num_envs=2, objective="TD", road="iso8608",
                            road_kwargs={"seed": 4, "n_waves": 20})
    assert venv.reset()[0, 8] == 1.0  # ISO road flag in the context
    prob = qcar_gym.make_problem("paper", road="iso8608", road_kwargs={"seed": 4, "n_waves": 20})
    _, rewards, _, _ = venv.step(np.zeros((2, 4), np.float32))
    np.testing.assert_allclose(rewards, -prob.metrics(PAPER.bounds.mean(axis=1))["TD"][0], rtol=1e-6)


def test_ppo_trains_on_the_adapter():
    venv = VecCheckNan(DesignVecEnv.from_problem(PAPER, objective="mixed", num_envs=8, seed=0), raise_exception=True)
    model = PPO("MlpPolicy", venv, n_steps=8, batch_size=32, n_epochs=2, policy_kwargs={"net_arch": [16, 16]},
                seed=0, device="cpu")
    model.learn(total_timesteps=128)  # two rollouts of 8 envs x 8 steps, each followed by an update
    assert model.num_timesteps == 128
    action, _ = model.predict(venv.reset(), deterministic=True)
    assert action.shape == (8, 4) and np.isfinite(action).all()
    _, rewards, dones, _ = venv.step(np.clip(action, -1, 1))
    optimum = qcar_gym.make_problem("paper").reference("mixed").fun
    assert dones.all() and (rewards <= -optimum * (1 - 1e-9)).all()  # no design beats the optimum


def test_seed_makes_action_sampling_reproducible():
    a = DesignVecEnv(sphere, BOX, 2, seed=9)
    b = DesignVecEnv(sphere, BOX, 2, seed=9)
    np.testing.assert_array_equal(a.action_space.sample(), b.action_space.sample())
    a.seed(4)
    a.reset()
    b.seed(4)
    b.reset()
    np.testing.assert_array_equal(a.action_space.sample(), b.action_space.sample())


def test_vecenv_attribute_api():
    venv = DesignVecEnv(sphere, BOX, 3)
    assert venv.get_attr("render_mode") == [None] * 3
    assert venv.get_attr("num_envs", indices=[0, 2]) == [3, 3]
    assert venv.env_is_wrapped(gym.Wrapper) == [False] * 3
    assert len(venv.env_method("reset", indices=1)) == 1
    venv.set_attr("tag", "x")
    assert venv.get_attr("tag") == ["x"] * 3
    with pytest.raises(ValueError, match="all indices"):
        venv.set_attr("tag", "y", indices=[0])
    venv.close()
    assert venv.closed


@pytest.mark.parametrize("actions, match", [
    (np.array([[np.nan, 0, 0], [0, 0, 0]], np.float32), "finite"),
    (np.array([[0, 1.5, 0], [0, 0, 0]], np.float32), "outside"),
    (np.zeros((2, 4), np.float32), "shape"),
    (np.zeros((3, 3), np.float32), "shape"),
    (np.zeros(3, np.float32), "shape"),
])
def test_bad_actions_raise(actions, match):
    venv = DesignVecEnv(sphere, BOX, 2)
    venv.reset()
    with pytest.raises(ValueError, match=match):
        venv.step(actions)


def test_bad_constructor_arguments_and_objective_results_raise():
    with pytest.raises(ValueError, match="callable"):
        DesignVecEnv("sphere", BOX, 2)
    with pytest.raises(ValueError, match="num_envs"):
        DesignVecEnv(sphere, BOX, 0)
    with pytest.raises(ValueError, match="bounds"):
        DesignVecEnv(sphere, [[1, 0]], 2)
    with pytest.raises(ValueError, match="observation"):
        DesignVecEnv(sphere, BOX, 2, observation=[[1.0]])
    with pytest.raises(ValueError, match="unknown objective"):
        DesignVecEnv.from_problem(PAPER, objective="comfort")
    bad = DesignVecEnv(lambda X: np.full(len(X), np.nan), BOX, 2)
    bad.reset()
    with pytest.raises(ValueError, match="finite values"):
        bad.step(np.zeros((2, 3), np.float32))
    with pytest.raises(ValueError, match="random ISO 8608 road"):
        make_sb3_vec_env(ENV_ID, num_envs=2, objective="HA", road="iso8608")
    with pytest.raises(ValueError, match="qcar-gym design env"):
        make_sb3_vec_env("CartPole-v1", num_envs=2)


# README example ("Use it from your agent") ------------------------------------------------------
SB3_EXAMPLE = '''\
import torch
from stable_baselines3 import PPO
from qcar_gym.envs.sb3 import make_sb3_vec_env

torch.set_num_threads(1)  # tiny networks: on a 2-core machine more threads only contend
# 64 one-step episodes per step, evaluated in one batched call; env kwargs as for gym.make
venv = make_sb3_vec_env("qcar_gym/SeatSuspension-v0", num_envs=64, seed=0, objective="mixed")
model = PPO("MlpPolicy", venv, n_steps=4, batch_size=64, learning_rate=1e-2,
            policy_kwargs=dict(net_arch=[32, 32]), seed=0)
model.learn(total_timesteps=2048)
action, _ = model.predict(venv.reset(), deterministic=True)
obs, rewards, dones, infos = venv.step(action)
print(-rewards[0], infos[0]["x"])  # 0.3409 at (2500, 131.59, 8000, 1470); the optimum is 0.3214
'''


def _run_sb3_example(source, timesteps, capsys):
    namespace = {}
    exec(compile(source, "<README SB3 example>", "exec"), namespace)
    rewards, infos = namespace["rewards"], namespace["infos"]
    assert namespace["model"].num_timesteps == timesteps
    expected = PAPER.evaluate(np.stack([i["x"] for i in infos]))["J_mixed"]
    np.testing.assert_allclose(-rewards, expected.astype(np.float32), rtol=1e-6)
    assert capsys.readouterr().out.count("\n") == 1
    return rewards


def test_sb3_readme_example_runs(capsys):
    """The README's example with one PPO rollout (256 steps) instead of its 2 048: every line runs, the step's
    rewards are minus the problem's own J_mixed of the designs it reports, and none beats the optimum."""
    assert SB3_EXAMPLE.count("total_timesteps=2048") == 1
    rewards = _run_sb3_example(SB3_EXAMPLE.replace("total_timesteps=2048", "total_timesteps=256"), 256, capsys)
    assert np.all(-rewards >= np.float32(PAPER.reference("mixed").fun) * (1 - 1e-6))


# the example as the README gives it (2 048 steps, 1.4 CPU-s): its stated outcome. The same lines run in the
# default suite with one rollout: test_sb3_readme_example_runs
@pytest.mark.slow
def test_sb3_readme_example_reaches_what_the_readme_says(capsys):
    rewards = _run_sb3_example(SB3_EXAMPLE, 2048, capsys)
    # the README says what to expect: within 10 % of the optimum 0.3214 (it prints 0.3409)
    assert -rewards[0] < 1.1 * PAPER.reference("mixed").fun
