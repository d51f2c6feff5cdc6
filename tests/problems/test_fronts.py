"""Problem.objectives and the reference Pareto fronts the problems ship (:mod:`qcar_gym.problems.fronts`; the
ε-constraint method itself on analytic problems: tests/references/test_pareto.py)."""

import numpy as np
import pytest

import qcar_gym
from qcar_gym.problems import fronts
from qcar_gym.problems.fronts import reference_front
from qcar_gym.references import pareto
from qcar_gym.references.front_coverage import staircase_hv
from qcar_gym.references.pareto import nondominated_mask
from tests.support.tolerances import STORED_G_ATOL, STORED_RTOL
from tests.support.sampling import face_or_inside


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


def test_shipped_paper_fronts_are_used_without_computation(prob, monkeypatch):
    def boom(*a, **k):
        raise AssertionError("the paper front should come from the package data")

    monkeypatch.setattr(fronts, "compute_front", boom)
    assert prob.front_pairs == (("HA", "SD"), ("HA", "TD"), ("CF", "HA"))  # the paper preset's shipped pairs
    for pair in prob.front_pairs:
        front = reference_front(prob, pair)
        assert front.pair == pair and front.F.shape[0] >= 40


def test_paper_fronts_against_reference_solver_and_dense_sampling(prob):
    # 10 000 designs, each coordinate on its lower face, its upper face or uniform inside (1/3 each: the fronts'
    # designs sit on faces)
    M = prob.metrics(face_or_inside(prob.bounds, 10000, np.random.default_rng(12345)))
    for pair in prob.front_pairs:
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
    pair = ride.front_pairs[0]
    made = pareto.Front(pair=pair, F=np.array([[1.0, 2.0], [2.0, 1.0]]), X=np.zeros((2, 4)), nfev=7)
    monkeypatch.setattr(fronts, "compute_front", lambda prob, p, options: made)
    ride_key = ",".join(pair)
    path = tmp_path / "fronts.json"
    path.write_text(json.dumps({
        "0123456789abcdef|v2|30,11,3,3,4": {ride_key: {"old": "ride, another fingerprint"}},
        f"{ride.fingerprint()}|v1|5,5,1,1,1": {ride_key: {"old": "ride, other options"}},
        "fedcba9876543210|v2|30,11,3,3,4": {"HA,SD": {"kept": "paper"}, "HA,TD": {}, "CF,HA": {}},
    }))
    fronts.write_front_cache(path, problems=("ride",), progress=None)
    data = json.loads(path.read_text())
    new_key = fronts.cache_key(ride, pareto.FrontOptions())  # fingerprint, front version and default settings
    assert new_key.startswith(f"{ride.fingerprint()}|v{pareto.FRONT_VERSION}|")
    assert sorted(data) == sorted(["fedcba9876543210|v2|30,11,3,3,4", new_key])
    # as JSON text: equal entries, NaN fields included (NaN != NaN in a dict comparison)
    assert json.dumps(data[new_key][ride_key], sort_keys=True) == json.dumps(made.to_json(), sort_keys=True)
    assert data["fedcba9876543210|v2|30,11,3,3,4"]["HA,SD"] == {"kept": "paper"}


@pytest.mark.slow
def test_shipped_front_regenerates(prob):
    """Recomputed here, the shipped HA-SD front comes back. Rounding (another CPU, kernels equal to 1e-14) can flip
    which of two equal gaps is halved first, so the points need not be the same: the check is that each front's
    certified interval of the true hypervolume, ``[hv, hv (1 + hv_bound)]``, contains the other's value up to
    that bound, and that neither front's points dominate the other's by more than 1e-6 of the span."""
    fresh = fronts.compute_front(prob, ("HA", "SD"))
    shipped = reference_front(prob, ("HA", "SD"))
    lo, hi = shipped.F.min(axis=0), shipped.F.max(axis=0)
    Zf, Zs = ((f.F - lo) / (hi - lo) for f in (fresh, shipped))
    hv = [staircase_hv(Z[np.argsort(Z[:, 0])]) for Z in (Zf, Zs)]
    assert hv[1] <= hv[0] * (1 + fresh.hv_bound) + 1e-9 and hv[0] <= hv[1] * (1 + shipped.hv_bound) + 1e-9, hv
    for A, B in ((Zf, Zs), (Zs, Zf)):  # no point of A beats a point of B by more than 1e-6 in both objectives
        assert not np.any(np.all(A[:, None, :] < B[None, :, :] - 1e-6, axis=2))


@pytest.mark.slow
@pytest.mark.parametrize("pair", qcar_gym.PaperProblem.front_pairs)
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
    monkeypatch.setattr(fronts, "compute_front", lambda *a, **k: pytest.fail("the ride front should be shipped"))
    assert ride.front_pairs == (("AW_seat", "SD_rms"),)
    pair = ride.front_pairs[0]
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
