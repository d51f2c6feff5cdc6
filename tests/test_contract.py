"""One test over every registered problem -- and a toy problem registered from this test package -- through the
Problem contract and every layer: the checker, the design env and its vector env (Gymnasium's env checker), the
contextual and MO envs, the SB3 adapter, each optimiser, a ``qcar bench`` run and its report, a dataset row and
``qcar evaluate``. A layer that special-cased a problem by name would fail the toy."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import optimizers
import qcar_gym
from qcar_gym.cli import main as qcar_main
from qcar_gym.problems.checker import check_problem
from qcar_gym.problems.registry import register_problem, unregister_problem

#: Keywords that keep each problem's reference solves cheap (the robust problem on 2 + 2 masses).
CHEAP = {"paper": {}, "ride": {}, "robust": {"distribution": {"kind": "uniform", "nodes": 2, "worst_points": 2}},
         "codesign": {}, "toy": {}}


@pytest.fixture(scope="module", autouse=True)
def toy():
    """The toy problem of tests/support/toy_problem.py, registered for this module only."""
    register_problem("toy", "tests.support.toy_problem:make_toy", description="a toy problem of the tests")
    yield
    unregister_problem("toy")


def _names():
    return ["paper", "ride", "robust", "codesign", "toy"]


def test_every_registered_problem_is_covered():
    assert set(_names()) == set(qcar_gym.problem_names())


@pytest.fixture(scope="module", params=_names())
def case(request):
    name = request.param
    return name, CHEAP[name], qcar_gym.make_problem(name, **CHEAP[name])


def test_the_contract(case):
    name, kw, prob = case
    check_problem(prob, reference=True)
    assert prob.name == name and prob.fingerprint() == qcar_gym.make_problem(name, **prob.to_config()).fingerprint()


def test_the_toy_problems_reference_is_its_analytic_optimum():
    toy = qcar_gym.make_problem("toy", c=0.8)  # c + 1 > limit: the optimum sits on the constraint
    for objective in toy.objective_names:
        x, f = toy.exact_optimum(objective)
        ref = toy.reference(objective)
        assert ref.fun == pytest.approx(f, abs=1e-9) and np.allclose(ref.x, x, atol=1e-5)
    assert toy.canonical("distance") == "dist"


def _expected_reward(prob, x, objective=None):
    """``-(f + P v)`` computed from ``evaluate`` and ``violation`` (the design env's reward, by its definition)."""
    key = prob.canonical(objective)
    f = float(prob.evaluate(x)[prob.metric_of(key)][0])
    v = float(prob.violation(x)[0])
    return -(f + prob.default_penalty(key) * v)


def test_the_design_env_and_its_vector_env(case):
    from gymnasium.utils.env_checker import check_env

    name, kw, prob = case
    env = gym.make("qcar_gym/SeatSuspension-v0", problem=name, **kw)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=3)
    assert obs.shape == prob.observation().shape and np.array_equal(obs, prob.observation())
    a = np.linspace(-0.5, 0.5, len(prob.design_names)).astype(np.float32)
    _, r, term, trunc, info = env.step(a)
    assert term and not trunc
    assert r == pytest.approx(_expected_reward(prob, info["x"]), rel=1e-12)
    venv = gym.make_vec("qcar_gym/SeatSuspension-v0", num_envs=3, vectorization_mode="vector_entry_point",
                        problem=name, **kw)
    venv.reset(seed=3)
    _, rewards, *_ = venv.step(np.tile(a, (3, 1)))
    np.testing.assert_allclose(rewards, r, rtol=1e-12)


def test_the_contextual_and_mo_envs(case):
    name, kw, prob = case
    if prob.condition_space is not None:
        env = gym.make("qcar_gym/SeatSuspensionContext-v0", problem=name, **kw,
                       **({"penalty": 10.0} if prob.constraint_names else {}))
        obs, info = env.reset(seed=0)
        assert obs.shape == (len(prob.condition_space.names),) and set(info["conditions"]) == set(
            prob.condition_space.names)
        _, r, *_ = env.step(np.zeros(len(prob.design_names), np.float32))
        assert np.isfinite(r)
    mo = gym.make("qcar_gym/SeatSuspensionMO-v0", problem=name, disable_env_checker=True, **kw)  # vector reward
    mo.reset(seed=0)
    _, reward, *_ , info = mo.step(np.zeros(len(prob.design_names), np.float32))
    want = [-float(prob.evaluate(info["x"])[k][0]) for k in mo.unwrapped.objective_names]
    np.testing.assert_allclose(reward, want, rtol=1e-12)


def test_the_sb3_adapter(case):
    pytest.importorskip("stable_baselines3")
    from qcar_gym.envs.sb3 import make_sb3_vec_env

    name, kw, prob = case
    venv = make_sb3_vec_env("qcar_gym/SeatSuspension-v0", 2, seed=0, problem=name, **kw)
    venv.reset()
    _, rewards, dones, infos = venv.step(np.zeros((2, len(prob.design_names)), np.float32))
    assert dones.all() and rewards[0] == pytest.approx(_expected_reward(prob, infos[0]["x"]), rel=1e-6)


@pytest.mark.parametrize("method", sorted(optimizers.available()))
def test_each_optimiser(case, method):
    name, kw, prob = case
    options = {"n_envs": 7, "n_steps": 1} if method == "rl" else {}
    if method == "rl":
        pytest.importorskip("stable_baselines3")
    res = optimizers.minimize(method, prob.objective(), prob.bounds, budget=14, seed=1,
                              constraints=prob.constraint_function(), **options)
    assert res.nfev <= 14 and res.x.shape == (len(prob.design_names),)
    prob.validate(res.x)  # a design of the box
    assert res.fun == pytest.approx(float(prob.objective()(res.x)[0]), rel=1e-12)


def test_a_bench_run_and_its_report(case, tmp_path):
    name, kw, prob = case
    table = {"problem": name, "objective": prob.default_objective, **kw}
    path = tmp_path / "cfg.toml"
    body = "\n".join(f"{k} = {json.dumps(v)}" if not isinstance(v, dict) else "" for k, v in table.items())
    tables = "".join(f"\n[problems.{k}]\n" + "\n".join(f"{kk} = {json.dumps(vv)}" for kk, vv in v.items())
                     for k, v in table.items() if isinstance(v, dict))
    path.write_text(f'[experiment]\nbudget = 12\nseeds = 1\nout = "{(tmp_path / "o").as_posix()}"\n[[problems]]\n'
                    f'{body}{tables}\n[[optimizers]]\nname = "random"\n')
    assert qcar_main(["bench", "--config", str(path), "--jobs", "1", "--no-progress", "--no-figures"]) == 0
    text = (tmp_path / "o" / "report.md").read_text()
    assert f"Problem `{prob.default_objective}`" in text and "Fixed-budget" in text
    assert f"{prob.reference().x[0]:.6g}" in text  # the design table shows the reference design


def test_a_dataset_row(case):
    from qcar_gym.problems.datasets import solve_row

    name, kw, prob = case
    if prob.condition_space is None:
        pytest.skip(f"problem {name!r} has no conditions: no dataset of conditions")
    space = prob.condition_space
    condition = space.row(space.sample(np.random.default_rng(0), 1), 0)
    if name == "ride":
        condition.update(road_class="A", speed=10.0)  # a condition with feasible designs
    row = solve_row(name, prob.default_objective, condition, kw)
    moved = prob.with_conditions(**condition)
    assert row["fingerprint"] == moved.fingerprint() and row["feasible"]
    x = np.array([row[k] for k in prob.design_names])
    assert row["objective"] == pytest.approx(float(moved.objective()(x)[0]), rel=1e-9)


def test_qcar_evaluate(case, capsys):
    name, kw, prob = case
    x = prob.bounds.mean(axis=1)
    sets = [a for k, v in kw.items() for a in ("--set", f"{k}={json.dumps(v)}")]
    assert qcar_main(["evaluate", "--problem", name, *sets, "--json", *map(repr, x.tolist())]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["problem"] == name
    for k, v in prob.evaluate(x).items():
        assert data["metrics"][k] == pytest.approx(float(v[0]), rel=1e-12)
    assert set(data["constraints"]) == set(prob.constraint_names)
