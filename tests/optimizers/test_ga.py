"""Operators and presets of Goldberg's simple GA (``optimizers.ga``), against independent expectations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

import optimizers
from optimizers.ga import GA_PRESETS, GAOptions, GeneticAlgorithm
from optimizers.ga_operators import (
    bit_flip_mutation,
    decode,
    encode,
    minimisation_fitness,
    roulette_select,
    single_point_crossover,
)


def test_roulette_frequencies_match_fitness_proportions():
    fitness = np.array([1.0, 2.0, 3.0, 4.0, 0.0, 10.0])
    n = 40_000
    idx = roulette_select(fitness, n, np.random.default_rng(0))
    counts = np.bincount(idx, minlength=fitness.size)
    assert counts[4] == 0  # zero fitness is never picked
    nz = fitness > 0
    expected = n * fitness[nz] / fitness.sum()
    assert stats.chisquare(counts[nz], expected).pvalue > 1e-3


def test_minimisation_fitness_reverses_order_and_is_affine_invariant():
    f = np.array([3.0, 1.0, 2.0, 7.0])
    g = minimisation_fitness(f, 0.01)
    assert np.argmax(g) == 1 and np.argmin(g) == 3
    np.testing.assert_allclose(g, (7.0 - f) + 0.01 * 6.0)
    g2 = minimisation_fitness(10.0 * f - 4.0, 0.01)
    np.testing.assert_allclose(g2 / g2.sum(), g / g.sum())
    assert np.all(minimisation_fitness(f, 0.0) >= 0.0) and minimisation_fitness(f, 0.0)[3] == 0.0


def test_all_equal_population_selects_uniformly():
    g = minimisation_fitness(np.full(5, 2.5), 0.01)
    np.testing.assert_array_equal(g, np.ones(5))
    counts = np.bincount(roulette_select(g, 50_000, np.random.default_rng(1)), minlength=5)
    assert stats.chisquare(counts).pvalue > 1e-3
    res = optimizers.minimize("ga", lambda X: np.ones(len(X)), [[0, 1]] * 2, budget=95, seed=0)
    assert res.nfev == 95 and res.fun == 1.0


def test_crossover_rate_cut_points_and_conservation():
    rng = np.random.default_rng(2)
    L, pairs = 12, 20_000
    parents = np.zeros((2 * pairs, L), dtype=np.uint8)
    parents[1::2] = 1  # pairs (zeros, ones): a crossing shows as a 0..0 1..1 child
    children = single_point_crossover(parents, 0.6, rng)
    a, b = children[0::2], children[1::2]
    np.testing.assert_array_equal(a + b, np.ones_like(a))  # bits at every position are conserved in a pair
    crossed = a.any(axis=1)
    n_cross = crossed.sum()
    sd = np.sqrt(pairs * 0.6 * 0.4)
    assert abs(n_cross - 0.6 * pairs) < 4 * sd
    ac = a[crossed]
    cuts = np.argmax(ac == 1, axis=1)
    assert np.all(np.diff(ac.astype(int), axis=1) >= 0)  # one tail swap: 0...0 1...1
    counts = np.bincount(cuts, minlength=L)
    assert counts[0] == 0  # cut points are 1 .. L-1
    assert stats.chisquare(counts[1:]).pvalue > 1e-3
    np.testing.assert_array_equal(single_point_crossover(parents, 0.0, rng), parents)


def test_crossover_copies_an_odd_last_parent():
    parents = np.arange(3 * 4).reshape(3, 4).astype(np.uint8) % 2
    out = single_point_crossover(parents, 1.0, np.random.default_rng(0))
    np.testing.assert_array_equal(out[2], parents[2])


@pytest.mark.parametrize("p_m", [0.02, 0.0333, 0.3])
def test_bit_flip_rate(p_m):
    rng = np.random.default_rng(3)
    pop = rng.integers(0, 2, size=(400, 120), dtype=np.uint8)
    out = bit_flip_mutation(pop, p_m, rng)
    n = pop.size
    flips = int((out != pop).sum())
    assert abs(flips - p_m * n) < 4 * np.sqrt(n * p_m * (1 - p_m))
    np.testing.assert_array_equal(bit_flip_mutation(pop, 0.0, rng), pop)


@pytest.mark.parametrize("bits", [1, 4, 30])
def test_decoding_levels_and_precision(bits):
    bounds = np.array([[2500.0, 20000.0], [-1.0, 3.0]])
    span = bounds[:, 1] - bounds[:, 0]
    levels = 2**bits - 1
    rng = np.random.default_rng(4)
    v = rng.integers(0, levels + 1, size=(500, 2))
    v[0], v[1] = 0, levels
    X = decode(encode(v, bits), bounds, bits)
    np.testing.assert_allclose(X, bounds[:, 0] + v / levels * span, rtol=1e-14, atol=0)
    np.testing.assert_array_equal(X[0], bounds[:, 0])
    np.testing.assert_array_equal(X[1], bounds[:, 1])
    # Nearest grid level of any point is within half a level spacing span / (2**bits - 1).
    x = bounds[:, 0] + rng.random((1000, 2)) * span
    nearest = np.rint((x - bounds[:, 0]) / span * levels).astype(np.int64)
    err = np.abs(decode(encode(nearest, bits), bounds, bits) - x)
    assert np.all(err <= 0.5 * span / levels * (1 + 1e-9))


def test_decoding_small_gene_has_all_levels():
    bits = 3
    chrom = encode(np.arange(8)[:, None], bits)
    X = decode(chrom, np.array([[0.0, 7.0]]), bits)[:, 0]
    np.testing.assert_array_equal(X, np.arange(8.0))


def test_presets_and_overrides():
    p = GAOptions()
    assert (p.population, p.bits, p.p_crossover, p.p_mutation) == (30, 30, 0.1, 0.02)
    g = GAOptions(preset="goldberg")  # issue 11: Goldberg's rule P_m = 1/L, not his 30-bit string's 0.0333
    assert (g.population, g.p_crossover, g.p_mutation) == (30, 0.6, "1/L")
    o = GAOptions(preset="goldberg", population=11, p_mutation=0.01)
    assert (o.population, o.p_crossover, o.p_mutation) == (11, 0.6, 0.01)
    assert set(GA_PRESETS) == {"paper", "goldberg", "matlab"}


def test_generation_sizes_and_elitism_keeps_the_best():
    bounds = np.array([[0.0, 1.0]] * 3)
    opts = GAOptions(population=10, bits=8, elitism=2, p_mutation=0.2)
    ga = GeneticAlgorithm(bounds, 1000, np.random.default_rng(5), opts)
    f = lambda X: np.sum((X - 0.25) ** 2, axis=1)
    X0 = ga.ask()
    assert X0.shape == (10, 3)
    f0 = f(X0)
    ga.tell(X0, f0)
    best2 = np.sort(f0)[:2]
    elite_X = decode(ga._pop[:2], bounds, 8)
    np.testing.assert_allclose(f(elite_X), best2)
    X1 = ga.ask()
    assert X1.shape == (8, 3)  # elites are not re-evaluated
    pop_best = [f0.min()]
    for _ in range(20):
        fX = f(X1)
        ga.tell(X1, fX)
        pop_best.append(min(pop_best[-1], fX.min()))
        assert ga._f[:2].min() == pop_best[-1]  # the best ever seen is carried as an elite
        assert ga._f[:2].max() <= np.sort(np.concatenate([best2, fX]))[1] + 1e-15
        best2 = ga._f[:2].copy()
        X1 = ga.ask()


# goldberg and matlab run with -m slow: the default suite runs the same GA loop on the same objective with the
# paper preset, and those two presets elsewhere: tests/optimizers/test_peers.py::test_ga_presets_one_over_l_and_matlab (a
# matlab run: elitism, improvement) and tests/optimizers/test_constraints.py::test_ga_with_deb_rule_beats_random_search_on_the_
# constrained_problem (goldberg against random search)
@pytest.mark.parametrize("preset", ["paper", pytest.param("goldberg", marks=pytest.mark.slow),
                                    pytest.param("matlab", marks=pytest.mark.slow)])
def test_ga_improves_on_the_paper_objective(preset):
    import qcar_gym
    prob = qcar_gym.make_problem("paper")
    f = prob.objective("mixed")
    # 2000 evaluations (was 600): at 600 every preset's median gap over 10 seeds is ~3 (measured for issue 11),
    # so a one-seed bound of 3x the reference at 600 held or failed by the seed's luck.
    res = optimizers.minimize("ga", f, prob.bounds, budget=2000, seed=0, preset=preset)
    first_gen = res.history.f[:30]
    assert res.fun < np.min(first_gen)  # the GA improved on its random initial population
    assert res.fun < 3.0 * prob.reference("mixed").fun
