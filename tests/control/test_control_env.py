"""``qcar_gym/SeatSuspensionControl-v0`` and its vector env: checkers, dynamics, reward, episodes, seeding, errors."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode
from scipy.integrate import solve_ivp

import qcar_gym
from qcar_gym.envs.control_core import ControlBatch
from qcar_gym.control.plant import continuous_model
from qcar_gym.control.setup import ControlSetup
from qcar_gym.envs.control import SeatSuspensionControlEnv, SeatSuspensionControlVectorEnv
from qcar_gym.metrics.iso2631 import wk_state_space
from qcar_gym.metrics.stationary import G
from qcar_gym.model.state_space import IP, IS, IU, mass_stiffness_damping

ENV_ID = "qcar_gym/SeatSuspensionControl-v0"
RIDE_SPACE = qcar_gym.condition_space("ride")
VARIANTS = [dict(), dict(observation="sensors"), dict(actuator="seat"), dict(actuator="semi-active"),
            dict(actuator="seat", observation="sensors", condition_distribution=RIDE_SPACE)]


@pytest.mark.parametrize("kwargs", VARIANTS, ids=["state", "sensors", "seat", "semi-active", "seat-sensors-dist"])
def test_gymnasium_checker_accepts_every_variant(kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker reports problems as warnings: none allowed
        check_env(gym.make(ENV_ID, **kwargs).unwrapped)


def test_stable_baselines3_checker_accepts_the_env():
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_checker.check_env(SeatSuspensionControlEnv())
        sb3_checker.check_env(SeatSuspensionControlEnv(observation="sensors", condition_distribution=RIDE_SPACE))


def test_registered_with_its_vector_entry_point():
    spec = gym.spec(ENV_ID)
    assert spec.vector_entry_point == "qcar_gym.envs.control:SeatSuspensionControlVectorEnv"
    assert ENV_ID in qcar_gym.envs.ENV_IDS
    envs = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", actuator="seat")
    assert isinstance(envs.unwrapped, SeatSuspensionControlVectorEnv) and envs.unwrapped.setup.actuator == "seat"
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (3, 16) and obs.dtype == np.float32


class _Draws:
    """A stand-in generator: ``standard_normal`` gives ``reset_value`` for the first draw, zeros afterwards."""

    def __init__(self, reset_value: float):
        self.first = True
        self.reset_value = reset_value

    def standard_normal(self, size):
        out = np.full(size, self.reset_value if self.first else 0.0)
        self.first = False
        return out


@pytest.mark.parametrize("actuator,action", [("suspension", 0.4), ("seat", -0.7), ("semi-active", 0.9)])
def test_one_noise_free_step_is_the_integrated_continuous_model_and_its_stage_cost(actuator, action):
    setup = ControlSetup(actuator=actuator, observation="sensors", rho_sd=0.3, rho_td=0.2, rho_u=0.05, u_ref=500.0)
    core = ControlBatch(setup, 1)
    core.reset(np.array([0]), _Draws(0.7), clear_noise=True)
    x0 = core.x[0].copy()
    cost, y, u = core.step(np.array([action]), _Draws(0.0))
    # the held force, written out: u_max a, or the damper's force beyond c_s
    v_rel = x0[4 + IS] - x0[4 + IU]
    c = setup.c_min + (action + 1) / 2 * (setup.c_max - setup.c_min)
    expected_u = (-(c - setup.design[3]) * v_rel) if actuator == "semi-active" else action * setup.u_max
    assert u[0] == pytest.approx(expected_u, rel=1e-12)
    # the next state, by integrating the continuous model with the force held (road velocity 0: no noise)
    model = continuous_model(setup.params, np.array(setup.design)[None], np.array([setup.m]), actuator)
    sol = solve_ivp(lambda t, x: model.A[0] @ x + model.B_u[0] * expected_u, (0.0, setup.dt), x0,
                    method="DOP853", rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(core.x[0], sol.y[:, -1], rtol=0, atol=1e-9 * np.abs(sol.y[:, -1]).max())
    # the stage cost at x0, from the definitions
    p = setup.params
    a_w = wk_state_space().c @ x0[8:]
    sd = x0[IS] - x0[IU]
    dtl = p.k_y * (0.0 - x0[IU]) / ((setup.m + p.m_s + p.m_u) * G)  # road-relative: z_r - z_u = -y_u
    np.testing.assert_allclose(y[0], [a_w, sd, dtl], rtol=1e-12)
    expected = a_w**2 + 0.3 * (sd / (setup.s_max / 3)) ** 2 + 0.2 * (dtl / (1 / 3)) ** 2 + 0.05 * (u[0] / 500) ** 2
    assert cost[0] == pytest.approx(expected, rel=1e-12)
    # the sensors after the step (noise-free here): accelerations at t_1 with the force of the step
    M, K, C = mass_stiffness_damping(p, np.array(setup.design)[None], np.array([setup.m]))
    x1 = core.x[0]
    f = np.zeros(4)
    if actuator == "seat":
        f[IP], f[IS] = expected_u, -expected_u
    else:
        f[IS], f[IU] = expected_u, -expected_u
    acc = (-K[0] @ x1[:4] - C[0] @ x1[4:8] + f) / M[0]
    obs = core.observations()[0].astype(float)
    scaled = obs[:4] * setup.sensor_scale
    np.testing.assert_allclose(scaled, [acc[IS], acc[IP], x1[IS] - x1[IU], x1[4 + IS] - x1[4 + IU]], rtol=2e-7,
                               atol=1e-7 * np.abs(scaled).max())
    assert obs[4] == pytest.approx(expected_u / 500.0, rel=1e-6)


def test_reward_and_info_follow_their_definitions_with_custom_weights():
    env = SeatSuspensionControlEnv(rho_sd=0.5, rho_td=0.25, rho_u=0.2, u_ref=700.0, s_max=0.05)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(20):
        a = rng.uniform(-1, 1, 1).astype(np.float32)
        _, reward, terminated, truncated, info = env.step(a)
        expected = (info["a_w"] ** 2 + 0.5 * (info["SD"] / (0.05 / 3)) ** 2 + 0.25 * (info["DTL"] * 3) ** 2
                    + 0.2 * (info["force"] / 700.0) ** 2)
        assert reward == pytest.approx(-expected, rel=1e-12)
        assert info["force"] == pytest.approx(float(a[0]) * 2000.0, rel=1e-7)
        assert info["rattle"] == pytest.approx(abs(info["SD"]) - 0.05, rel=1e-15)
        assert info["road_holding"] == pytest.approx(-1.0 - info["DTL"], rel=1e-15)
        assert terminated is False and truncated is False
        assert all(type(v) is float for v in info.values())


def test_semi_active_damper_at_c_s_is_the_passive_car_and_reports_its_damping():
    passive = SeatSuspensionControlEnv()
    semi = SeatSuspensionControlEnv(actuator="semi-active")
    a = semi.setup.damping_to_action(semi.setup.design[3])
    o1, _ = passive.reset(seed=11)
    o2, _ = semi.reset(seed=11)
    np.testing.assert_array_equal(o1, o2)
    for _ in range(50):
        o1, r1, *_ = passive.step(np.zeros(1))
        o2, r2, _, _, info = semi.step(np.array([a]))
        assert r2 == pytest.approx(r1, rel=1e-12, abs=1e-15)
        assert info["damping"] == pytest.approx(semi.setup.design[3], rel=1e-12)
        assert abs(info["force"]) < 1e-9
    _, _, _, _, info = semi.step(np.array([1.0]))
    assert info["damping"] == semi.setup.c_max


def test_episode_is_truncated_after_T_steps_and_refuses_steps_after_the_end():
    env = SeatSuspensionControlEnv(T=5)
    with pytest.raises(ResetNeeded):
        env.step(np.zeros(1))
    env.reset(seed=0)
    flags = [env.step(np.zeros(1))[2:4] for _ in range(5)]
    assert flags == [(False, False)] * 4 + [(False, True)]
    with pytest.raises(ResetNeeded):
        env.step(np.zeros(1))


def _rollout(env, seed, n_steps, batched):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(1)
    out = [obs]
    for _ in range(n_steps):
        a = rng.uniform(-1, 1, (1, 1) if batched else (1,))
        obs, reward, *_ = env.step(a)
        out += [obs, np.atleast_1d(reward)]
    return np.concatenate([np.ravel(o) for o in out])


@pytest.mark.parametrize("kwargs", [dict(), dict(observation="sensors", condition_distribution=RIDE_SPACE)])
def test_single_env_is_the_vector_env_at_one_sub_env_and_seeds_reproduce(kwargs):
    single = _rollout(SeatSuspensionControlEnv(**kwargs), 5, 300, batched=False)  # > one block of noise draws
    vector = _rollout(SeatSuspensionControlVectorEnv(1, **kwargs), 5, 300, batched=True)
    np.testing.assert_array_equal(single, vector)
    again = _rollout(SeatSuspensionControlEnv(**kwargs), 5, 300, batched=False)
    np.testing.assert_array_equal(single, again)
    other = _rollout(SeatSuspensionControlEnv(**kwargs), 6, 300, batched=False)
    assert not np.array_equal(single, other)


def test_vector_env_autoreset_modes():
    T = 3
    nxt = SeatSuspensionControlVectorEnv(2, T=T)
    nxt.reset(seed=0)
    zeros = np.zeros((2, 1))
    for _ in range(T - 1):
        _, _, _, trunc, _ = nxt.step(zeros)
        assert not trunc.any()
    _, _, term, trunc, infos = nxt.step(zeros)
    assert trunc.all() and not term.any() and infos["_a_w"].all()
    obs, rewards, term, trunc, infos = nxt.step(zeros)  # NEXT_STEP: the reset step
    assert (rewards == 0).all() and not trunc.any() and infos == {}
    assert (nxt.core.t == 0).all()

    same = SeatSuspensionControlVectorEnv(2, T=T, autoreset_mode="SameStep")
    same.reset(seed=0)
    for _ in range(T - 1):
        same.step(zeros)
    obs, rewards, term, trunc, infos = same.step(zeros)
    assert trunc.all() and infos["_final_obs"].all() and infos["final_info"]["_a_w"].all()
    assert infos["final_obs"][0].shape == (16,) and (rewards != 0).all() and (same.core.t == 0).all()

    off = SeatSuspensionControlVectorEnv(2, T=T, autoreset_mode=AutoresetMode.DISABLED)
    off.reset(seed=0)
    for _ in range(T):
        off.step(zeros)
    with pytest.raises(ValueError, match="reset_mask"):
        off.step(zeros)
    off.reset(options={"reset_mask": np.array([True, True])})
    off.step(zeros)


def test_a_condition_distribution_draws_each_episodes_plant():
    # one condition far from the nominal one (class E at 35 m/s, 100 kg): the initial states and the first
    # stage costs have that condition's passive stationary law, and the observation carries the condition
    space = RIDE_SPACE.restrict(m=(100.0, 100.0), speed=(35.0, 35.0), road_class=("E",))
    n = 2000
    envs = SeatSuspensionControlVectorEnv(n, condition_distribution=space)
    obs, infos = envs.reset(seed=2)
    assert (infos["road_class"] == "E").all() and (infos["m"] == 100.0).all() and infos["_m"].all()
    np.testing.assert_array_equal(obs[:, 16:], np.tile(space.normalise({"m": 100.0, "speed": 35.0,
                                                                         "road_class": "E"}), (n, 1)))
    plant = envs.setup.plant({"m": 100.0, "speed": 35.0, "road_class": "E"})
    x = obs[:, :16].astype(float) * envs.setup.state_scale
    var = np.diag(plant.P0[0])
    np.testing.assert_allclose((x * x).mean(axis=0), var, rtol=0.15)  # 2 000 samples: 3.2 % per variance
    _, rewards, *_ = envs.step(np.zeros((n, 1)))
    expected = np.sum(plant.Q[0] * plant.P0[0])
    assert abs(-rewards.mean() - expected) < 4 * rewards.std() / np.sqrt(n)
    assert expected > 5 * np.sum(envs.setup.nominal_plant.Q[0] * envs.setup.nominal_plant.P0[0])


BAD_SETUPS = [
    (dict(actuator="hydraulic"), "actuator must be one of"),
    (dict(observation="pixels"), "observation must be one of"),
    (dict(dt=0.0), "dt must be a positive finite number"),
    (dict(dt=-0.01), "dt must be a positive finite number"),
    (dict(rho_sd=0.0), "rho_sd must be a positive"),
    (dict(rho_td=-1.0), "rho_td must be a positive"),
    (dict(rho_u=float("nan")), "rho_u must be a positive"),
    (dict(u_ref=0), "u_ref must be a positive"),
    (dict(T=0), "T must be a positive integer"),
    (dict(T=2.5), "T must be a positive integer"),
    (dict(u_max=-5.0), "u_max must be a positive"),
    (dict(actuator="semi-active", u_max=100.0), "u_max is not used by the semi-active"),
    (dict(c_min=2000.0, c_max=1000.0), "c_min must be < c_max"),
    (dict(actuator="semi-active", c_min=1500.0), r"c_s=.* must lie in the damper range"),
    (dict(sensor_noise=(0.1, 0.1, 0.1)), "sensor_noise must be 4"),
    (dict(sensor_noise=(0.1, 0.1, 0.0, 0.1)), r"sensor_noise\[2\] must be a positive"),
    (dict(m=-70.0), "m must be a positive"),
    (dict(road_class="Z"), "road_class must be one of"),
    (dict(speed=0.0), "speed must be a finite number > 0"),
    (dict(s_max=float("inf")), "s_max must be a finite number > 0"),
    (dict(design=[1.0, 2.0, 3.0, 4.0]), "outside the design box"),
    (dict(condition_distribution={"m": (50, 60)}), "condition_distribution must be the ride problem's"),
    (dict(params="paper"), "params must be a qcar_gym Params"),
]


@pytest.mark.parametrize("kwargs,match", BAD_SETUPS, ids=[str(sorted(k))[2:-2].split("'")[0] + f"-{i}"
                                                          for i, (k, _) in enumerate(BAD_SETUPS)])
def test_bad_keywords_are_refused_naming_field_and_value(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SeatSuspensionControlEnv(**kwargs)


@pytest.mark.parametrize("action,match", [
    (np.array([np.nan]), r"action\[0\] must be finite"),
    (np.array([1.5], dtype=np.float32), r"outside the action space \[-1, 1\]"),
    (np.array([-1.01]), r"outside the action space"),
    (np.zeros(2), r"shape \(1,\)"),
    (np.array(["0.5"]), "real numeric"),
])
def test_bad_actions_are_refused(action, match):
    env = SeatSuspensionControlEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)
    envs = SeatSuspensionControlVectorEnv(2)
    envs.reset(seed=0)
    with pytest.raises(ValueError):
        envs.step(np.vstack([np.zeros_like(action[:1], dtype=float), action[:1].reshape(1, -1)[:, :1]])
                  if action.dtype.kind == "f" and action.size == 1 else np.zeros((2, 2)))


def test_actions_within_float32_rounding_of_the_bounds_are_pinned():
    env = SeatSuspensionControlEnv()
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([1.0 + 1e-8]))
    assert info["force"] == 2000.0
    with pytest.raises(ValueError, match="reset takes no options"):
        env.reset(options={"low": 0})


def test_an_autoreset_to_a_new_condition_uses_its_own_road_noise():
    # classes A and E differ 256-fold in road density: after the autoreset the class-A episodes' costs must
    # have class A's law (no road noise drawn ahead for the previous episode's plant)
    space = RIDE_SPACE.restrict(m=(100.0, 100.0), speed=(35.0, 35.0), road_class=("A", "E"))
    n = 1000
    envs = SeatSuspensionControlVectorEnv(n, condition_distribution=space, T=2)
    envs.reset(seed=8)
    zeros = np.zeros((n, 1))
    envs.step(zeros), envs.step(zeros)  # episode 1
    _, _, _, _, infos = envs.step(zeros)  # the reset step: new conditions
    envs.step(zeros)
    _, rewards, _, truncated, _ = envs.step(zeros)  # the second step of episode 2: x_1 carries e_0
    assert truncated.all()
    plant = envs.setup.plant({"m": 100.0, "speed": 35.0, "road_class": "A"})
    expected = np.sum(plant.Q[0] * plant.P0[0])
    a = infos["road_class"] == "A"
    assert 0.3 * n < a.sum() < 0.7 * n
    assert -rewards[a].mean() == pytest.approx(expected, rel=0.25)


def test_the_core_takes_a_plant_per_episode_for_other_designs():
    # what a co-design env needs: episodes with their own passive designs in one batch; each episode's
    # passive cost has its design's law (the ride problem's metrics)
    setup = ControlSetup()
    designs = np.array([setup.design, [9_000.0, 800.0, 15_000.0, 700.0]])
    n = 2000
    core = ControlBatch(setup, n, per_episode=True)
    idx = np.arange(n)
    for j in range(2):  # a one-row plant serves every index given
        core.set_plants(idx[j::2], setup.plant(designs=designs[j]))
    rng = np.random.default_rng(0)
    core.reset(idx, rng, clear_noise=True)
    cost, _, _ = core.step(np.zeros(n), rng)
    ride = qcar_gym.make_problem("ride").evaluate(designs)
    for j in range(2):
        expected = ride["AW_seat"][j] ** 2 + 0.1 * (3 * ride["SD_rms"][j] / 0.035) ** 2 + 0.1 * (3 * ride["DTL"][j]) ** 2
        c = cost[j::2]
        assert abs(c.mean() - expected) < 4 * c.std() / np.sqrt(len(c))
    with pytest.raises(ValueError, match="per_episode=True"):
        ControlBatch(setup, 2).set_plants(np.arange(2), setup.plant())
