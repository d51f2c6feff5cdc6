"""The multi-objective methods: budget, box, seeding, history, non-dominated set, constraints, extras."""

import sys

import numpy as np
import pytest

from optimizers.mo import available_mo, minimize_mo

BOUNDS = [[0.0, 1.0]] * 3
SMALL = {"random": {"batch": 16}, "nsga2": {"pop_size": 20}, "comocma": {"n_kernels": 3},
         "weighted": {"n_weights": 2}}


def zdt1(X):
    f1 = X[:, 0]
    g = 1 + 9 * X[:, 1:].mean(axis=1)
    return np.column_stack([f1, g * (1 - np.sqrt(f1 / g))])


def brute_nondominated(F):
    keep = []
    for i, f in enumerate(F):
        dominated = np.any(np.all(F <= f, axis=1) & np.any(F < f, axis=1))
        first = np.flatnonzero(np.all(F == f, axis=1))[0] == i
        keep.append(not dominated and first)
    return np.array(keep)


def test_available():
    assert available_mo() == ("comocma", "nsga2", "random", "weighted")


@pytest.mark.parametrize("name", ["random", "nsga2", "comocma", "weighted"])
def test_budget_seed_history(name):
    budget = 67  # no method's batch divides it
    res = minimize_mo(name, zdt1, BOUNDS, budget=budget, seed=3, **SMALL[name])
    assert res.nfev == budget == len(res.history) == res.history.X.shape[0]
    assert res.history.F.shape == (budget, 2) and res.message == "budget exhausted"
    assert np.all((res.history.X >= 0) & (res.history.X <= 1))
    np.testing.assert_array_equal(res.history.F, zdt1(res.history.X))
    np.testing.assert_array_equal(res.history.violation, 0.0)
    # the returned set is the non-dominated subset of every evaluation
    keep = brute_nondominated(res.history.F)
    np.testing.assert_array_equal(res.F, res.history.F[keep])
    np.testing.assert_array_equal(res.X, res.history.X[keep])
    # a second run seeded with a Generator of seed 3 repeats the run; seed 4 does not
    gen = minimize_mo(name, zdt1, BOUNDS, budget=budget, seed=np.random.default_rng(3), **SMALL[name])
    np.testing.assert_array_equal(gen.history.X, res.history.X)
    other = minimize_mo(name, zdt1, BOUNDS, budget=budget, seed=4, **SMALL[name])
    assert not np.array_equal(other.history.X, res.history.X)


def _front_gap(res):
    # the ZDT1 front has f2 = 1 - sqrt(f1) at g = 1; hypervolume-free check: mean distance of the set above it
    f1, f2 = res.F.T
    return float(np.mean(f2 - (1 - np.sqrt(f1))))


@pytest.mark.parametrize("name", ["nsga2", "comocma", "weighted"])
def test_methods_beat_random_search(name):
    # one run of the method at budget 300 against random search's median over 3 seeds (random search costs
    # nothing): seed 0's gap is 0.035 (nsga2), 0.21 (comocma), 0.23 (weighted) against 1.5; over seeds 0-2 each
    # method's worst gap (0.15, 0.81, 0.41) is below random search's best (1.28)
    rand = np.median([_front_gap(minimize_mo("random", zdt1, BOUNDS, budget=300, seed=s)) for s in range(3)])
    assert _front_gap(minimize_mo(name, zdt1, BOUNDS, budget=300, seed=0, **SMALL[name])) < 0.5 * rand


# medians over 3 seeds of each method at budget 600 (0.4-0.7 CPU-s each); the same methods and check run in the
# default suite on one seed at budget 300: test_methods_beat_random_search
@pytest.mark.slow
@pytest.mark.parametrize("name", ["nsga2", "comocma", "weighted"])
def test_methods_beat_random_search_median_of_seeds(name):
    rand = np.median([_front_gap(minimize_mo("random", zdt1, BOUNDS, budget=600, seed=s)) for s in range(3)])
    meth = np.median([_front_gap(minimize_mo(name, zdt1, BOUNDS, budget=600, seed=s, **SMALL[name]))
                      for s in range(3)])
    assert meth < rand


@pytest.mark.parametrize("name", ["random", "nsga2"])
def test_constraints(name):
    def g(X):
        return np.column_stack([X[:, 0] - 0.5, 0.1 - X[:, 0]])  # feasible: 0.1 <= x0 <= 0.5

    res = minimize_mo(name, zdt1, BOUNDS, budget=120, seed=0, constraints=g, **SMALL[name])
    X = res.history.X
    expected = np.maximum(X[:, 0] - 0.5, 0) + np.maximum(0.1 - X[:, 0], 0)
    np.testing.assert_allclose(res.history.violation, expected)
    assert res.F.shape[0] > 0 and np.all((res.X[:, 0] >= 0.1) & (res.X[:, 0] <= 0.5))
    feas = expected <= 0
    keep = brute_nondominated(res.history.F[feas])
    np.testing.assert_array_equal(res.F, res.history.F[feas][keep])


@pytest.mark.parametrize("name", ["comocma", "weighted"])
def test_constraints_refused_where_unsupported(name):
    with pytest.raises(ValueError, match="does not handle constraints"):
        minimize_mo(name, zdt1, BOUNDS, budget=10, seed=0, constraints=lambda X: X[:, :1])


def test_bad_input():
    with pytest.raises(ValueError, match="unknown multi-objective method 'nsga3'"):
        minimize_mo("nsga3", zdt1, BOUNDS, budget=10, seed=0)
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['popsize'\]"):
        minimize_mo("nsga2", zdt1, BOUNDS, budget=10, seed=0, popsize=4)
    with pytest.raises(ValueError, match="budget"):
        minimize_mo("random", zdt1, BOUNDS, budget=0, seed=0)
    with pytest.raises(ValueError, match="seed"):
        minimize_mo("random", zdt1, BOUNDS, budget=10, seed=-1)
    with pytest.raises(ValueError, match="pop_size"):
        minimize_mo("nsga2", zdt1, BOUNDS, budget=10, seed=0, pop_size=2)
    with pytest.raises(ValueError, match="normalise"):
        minimize_mo("weighted", zdt1, BOUNDS, budget=10, seed=0, normalise="max")


@pytest.mark.parametrize("name, module", [("nsga2", "pymoo"), ("comocma", "comocma")])
def test_missing_extra_names_it(name, module, monkeypatch):
    monkeypatch.setitem(sys.modules, module, None)  # import now raises ImportError
    with pytest.raises(ImportError, match=r'qcar-gym\[mo\]'):
        minimize_mo(name, zdt1, BOUNDS, budget=10, seed=0)


def test_weighted_ideal_normalisation_needs_positive_ideal():
    # shifted ZDT1 has a negative ideal point: the paper's (f - z) / z form is undefined there
    with pytest.raises(ValueError, match="positive ideal"):
        minimize_mo("weighted", lambda X: zdt1(X) - 1.0, BOUNDS, budget=100, seed=0, normalise="ideal")
