"""The envs as other libraries use them: SB3 built from the env id, rendering, pickling, vector wrappers."""

from __future__ import annotations

import importlib
import pickle
import sys

import gymnasium as gym
import numpy as np
import pytest

import qcar_gym
from qcar_gym.envs.design import SeatSuspensionEnv

ENV_ID = "qcar_gym/SeatSuspension-v0"


@pytest.fixture
def one_torch_thread():
    torch = pytest.importorskip("torch")
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


# ---- rendering ---------------------------------------------------------------------------------------------------
def test_rgb_array_render_is_an_image_of_the_last_design():
    env = gym.make(ENV_ID, render_mode="rgb_array")
    assert "rgb_array" in env.metadata["render_modes"] and env.metadata["render_fps"] > 0
    env.reset(seed=0)
    placeholder = env.render()  # nothing stepped yet: a frame that says so
    assert placeholder.shape == (320, 480, 3) and placeholder.dtype == np.uint8
    prob = qcar_gym.make_problem("paper")
    frames = []
    for a in (np.full(4, -1.0, np.float32), np.full(4, 1.0, np.float32)):
        env.step(a)
        frame = env.render()
        assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
        assert frame.shape[:2] == (320, 480)
        assert frame.std() > 10  # something is drawn, not a blank canvas
        frames.append(frame)
        env.reset()
    assert np.mean(frames[0] != frames[1]) > 0.01  # two designs give two pictures
    assert np.mean(frames[0] != placeholder) > 0.01
    assert np.array_equal(prob.classic["lower"][:2], [2500, 131.59])  # (the actions above are box corners)


def test_render_mode_none_renders_nothing_and_other_modes_are_refused():
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    env.step(np.zeros(4, np.float32))
    assert env.unwrapped.render_mode is None and env.unwrapped.render() is None
    with pytest.raises(ValueError, match="render_mode must be None or 'rgb_array'"):
        SeatSuspensionEnv(render_mode="human")
    # gym.make turns "human" into rgb_array frames shown by Gymnasium's HumanRendering wrapper
    from gymnasium.wrappers import HumanRendering

    human = gym.make(ENV_ID, render_mode="human")
    assert isinstance(human, HumanRendering) and human.unwrapped.render_mode == "rgb_array"


def test_gymnasium_checker_accepts_rgb_array_env():
    from gymnasium.utils.env_checker import check_env

    check_env(gym.make(ENV_ID, render_mode="rgb_array").unwrapped, skip_render_check=False)


# ---- SB3 from the env id (it passes render_mode="rgb_array") --------------------------------------------------
def test_sb3_ppo_and_sac_from_the_env_id(one_torch_thread):
    sb3 = pytest.importorskip("stable_baselines3")
    # one PPO rollout of 16 steps (one epoch of two minibatches); SAC: 4 gradient steps after 8 random ones
    ppo = sb3.PPO("MlpPolicy", ENV_ID, n_steps=16, batch_size=8, n_epochs=1, seed=0, device="cpu")
    ppo.learn(total_timesteps=16)
    sac = sb3.SAC("MlpPolicy", ENV_ID, learning_starts=8, batch_size=8, seed=0, device="cpu")
    sac.learn(total_timesteps=12)
    assert ppo.num_timesteps == 16 and sac.num_timesteps == 12
    for model in (ppo, sac):
        action, _ = model.predict(np.ones(12, np.float32), deterministic=True)
        assert action.shape == (4,) and np.all(np.abs(action) <= 1.0)


@pytest.mark.parametrize("vec_cls, start_method", [
    ("DummyVecEnv", None), ("SubprocVecEnv", "fork"),
    # SB3's default start method (forkserver) starts fresh interpreters, which know the id only through the
    # "qcar_gym:" module prefix; their imports (torch) make this case slow
    pytest.param("SubprocVecEnv", "forkserver", marks=pytest.mark.slow),
])
def test_sb3_make_vec_env_from_the_env_id(vec_cls, start_method, one_torch_thread):
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common import vec_env
    from stable_baselines3.common.env_util import make_vec_env

    kwargs = {"start_method": start_method} if start_method else None
    env_id = "qcar_gym:" + ENV_ID if start_method == "forkserver" else ENV_ID
    venv = make_vec_env(env_id, n_envs=2, seed=0, vec_env_cls=getattr(vec_env, vec_cls), vec_env_kwargs=kwargs)
    try:
        # one rollout of 2 envs x 8 steps through the vec env, one epoch
        model = sb3.PPO("MlpPolicy", venv, n_steps=8, batch_size=16, n_epochs=1, seed=0, device="cpu")
        model.learn(total_timesteps=16)
        assert model.num_timesteps == 16
        obs = venv.reset()
        _, rewards, dones, infos = venv.step(np.full((2, 4), -1.0, np.float32))
        assert dones.all() and rewards[0] == pytest.approx(-infos[0]["J_mixed"], rel=1e-6)
        # the box corner (2500, 131.59, 8000, 490) evaluated by the problem itself
        x = np.array([2500, 131.59, 8000, 490])
        assert -rewards[0] == pytest.approx(qcar_gym.make_problem("paper").evaluate(x)["J_mixed"][0], rel=1e-6)
        assert obs.shape == (2, 12)
    finally:
        venv.close()


# ---- pickling -----------------------------------------------------------------------------------------------------
def test_problem_objectives_and_the_sb3_adapter_pickle():
    pytest.importorskip("stable_baselines3")
    from qcar_gym.envs.sb3 import DesignVecEnv

    prob = qcar_gym.make_problem("paper")
    X = np.array([prob.classic["lower"], prob.classic["upper"]])
    for name in ("mixed", "HA", "CF"):
        f = pickle.loads(pickle.dumps(prob.objective(name)))
        np.testing.assert_array_equal(f(X), prob.objective(name)(X))
    venv = DesignVecEnv.from_problem(prob, "mixed", num_envs=2, seed=0)
    clone = pickle.loads(pickle.dumps(venv))
    a = np.array([[-1, -1, -1, 1], [1, 1, 0, 0]], np.float32)
    venv.reset(), clone.reset()
    _, r1, _, _ = venv.step(a)
    _, r2, _, _ = clone.step(a)
    np.testing.assert_array_equal(r1, r2)
    # J_mixed of the first action's design, from the paper's Table 1 row "Mixed" neighbourhood: box corner
    assert -r1[0] == pytest.approx(prob.evaluate([2500, 131.59, 8000, 1470])["J_mixed"][0], rel=1e-6)


# ---- one design's response ------------------------------------------------------------------------------------
def test_response_of_one_design_is_one_dimensional():
    prob = qcar_gym.make_problem("paper")
    x = prob.classic["upper"]
    one = prob.response(x)
    n_samples = prob.params.n_steps + 1
    assert one.t.shape == (n_samples,) == (5001,)
    for series in (one.z_t, one.a_t, one.a_s, one.force, one.z_r, one.suspension_deflection, one.tyre_deflection):
        assert series.shape == (n_samples,)
    batch = prob.response(np.array([x, prob.classic["lower"]]))
    assert batch.z_t.shape == (2, n_samples)
    np.testing.assert_array_equal(batch.z_t[0], one.z_t)
    np.testing.assert_array_equal(batch.tyre_deflection[0], one.tyre_deflection)
    assert prob.response(x[None]).z_t.shape == (1, n_samples)  # an explicit batch of one stays a batch
    assert one.z_t[-1] == pytest.approx(prob.params.h, rel=1e-2)  # settles on the step (T = 5 s)


# ---- vector wrappers need NEXT_STEP autoreset ----------------------------------------------------------------
# RescaleObservation maps the unbounded ratios of the context (high = float32 max): Gymnasium's Box warns
@pytest.mark.filterwarnings("ignore:overflow encountered in cast:RuntimeWarning")
def test_vector_wrappers_work_with_the_next_step_autoreset_recipe():
    from gymnasium.vector import AutoresetMode
    from gymnasium.wrappers.vector import DtypeObservation, FlattenObservation, NormalizeObservation, \
        RescaleObservation

    default = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point")
    with pytest.raises(ValueError, match="autoreset_mode"):  # Gymnasium refuses SAME_STEP for these wrappers
        NormalizeObservation(default)
    batched = gym.make_vec(ENV_ID, num_envs=2, autoreset_mode=AutoresetMode.NEXT_STEP)  # the batched env
    synced = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="sync",  # N single envs
                          vector_kwargs={"autoreset_mode": AutoresetMode.NEXT_STEP})
    results = []
    for envs in (batched, synced):
        envs = DtypeObservation(envs, np.float64)
        envs = RescaleObservation(envs, 0.0, 1.0)
        envs = FlattenObservation(envs)
        envs = NormalizeObservation(envs)
        obs, _ = envs.reset(seed=0)
        assert obs.shape == (2, 12)
        _, rewards, terminated, _, infos = envs.step(np.zeros((2, 4), np.float32))
        assert terminated.all() and np.all(rewards < 0)
        results.append(rewards)
        _, rewards2, terminated, _, _ = envs.step(np.zeros((2, 4), np.float32))  # NEXT_STEP: this step resets
        assert not terminated.any() and np.all(rewards2 == 0)
    np.testing.assert_allclose(results[0], results[1], rtol=1e-12)


# ---- missing extras ------------------------------------------------------------------------------------------------
def test_missing_stable_baselines3_names_the_rl_extra(monkeypatch):
    from qcar_gym.utils.extras import MissingExtraError

    monkeypatch.setitem(sys.modules, "stable_baselines3", None)
    monkeypatch.delitem(sys.modules, "stable_baselines3.common.vec_env", raising=False)
    monkeypatch.delitem(sys.modules, "stable_baselines3.common", raising=False)
    monkeypatch.delitem(sys.modules, "qcar_gym.envs.sb3", raising=False)
    with pytest.raises(MissingExtraError, match=r'pip install "qcar-gym\[rl\]"'):
        importlib.import_module("qcar_gym.envs.sb3")
    assert issubclass(MissingExtraError, ImportError)


def test_require_names_the_extra_of_each_optional_module(monkeypatch):
    from qcar_gym.utils.extras import MissingExtraError, require

    for module, extra in (("distributed", "dask"), ("torch", "rl"), ("pyarrow", "data")):
        monkeypatch.setitem(sys.modules, module, None)
        with pytest.raises(MissingExtraError, match=rf"qcar-gym\[{extra}\]"):
            require(module, "this feature")
    assert require("numpy", "x") is np
