"""The one exact-penalty rule (qcar_gym.problems.penalty): its bound is exact on its grid for the ride and the robust
problem, the default weight keeps every infeasible design of a denser sample above the constrained optimum,
the pooled rule over conditions, and the dataset card storing it (old cards still read)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

import qcar_gym
from qcar_gym.problems import penalty
from qcar_gym.problems.datasets import dataset_penalty, read_dataset
from qcar_gym.problems.robust.problem import MassDistribution
from tests.support.sampling import face_or_inside

CHEAP = MassDistribution(nodes=2, worst_points=2)  # 4 masses per design (as in test_robust_env)


def _problems():
    return {"ride": (qcar_gym.make_problem("ride"), "AW_seat"),
            "ride-HA": (qcar_gym.make_problem("ride"), "HA_rms"),
            "ride-95kg-33ms": (qcar_gym.make_problem("ride", road_class="C", speed=33.0, m=95.0), "AW_seat"),
            "robust": (qcar_gym.make_problem("robust", distribution=CHEAP), "AW_seat_mean")}


# robust (21 constrained solves' worth) is slow-marked: the same rule on the same grid as the ride cases; the
# robust env's reward test and test_default_weight_is_exact_on_a_denser_sample cover the robust problem's use of it
@pytest.mark.parametrize("label", ["ride", "ride-HA", pytest.param("robust", marks=pytest.mark.slow)])
def test_bound_is_exact_on_its_grid(label):
    """With P just above r no infeasible grid design scores below f*; just below r one does (r > 0 here: some
    infeasible designs beat the optimum), and the default weight 10 max(r, s) is above r."""
    prob, key = _problems()[label]
    f_star = prob.reference(key).fun
    X = penalty.penalty_designs(prob.bounds)
    assert X.shape == (penalty.PENALTY_GRID ** 4, 4)
    f, v = prob.objective(key)(X), prob.violation(X)
    bad = v > 0
    assert (f[bad] < f_star).any()  # the constraints bind: without a penalty an infeasible design would win
    t = penalty.penalty_terms(prob, key, f_star)
    assert t.r > 0
    assert (f + t.r * (1 + 1e-9) * v)[bad].min() >= f_star - 1e-15
    assert (f + t.r * (1 - 1e-6) * v)[bad].min() < f_star
    P = prob.default_penalty(key)
    assert P == penalty.exact_penalty(prob, key) == 10.0 * max(t.r, t.s) >= 10.0 * t.r


# robust slow-marked (each design costs 4 masses): the same rule and function as the ride case, whose default test
# stays; the robust env's reward test covers the robust problem's default penalty
@pytest.mark.parametrize("label, n", [("ride-95kg-33ms", 5_000),
                                      pytest.param("ride-95kg-33ms", 20_000, marks=pytest.mark.slow),
                                      pytest.param("robust", 5_000, marks=pytest.mark.slow)])
def test_default_weight_is_exact_on_a_denser_sample(label, n):
    """Off the rule's grid: a seeded sample with each coordinate on a face or inside (1/3 each: box optima sit on
    faces) has no design whose penalised value beats the constrained optimum (the default ride scenario: the same
    check in tests/envs/test_ride_env.py)."""
    prob, key = _problems()[label]
    f_star = prob.reference(key).fun
    X = face_or_inside(prob.bounds, n, np.random.default_rng(11))
    f, v = prob.objective(key)(X), prob.violation(X)
    assert (f + prob.default_penalty(key) * v).min() >= f_star * (1 - 1e-12)
    assert ((f < f_star) & (v > 0)).any()


def test_pooled_rule_over_conditions():
    base = qcar_gym.make_problem("ride")
    # the second has violations of at most 7e-5 on the grid, the last no feasible design at all
    conds = [{"m": 95.0, "speed": 33.0, "road_class": "C"}, {"m": 80.0, "speed": 30.0, "road_class": "B"},
             {"m": 80.0, "speed": 30.0, "road_class": "E"}]
    probs = [base.with_conditions(**c) for c in conds]
    optima = [probs[0].reference("AW_seat").fun, probs[1].reference("AW_seat").fun, None]
    with pytest.raises(qcar_gym.NoFeasibleDesign, match="no feasible design"):
        probs[2].reference("AW_seat")
    terms = [penalty.penalty_terms(p, "AW_seat", b) for p, b in zip(probs, optima)]
    assert terms[2].r == 0.0 and terms[2].v_max > 0
    P = penalty.penalty_over_conditions(base, "AW_seat", conds, optima)
    pooled = penalty.pool(terms)
    assert pooled.r == max(t.r for t in terms) and pooled.v_max == max(t.v_max for t in terms)
    assert P == 10.0 * max(pooled.r, (pooled.f_max - pooled.f_min) / pooled.v_max)
    # one condition: the pooled rule is the problem's own default
    assert penalty.penalty_over_conditions(base, "AW_seat", conds[:1], optima[:1]) == probs[0].default_penalty()
    # every condition's grid designs are exact under the pooled weight
    X = penalty.penalty_designs(base.bounds)
    for p, b in zip(probs[:2], optima[:2]):
        assert (p.objective("AW_seat")(X) + P * p.violation(X)).min() >= b * (1 - 1e-12)
    # the spread term is pooled: the nearly feasible condition alone has a far larger one (measured 7 600)
    assert 0 < terms[1].v_max < 1e-4 and terms[1].s > 100 * pooled.s


def test_unconstrained_problem_has_weight_zero():
    assert penalty.exact_penalty(qcar_gym.make_problem("robust", base="paper", distribution=CHEAP), "HA") == 0.0


def test_grid_terms_reject_bad_values():
    with pytest.raises(ValueError, match="v >= 0"):
        penalty.grid_terms(np.ones(3), -np.ones(3), 1.0)
    with pytest.raises(ValueError, match="same shape"):
        penalty.grid_terms(np.ones(3), np.ones(2), 1.0)
    with pytest.raises(ValueError, match="at least one condition"):
        penalty.pool([])


def test_dataset_card_stores_the_rule_and_old_cards_still_read(small_ride_dataset, tmp_path):
    out = shutil.copytree(small_ride_dataset, tmp_path / "d")  # a 3-condition build (conftest.py); changed below
    data = read_dataset(out)
    card = data.card
    assert card["penalty_rule"] == penalty.penalty_rule()
    base = qcar_gym.make_problem("ride")
    conds = [{k: data.columns[k][i].item() for k in ("m", "speed", "road_class")} for i in range(len(data))]
    optima = [float(data.columns["objective"][i]) if data.columns["feasible"][i] else None for i in range(len(data))]
    want = penalty.penalty_over_conditions(base, "AW_seat", conds, optima)
    assert card["penalty"] == pytest.approx(want, rel=1e-12) and dataset_penalty(data) == card["penalty"]
    # a card from before the rule was shared (no penalty, no penalty_rule): the rule is computed from its rows
    old = {k: v for k, v in card.items() if k not in ("penalty", "penalty_rule")}
    (out / "card.json").write_text(json.dumps(old))
    assert dataset_penalty(read_dataset(out)) == pytest.approx(want, rel=1e-12)
