"""Constrained optimisation through ``optimizers.minimize(..., constraints=g)`` for every method.

The analytic problem: minimise ``(x0 - 1)^2 + (x1 - 1)^2`` on ``[-3, 3]^2`` subject to ``x0 + x1 <= 1`` (and an
inactive ``x0 >= -2``). The unconstrained minimum (1, 1) is infeasible; the constrained optimum is the
projection of (1, 1) on the line, ``x* = (0.5, 0.5)``, ``f* = 0.5`` (KKT: gradient 2(x - 1) = -lambda (1, 1)).
"""

from __future__ import annotations

import numpy as np
import pytest

import optimizers
from optimizers.feasibility import deb_order, deb_scalar, total_violation
from tests.support.rl_fast import rl_fast

NAMES = optimizers.available()
BOX = np.array([[-3.0, 3.0], [-3.0, 3.0]])
X_STAR = np.array([0.5, 0.5])
F_STAR = 0.5


def f(X):
    return np.sum((X - 1.0) ** 2, axis=1)


def g(X):
    return np.stack([X[:, 0] + X[:, 1] - 1.0, -X[:, 0] - 2.0], axis=1)


def g_never(X):
    """Infeasible everywhere; least total violation 0.5 + 0 at x0 = 0 (second row never violated)."""
    return np.stack([0.5 + X[:, 0] ** 2, X[:, 1] - 10.0], axis=1)


def run(name, budget, seed, constraints=g, fast=True, **opts):
    """``rl`` gets the cheap one-step prime rollouts of tests/support/rl_fast.py unless ``fast=False``."""
    fast_opts = rl_fast(budget) if name == "rl" and fast else {}
    return optimizers.minimize(name, f, BOX, budget=budget, seed=seed, constraints=constraints,
                               **{**fast_opts, **opts})


# Each method finds a feasible design near the known optimum -------------------------------------------------
@pytest.mark.parametrize("name, budget, f_tol, x_tol", [
    ("cmaes", 600, 1e-4, 1e-2),   # augmented Lagrangian converges onto the constraint
    ("de", 1000, 1e-3, 2e-2),     # scipy's Lampinen selection, population 30
    ("random", 1000, 0.3, 0.5),   # the floor: 1000 uniform samples of a 36-unit^2 box
])
@pytest.mark.parametrize("seed", [0, 1])
def test_finds_feasible_design_near_the_constrained_optimum(name, budget, f_tol, x_tol, seed):
    res = run(name, budget, seed)
    assert res.feasible and res.violation == 0.0
    assert np.all(g(res.x[None])[0] <= 0.0)
    assert res.fun >= F_STAR - 1e-12  # no feasible design beats the analytic optimum
    assert res.fun - F_STAR < f_tol
    assert np.abs(res.x - X_STAR).max() < x_tol
    assert res.nfev <= budget if name == "cmaes" else res.nfev == budget


def test_ga_with_deb_rule_beats_random_search_on_the_constrained_problem():
    # Goldberg preset with elitism; the binary GA stalls on some seeds (f = 1 at a corner of the feasible
    # set), so compare medians over seeds against random search at the same budget, not a tolerance per seed.
    seeds = range(7)
    ga = [run("ga", 2000, s, preset="goldberg", elitism=2) for s in seeds]
    rnd = [run("random", 2000, s) for s in seeds]
    assert all(r.feasible for r in ga)
    assert np.median([r.fun for r in ga]) - F_STAR < 0.5 * (np.median([r.fun for r in rnd]) - F_STAR)
    assert max(r.fun for r in ga) - F_STAR < 0.6


# rl with 37 envs of one step (10 updates of 10 full-batch gradient steps, tests/support/rl_fast.py; ~0.5 CPU-s): seeds
# 0-4 end with 70-79 % feasible in the last 100 evaluations against 25-33 % in the first 100, 0.16-0.79 above f*
# (the defaults, 24 updates of 40 steps, 4 CPU-s: 76-87 % against 36-47 %, 0.09-1.25 above f*); the defaults
# run with -m slow (rl-defaults), covered in the default suite by the same method, budget and checks (rl)
@pytest.mark.parametrize("name, f_tol, opts", [
    pytest.param("ga", 0.5, {"preset": "goldberg", "p_mutation": 0.0333, "elitism": 2}, id="ga"),
    pytest.param("rl", 1.5, {"n_envs": 37, "n_steps": 1}, id="rl"),
    pytest.param("rl", 1.5, {}, id="rl-defaults", marks=pytest.mark.slow),
])
def test_deb_selection_drives_the_search_into_a_small_feasible_set(name, f_tol, opts):
    # Tight feasible set x0 + x1 <= -4 (5.6 % of the box), optimum (-2, -2) with f* = 18. A method selecting by
    # Deb's rule must evaluate far more feasible designs late in the run than early, and end near x*.
    def g_tight(X):
        return (X[:, 0] + X[:, 1] + 4.0)[:, None]

    # the GA's settings are pinned (P_m 0.0333, Goldberg's old preset value): this checks Deb's selection, not a preset
    res = run(name, 400, 0, constraints=g_tight, fast=False, **opts)
    feasible = res.history.violation == 0.0
    assert res.feasible and res.nfev == 400
    assert feasible[-100:].mean() > 0.6 and feasible[-100:].mean() > feasible[:100].mean() + 0.3
    assert 18.0 - 1e-12 <= res.fun < 18.0 + f_tol


# Contract: budget, seed, history, result ----------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("budget", [1, 137])  # 1: less than scipy's constraint probe plus one population
def test_budget_exact_same_seed_same_history(name, budget):
    a, b = run(name, budget, 3), run(name, budget, 3)
    assert a.nfev == b.nfev == budget == len(a.history)
    for field in ("X", "f", "violation", "g", "best"):
        np.testing.assert_array_equal(getattr(a.history, field), getattr(b.history, field))
    np.testing.assert_array_equal(a.x, b.x)


@pytest.mark.parametrize("name", NAMES)
def test_history_violation_best_and_result_follow_g_and_deb(name):
    res = run(name, 120, 5)
    h = res.history
    G = g(h.X)  # independent recomputation on the recorded designs
    np.testing.assert_array_equal(h.g, G)
    np.testing.assert_allclose(h.violation, np.maximum(G, 0.0).sum(axis=1), rtol=0, atol=0)
    np.testing.assert_array_equal(h.f, f(h.X))
    best, running = [], np.inf
    for fi, vi in zip(h.f, h.violation):
        if vi == 0.0:
            running = min(running, fi)
        best.append(running)
    np.testing.assert_array_equal(h.best, best)
    feasible = h.violation == 0.0
    assert res.feasible == feasible.any()
    if feasible.any():  # res.x: the first evaluation reaching the best feasible value
        i = int(np.flatnonzero(feasible)[np.argmin(h.f[feasible])])
        np.testing.assert_array_equal(res.x, h.X[i])
        assert res.fun == h.f[i] == h.best[-1] and res.violation == 0.0


@pytest.mark.parametrize("name", NAMES)
def test_nothing_feasible_gives_the_least_violating_design(name):
    res = run(name, 150, 2, constraints=g_never)
    h = res.history
    assert not res.feasible
    assert np.all(np.isinf(h.best))
    i = int(np.argmin(h.violation))
    assert res.violation == h.violation[i] == 0.5 + h.X[i, 0] ** 2
    np.testing.assert_array_equal(res.x, h.X[i])
    assert res.fun == h.f[i]


def test_unconstrained_history_has_zero_violation_and_no_constraint_columns():
    res = optimizers.minimize("random", f, BOX, budget=50, seed=0)
    assert res.feasible and res.violation == 0.0
    assert res.history.violation.shape == (50,) and not res.history.violation.any()
    assert res.history.g.shape == (50, 0)
    np.testing.assert_array_equal(res.history.best, np.minimum.accumulate(res.history.f))


def test_f_and_g_called_once_per_batch_on_the_same_designs():
    calls = []

    def f_rec(X):
        calls.append(("f", np.array(X)))
        return f(X)

    def g_rec(X):
        calls.append(("g", np.array(X)))
        return g(X)

    for name in ("de", "cmaes"):
        calls.clear()
        res = optimizers.minimize(name, f_rec, BOX, budget=100, seed=0, constraints=g_rec)
        kinds = [c[0] for c in calls]
        assert kinds == ["f", "g"] * (len(calls) // 2)
        for (_, Xf), (_, Xg) in zip(calls[::2], calls[1::2]):
            np.testing.assert_array_equal(Xf, Xg)
        assert sum(c[1].shape[0] for c in calls[::2]) == res.nfev == 100


def test_callback_progress_with_constraints():
    seen = []
    optimizers.minimize("random", f, BOX, budget=30, seed=0, constraints=g_never, batch=10,
                        callback=lambda p: seen.append(p))
    assert [p.nfev for p in seen] == [10, 20, 30]
    assert all(np.isinf(p.best_f) and not p.feasible and p.best_violation >= 0.5 for p in seen)
    assert all(p.batch_violation.shape == (10,) for p in seen)
    assert seen[-1].best_violation <= seen[0].best_violation


# Validation ---------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("bad, match", [
    (lambda X: X[:, 0], r"constraints returned shape \(\d+,\) for a batch of \d+; allowed: \(\d+, k\) with k >= 1"),
    (lambda X: np.zeros((X.shape[0], 0)), r"constraints returned shape \(\d+, 0\)"),
    (lambda X: np.zeros((X.shape[0] + 1, 1)), r"constraints returned shape"),
    (lambda X: np.full((X.shape[0], 2), np.nan), r"constraints returned g\[0\]=nan .* allowed: finite"),
    (lambda X: np.full((X.shape[0], 1), np.inf), r"g\[0\]=inf"),
])
def test_bad_constraint_output_is_refused(bad, match):
    with pytest.raises(ValueError, match=match):
        optimizers.minimize("random", f, BOX, budget=20, seed=0, constraints=bad)


def test_constraint_count_must_not_change_and_g_must_be_callable():
    state = {"k": 1}

    def g_grows(X):
        state["k"] += 1
        return np.zeros((X.shape[0], state["k"]))

    with pytest.raises(ValueError, match=r"constraints returned shape \(10, 3\) .* allowed: \(10, 2\)"):
        optimizers.minimize("random", f, BOX, budget=40, seed=0, constraints=g_grows, batch=10)
    with pytest.raises(ValueError, match=r"constraints=3 is not callable"):
        optimizers.minimize("random", f, BOX, budget=40, seed=0, constraints=3)


# Deb's rule itself --------------------------------------------------------------------------------------------
def test_deb_order_and_scalar_agree_with_pairwise_tournament_rule():
    rng = np.random.default_rng(0)
    fv = rng.normal(size=40)
    v = np.where(rng.random(40) < 0.5, 0.0, rng.random(40))

    def beats(i, j):  # Deb (2000), the three rules
        if v[i] == 0 and v[j] > 0:
            return True
        if v[i] == 0 and v[j] == 0:
            return fv[i] < fv[j]
        return v[i] > 0 and v[j] > 0 and v[i] < v[j]

    order = deb_order(fv, v)
    for a, b in zip(order[:-1], order[1:]):
        assert not beats(b, a)
    s = deb_scalar(fv, v)
    for i in range(40):
        for j in range(40):
            if beats(i, j):
                assert s[i] < s[j]
    np.testing.assert_array_equal(deb_order(fv, np.zeros(40)), np.argsort(fv, kind="stable"))
    np.testing.assert_array_equal(total_violation(np.array([[-1.0, 2.0], [0.0, 0.5]])), [2.0, 0.5])


# ipop at 700: the first run stops after 564 evaluations (pycma's tolfun), the restart (population 12) spends the
# rest. bipop runs with -m slow at 2 000, where it starts its small runs: below about 1 500 it makes exactly ipop's
# runs here (its first restart is a large one), so the default suite's ipop case covers that path, and bipop's
# own rules are tests/optimizers/test_optimizers.py::test_cmaes_restart_populations_follow_pycmas_rules_and_the_budget[bipop]
@pytest.mark.parametrize("strategy, budget", [("ipop", 700), pytest.param("bipop", 2000, marks=pytest.mark.slow)])
def test_cmaes_constraints_with_restarts_spend_the_budget_and_stay_on_the_optimum(strategy, budget, tmp_path,
                                                                                  monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = run("cmaes", budget, 0, restarts=3, restart_strategy=strategy)
    assert res.nfev == budget and res.feasible
    assert res.fun - F_STAR < 1e-4 and np.abs(res.x - X_STAR).max() < 1e-2
    assert "restart" in res.message or res.message == "budget exhausted"
    assert list(tmp_path.iterdir()) == []  # pycma and its augmented Lagrangian wrote nothing
