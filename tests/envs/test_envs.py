"""Tests of the Gymnasium design environments (single and vector) and of the action map."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import qcar_gym
from qcar_gym.envs import ENV_IDS
from qcar_gym.problems.quarter_car import CONTEXT_FIELDS
from qcar_gym.envs.spaces import ACTION_TOLERANCE, action_to_design, design_to_action

ENV_ID = "qcar_gym/SeatSuspension-v0"
PAPER_J_MIXED = qcar_gym.make_problem("paper").reference("mixed").fun  # the reference solver's optimum
PAPER = qcar_gym.make_problem("paper")
#: Cheap, non-default scenarios (individual objective, no ideal point needed).
CHEAP_SCENARIOS = [
    dict(objective="HA", road="bump"),
    dict(objective="SD", road="iso8608", road_kwargs={"road_class": "D", "n_waves": 20}),
]


MO_ENV_ID = "qcar_gym/SeatSuspensionMO-v0"


def _registered_ids():
    return sorted(k for k in gym.registry if k.startswith("qcar_gym/"))


def _expected_design(a, bounds):
    """The affine map written out independently of the package: lo + (a + 1) / 2 * (hi - lo)."""
    a = np.asarray(a, dtype=np.float64)
    return bounds[:, 0] + (a + 1.0) / 2.0 * (bounds[:, 1] - bounds[:, 0])


def assert_same(a, b, path="info"):
    """Recursive equality of infos (dicts / arrays / object arrays), dtypes included.

    Exact, except that float values may differ in the last bits: the problem evaluates a batch of N designs and
    N batches of one with different floating-point orderings (observed: 1 ulp), so floats get ``rtol=1e-13``.
    """
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), f"{path}: keys {sorted(a)} != {sorted(b)}"
        for k in a:
            assert_same(a[k], b[k], f"{path}[{k!r}]")
    elif isinstance(a, np.ndarray) and a.dtype == object:
        assert isinstance(b, np.ndarray) and b.dtype == object and a.shape == b.shape, path
        for i, (u, v) in enumerate(zip(a, b)):
            assert_same(u, v, f"{path}[{i}]")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype, f"{path}: {a!r} vs {b!r}"
        if np.issubdtype(a.dtype, np.floating):
            np.testing.assert_allclose(a, b, rtol=1e-13, atol=0, err_msg=path)
        else:
            np.testing.assert_array_equal(a, b, err_msg=path)
    elif isinstance(a, float):
        assert type(b) is float and a == pytest.approx(b, rel=1e-13, abs=0), f"{path}: {a!r} != {b!r}"
    else:
        assert type(a) is type(b) and a == b, f"{path}: {a!r} != {b!r}"


# Registration -----------------------------------------------------------------------------------
def test_registered_ids_are_the_declared_ones():
    assert _registered_ids() == sorted(ENV_IDS) == sorted([ENV_ID, "qcar_gym/SeatSuspensionContext-v0", MO_ENV_ID,
                                                            "qcar_gym/SeatSuspensionControl-v0"])
    for env_id in (ENV_ID, "qcar_gym/SeatSuspensionContext-v0"):
        spec = gym.spec(env_id)
        assert spec.vector_entry_point is not None and spec.max_episode_steps is None


def test_make_with_module_prefix_in_fresh_interpreter():
    # a new process that has not imported qcar_gym (only optimizers, which does not) makes the env through the
    # "qcar_gym:" prefix (tests/support/fresh_interpreter.py; the same child checks test_optimizers' light import)
    from tests.support.fresh_interpreter import fresh_interpreter_report

    report = fresh_interpreter_report()
    assert report["qcar_gym_imported_before_make"] is False
    x = _expected_design(np.zeros(4), PAPER.bounds)
    assert float(report["reward"]) == -PAPER.evaluate(x)["CF"][0]
    assert report["terminated"] == "True" and report["truncated"] == "False"


# Checkers ---------------------------------------------------------------------------------------
# the paper objectives of SeatSuspension-v0 (the contextual env has its own checks: tests/envs/test_context_env.py)
@pytest.mark.parametrize("env_id", [ENV_ID])
@pytest.mark.parametrize("objective", qcar_gym.OBJECTIVES)
def test_gymnasium_check_env_every_objective(env_id, objective):
    env = gym.make(env_id, objective=objective)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker reports problems as warnings: none allowed
        check_env(env.unwrapped)


@pytest.mark.parametrize("kwargs", CHEAP_SCENARIOS, ids=["bump", "iso8608-random"])
def test_gymnasium_check_env_other_roads(kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(ENV_ID, **kwargs).unwrapped)


# Episode semantics ------------------------------------------------------------------------------
@pytest.mark.parametrize("objective", qcar_gym.OBJECTIVES)
def test_reward_is_minus_objective_of_mapped_design(objective):
    # every metric asked for, J_mixed included (by default the info holds J_mixed only where it is the objective:
    # test_default_info_reports_j_mixed_only_as_the_objective)
    env = gym.make(ENV_ID, objective=objective, info_metrics=PAPER.metric_names)
    rng = np.random.default_rng(7)
    for _ in range(3):
        obs0, _ = env.reset(seed=int(rng.integers(1000)))
        a = rng.uniform(-1, 1, 4).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(a)
        x = _expected_design(a, PAPER.bounds)
        m = PAPER.evaluate(x)
        key = "J_mixed" if objective == "mixed" else objective
        np.testing.assert_allclose(info["x"], x, rtol=1e-15)
        assert reward == pytest.approx(-m[key][0], rel=1e-12)
        assert terminated is True and truncated is False
        for k in ("HA", "CF", "SD", "TD", "SMA", "VDV", "J_mixed"):
            assert info[k] == pytest.approx(m[k][0], rel=1e-12)
        assert "ideal" not in info and env.unwrapped.problem.ideal == pytest.approx(PAPER.ideal, rel=1e-12)
        np.testing.assert_array_equal(obs, obs0)


@pytest.mark.parametrize("objective", ["mixed", "CF"])
def test_default_info_reports_j_mixed_only_as_the_objective(objective):
    """The info reports every metric but the costly J_mixed, unless it is the objective or asked for by
    ``info_metrics=`` (which replaced ``mixed_info=``); ``info_metrics`` limits the info to the metrics named."""
    a = np.array([0.5, -0.25, 1.0, -1.0], np.float32)
    env = gym.make(ENV_ID, objective=objective)
    env.reset(seed=0)
    info = env.step(a)[-1]
    m = PAPER.evaluate(_expected_design(a, PAPER.bounds))
    assert ("J_mixed" in info) == (objective == "mixed")
    for k in ("HA", "CF", "SD", "TD", "SMA", "VDV"):
        assert info[k] == pytest.approx(m[k][0], rel=1e-12)
    env = gym.make(ENV_ID, objective=objective, info_metrics=("HA", "J_mixed"))
    env.reset(seed=0)
    _, reward, _, _, info = env.step(a)
    assert sorted(info) == ["HA", "J_mixed", "x"]
    assert info["J_mixed"] == pytest.approx(m["J_mixed"][0], rel=1e-12)
    assert reward == pytest.approx(-m["J_mixed" if objective == "mixed" else objective][0], rel=1e-12)


def test_reference_optimum_gives_paper_reward():
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    x_star = np.array([2500.0, 145.868, 8000.0, 1470.0])
    a = design_to_action(x_star, PAPER.bounds).astype(np.float32)
    _, reward, *_ = env.step(a)
    assert reward == pytest.approx(-PAPER_J_MIXED, rel=1e-4)  # x_star is printed to 6 digits


def test_observation_is_normalised_context():
    obs, _ = gym.make(ENV_ID).reset(seed=0)
    paper = dict(zip(CONTEXT_FIELDS, obs))
    assert [paper[k] for k in ("m", "m_s", "m_u", "k_y", "c_t", "k_t")] == [1.0] * 6
    assert (paper["road_step"], paper["road_bump"], paper["road_iso8608"], paper["road_level"]) == (1, 0, 0, 1)
    env = gym.make(ENV_ID, objective="HA", m=80.0, k_y=200_000.0, road="bump",
                   road_kwargs={"speed": 10.0, "height": 0.1})
    obs, _ = env.reset(seed=0)
    ctx = dict(zip(CONTEXT_FIELDS, obs))
    assert ctx["m"] == pytest.approx(80 / 65) and ctx["k_y"] == pytest.approx(200_000 / 160_000)
    assert (ctx["road_step"], ctx["road_bump"], ctx["road_speed"], ctx["road_level"]) == (0, 1, 2, 2)
    assert obs in env.observation_space


def test_overrides_flow_into_the_reward():
    env = gym.make(ENV_ID, objective="HA", m=80.0, bounds=((3000, 9000), (200, 900),
                                                                            (9000, 20000), (500, 1400)))
    env.reset(seed=0)
    a = np.array([0.5, -0.25, 1.0, -1.0], np.float32)
    _, reward, _, _, info = env.step(a)
    prob = qcar_gym.make_problem("paper", m=80.0, bounds=((3000, 9000), (200, 900), (9000, 20000), (500, 1400)))
    x = _expected_design(a, prob.bounds)
    assert reward == pytest.approx(-prob.metrics(x)["HA"][0], rel=1e-12)
    assert "J_mixed" not in info and "ideal" not in info
    assert info["x"][2] == 20000.0 and info["x"][3] == 500.0


def test_same_seed_same_everything_and_random_road_draws():
    kw = CHEAP_SCENARIOS[1]
    runs = []
    for _ in range(2):
        env = gym.make(ENV_ID, **kw)
        env.action_space.seed(3)
        out = []
        for ep in range(2):
            obs, info0 = env.reset(seed=11 if ep == 0 else None)
            out.append((obs, info0, *env.step(env.action_space.sample())))
        runs.append(out)
    for ep_a, ep_b in zip(*runs):
        for u, v in zip(ep_a, ep_b, strict=True):
            assert_same(u, v)
    seeds = [ep[1]["road_seed"] for ep in runs[0]]
    assert seeds[0] != seeds[1]  # each episode draws a new road
    assert seeds[0] == int(np.random.Generator(np.random.PCG64(11)).integers(0, 2**31 - 1))
    assert runs[0][0][-1]["road_seed"] == seeds[0]  # the step info names the episode's road
    prob = qcar_gym.make_problem("paper", road="iso8608", road_kwargs={**kw["road_kwargs"], "seed": seeds[0]})
    x = runs[0][0][-1]["x"]
    assert runs[0][0][3] == pytest.approx(-prob.metrics(x)["SD"][0], rel=1e-12)


def test_fixed_iso_road_is_not_redrawn():
    env = gym.make(ENV_ID, objective="TD", road="iso8608", road_kwargs={"seed": 5, "n_waves": 20})
    _, info = env.reset(seed=0)
    assert info == {} and env.unwrapped.problem.road.seed == 5


def test_step_needs_reset():
    env = gym.make(ENV_ID).unwrapped
    with pytest.raises(ResetNeeded):
        env.step(np.zeros(4, np.float32))
    env.reset(seed=0)
    env.step(np.zeros(4, np.float32))
    with pytest.raises(ResetNeeded):
        env.step(np.zeros(4, np.float32))


# Bad input --------------------------------------------------------------------------------------
@pytest.mark.parametrize("action, match", [
    (np.array([np.nan, 0, 0, 0], np.float32), "finite"),
    (np.array([0, np.inf, 0, 0], np.float32), "finite"),
    (np.array([0, 0, 1.5, 0], np.float32), r"action\[2\] = 1.5 is outside"),
    (np.array([0, 0, 0, -1.00001], np.float32), "outside"),
    (np.zeros(3, np.float32), "shape"),
    (np.zeros((1, 4), np.float32), "shape"),
    (np.array(["a", "b", "c", "d"]), "numeric"),
])
def test_bad_actions_raise(action, match):
    env = gym.make(ENV_ID).unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)
    venv = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    batch = np.stack([np.zeros_like(action), action]) if action.shape == (4,) else action
    with pytest.raises(ValueError):
        venv.step(batch)


@pytest.mark.parametrize("kwargs, match", [
    (dict(objective="comfort"), "unknown objective 'comfort'"),
    (dict(road="gravel"), "unknown road 'gravel'"),
    (dict(road="bump", road_kwargs={"width": 1}), "bad arguments"),
    (dict(mass=70), "unknown parameter"),
    (dict(m=-1.0), "m must be a positive"),
    (dict(info_metrics=("comfort",)), r"unknown metric name\(s\) \['comfort'\]"),
    (dict(mixed_info=False), "mixed_info"),  # the keyword is gone: an unknown keyword of the paper problem
    # ("human" is not refused by gym.make any more: the env renders rgb_array, which Gymnasium wraps in
    # HumanRendering; see test_env_integration.py)
    (dict(render_mode="ansi"), "render_mode"),
])
@pytest.mark.filterwarnings("ignore:.*render_mode:UserWarning")
def test_bad_env_arguments_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make(ENV_ID, **kwargs)
    with pytest.raises(ValueError, match=match):
        gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", **kwargs)


def test_bad_vector_arguments_raise():
    for n in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match="num_envs"):
            gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point")
    with pytest.raises(ValueError, match="autoreset_mode"):
        gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", autoreset_mode="Sometimes")
    venv = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point")
    with pytest.raises(ValueError, match="reset_mask"):
        venv.reset(options={"reset_mask": np.array([1, 0])})
    with pytest.raises(ValueError, match="seed"):
        venv.reset(seed=[1, 2, 3])


# Action map -------------------------------------------------------------------------------------
def test_action_map_endpoints_tolerance_and_inverse():
    b = PAPER.bounds
    np.testing.assert_array_equal(action_to_design(-np.ones(4, np.float32), b), b[:, 0])
    np.testing.assert_array_equal(action_to_design(np.ones(4, np.float32), b), b[:, 1])
    just_over = np.full(4, np.nextafter(np.float32(1), np.float32(2)))
    assert float(just_over[0]) - 1.0 <= ACTION_TOLERANCE
    np.testing.assert_array_equal(action_to_design(just_over, b), b[:, 1])  # pinned, never outside
    np.testing.assert_array_equal(action_to_design(-just_over, b), b[:, 0])
    with pytest.raises(ValueError, match="outside"):
        action_to_design(np.full(4, 1.0 + 4 * ACTION_TOLERANCE), b)
    A = np.random.default_rng(0).uniform(-1, 1, (200, 4))
    X = action_to_design(A, b, batched=True)
    np.testing.assert_allclose(X, _expected_design(A, b), rtol=1e-15)
    assert ((X >= b[:, 0]) & (X <= b[:, 1])).all()
    np.testing.assert_allclose(design_to_action(X, b, batched=True), A, atol=1e-12)
    with pytest.raises(ValueError, match="outside the design box"):
        design_to_action(b[:, 1] * 1.01, b)
    with pytest.raises(ValueError, match="bounds row 1"):
        action_to_design(np.zeros(2), [[0, 1], [2, 2]])


# Vector env -------------------------------------------------------------------------------------
def _rollout(venv, actions, seed):
    out = [venv.reset(seed=seed)]
    for a in actions:
        out.append(venv.step(a))
    return out


def _compare_rollouts(ours, ref):
    for step_ours, step_ref in zip(ours, ref, strict=True):
        for u, v in zip(step_ours, step_ref, strict=True):
            assert_same(u, v, "step")


@pytest.mark.parametrize("mode", list(AutoresetMode))
@pytest.mark.parametrize("kwargs", [dict(objective="mixed"), CHEAP_SCENARIOS[1]], ids=["step-mixed", "iso-random"])
def test_vector_env_equals_sync_vector_of_single_envs(mode, kwargs):
    n = 4 if kwargs.get("road") != "iso8608" else 2
    actions = np.random.default_rng(1).uniform(-1, 1, (3, n, 4)).astype(np.float32)
    ours = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", autoreset_mode=mode, **kwargs)
    ref = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode},
                       **kwargs)
    assert ours.metadata["autoreset_mode"] == mode
    assert ours.single_observation_space == ref.single_observation_space
    assert ours.action_space == ref.action_space and ours.observation_space == ref.observation_space
    if mode == AutoresetMode.DISABLED:
        mask = np.array([True] * n)
        r_ours, r_ref = [ours.reset(seed=5), ours.step(actions[0])], [ref.reset(seed=5), ref.step(actions[0])]
        r_ours.append(ours.reset(options={"reset_mask": mask.copy()}))
        r_ref.append(ref.reset(options={"reset_mask": mask.copy()}))
        r_ours.append(ours.step(actions[1]))
        r_ref.append(ref.step(actions[1]))
        _compare_rollouts(r_ours, r_ref)
        with pytest.raises(ValueError, match="reset_mask"):
            ours.step(actions[2])
    else:
        _compare_rollouts(_rollout(ours, actions, 5), _rollout(ref, actions, 5))


def test_vector_env_default_mode_is_same_step():
    venv = gym.make_vec(ENV_ID, num_envs=2)  # the spec's vector_entry_point is the default
    assert type(venv).__name__ == "SeatSuspensionVectorEnv"
    assert venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    venv.reset(seed=0)
    for _ in range(2):  # no wasted step: every step evaluates every sub-env
        _, rewards, terminated, _, infos = venv.step(np.zeros((2, 4), np.float32))
        assert terminated.all() and (rewards < 0).all() and infos["_final_info"].all()


def test_vector_env_evaluates_in_one_batched_call(monkeypatch):
    calls = []
    original = qcar_gym.PaperProblem._evaluate  # every evaluation of a Problem goes through its _evaluate hook

    def counting(self, X, conditions, names):
        calls.append(np.shape(X))
        return original(self, X, conditions, names)

    monkeypatch.setattr(qcar_gym.PaperProblem, "_evaluate", counting)
    n = 64
    venv = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    A = np.random.default_rng(2).uniform(-1, 1, (n, 4)).astype(np.float32)
    _, rewards, *_ = venv.step(A)
    assert calls == [(n, 4)]
    monkeypatch.undo()
    np.testing.assert_allclose(rewards, -PAPER.evaluate(_expected_design(A, PAPER.bounds))["J_mixed"], rtol=1e-12)


# README example ("Use it from your agent") ------------------------------------------------------
GYMNASIUM_EXAMPLE = '''\
import gymnasium as gym
import qcar_gym  # registers qcar_gym/SeatSuspension-v0

env = gym.make("qcar_gym/SeatSuspension-v0", objective="mixed")  # or "HA", road="bump", m=80.0, ...
obs, info = env.reset(seed=0)
env.action_space.seed(0)
action = env.action_space.sample()  # in [-1, 1]^4 -> (k_c, c_c, k_s, c_s) in the design box
obs, reward, terminated, truncated, info = env.step(action)  # one step per episode
print(reward, info["x"], info["J_mixed"])  # reward = -J_mixed(x)

envs = gym.make_vec("qcar_gym/SeatSuspension-v0", num_envs=1024)  # one batched evaluation per step
obs, infos = envs.reset(seed=0)
obs, rewards, terminated, truncated, infos = envs.step(envs.action_space.sample())
print(rewards.max(), infos["final_info"]["x"][rewards.argmax()])
'''


def test_gymnasium_readme_example_runs(capsys):
    namespace = {}
    exec(compile(GYMNASIUM_EXAMPLE, "<README gymnasium example>", "exec"), namespace)
    reward, info, rewards = namespace["reward"], namespace["info"], namespace["rewards"]
    assert reward == pytest.approx(-PAPER.evaluate(info["x"])["J_mixed"][0], rel=1e-12)
    assert rewards.shape == (1024,) and (rewards <= -PAPER_J_MIXED * (1 - 1e-9)).all()
    assert len(capsys.readouterr().out.splitlines()) == 2
