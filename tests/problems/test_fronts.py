"""Problem.objectives, the non-dominated filter and the reference Pareto fronts (ε-constraint sweeps)."""

import numpy as np
import pytest

import qcar_gym
from qcar_gym.references import pareto
from qcar_gym.references.pareto import FrontOptions, epsilon_front, nondominated_mask, reference_front
from tolerances import STORED_G_ATOL, STORED_RTOL
from sampling import face_or_inside


@pytest.fixture(scope="module")
def prob():
    return qcar_gym.make_problem("paper")


def test_objectives_are_the_evaluate_columns(prob):
    X = np.array([prob.classic["lower"], prob.classic["upper"], [5000.0, 500.0, 12000.0, 1200.0]])
    m = prob.evaluate(X)
    F = prob.objectives(("SD", "HA", "J_mixed"))(X)
    assert F.shape == (3, 3)
    np.testing.assert_array_equal(F, np.column_stack([m["SD"], m["HA"], m["J_mixed"]]))
    np.testing.assert_array_equal(prob.objectives("CF")(X)[:, 0], m["CF"])


@pytest.mark.parametrize("names", [(), ("HA", "HA"), ("HA", "speed")])
def test_objectives_rejects_bad_names(prob, names):
    with pytest.raises(ValueError, match="names|unknown"):
        prob.objectives(names)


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
                          options=FrontOptions(n_eps=5, grid=5, starts=1, refine=1, neighbours=2))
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

    front = epsilon_front(F, [[-1.0, 2.0], [-1.0, 1.0]], options=FrontOptions(n_eps=6, grid=7, starts=2, refine=1))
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
                          options=FrontOptions(n_eps=5, grid=7, starts=2, refine=1))
    f1, f2 = front.F.T
    assert np.all(front.X[:, 0] >= 0.4 - 1e-12)
    assert f1.min() == pytest.approx(0.16, abs=1e-7) and f2.max() == pytest.approx(0.36, abs=1e-7)
    np.testing.assert_allclose(f2, (1 - np.sqrt(f1)) ** 2, atol=1e-6)


@pytest.mark.parametrize("kw", [{"n_eps": 1}, {"grid": 1}, {"starts": 0}, {"n_eps": 2.5}])
def test_front_options_validated(kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        FrontOptions(**kw)


def test_shipped_paper_fronts_are_used_without_computation(prob, monkeypatch):
    def boom(*a, **k):
        raise AssertionError("the paper front should come from the package data")

    monkeypatch.setattr(pareto, "compute_front", boom)
    for pair in pareto.PAPER_PAIRS:
        front = reference_front(prob, pair)
        assert front.pair == pair and front.F.shape[0] >= 40


def test_paper_fronts_against_reference_solver_and_dense_sampling(prob):
    # 10 000 designs, each coordinate on its lower face, its upper face or uniform inside (1/3 each: the fronts'
    # designs sit on faces)
    M = prob.metrics(face_or_inside(prob.bounds, 10000, np.random.default_rng(12345)))
    for pair in pareto.PAPER_PAIRS:
        front = reference_front(prob, pair)
        a, b = front.F.T
        # each point's values are the problem's own at its design
        np.testing.assert_allclose(prob.objectives(pair)(front.X), front.F, rtol=STORED_RTOL)
        # non-dominated and sorted
        assert nondominated_mask(front.F).all() and np.all(np.diff(a) > 0) and np.all(np.diff(b) < 0)
        # the anchors are the reference solver's optima of each objective
        assert a.min() == pytest.approx(prob.reference(pair[0]).fun, rel=1e-9)
        assert b.min() == pytest.approx(prob.reference(pair[1]).fun, rel=1e-9)
        # certified: no sampled design satisfies a point's constraint and beats it (either direction), and the
        # sample comes within 10 % of every point (measured: at most 5.3 %; 20 000 uniform designs: up to 21 %)
        Sa, Sb = M[pair[0]], M[pair[1]]
        assert max(np.min(np.maximum(Sa / fa - 1, Sb / fb - 1)) for fa, fb in front.F) < 0.10, pair
        for ai, bi in front.F:
            assert not np.any((Sb <= bi) & (Sa < ai * (1 - 1e-9))), (pair, ai, bi)
            assert not np.any((Sa <= ai) & (Sb < bi * (1 - 1e-9))), (pair, ai, bi)


def test_front_pair_validated(prob):
    with pytest.raises(ValueError, match="pair"):
        reference_front(prob, ("HA",))
    with pytest.raises(ValueError, match="unknown"):
        reference_front(prob, ("HA", "XX"))


def test_write_front_cache_replaces_a_problems_older_entries_and_keeps_the_others(tmp_path, monkeypatch):
    """Recomputing the ride front drops its entries under an earlier fingerprint (an older solver version) and under
    its own with other options, writes the new one and keeps the paper's (compute_front stubbed: no solve)."""
    import json

    ride = qcar_gym.make_problem("ride")
    pair = pareto.RIDE_PAIRS[0]
    made = pareto.Front(pair=pair, F=np.array([[1.0, 2.0], [2.0, 1.0]]), X=np.zeros((2, 4)), nfev=7)
    monkeypatch.setattr(pareto, "compute_front", lambda prob, p, options: made)
    ride_key = ",".join(pair)
    path = tmp_path / "fronts.json"
    path.write_text(json.dumps({
        "0123456789abcdef|v2|30,11,3,3,4": {ride_key: {"old": "ride, another fingerprint"}},
        f"{ride.fingerprint()}|v1|5,5,1,1,1": {ride_key: {"old": "ride, other options"}},
        "fedcba9876543210|v2|30,11,3,3,4": {"HA,SD": {"kept": "paper"}, "HA,TD": {}, "CF,HA": {}},
    }))
    pareto.write_front_cache(path, problems=("ride",), progress=None)
    data = json.loads(path.read_text())
    assert sorted(data) == sorted(["fedcba9876543210|v2|30,11,3,3,4",
                                   f"{ride.fingerprint()}|v{pareto.FRONT_VERSION}|30,11,3,3,4"])
    assert data[f"{ride.fingerprint()}|v{pareto.FRONT_VERSION}|30,11,3,3,4"][ride_key] == made.to_json()
    assert data["fedcba9876543210|v2|30,11,3,3,4"]["HA,SD"] == {"kept": "paper"}


@pytest.mark.slow
def test_shipped_front_regenerates(prob):
    fresh = pareto.compute_front(prob, ("HA", "SD"))
    shipped = reference_front(prob, ("HA", "SD"))
    np.testing.assert_allclose(fresh.F, shipped.F, rtol=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("pair", pareto.PAPER_PAIRS)
def test_no_nsga2_evaluation_beats_the_paper_fronts(prob, pair):
    # a second, independent method: every design NSGA-II evaluates (2 seeds x 2000) is weakly dominated by
    # nothing better than the front's own points, i.e. it never beats a front point in one objective while
    # matching it in the other
    from optimizers.mo import minimize_mo

    front = reference_front(prob, pair)
    F = np.vstack([minimize_mo("nsga2", prob.objectives(pair), prob.bounds, budget=2000, seed=s,
                               pop_size=40).history.F for s in range(2)])
    for a, b in front.F:
        m = (F[:, 0] <= a) & (F[:, 1] <= b)
        assert not np.any((F[m, 0] < a * (1 - 1e-9)) | (F[m, 1] < b * (1 - 1e-9))), (pair, a, b)


# 10 000 designs by default (about 1 700 feasible, within 2.3 % of every front point); 20 000 with -m slow
@pytest.mark.parametrize("n, feasible", [(10_000, 1500), pytest.param(20_000, 3000, marks=pytest.mark.slow)])
def test_shipped_ride_front_is_feasible_anchored_and_not_beaten_by_feasible_sampling(monkeypatch, n, feasible):
    # the comfort / rattle-space front of the default ride problem, under its two constraints
    ride = qcar_gym.make_problem("ride")
    monkeypatch.setattr(pareto, "compute_front", lambda *a, **k: pytest.fail("the ride front should be shipped"))
    pair = pareto.RIDE_PAIRS[0]
    front = reference_front(ride, pair)
    a, b = front.F.T
    np.testing.assert_allclose(ride.objectives(pair)(front.X), front.F, rtol=STORED_RTOL)
    assert (ride.constraint_function()(front.X) <= STORED_G_ATOL).all()  # every front design is feasible
    assert nondominated_mask(front.F).all() and front.F.shape[0] >= 40
    # the anchors are the constrained reference optima of each objective
    assert a.min() == pytest.approx(ride.reference(pair[0]).fun, rel=1e-9)
    assert b.min() == pytest.approx(ride.reference(pair[1]).fun, rel=1e-9)
    # each coordinate on its lower face, its upper face or uniform inside (1/3 each: the front's designs sit on
    # faces); 20 000 designs hold about 3 500 feasible ones (50 000 uniform ones about 2 200)
    X = face_or_inside(ride.bounds, n, np.random.default_rng(2024))
    ok = (ride.constraint_function()(X) <= 0).all(axis=1)
    M = ride.evaluate(X[ok])
    Sa, Sb = M[pair[0]], M[pair[1]]
    assert ok.sum() > feasible
    # the sample comes within 2.5 % of every front point (the comparison is not vacuous)
    assert max(np.min(np.maximum(Sa / fa - 1, Sb / fb - 1)) for fa, fb in front.F) < 0.025
    for ai, bi in front.F:
        assert not np.any((Sb <= bi) & (Sa < ai * (1 - 1e-9))), (ai, bi)
        assert not np.any((Sa <= ai) & (Sb < bi * (1 - 1e-9))), (ai, bi)
