"""Front coverage: the gap bounds of :mod:`qcar_gym.references.front_coverage` against fronts known in closed form,
and the shipped fronts against dense samples of their problems."""

from __future__ import annotations

import numpy as np
import pytest

from qcar_gym.references.front_coverage import fill_gaps, staircase_hv
from qcar_gym.references.pareto import FrontOptions, epsilon_front, nondominated_mask


def curve(a):
    """A front with a sharp knee: b = (1 - a)^12 over a in [0, 1] (steep at a = 0, flat beyond a = 0.4)."""
    return (1.0 - a) ** 12


def exact_solver(hole=None):
    """The ε-constraint problems of the curve solved in closed form; ``hole``: an interval of ``a`` with no
    feasible design (a disconnected front)."""
    def feasible(a):
        return a if hole is None or not hole[0] < a < hole[1] else (hole[1] if a > hole[0] else a)

    def solve(obj, con, eps, starts):
        if obj == 0:  # min a s.t. b <= eps
            a = 1.0 - min(max(eps, 0.0), 1.0) ** (1 / 12)
            a = a if hole is None or not hole[0] < a < hole[1] else hole[1]
        else:  # min b s.t. a <= eps: the largest feasible a <= eps
            a = min(max(eps, 0.0), 1.0)
            a = a if hole is None or not hole[0] < a < hole[1] else hole[0]
        return np.array([feasible(a)])

    def value(u):
        return np.array([u[0], curve(u[0])])

    return solve, value


def hidden_hv(points, a_dense):
    """The hypervolume the dense curve adds to the points (normalised as fill_gaps does)."""
    V = np.array([v for _, v in points])
    ideal, span = V.min(axis=0), np.ptp(V, axis=0)
    Z = (V - ideal) / span
    D = (np.column_stack([a_dense, curve(a_dense)]) - ideal) / span
    both = np.vstack([Z, D])
    both = both[nondominated_mask(both)]
    both = both[np.argsort(both[:, 0])]
    return staircase_hv(both) - staircase_hv(Z), staircase_hv(Z)


@pytest.mark.parametrize("coverage", [1e-2, 1e-3])
def test_every_gap_bound_holds_and_meets_the_target_on_a_knee(coverage):
    solve, value = exact_solver()
    start = [(np.array([a]), value(np.array([a]))) for a in (0.0, 1.0)]  # the two anchors only
    points, gap_bound, hv_bound = fill_gaps(start, solve, value, coverage=coverage, max_points=10_000)
    assert gap_bound <= hv_bound <= coverage
    a = np.array([u[0] for u, _ in points])
    assert np.all(np.diff(a) > 0)
    # the true front (a dense sample of the curve) hides no more than the bounds say, gap by gap and in all
    dense = np.linspace(0.0, 1.0, 200_001)
    missing, hv = hidden_hv(points, dense)
    assert 0 <= missing <= hv_bound * hv
    for lo, hi in zip(a[:-1], a[1:]):
        inside = dense[(dense > lo) & (dense < hi)]
        gap_missing, _ = hidden_hv(points, inside)
        assert gap_missing <= coverage * hv * (1 + 1e-9)
    # the knee is where the points crowd: more of them in a < 0.2 (a fifth of the range) than beyond it
    assert np.sum(a < 0.2) > np.sum(a >= 0.2)


def test_a_hole_in_the_front_is_certified_empty_and_the_loop_ends():
    solve, value = exact_solver(hole=(0.3, 0.5))
    start = [(np.array([a]), value(np.array([a]))) for a in (0.0, 1.0)]
    points, gap_bound, hv_bound = fill_gaps(start, solve, value, coverage=1e-3, max_points=10_000)
    a = np.array([u[0] for u, _ in points])
    assert gap_bound <= hv_bound <= 1e-3 and not np.any((a > 0.3) & (a < 0.5))
    assert np.any(np.isclose(a, 0.3))  # the hole's left edge, where the front jumps
    dense = np.linspace(0.0, 1.0, 200_001)
    missing, hv = hidden_hv(points, dense[(dense <= 0.3) | (dense >= 0.5)])
    assert 0 <= missing <= hv_bound * hv
    assert len(points) < 500


def test_max_points_stops_the_loop_and_reports_the_bound():
    solve, value = exact_solver()
    start = [(np.array([a]), value(np.array([a]))) for a in (0.0, 1.0)]
    points, gap_bound, hv_bound = fill_gaps(start, solve, value, coverage=1e-6, max_points=8)
    assert len(points) == 8 and gap_bound > 1e-6 and hv_bound >= gap_bound


def test_epsilon_front_fills_its_knee():
    """The ε sweeps space their points evenly in each objective, which leaves the knee of (1 - a)^12 open;
    step 6 closes it to the requested coverage, checked against the exact curve."""
    def F(X):
        return np.column_stack([X[:, 0], curve(X[:, 0]) + X[:, 1] ** 2])

    front = epsilon_front(F, [[0.0, 1.0], [0.0, 1.0]],
                          options=FrontOptions(n_eps=4, grid=5, starts=1, refine=0, coverage=1e-3))
    assert front.gap_bound <= front.hv_bound <= 1e-3
    points = [(None, v) for v in front.F]
    missing, hv = hidden_hv(points, np.linspace(0.0, 1.0, 200_001))
    assert missing <= max(front.hv_bound, 1e-9) * hv * (1 + 1e-6)
    np.testing.assert_allclose(front.F[:, 1], curve(front.F[:, 0]), rtol=1e-5, atol=1e-9)


def test_options_refuse_bad_coverage():
    for bad in (0, 1, -0.1, "0.1", True, float("nan")):
        with pytest.raises(ValueError, match="coverage="):
            FrontOptions(coverage=bad)
    with pytest.raises(ValueError, match="max_points="):
        FrontOptions(max_points=1)


def shipped_cases():
    import qcar_gym

    return [(name, pair) for name in qcar_gym.problem_names() for pair in qcar_gym.make_problem(name).front_pairs]


@pytest.mark.parametrize("name, pair", shipped_cases())
def test_shipped_fronts_hide_little_hypervolume_from_a_dense_sample(name, pair):
    """No feasible design of a dense seeded sample of the box (plus the designs the front's own neighbours
    span) adds more than the front's certified share to its hypervolume."""
    import qcar_gym
    from qcar_gym.problems.fronts import shipped_front

    prob = qcar_gym.make_problem(name)
    front = shipped_front(prob, pair)
    assert front is not None, f"no shipped {name} {pair} front for this problem's fingerprint"
    assert front.gap_bound <= front.hv_bound <= 1e-3
    rng = np.random.default_rng(20261221)
    lo, hi = prob.bounds[:, 0], prob.bounds[:, 1]
    X = lo + (hi - lo) * rng.random((20_000, lo.size))
    # designs between neighbouring front points (in the unit box), where a gap would hide a better design
    U = (front.X - lo) / (hi - lo)
    t = rng.random((U.shape[0] - 1, 8, 1))
    between = (U[:-1, None] + t * (U[1:, None] - U[:-1, None])).reshape(-1, lo.size)
    X = np.vstack([X, lo + (hi - lo) * between])
    if name == "ride":
        X = np.vstack([X, [[2500.0, 236.54, 8000.0, 1470.0]]])  # the knee design the 60-point front missed
    F = np.column_stack([prob.objective(p)(X) for p in pair])
    if prob.constraint_names:
        F = F[prob.violation(X) <= 0]
    ideal, span = front.ideal, front.nadir - front.ideal
    Zf = (front.F - ideal) / span
    Z = np.vstack([Zf, (F - ideal) / span])
    Z = Z[nondominated_mask(Z) & np.all(Z < 1.1, axis=1)]
    Z = Z[np.argsort(Z[:, 0])]
    assert staircase_hv(Z) <= staircase_hv(Zf) * (1 + front.hv_bound) + 1e-12
