"""The non-dominated filter and the ε-constraint method of :mod:`qcar_gym.references.pareto` on analytic problems
(the shipped fronts of the problems: tests/problems/test_fronts.py)."""

import numpy as np
import pytest

from qcar_gym.references.pareto import FrontOptions, epsilon_front, nondominated_mask


def test_nondominated_mask_hand_case():
    F = np.array([[1, 5], [2, 2], [3, 3], [5, 1], [2, 2], [1, 6], [4, 1]])
    # (3,3) dominated by (2,2); the second (2,2) is a duplicate; (1,6) by (1,5); (5,1) by (4,1)
    assert nondominated_mask(F).tolist() == [True, True, False, False, False, False, True]


def test_nondominated_mask_two_objective_sweep_matches_pairwise_definition():
    # the 2-objective fast path against the generic pairwise path (a constant third column changes nothing)
    rng = np.random.default_rng(0)
    for _ in range(200):
        F = rng.integers(0, 6, (int(rng.integers(1, 30)), 2)).astype(float)  # many ties and duplicates
        np.testing.assert_array_equal(nondominated_mask(F), nondominated_mask(np.column_stack([F, np.ones(len(F))])))


def test_epsilon_front_of_an_analytic_problem_with_anchors_on_the_box():
    # f1 = |x|^2, f2 = |x - (1, 0)|^2 over x1 in [0.25, 0.75]: both objectives' minima lie on a face of the box
    # (as most of the quarter car's optima do), the Pareto set is the segment x2 = 0, 0.25 <= x1 <= 0.75, and the
    # front is f2 = (1 - sqrt(f1))^2 for f1 in [1/16, 9/16]
    def F(X):
        return np.column_stack([(X ** 2).sum(axis=1), ((X - [1.0, 0.0]) ** 2).sum(axis=1)])

    front = epsilon_front(F, [[0.25, 0.75], [-1.0, 1.0]],
                          options=FrontOptions(n_eps=5, grid=5, starts=1, refine=1, neighbours=2, coverage=0.05))
    f1, f2 = front.F.T
    assert front.F.shape[0] >= 6
    np.testing.assert_allclose(f2, (1 - np.sqrt(f1)) ** 2, atol=1e-9)
    assert f1.min() == pytest.approx(1 / 16, abs=1e-12) and f2.min() == pytest.approx(1 / 16, abs=1e-12)
    assert np.all(np.diff(f1) > 0) and np.all(np.diff(f2) < 0)
    np.testing.assert_allclose(front.X[:, 1], 0.0, atol=1e-3)
    np.testing.assert_allclose(F(front.X), front.F)


@pytest.mark.slow  # the box-anchored variant above runs by default; here both minima are interior (~7 CPU-s: the
# first ε of each sweep is the other objective's minimum, a one-point feasible set that SLSQP polishes to maxiter)
def test_epsilon_front_of_an_analytic_problem():
    # f1 = |x|^2, f2 = |x - (1, 0)|^2: the Pareto set is the segment x2 = 0, 0 <= x1 <= 1, and the front is
    # f2 = (1 - sqrt(f1))^2 for f1 in [0, 1].
    def F(X):
        return np.column_stack([(X ** 2).sum(axis=1), ((X - [1.0, 0.0]) ** 2).sum(axis=1)])

    front = epsilon_front(F, [[-1.0, 2.0], [-1.0, 1.0]],
                          options=FrontOptions(n_eps=6, grid=7, starts=2, refine=1, coverage=0.05))
    f1, f2 = front.F.T
    assert front.F.shape[0] >= 8
    np.testing.assert_allclose(f2, (1 - np.sqrt(f1)) ** 2, atol=1e-6)
    assert f1.min() < 1e-8 and f2.min() < 1e-8  # both anchors reached
    assert np.all(np.diff(f1) > 0) and np.all(np.diff(f2) < 0)
    np.testing.assert_allclose(front.X[:, 1], 0.0, atol=1e-3)
    np.testing.assert_allclose(F(front.X), front.F)


@pytest.mark.slow  # covered by the shipped constrained ride front's test (feasible, anchored, not beaten)
def test_epsilon_front_with_a_constraint():
    # the same problem with x1 >= 0.4 (g = 0.4 - x1 <= 0): the front is the segment x1 in [0.4, 1], x2 = 0
    def F(X):
        return np.column_stack([(X ** 2).sum(axis=1), ((X - [1.0, 0.0]) ** 2).sum(axis=1)])

    front = epsilon_front(F, [[-1.0, 2.0], [-1.0, 1.0]], constraints=lambda X: 0.4 - X[:, :1],
                          options=FrontOptions(n_eps=5, grid=7, starts=2, refine=1, coverage=0.05))
    f1, f2 = front.F.T
    assert np.all(front.X[:, 0] >= 0.4 - 1e-12)
    assert f1.min() == pytest.approx(0.16, abs=1e-7) and f2.max() == pytest.approx(0.36, abs=1e-7)
    np.testing.assert_allclose(f2, (1 - np.sqrt(f1)) ** 2, atol=1e-6)


@pytest.mark.parametrize("kw", [{"n_eps": 1}, {"grid": 1}, {"starts": 0}, {"n_eps": 2.5}])
def test_front_options_validated(kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        FrontOptions(**kw)
