"""The contextual design env ``qcar_gym/SeatSuspensionContext-v0``: API checkers, vector env, SB3 adapter, regret."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import qcar_gym
from qcar_gym.problems.datasets import shipped_dataset
from qcar_gym.envs.spaces import design_to_action

ID = "qcar_gym/SeatSuspensionContext-v0"
FEASIBLE = qcar_gym.condition_space("ride").restrict(road_class=("A", "B"))


def _grid_distribution(rng):
    """Conditions drawn from the shipped ride dataset's grid (so f* is looked up, not solved)."""
    data = shipped_dataset("ride")
    i = int(rng.integers(0, len(data)))
    return {"m": float(data.columns["m"][i]), "speed": float(data.columns["speed"][i]),
            "road_class": str(data.columns["road_class"][i])}


def _feasible_grid_distribution(rng):
    """Conditions of the shipped ride dataset's grid where some design is feasible (f* looked up, never nan)."""
    data = shipped_dataset("ride")
    i = int(rng.choice(np.flatnonzero(data.columns["feasible"])))
    return {"m": float(data.columns["m"][i]), "speed": float(data.columns["speed"][i]),
            "road_class": str(data.columns["road_class"][i])}


def test_gymnasium_check_env():
    check_env(gym.make(ID).unwrapped)
    # regret is nan where no design is feasible (nan != nan in the checker's determinism test): feasible grid
    # conditions, whose f* the env looks up (off the grid it solves, ~0.5 CPU-s a condition: regret_off_the_grid)
    check_env(gym.make(ID, regret_info=True, condition_distribution=_feasible_grid_distribution).unwrapped)
    check_env(gym.make(ID, problem="paper", objective="SD").unwrapped)


def test_sb3_check_env():
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    sb3_check_env(gym.make(ID).unwrapped, warn=True)


def test_observation_is_the_normalised_condition_and_reset_options_set_it():
    env = gym.make(ID)
    obs, info = env.reset(seed=0, options={"conditions": {"m": 110.0, "speed": 10.0, "road_class": "E"}})
    np.testing.assert_array_equal(obs, np.array([1.0, 0.0, 1.0], dtype=np.float32))
    assert info == {"conditions": {"m": 110.0, "speed": 10.0, "road_class": "E"}}
    obs, info = env.reset(options={"conditions": {"m": 50.0}})  # others: the base problem's (C, 25 m/s)
    assert info["conditions"] == {"m": 50.0, "speed": 25.0, "road_class": "C"}
    a = env.reset(seed=3)[1]["conditions"]
    b = env.reset(seed=3)[1]["conditions"]
    assert a == b
    with pytest.raises(ValueError, match="outside its range"):
        env.reset(options={"conditions": {"m": 200.0}})
    with pytest.raises(ValueError, match="not supported"):
        env.reset(options={"road": 1})


def test_reward_is_the_single_condition_envs_reward():
    """Independent of the per-row path: the reward at a condition equals -(f + P v) of the problem built at that
    condition."""
    env = gym.make(ID, penalty=123.0)
    cond = {"m": 95.0, "speed": 33.0, "road_class": "C"}
    env.reset(options={"conditions": cond})
    action = np.array([0.2, -0.5, 0.9, -0.1], dtype=np.float32)
    _, reward, *_, info = env.step(action)
    prob = qcar_gym.make_problem("ride", **cond)
    x = info["x"]
    want = prob.objective("AW_seat")(x)[0] + 123.0 * prob.violation(x)[0]
    assert reward == pytest.approx(-want, rel=1e-12)
    assert info["feasible"] == (prob.violation(x)[0] == 0)


def test_regret_is_nonnegative_and_zero_at_the_reference_design():
    env = gym.make(ID, regret_info=True, condition_distribution=_grid_distribution)
    rng = np.random.default_rng(0)
    data = shipped_dataset("ride")
    seen_feasible = 0
    for k in range(40):
        _, info = env.reset(seed=k)
        _, _, _, _, step = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
        if np.isnan(step["optimum"]):
            assert not data.columns["feasible"][data.lookup(info["conditions"])]
            continue
        seen_feasible += 1
        assert step["regret"] >= -1e-6 * step["optimum"]
    assert seen_feasible >= 5
    # at the reference design of a feasible grid condition the regret is 0
    i = int(np.flatnonzero(data.columns["feasible"])[3])
    cond = {k: data.columns[k][i].item() for k in ("m", "speed", "road_class")}
    x = np.array([data.columns[k][i] for k in ("k_c", "c_c", "k_s", "c_s")])
    env.reset(options={"conditions": cond})
    _, _, _, _, step = env.step(design_to_action(x, env.unwrapped.task.bounds))
    assert abs(step["regret"]) <= 1e-9 * step["optimum"]


def test_regret_off_the_grid_uses_the_solver():
    env = gym.make(ID, regret_info=True)
    cond = {"m": 95.0, "speed": 17.0, "road_class": "B"}  # 17 m/s lies between the dataset's speed levels
    ref = qcar_gym.reference_for("ride", cond, "AW_seat")
    env.reset(options={"conditions": cond})
    _, _, _, _, step = env.step(design_to_action(ref.x, env.unwrapped.task.bounds))
    assert step["optimum"] == ref.fun and abs(step["regret"]) <= 1e-9 * ref.fun
    env.reset(options={"conditions": {"road_class": "E", "speed": 35.0}})
    _, _, _, _, step = env.step(np.zeros(4, np.float32))
    assert np.isnan(step["regret"]) and not step["feasible"]


def test_default_penalty_makes_no_infeasible_grid_design_beat_the_optimum():
    """The default penalty's documented property, checked at every eighth feasible grid condition (12 of 89) on a
    5^4 grid of the box (another grid than the 7^4 one the bound was measured on)."""
    env = gym.make(ID)
    task = env.unwrapped.task
    data = shipped_dataset("ride")
    b = task.bounds
    axes = np.linspace(0, 1, 5)
    U = np.stack(np.meshgrid(*([axes] * 4), indexing="ij"), -1).reshape(-1, 4)
    X = b[:, 0] + U * (b[:, 1] - b[:, 0])
    for i in np.flatnonzero(data.columns["feasible"])[::8]:
        cond = {k: data.columns[k][i].item() for k in ("m", "speed", "road_class")}
        prob = qcar_gym.make_problem("ride", **cond)
        f = prob.objective("AW_seat")(X) + task.penalty * prob.violation(X)
        assert f.min() >= data.columns["objective"][i] * (1 - 1e-9)


@pytest.mark.parametrize("mode", [AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP])
def test_vector_env_equals_sync_vector_env_of_single_envs(mode):
    kw = dict(regret_info=True, condition_distribution=_grid_distribution)
    n = 5
    vec = gym.make_vec(ID, num_envs=n, vectorization_mode="vector_entry_point", autoreset_mode=mode, **kw)
    ref = SyncVectorEnv([lambda: gym.make(ID, **kw) for _ in range(n)], autoreset_mode=mode)
    o1, i1 = vec.reset(seed=11)
    o2, i2 = ref.reset(seed=11)
    np.testing.assert_array_equal(o1, o2)
    _same_infos(i1, i2)
    rng = np.random.default_rng(1)
    for _ in range(4):
        a = rng.uniform(-1, 1, (n, 4)).astype(np.float32)
        r1 = vec.step(a)
        r2 = ref.step(a)
        for u, v in zip(r1[:4], r2[:4]):
            np.testing.assert_array_equal(u, v)
        _same_infos(r1[4], r2[4])


def _same_infos(a: dict, b: dict):
    assert set(a) == set(b), (sorted(a), sorted(b))
    for k in a:
        if k.startswith("_"):
            np.testing.assert_array_equal(a[k], b[k])
            continue
        mask = a[f"_{k}"]
        if isinstance(a[k], dict):
            _same_infos(a[k], b[k])
        elif k == "final_obs":
            for u, v, m in zip(a[k], b[k], mask):
                if m:
                    np.testing.assert_array_equal(u, v)
        else:
            np.testing.assert_array_equal(np.asarray(a[k])[mask], np.asarray(b[k])[mask])


def test_vector_env_evaluates_mixed_conditions_in_one_call(monkeypatch):
    vec = gym.make_vec(ID, num_envs=6, vectorization_mode="vector_entry_point", penalty=50.0)
    calls = []
    task = vec.unwrapped.task
    original = task.base._evaluate  # every evaluation of a Problem goes through its _evaluate hook

    def counting(X, conditions, names):
        calls.append(len(X))
        return original(X, conditions, names)

    monkeypatch.setattr(task.base, "_evaluate", counting)
    vec.reset(seed=0)
    vec.step(np.zeros((6, 4), np.float32))
    assert calls == [6]


def test_bad_configuration_raises():
    with pytest.raises(ValueError, match="are the env's conditions"):
        gym.make(ID, m=80.0)
    with pytest.raises(ValueError, match="penalty must be"):
        gym.make(ID, penalty=-1.0)
    with pytest.raises(ValueError, match="penalty applies to problems with constraints only"):
        gym.make(ID, problem="paper", penalty=1.0)
    with pytest.raises(ValueError, match="unknown objective"):
        gym.make(ID, objective="CF")
    with pytest.raises(ValueError, match="pass penalty="):
        gym.make(ID, objective="SD_rms")
    with pytest.raises(ValueError, match="condition_distribution must be"):
        gym.make(ID, condition_distribution="uniform")


def test_sb3_adapter_batches_and_learns_a_little():
    from stable_baselines3 import PPO

    from qcar_gym.envs.sb3 import ContextDesignVecEnv

    venv = ContextDesignVecEnv(num_envs=8, seed=0, condition_distribution=FEASIBLE)
    obs = venv.reset()
    again = ContextDesignVecEnv(num_envs=8, seed=0, condition_distribution=FEASIBLE).reset()
    np.testing.assert_array_equal(obs, again)  # seeded conditions
    assert obs.shape == (8, 3) and venv.observation_space.contains(obs[0])
    actions = np.random.default_rng(0).uniform(-1, 1, (8, 4)).astype(np.float32)
    conds = [c["conditions"] for c in venv.reset_infos]
    nobs, rewards, dones, infos = venv.step(actions)
    single = gym.make(ID, condition_distribution=FEASIBLE)
    for i in range(8):
        single.reset(options={"conditions": conds[i]})
        assert rewards[i] == np.float32(single.step(actions[i])[1])
        assert infos[i]["conditions"] == conds[i]
    assert dones.all() and not np.array_equal(nobs, obs)
    model = PPO("MlpPolicy", venv, n_steps=8, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(64)
    a, _ = model.predict(nobs, deterministic=True)
    assert a.shape == (8, 4)


def test_paper_contextual_env_regret_at_a_grid_mass():
    data = shipped_dataset("paper")
    env = gym.make(ID, problem="paper", regret_info=True)
    x = np.array([data.columns[k][2] for k in ("k_c", "c_c", "k_s", "c_s")])
    obs, _ = env.reset(options={"conditions": {"m": 70.0}})
    assert obs.tolist() == [pytest.approx(1 / 3)]
    _, reward, *_, info = env.step(design_to_action(x, env.unwrapped.task.bounds))
    assert info["optimum"] == data.columns["objective"][2] and abs(info["regret"]) <= 1e-9
    assert reward == pytest.approx(-info["J_mixed"], rel=1e-12)
    env.reset(options={"conditions": {"m": 70.0}})
    _, _, *_, info = env.step(np.zeros(4, np.float32))
    assert info["regret"] > 0
