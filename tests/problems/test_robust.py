"""The robust problem: quadrature accuracy against dense mass integrals, worst case and constraints against a
dense mass grid, the problem contract, and validation."""

import numpy as np
import pytest
from scipy.integrate import simpson
from scipy.stats import norm

import qcar_gym
from qcar_gym.problems.robust.problem import HERMITE_RTOL, QUADRATURE_RTOL, WORST_RTOL, MassDistribution
from qcar_gym.metrics.stationary import stationary_metrics


@pytest.fixture(scope="module")
def designs():
    prob = qcar_gym.make_problem("robust")
    lo, hi = prob.bounds.T
    return lo + np.random.default_rng(1).random((20, 4)) * (hi - lo)


def test_registered():
    assert "robust" in qcar_gym.problem_names()


def test_gauss_legendre_mean_matches_dense_simpson(designs):
    prob = qcar_gym.make_problem("robust")
    e = prob.evaluate(designs)
    M = np.linspace(50.0, 110.0, 401)  # Simpson's own error here: 6e-12 relative (against 2 001 masses)
    pm = prob.per_mass(designs, M)
    for k in prob._base_metrics:
        dense = simpson(pm[k], x=M, axis=1) / 60.0
        np.testing.assert_allclose(e[f"{k}_mean"], dense, rtol=QUADRATURE_RTOL, err_msg=k)


def test_per_mass_batch_equals_single_condition_problems(designs):
    prob = qcar_gym.make_problem("robust")
    M = np.array([50.0, 77.0, 110.0])
    pm = prob.per_mass(designs[:5], M)
    for j, m in enumerate(M):
        single = qcar_gym.make_problem("ride", m=float(m))
        ref = {**single.evaluate(designs[:5]), **single.constraints(designs[:5])}
        for k, v in pm.items():
            np.testing.assert_allclose(v[:, j], ref[k], rtol=1e-12, atol=1e-15, err_msg=k)


def test_gauss_hermite_mean_matches_dense_normal_expectation(designs):
    prob = qcar_gym.make_problem("robust", distribution="normal")
    designs = designs[:6]
    e = prob.evaluate(designs)
    M = np.linspace(80.0 - 80.0, 80.0 + 80.0, 1601)[1:]  # mean +- 8 sd, masses > 0 (the core takes any mass)
    w = norm.pdf(M, 80.0, 10.0)
    base = prob.base
    rows = np.repeat(designs, M.size, axis=0)
    mm = stationary_metrics(base.params, rows, base.scenario.q, np.tile(M, designs.shape[0]))
    for k in prob._base_metrics:
        dense = simpson(mm[k].reshape(designs.shape[0], -1) * w, x=M, axis=1) / simpson(w, x=M)
        np.testing.assert_allclose(e[f"{k}_mean"], dense, rtol=HERMITE_RTOL, err_msg=k)


def test_worst_case_and_constraints_against_dense_mass_grid(designs):
    prob = qcar_gym.make_problem("robust", statistic="worst")
    e, g = prob.evaluate(designs), prob.constraints(designs)
    M = np.linspace(50.0, 110.0, 601)
    pm = prob.per_mass(designs, M)
    for k in prob._base_metrics:
        dense = pm[k].max(axis=1)
        assert np.all(e[f"{k}_worst"] <= dense * (1 + 1e-12)), k  # a max over fewer masses
        np.testing.assert_allclose(e[f"{k}_worst"], dense, rtol=WORST_RTOL, err_msg=k)
    for k in prob.constraint_names:
        np.testing.assert_allclose(g[k], pm[k].max(axis=1), atol=1e-5, err_msg=k)
    gf = prob.constraint_function()(designs)
    assert gf.shape == (20, 2)
    np.testing.assert_array_equal(gf[:, 0], g["rattle"])
    # objective: base metric name -> the problem's statistic
    np.testing.assert_array_equal(prob.objective("AW_seat")(designs), e["AW_seat_worst"])
    np.testing.assert_array_equal(prob.objective("AW_seat_mean")(designs), prob.evaluate(designs)["AW_seat_mean"])


def test_contract_and_fingerprint():
    a = qcar_gym.make_problem("robust")
    b = qcar_gym.make_problem("robust", statistic="worst")
    c = qcar_gym.make_problem("robust", distribution="normal")
    assert len({a.fingerprint(), b.fingerprint(), c.fingerprint()}) == 3
    assert a.fingerprint() == qcar_gym.make_problem("robust").fingerprint()
    assert a.constraint_names == ("rattle", "road_holding")
    assert set(a.evaluate(a.classic["lower"])) == set(a.metric_names)
    # the default objective comes first, by its explicit name; the base metric name is its alias
    assert a.objective_names[0] == "AW_seat_mean" and a.canonical("AW_seat") == "AW_seat_mean"
    assert a.bounds.shape == (4, 2)
    p = qcar_gym.make_problem("robust", base="paper", objective="HA")
    assert p.constraint_names == () and p.constraint_function() is None and p.constraints(p.classic["lower"]) == {}
    np.testing.assert_array_equal(p.violation(p.classic["lower"]), [0.0])


@pytest.mark.slow  # the constrained reference solver over 11^4 designs x 21 masses: ~10 s CPU
def test_robust_optimum_is_feasible_for_every_driver_and_beats_grid():
    prob = qcar_gym.make_problem("robust", road_class="B", speed=20.0)
    ref = prob.reference("AW_seat")
    assert np.all(prob.constraint_function()(ref.x) <= 1e-12)
    # the per-mass rows at a dense mass grid: feasible for every driver up to the grid's resolution
    pm = prob.per_mass(ref.x[None, :], np.linspace(50, 110, 121))
    assert pm["rattle"].max() <= 1e-5 and pm["road_holding"].max() <= 1e-9
    # no random feasible design beats it (an independent check of the solver's answer)
    lo, hi = prob.bounds.T
    X = lo + np.random.default_rng(0).random((3000, 4)) * (hi - lo)
    f, v = prob.objective("AW_seat")(X), prob.violation(X)
    assert np.all(f[v == 0] >= ref.fun * (1 - 1e-9))
    # at each mass the robust design is no better than that mass's own optimum
    own = qcar_gym.reference_for("ride", {"m": 110.0, "road_class": "B", "speed": 20.0}).fun
    assert prob.per_mass(ref.x[None, :], [110.0])["AW_seat"][0, 0] >= own * (1 - 1e-9)


@pytest.mark.parametrize("kwargs, match", [
    ({"statistic": "median"}, "statistic"),
    ({"distribution": "beta"}, "kind"),
    ({"m": 80.0}, "driver mass"),
    ({"objective": "CF"}, "unknown objective"),
    ({"base": "robust"}, "base"),
])
def test_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        qcar_gym.make_problem("robust", **kwargs)


@pytest.mark.parametrize("kwargs, match", [
    ({"lo": 40.0}, "lo"), ({"kind": "normal", "sd": 15.0}, "sd"), ({"kind": "normal", "sd": -1.0}, "sd"),
    ({"nodes": 0}, "nodes"), ({"worst_points": 1}, "worst_points"), ({"kind": "normal", "nodes": 9}, "nodes"),
])
def test_bad_distribution(kwargs, match):
    with pytest.raises(ValueError, match=match):
        MassDistribution(**kwargs)


@pytest.mark.slow  # two robust reference optima and seven per-mass ones: ~20 s CPU
def test_qcar_robust_writes_price_of_robustness(tmp_path):
    import json

    from qcar_gym.cli import main

    assert main(["robust", "--out", str(tmp_path), "--road-class", "B", "--speed", "20"]) == 0
    for ext in ("csv", "md", "png", "json"):
        assert (tmp_path / f"price.{ext}").is_file()
    data = json.loads((tmp_path / "price.json").read_text())
    for r in data["rows"]:
        # a robust design is feasible at every mass, so it cannot beat that mass's own (best feasible) optimum
        for lab in ("mean", "worst"):
            assert r[f"{lab}_feasible"] and r[lab] >= r["optimum"] * (1 - 1e-9)
    # the worst-case design minimises max_m f: its max over the table is no larger than the mean design's
    assert max(r["worst"] for r in data["rows"]) <= max(r["mean"] for r in data["rows"]) * (1 + 1e-9)


def test_optimisers_take_the_robust_problem():
    import optimizers

    prob = qcar_gym.make_problem("robust", statistic="worst")
    f = prob.objective("AW_seat")
    res = optimizers.minimize("cmaes", f, prob.bounds, budget=40, seed=0)
    assert res.nfev == 40 and np.all((res.x >= prob.bounds[:, 0]) & (res.x <= prob.bounds[:, 1]))
    assert res.fun == pytest.approx(float(f(res.x[None, :])[0]), rel=1e-12)


def test_robust_problem_has_the_whole_problem_contract():
    # objectives(names) stacks what objective(name) gives; conditions are the base's without the integrated mass
    prob = qcar_gym.make_problem("robust")
    X = prob.bounds[:, 0] + np.array([[0.2], [0.7]]) * (prob.bounds[:, 1] - prob.bounds[:, 0])
    F = prob.objectives(["AW_seat_mean", "SD_rms_worst"])(X)
    assert F.shape == (2, 2)
    np.testing.assert_array_equal(F[:, 0], prob.objective("AW_seat_mean")(X))
    np.testing.assert_array_equal(F[:, 1], prob.objective("SD_rms_worst")(X))
    assert "m" not in prob.conditions and prob.conditions == {
        k: v for k, v in qcar_gym.make_problem("ride").conditions.items() if k != "m"}
    with pytest.raises(ValueError, match="unknown objective"):
        prob.objectives(["nope"])


def test_describe_states_the_constraints_once():
    import qcar_gym

    text = qcar_gym.make_problem("robust").describe()
    assert text.count("rattle") == 1 and "every driver" in text
