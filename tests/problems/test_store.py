"""Sharing reference optima between processes (``qcar_gym.problems.store``: ``export_references`` /
``import_references``) for EVERY registered problem, by the problem's own objective names."""

from __future__ import annotations

import json

import numpy as np
import pytest

import qcar_gym
from qcar_gym.problems import store
from qcar_gym.problems.store import export_references, import_references
from tests.support.tolerances import STORED_G_ATOL, STORED_RTOL


def _no_solving(self, name, **kwargs):
    raise AssertionError(f"reference of {name!r} solved again")


@pytest.fixture
def empty_memo(monkeypatch):
    """A process that has solved nothing yet (a fresh worker). Only where the test needs it: the references a test
    solves into an emptied memo are thrown away after it, and later tests would solve them again."""
    monkeypatch.setattr(store, "_SOLVED", {})


# "paper" and "ride" (other registered problems, e.g. "robust", solve references for minutes: not here). "ride"
# solves its 7 constrained references (~2 CPU-s) and runs with -m slow; in the default suite the "paper" case
# checks the export of every objective name and the round trips below export, import and check ride references.
@pytest.mark.parametrize("name", ["paper", pytest.param("ride", marks=pytest.mark.slow)])
def test_export_covers_the_problems_own_objectives_and_each_entry_is_its_design(name):
    # whatever this process has solved already is exported as it is, the rest is solved now (and kept)
    prob = qcar_gym.make_problem(name)
    data = json.loads(json.dumps(export_references(prob)))  # plain JSON, as references.json holds it
    assert list(data) == [prob.fingerprint()]
    entry = data[prob.fingerprint()]
    assert set(entry) == set(prob.objective_names)
    for key, e in entry.items():
        x = np.array(e["x"])
        # the value is the objective of the design it names, recomputed here (not the solver's own number)
        assert float(prob.objective(key)(x)[0]) == pytest.approx(e["fun"], rel=STORED_RTOL)
        if prob.constraint_names:  # a constrained problem's reference is a feasible design
            g = prob.constraint_function()(x)
            assert (g <= STORED_G_ATOL).all(), (key, g)


def test_ride_references_round_trip_into_a_fresh_process_without_solving(monkeypatch):
    prob = qcar_gym.make_problem("ride", road_class="C", speed=20.0)
    data = json.loads(json.dumps(export_references(prob, ["AW_seat", "SD_rms"])))
    assert set(data[prob.fingerprint()]) == {"AW_seat", "SD_rms"}
    for key, e in data[prob.fingerprint()].items():  # each entry: a feasible design and its objective, recomputed
        x = np.array(e["x"])
        assert float(prob.objective(key)(x)[0]) == pytest.approx(e["fun"], rel=STORED_RTOL)
        assert (prob.constraint_function()(x) <= STORED_G_ATOL).all(), key
    monkeypatch.setattr(store, "_SOLVED", {})  # the worker knows nothing ...
    monkeypatch.setattr(qcar_gym.RideProblem, "solve_reference", _no_solving)  # ... and must not solve
    import_references(data)
    again = qcar_gym.make_problem("ride", road_class="C", speed=20.0)
    for key in ("AW_seat", "SD_rms"):
        res = again.reference(key)
        assert res.fun == data[prob.fingerprint()][key]["fun"]
        np.testing.assert_array_equal(res.x, data[prob.fingerprint()][key]["x"])
    with pytest.raises(AssertionError, match="solved again"):  # what was not imported is not there
        again.reference("TD_rms")
    # An entry only serves the problem it was solved for: another scenario has another fingerprint (off the shipped
    # dataset's grid of speeds, whose AW_seat rows would serve it without a solve)
    other = qcar_gym.make_problem("ride", road_class="B", speed=22.0)
    assert other.fingerprint() != prob.fingerprint()
    with pytest.raises(AssertionError, match="solved again"):
        other.reference("AW_seat")


def test_paper_and_ride_references_share_one_file(monkeypatch):
    paper, ride = qcar_gym.make_problem("paper"), qcar_gym.make_problem("ride")
    data = {**export_references(paper, ["J_mixed", "HA"]), **export_references(ride, ["AW_seat"])}
    assert set(data) == {paper.fingerprint(), ride.fingerprint()}
    assert set(data[paper.fingerprint()]) == {"mixed", "HA"}  # the alias is stored under its canonical name
    monkeypatch.setattr(store, "_SOLVED", {})
    monkeypatch.setattr(qcar_gym.RideProblem, "solve_reference", _no_solving)
    import_references(json.loads(json.dumps(data)))
    assert ride.reference("AW_seat").fun == data[ride.fingerprint()]["AW_seat"]["fun"]


def test_export_names_are_checked_against_the_problem(empty_memo):
    ride = qcar_gym.make_problem("ride")
    with pytest.raises(ValueError, match=r"unknown objective 'HA'.*AW_seat"):
        export_references(ride, ["HA"])  # a paper objective is not a ride objective
    with pytest.raises(ValueError, match=r"unknown objective 'AW_seat'.*mixed"):
        export_references(qcar_gym.make_problem("paper"), ["AW_seat"])


@pytest.mark.parametrize(("data", "match"), [
    ([], "object by problem fingerprint"),
    ({"fp": []}, r"references\['fp'\] must be an object by objective name"),
    ({"fp": {"AW_seat": {"x": [1.0], "fun": 1.0}}}, "keys 'x', 'fun', 'nfev'"),
    ({"fp": {"AW_seat": {"x": "abc", "fun": 1.0, "nfev": 3}}}, r"\['AW_seat'\]\.x must be"),
    ({"fp": {"AW_seat": {"x": [1.0, float("nan")], "fun": 1.0, "nfev": 3}}}, r"\.x must be"),
    ({"fp": {"AW_seat": {"x": [1.0], "fun": "low", "nfev": 3}}}, r"\.fun must be a finite number"),
    ({"fp": {"AW_seat": {"x": [1.0], "fun": 1.0, "nfev": -1}}}, r"\.nfev must be a non-negative integer"),
])
def test_malformed_references_raise_naming_the_entry_and_keep_nothing(data, match, empty_memo):
    good = {"good": {"AW_seat": {"x": [1.0, 2.0], "fun": 0.5, "nfev": 7}}}
    bad = {**good, **data} if isinstance(data, dict) else data
    with pytest.raises(ValueError, match=match):
        import_references(bad)
    assert store.known_reference("good", "AW_seat") is None  # checked before anything is kept
