"""The reference solver (version 3) against independent expectations: analytic minima, a basin narrower than a
grid cell, dense seeded random samples and CMA-ES at conditions off the paper preset."""

import numpy as np
import pytest

import qcar_gym
from qcar_gym.references.solver import reference_minima, reference_minimum

BOX = np.array([[0.0, 10.0], [-5.0, 5.0], [1.0, 3.0]])


def test_analytic_minima_interior_and_on_the_boundary():
    centre = np.array([3.3, -1.7, 2.2])

    def bowl(X):
        return 1.0 + np.sum(((X - centre) / [1.0, 2.0, 0.5]) ** 2, axis=1)

    res = reference_minimum(bowl, BOX)
    np.testing.assert_allclose(res.x, centre, rtol=0, atol=1e-5)
    assert res.fun == pytest.approx(1.0, rel=1e-10)
    # minimum outside the box along x0: the answer sits on that face
    shifted = np.array([-2.0, 0.4, 2.9])
    res = reference_minimum(lambda X: np.sum((X - shifted) ** 2, axis=1), BOX)
    np.testing.assert_allclose(res.x, [0.0, 0.4, 2.9], atol=1e-5)
    assert res.fun == pytest.approx(4.0, rel=1e-9)


def test_many_basins_global_one_found():
    """A separable cosine landscape with 3 x 3 x 3 basins; the global one is known analytically."""
    def f(X):
        U = (X - BOX[:, 0]) / (BOX[:, 1] - BOX[:, 0])
        return np.sum(-np.cos(6 * np.pi * U) * (1 + U), axis=1)

    res = reference_minimum(f, BOX)
    # per axis, -cos(6 pi u)(1 + u) is least at u = 1 (value -2): the corner (10, 5, 3)
    np.testing.assert_allclose(res.x, BOX[:, 1], atol=1e-6)
    assert res.fun == pytest.approx(-6.0, rel=1e-10)


def test_objectives_solved_together_equal_each_solved_alone():
    def metrics(X):
        return {"a": np.sum((X - [1.0, 0.0, 2.0]) ** 2, axis=1), "b": np.abs(X[:, 0] - 7.0) + X[:, 1] ** 2}

    together = reference_minima(metrics, {"a": lambda m: m["a"], "b": lambda m: m["b"]}, BOX)
    for k in ("a", "b"):
        alone = reference_minima(metrics, {k: lambda m, k=k: m[k]}, BOX)[k]
        assert together[k].fun == alone.fun and np.array_equal(together[k].x, alone.x)


def test_warm_start_and_argument_checks():
    def f(X):
        return np.sum((X - [9.0, 4.0, 1.5]) ** 2, axis=1)

    res = reference_minimum(f, BOX, x0=[9.0, 4.0, 1.5])
    assert res.fun <= 1e-20
    with pytest.raises(ValueError, match="x0"):
        reference_minimum(f, BOX, x0=[1.0, 2.0])
    with pytest.raises(ValueError, match="method"):
        reference_minimum(f, BOX, method="fast")
    with pytest.raises(ValueError, match="starts"):
        reference_minimum(f, BOX, starts=-1)
    with pytest.raises(ValueError, match="bounds"):
        reference_minimum(f, [[1.0, 0.0]])


def _random_designs(prob, n, seed):
    lo, hi = prob.bounds.T
    return lo + np.random.default_rng(seed).random((n, 4)) * (hi - lo)


@pytest.mark.slow
def test_step_off_preset_not_beaten_by_dense_sample_slow():
    """m = 110 kg (off the paper preset): the CF reference is no worse than 20 000 seeded random designs."""
    prob = qcar_gym.make_problem("paper", m=110.0)
    ref = prob.solve_reference("CF")
    cf = prob.metrics(_random_designs(prob, 20_000, seed=5))["CF"]
    assert cf.min() >= ref.fun * (1 - 1e-9)
    assert prob.metrics(ref.x)["CF"][0] == pytest.approx(ref.fun, rel=1e-12)


def _cma_best(f, prob, seed, budget=3000):
    import cma

    lo, hi = prob.bounds.T
    es = cma.CMAEvolutionStrategy(np.full(4, 0.5), 0.3, {"bounds": [0, 1], "seed": seed, "verbose": -9,
                                                         "maxfevals": budget, "tolfun": 1e-14, "tolx": 1e-12})
    while not es.stop():
        U = np.array(es.ask())
        es.tell(list(U), list(f(lo + U * (hi - lo))))
    return es.result.fbest


@pytest.mark.slow
@pytest.mark.parametrize("m", [50.0, 110.0])
def test_step_ideal_and_mixed_against_sample_and_cmaes_slow(m):
    prob = qcar_gym.make_problem("paper", m=m)
    X = np.vstack([_random_designs(prob, 40_000, seed=int(m)),
                   np.array(np.meshgrid(*prob.bounds, indexing="ij")).reshape(4, -1).T])
    sample = prob.metrics(X)
    for key in ("HA", "CF", "SD", "TD", "SMA"):
        ref = prob.reference(key)
        assert sample[key].min() >= ref.fun * (1 - 1e-9), key
        for seed in (1, 2):
            assert _cma_best(prob.objective(key), prob, seed) >= ref.fun * (1 - 1e-6), (key, seed)
    ref = prob.reference("mixed")
    assert prob.objective("mixed")(X).min() >= ref.fun * (1 - 1e-9)
    assert _cma_best(prob.objective("mixed"), prob, 3) >= ref.fun * (1 - 1e-6)


@pytest.mark.slow
def test_iso_road_cf_basin_narrower_than_a_cell_slow():
    """The measured failure of solver version 1: ISO C road, 20 m/s, seed 1. Version 1 gave CF 2.2148163 at
    (2500, 131.59, 12607.1, 490); CMA-ES finds 2.2103638 at (2580.56, 131.59, 12074.31, 490)."""
    prob = qcar_gym.make_problem("paper", road="iso8608", road_kwargs={"road_class": "C", "speed": 20, "seed": 1})
    ref = prob.solve_reference("CF")
    cma_point = prob.metrics([2580.56, 131.59, 12074.31, 490])["CF"][0]
    assert cma_point == pytest.approx(2.2103638, abs=1e-6)  # the independent witness, re-measured
    assert ref.fun <= cma_point * (1 + 1e-6)
    cf = prob.metrics(_random_designs(prob, 20_000, seed=7))["CF"]
    assert cf.min() >= ref.fun * (1 - 1e-9)
    for seed in (1, 2):
        assert _cma_best(prob.objective("CF"), prob, seed) >= ref.fun * (1 - 1e-6), seed


def test_minimum_just_off_a_face_not_missed():
    """m = 70 kg, SD: the minimum has k_c 0.14 % of its range above the bound (2524.7 N/m), k_s and c_s on theirs.
    An active-set solver that fixes k_c on its face misses it by 1.6e-5 (measured); a dense sample of the band
    next to that face, with k_s and c_s on their faces, must not beat the reference."""
    prob = qcar_gym.make_problem("paper", m=70.0)
    ref = prob.solve_reference("SD")
    lo, hi = prob.bounds.T
    rng = np.random.default_rng(70)
    n = 5_000
    X = np.column_stack([lo[0] + rng.random(n) * 0.005 * (hi[0] - lo[0]), 190.0 + rng.random(n) * 10.0,
                         np.full(n, hi[2]), np.full(n, hi[3])])
    assert prob.metrics(X)["SD"].min() >= ref.fun * (1 - 1e-9)
    assert ref.x[0] > lo[0]  # off the face
