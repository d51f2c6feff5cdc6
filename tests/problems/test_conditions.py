"""Conditions as inputs: condition spaces, per-row evaluation, references at one condition."""

from __future__ import annotations

import numpy as np
import pytest

import qcar_gym
from qcar_gym.problems.conditions import ConditionSpace
from tests.support.tolerances import STORED_G_ATOL, STORED_RTOL


def _designs(prob, n, seed):
    b = prob.bounds
    return b[:, 0] + np.random.default_rng(seed).random((n, 4)) * (b[:, 1] - b[:, 0])


def _rel(a, b):
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-300)))


def test_condition_spaces_declare_the_issue_ranges():
    paper, ride = qcar_gym.condition_space("paper"), qcar_gym.condition_space("ride")
    assert paper.names == ("m",) and paper.ranges == {"m": (50.0, 110.0)}
    assert ride.names == ("m", "speed", "road_class")
    assert ride.ranges["speed"] == (10.0, 35.0) and ride.ranges["road_class"] == ("A", "B", "C", "D", "E")
    assert ride.is_categorical("road_class") and not ride.is_categorical("m")
    assert qcar_gym.make_problem("paper").conditions == {"m": 65.0}
    assert qcar_gym.make_problem("ride", road_class="B", speed=12.0, m=70.0).conditions == {
        "m": 70.0, "speed": 12.0, "road_class": "B"}
    with pytest.raises(ValueError, match="unknown problem 'nope'"):
        qcar_gym.condition_space("nope")


def test_sample_is_seeded_inside_the_ranges_and_normalises_into_the_gym_space():
    space = qcar_gym.condition_space("ride")
    a = space.sample(np.random.default_rng(3), 500)
    b = space.sample(np.random.default_rng(3), 500)
    assert all(np.array_equal(a[k], b[k]) for k in space.names)
    assert (a["m"] >= 50).all() and (a["m"] <= 110).all() and (a["speed"] >= 10).all() and (a["speed"] <= 35).all()
    assert set(a["road_class"]) == set("ABCDE")  # 500 uniform draws hit every class
    U = space.normalise(a)
    assert U.dtype == np.float32 and U.shape == (500, 3)
    assert all(space.gym_space.contains(u) for u in U)
    # independent expectation of the map: ends of the ranges and class indices
    U = space.normalise({"m": [50.0, 110.0], "speed": [35.0, 10.0], "road_class": ["A", "E"]})
    np.testing.assert_array_equal(U, np.array([[0, 1, 0], [1, 0, 1]], dtype=np.float32))
    assert space.normalise({"m": 80.0, "speed": 22.5, "road_class": "C"})[0].tolist() == [0.5, 0.5, 0.5]


@pytest.mark.parametrize("conditions, match", [
    ({"m": 49.0}, r"'m' = 49.0 .* outside its range \[50.0, 110.0\] kg"),
    ({"m": np.nan}, "'m'"),
    ({"m": True}, "must be a number"),
    ({"speed": 36.0}, r"'speed' = 36.0 .* \[10.0, 35.0\] m/s"),
    ({"road_class": "F"}, r"'road_class' must be one of \['A', 'B', 'C', 'D', 'E'\], got 'F'"),
    ({"road_class": 3}, "'road_class' must be one of"),
    ({"mass": 60.0}, "unknown condition 'mass'"),
    ({"m": [60.0, 70.0], "speed": [20.0, 20.0, 20.0]}, "length"),
])
def test_out_of_range_conditions_raise_naming_the_condition(conditions, match):
    prob = qcar_gym.make_problem("ride")
    X = np.tile(prob.classic["lower"], (2, 1))
    with pytest.raises(ValueError, match=match):
        prob.evaluate(X, conditions=conditions)


def test_paper_problem_refuses_ride_conditions():
    prob = qcar_gym.make_problem("paper")
    with pytest.raises(ValueError, match="unknown condition 'speed'"):
        prob.metrics(prob.classic["lower"], conditions={"speed": 20.0})


@pytest.mark.parametrize("name, road", [("paper", "step"), ("paper", "bump"), ("ride", None)])
def test_per_row_conditions_equal_single_condition_evaluation_row_by_row(name, road):
    """A batch of MIXED conditions, row i at condition i, equals the problem built at condition i (its own
    make_problem overrides) evaluated on the same batch, row i, to 1e-12 relative."""
    prob = qcar_gym.make_problem(name) if road is None else qcar_gym.make_problem(name, road=road)
    space = qcar_gym.condition_space(name)
    n = 24
    X = _designs(prob, n, 0)
    c = space.sample(np.random.default_rng(1), n)
    evaluate = prob.evaluate if name == "ride" else prob.metrics
    got = evaluate(X, conditions=c)
    for i in range(0, n, 5):
        kw = space.row(c, i)
        single = qcar_gym.make_problem(name, **kw) if road is None else qcar_gym.make_problem(name, road=road, **kw)
        want = (single.evaluate if name == "ride" else single.metrics)(X[i:i + 1])
        for k, v in want.items():
            assert _rel(got[k][i:i + 1], v) <= 1e-12, (k, i, kw)


def test_ride_constraints_and_objective_take_per_row_conditions():
    prob = qcar_gym.make_problem("ride")
    X = _designs(prob, 6, 2)
    c = {"road_class": np.array(list("ABCDEA")), "speed": np.linspace(10, 35, 6)}
    g = prob.constraint_function()(X, conditions=c)
    f = prob.objective("AW_seat")(X, conditions=c)
    for i in range(6):
        single = qcar_gym.make_problem("ride", road_class=str(c["road_class"][i]), speed=float(c["speed"][i]))
        assert _rel(g[i], single.constraint_function()(X[i:i + 1])[0]) <= 1e-12
        assert _rel(f[i:i + 1], single.objective("AW_seat")(X[i:i + 1])) <= 1e-12
    # the one-entry cache must not serve another condition's values for the same designs
    assert not np.array_equal(prob.objective("AW_seat")(X), f)


def test_ride_rms_scales_with_the_square_root_of_the_road_intensity():
    """Independent expectation: the model is linear, the road velocity white, so every RMS value scales with
    sqrt(q) = sqrt(G_d(n0) v): class B (4x class A's G_d) at the same speed doubles every RMS."""
    prob = qcar_gym.make_problem("ride")
    X = _designs(prob, 5, 4)
    a = prob.evaluate(X, conditions={"road_class": "A", "speed": 20.0})
    b = prob.evaluate(X, conditions={"road_class": "B", "speed": 20.0})
    c = prob.evaluate(X, conditions={"road_class": "A", "speed": 80.0 / 4 * 1.5})  # 30 m/s: sqrt(1.5)
    for k in prob.metric_names:
        np.testing.assert_allclose(b[k], 2.0 * a[k], rtol=1e-12)
        np.testing.assert_allclose(c[k], np.sqrt(1.5) * a[k], rtol=1e-12)


def test_paper_mixed_per_row_uses_each_conditions_ideal_point():
    """At the paper's own mass the per-row J_mixed is the single-condition J_mixed (package cache, no solve)."""
    prob = qcar_gym.make_problem("paper")
    X = _designs(prob, 8, 5)
    got = prob.evaluate(X, conditions={"m": np.full(8, 65.0)})
    np.testing.assert_allclose(got["J_mixed"], prob.evaluate(X)["J_mixed"], rtol=1e-12)
    np.testing.assert_allclose(prob.objective("mixed")(X, conditions={"m": 65.0}), prob.evaluate(X)["J_mixed"],
                               rtol=1e-12)


@pytest.mark.slow
def test_paper_mixed_per_row_at_two_masses():
    prob = qcar_gym.make_problem("paper")
    X = _designs(prob, 6, 6)
    m = np.array([65.0, 80.0, 65.0, 80.0, 80.0, 65.0])
    got = prob.evaluate(X, conditions={"m": m})["J_mixed"]
    at80 = qcar_gym.make_problem("paper", m=80.0).evaluate(X)["J_mixed"]
    at65 = prob.evaluate(X)["J_mixed"]
    np.testing.assert_allclose(got, np.where(m == 80.0, at80, at65), rtol=1e-12)


@pytest.mark.parametrize("n", [6_000, pytest.param(20_000, marks=pytest.mark.slow)])
def test_reference_for_is_the_best_feasible_design_at_that_condition(n):
    """Against an independent dense seeded sample at an off-default condition: the reference is feasible and no
    feasible sampled design is better (to 1e-6 relative)."""
    cond = {"m": 95.0, "road_class": "B", "speed": 15.0}
    ref = qcar_gym.reference_for("ride", cond, "AW_seat")
    prob = qcar_gym.make_problem("ride", **cond)
    assert (prob.constraint_function()(ref.x) <= STORED_G_ATOL).all()
    np.testing.assert_allclose(prob.objective("AW_seat")(ref.x), ref.fun, rtol=STORED_RTOL)
    X = _designs(prob, n, 7)
    f, g = prob.objective("AW_seat")(X), prob.constraint_function()(X)
    ok = (g <= 0).all(axis=1)
    assert ok.any()
    assert ref.fun <= f[ok].min() * (1 + 1e-6)
    assert qcar_gym.reference_for("ride", cond, "AW_seat") is ref  # memoised


def test_reference_for_an_infeasible_condition_says_so():
    with pytest.raises(qcar_gym.NoFeasibleDesign, match="no feasible design of problem 'ride' at "):
        qcar_gym.reference_for("ride", {"road_class": "E", "speed": 30.0})
    with pytest.raises(ValueError, match="outside its range"):
        qcar_gym.reference_for("paper", {"m": 120.0})


def test_restrict_and_grid():
    space = qcar_gym.condition_space("ride").restrict(road_class=("A", "B"), speed=(10.0, 20.0))
    assert space.ranges["road_class"] == ("A", "B") and space.ranges["speed"] == (10.0, 20.0)
    g = space.grid({"m": 3, "speed": 2})
    assert len(g["m"]) == 3 * 2 * 2 and set(g["m"]) == {50.0, 80.0, 110.0} and set(g["speed"]) == {10.0, 20.0}
    space.check(g)
    with pytest.raises(ValueError, match="restrict 'speed'"):
        space.restrict(speed=(5.0, 20.0))
    with pytest.raises(ValueError, match="subset"):
        space.restrict(road_class=("F",))
    with pytest.raises(ValueError, match="lo <= hi"):
        ConditionSpace("x", ("a",), ((2.0, 1.0),), ("",))


@pytest.mark.parametrize("name", ["paper", "ride"])
def test_per_row_conditions_reach_the_ill_conditioned_fallback(name, monkeypatch):
    """With the condition-number limit at 0 every design takes the fallback (sampled response / Lyapunov solve):
    its per-row masses and road intensities must be those of each row."""
    import qcar_gym.model.modes
    import qcar_gym.metrics.stationary

    prob = qcar_gym.make_problem(name)
    space = qcar_gym.condition_space(name)
    X = _designs(prob, 3, 8)
    c = space.sample(np.random.default_rng(9), 3)
    monkeypatch.setattr(qcar_gym.model.modes, "COND_LIMIT", 0.0)
    monkeypatch.setattr(qcar_gym.metrics.stationary, "COND_LIMIT", 0.0)
    evaluate = prob.evaluate if name == "ride" else prob.metrics
    got = evaluate(X, conditions=c)
    monkeypatch.undo()
    for i in range(3):
        single = qcar_gym.make_problem(name, **space.row(c, i))
        want = (single.evaluate if name == "ride" else single.metrics)(X[i:i + 1])
        for k, v in want.items():  # fallback vs modal closed form: agree to the fallback's accuracy
            assert _rel(got[k][i:i + 1], v) <= (1e-6 if name == "paper" else 1e-8), (k, i)


def test_ride_reference_at_a_shipped_condition_is_the_datasets_row(monkeypatch):
    """AW_seat at a condition of the shipped grid is read, not solved: the same design and value as the dataset's
    row (reference_for); a row without a feasible design raises as the solver does; SD_rms is not in the dataset."""
    from qcar_gym.problems import store
    from qcar_gym.problems.datasets import shipped_dataset

    monkeypatch.setattr(store, "_SOLVED", {})
    monkeypatch.setattr(qcar_gym.RideProblem, "solve_reference",
                        lambda self, name, **kw: pytest.fail(f"{name} solved at a shipped condition"))
    d = shipped_dataset("ride")
    row = (d.columns["m"] == 80.0) & (d.columns["speed"] == 30.0) & (d.columns["road_class"] == "B")
    i = int(np.flatnonzero(row)[0])
    assert d.columns["feasible"][i]
    ref = qcar_gym.make_problem("ride", m=80.0, speed=30.0, road_class="B").reference("AW_seat")
    np.testing.assert_array_equal(ref.x, [d.columns[k][i] for k in ("k_c", "c_c", "k_s", "c_s")])
    assert ref.fun == d.columns["objective"][i]
    assert ref is qcar_gym.reference_for("ride", {"m": 80.0, "speed": 30.0, "road_class": "B"})
    with pytest.raises(qcar_gym.NoFeasibleDesign, match="no feasible design"):
        qcar_gym.make_problem("ride", m=80.0, speed=30.0, road_class="E").reference("AW_seat")
    with pytest.raises(pytest.fail.Exception, match="SD_rms solved"):
        qcar_gym.make_problem("ride", m=80.0, speed=30.0, road_class="B").reference("SD_rms")
