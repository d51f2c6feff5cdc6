"""Baseline policies: the laws they implement, their saturation bookkeeping, their Monte Carlo returns."""

from __future__ import annotations

import importlib
import sys

import numpy as np
import pytest

from qcar_gym.control.evaluate import exact_return, monte_carlo_return, stationary_cost
from qcar_gym.control.policies import (DEFAULT_GROUNDHOOK, DEFAULT_SKYHOOK, LQGPolicy, PassivePolicy,
                                       StateFeedbackPolicy, baselines, clipped_optimal_policy, groundhook_policy,
                                       lqr_policy, skyhook_policy)
from qcar_gym.control.riccati import lq_model, lqr
from qcar_gym.control.setup import ControlSetup
from qcar_gym.envs.control import SeatSuspensionControlEnv, SeatSuspensionControlVectorEnv
from qcar_gym.model.state_space import IS, IU


def _states_and_obs(setup, n=64, seed=0):
    """Random states from the passive stationary law and their ``"state"`` observations."""
    L = setup.nominal_plant.P0_factor[0]
    x = np.random.default_rng(seed).standard_normal((n, 16)) @ L.T
    return x, (x / setup.state_scale).astype(np.float32)


def test_active_skyhook_groundhook_and_lqr_forces_are_their_laws():
    setup = ControlSetup(u_max=1e6)
    x, obs = _states_and_obs(setup)
    xo = obs.astype(float) * setup.state_scale  # what the policy sees (float32 observation)
    sky = skyhook_policy(setup)(obs)[:, 0] * setup.u_max
    np.testing.assert_allclose(sky, -DEFAULT_SKYHOOK * xo[:, 4 + IS], rtol=1e-12)
    gnd = groundhook_policy(setup)(obs)[:, 0] * setup.u_max
    np.testing.assert_allclose(gnd, DEFAULT_GROUNDHOOK * xo[:, 4 + IU], rtol=1e-12)
    K = lqr(lq_model(setup.nominal_plant, setup.sensor_noise)).K
    np.testing.assert_allclose(lqr_policy(setup)(obs)[:, 0] * setup.u_max, -(xo @ K), rtol=1e-10)
    np.testing.assert_allclose(x, xo, rtol=1e-6)


def test_lqr_clips_at_u_max_and_reports_how_often():
    setup = ControlSetup(u_max=50.0)
    _, obs = _states_and_obs(setup, n=500)
    policy = lqr_policy(setup)
    a = policy(obs)
    wanted = -(obs.astype(float) * setup.state_scale) @ policy.linear_gain / 50.0
    assert a.shape == (500, 1) and np.abs(a).max() <= 1.0
    np.testing.assert_allclose(a[:, 0], np.clip(wanted, -1, 1), rtol=1e-12)
    assert policy.saturation_fraction == pytest.approx(np.mean(np.abs(wanted) > 1))
    assert 0 < policy.saturation_fraction < 1
    policy.reset(500)
    assert policy.saturation_fraction == 0.0


@pytest.mark.parametrize("law", ["skyhook", "groundhook", "clipped-optimal"])
def test_semi_active_damper_realises_the_wanted_force_where_it_can(law):
    setup = ControlSetup(actuator="semi-active")
    x, obs = _states_and_obs(setup, n=2000)
    xo = obs.astype(float) * setup.state_scale
    v = xo[:, 4 + IS] - xo[:, 4 + IU]
    if law == "skyhook":
        policy, wanted = skyhook_policy(setup), -DEFAULT_SKYHOOK * xo[:, 4 + IS]
    elif law == "groundhook":
        policy, wanted = groundhook_policy(setup), DEFAULT_GROUNDHOOK * xo[:, 4 + IU]
    else:
        K = lqr(lq_model(setup.nominal_plant, setup.sensor_noise)).K
        policy, wanted = clipped_optimal_policy(setup), -(xo @ K) - setup.design[3] * v
    c = setup.damping(policy(obs)[:, 0])
    force = -c * v  # the damper's force on the body at the instant
    lo, hi = np.minimum(-setup.c_min * v, -setup.c_max * v), np.maximum(-setup.c_min * v, -setup.c_max * v)
    reachable = (wanted >= lo) & (wanted <= hi)
    np.testing.assert_allclose(force[reachable], wanted[reachable], rtol=1e-9, atol=1e-9)
    # elsewhere the damper gives the reachable force nearest the wanted one
    nearest = np.clip(wanted, lo, hi)
    np.testing.assert_allclose(force, nearest, rtol=1e-9, atol=1e-9)
    assert policy.saturation_fraction == pytest.approx(np.mean(~reachable))
    assert policy.linear_gain is None and exact_return(policy) is None and stationary_cost(policy) is None


def test_passive_policy_is_zero_force_or_the_designs_damper():
    semi = ControlSetup(actuator="semi-active")
    _, obs = _states_and_obs(semi, n=3)
    assert semi.damping(PassivePolicy(semi)(obs)) == pytest.approx(semi.design[3])
    active = ControlSetup()
    np.testing.assert_array_equal(PassivePolicy(active)(obs), np.zeros((3, 1)))


def test_baselines_by_actuator_and_observation_and_refusals():
    names = {key: [p.name for p in baselines(ControlSetup(**kw))] for key, kw in {
        "suspension": {}, "seat": dict(actuator="seat"), "semi": dict(actuator="semi-active"),
        "sensors": dict(observation="sensors")}.items()}
    assert names == {"suspension": ["passive", "LQR", "skyhook", "groundhook"], "seat": ["passive", "LQR"],
                     "semi": ["passive", "skyhook", "groundhook", "clipped-optimal"], "sensors": ["passive", "LQG"]}
    with pytest.raises(ValueError, match="active actuator"):
        StateFeedbackPolicy(ControlSetup(actuator="semi-active"), np.zeros(16), "x")
    with pytest.raises(ValueError, match="'sensors' observation"):
        LQGPolicy(ControlSetup())
    with pytest.raises(ValueError, match="needs the 'state' observation"):
        lqr_policy(ControlSetup(observation="sensors"))(np.zeros((1, 5), np.float32))


def test_policies_drive_the_single_env_too():
    env = SeatSuspensionControlEnv(observation="sensors")
    policy = LQGPolicy(env.setup)
    obs, _ = env.reset(seed=0)
    policy.reset(1)
    for _ in range(10):
        action = policy(obs[None])[0]
        obs, _, _, _, info = env.step(action)
        assert info["force"] == pytest.approx(float(action[0]) * env.setup.u_max)


def test_clipped_optimal_beats_passive_and_the_semi_active_laws_stay_in_range():
    # Monte Carlo on the vector env (the semi-active closed loop is not linear): 128 episodes of 2 000 steps
    envs = SeatSuspensionControlVectorEnv(128, actuator="semi-active")
    passive = monte_carlo_return(envs, PassivePolicy(envs.setup), seed=4)
    clipped = monte_carlo_return(envs, clipped_optimal_policy(envs.setup), seed=4)
    assert clipped.mean - passive.mean > 3 * np.hypot(clipped.se, passive.se)
    assert 0 < clipped.saturation_fraction < 1
    assert exact_return(PassivePolicy(envs.setup)) == pytest.approx(-stationary_cost(PassivePolicy(envs.setup))
                                                                     * envs.setup.T, rel=1e-9)


def test_sb3_adapter_episodes_and_a_ppo_update():
    sb3 = pytest.importorskip("stable_baselines3")
    torch = pytest.importorskip("torch")
    from qcar_gym.envs.sb3 import ControlVecEnv

    venv = ControlVecEnv(4, T=5)
    venv.seed(3)
    obs = venv.reset()
    assert obs.shape == (4, 16)
    for k in range(5):
        obs, rewards, dones, infos = venv.step(np.zeros((4, 1), np.float32))
    assert dones.all() and rewards.dtype == np.float32
    assert all(i["TimeLimit.truncated"] and i["terminal_observation"].shape == (16,) for i in infos)
    assert (venv.envs.core.t == 0).all()  # reset in the same step
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        model = sb3.PPO("MlpPolicy", ControlVecEnv(2, T=8), n_steps=8, batch_size=8, n_epochs=1, seed=0,
                        device="cpu")
        model.learn(total_timesteps=16)
    finally:
        torch.set_num_threads(threads)
    assert model.num_timesteps == 16


def test_missing_stable_baselines3_names_the_rl_extra(monkeypatch):
    from qcar_gym.utils.extras import MissingExtraError

    monkeypatch.setitem(sys.modules, "stable_baselines3", None)
    for name in ("stable_baselines3.common.vec_env", "stable_baselines3.common", "qcar_gym.envs.sb3",
                 "qcar_gym.envs.sb3"):
        monkeypatch.delitem(sys.modules, name, raising=False)
    with pytest.raises(MissingExtraError, match=r'qcar_gym.envs.sb3.*pip install "qcar-gym\[rl\]"'):
        importlib.import_module("qcar_gym.envs.sb3")


def test_sb3_adapter_docstring_example_runs():
    pytest.importorskip("stable_baselines3")
    import doctest

    import qcar_gym.envs.sb3 as module

    result = doctest.testmod(module)
    assert result.attempted > 0 and result.failed == 0
