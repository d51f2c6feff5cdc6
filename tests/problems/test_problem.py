"""The design problem's contract: shapes, ideal point (re-derived), reference optima, h-independence."""

import numpy as np
import pytest

import qcar_gym
from qcar_gym.metrics.definitions import MIXED_TERMS
from tests.support.sampling import face_or_inside


@pytest.fixture(scope="module")
def prob():
    return qcar_gym.make_problem("paper")


def test_contract(prob):
    assert prob.design_names == ("k_c", "c_c", "k_s", "c_s")
    np.testing.assert_allclose(prob.bounds, [[2500, 20000], [131.59, 1649.3], [8000, 24000], [490, 1470]])
    np.testing.assert_allclose(prob.classic["lower"], [2500, 131.59, 16000, 980])
    np.testing.assert_allclose(prob.classic["upper"], [20000, 1649.3, 16000, 980])
    assert set(prob.ideal) == set(MIXED_TERMS)
    m = prob.evaluate(np.array([prob.classic["lower"]] * 3))
    assert {"HA", "CF", "SD", "TD", "SMA", "VDV", "J_mixed"} <= set(m)
    assert all(v.shape == (3,) for v in m.values())
    assert prob.evaluate(prob.classic["lower"])["J_mixed"].shape == (1,)


def test_mixed_objective_is_the_global_criterion(prob):
    X = prob.bounds[:, 0] + np.random.default_rng(0).random((10, 4)) * np.ptp(prob.bounds, axis=1)
    m = prob.evaluate(X)
    expected = sum(((m[k] - prob.ideal[k]) / prob.ideal[k]) ** 2 for k in MIXED_TERMS)
    np.testing.assert_allclose(m["J_mixed"], expected, rtol=1e-14)
    np.testing.assert_allclose(prob.objective("J_mixed")(X), m["J_mixed"], rtol=1e-14)
    np.testing.assert_allclose(prob.objective("CF")(X), m["CF"], rtol=1e-14)


# Re-deriving the cached optima (CF's alone costs ~20 CPU-s) runs with -m slow.
@pytest.fixture(scope="module")
def rederived(prob):
    """The reference solver run now (no cache) on the ideal point's smooth terms, in one call: one shared grid and
    one batched polish (solving together equals solving alone: tests/references/test_reference.py)."""
    return prob.solve_references(["HA", "SD", "TD"])


@pytest.fixture(scope="module")
def rederived_others(prob):
    """SMA and the mixed optimum (with the cached ideal point) re-derived in one call."""
    return prob.solve_references(["SMA", "mixed"])


# ~1.3 CPU-s for the three smooth terms: slow too. By default the cached ideal point is checked against a dense sample
# (below) and the solver on the paper problem by tests/references/test_reference.py::test_minimum_just_off_a_face_not_missed.
@pytest.mark.slow
@pytest.mark.parametrize("key", MIXED_TERMS)
def test_ideal_point_rederived_matches_cache(prob, rederived, key):
    """Re-derive every individual minimum with the reference solver; the shipped cache must agree."""
    fresh = prob.solve_reference(key) if key == "CF" else rederived[key]
    assert fresh.fun == pytest.approx(prob.ideal[key], rel=1e-6), key


@pytest.mark.slow
@pytest.mark.parametrize("key", ["SMA", "mixed"])
def test_other_reference_optima_rederived_match_cache(prob, rederived_others, key):
    """SMA and the mixed optimum (Table 1's other rows) re-derived too (mixed with the ideal point above)."""
    fresh = rederived_others[key]
    cached = prob.reference(key)
    assert fresh.fun == pytest.approx(cached.fun, rel=1e-6), key
    np.testing.assert_allclose(fresh.x, cached.x, rtol=1e-3, err_msg=key)


def test_ideal_point_not_beaten_by_dense_random_sample(prob):
    # each coordinate on a face or inside (1/3 each: box optima sit on faces): 4 000 such designs come within 2 % of
    # every ideal term, where 12 000 uniform ones came within 8.4 % (HA)
    X = face_or_inside(prob.bounds, 4_000, np.random.default_rng(1))
    corners = np.array(np.meshgrid(*prob.bounds, indexing="ij")).reshape(4, -1).T
    m = prob.evaluate(np.vstack([X, corners]))  # one simulation: the metrics and J_mixed (= objective("mixed"))
    for key in MIXED_TERMS:
        assert m[key].min() >= prob.ideal[key] * (1 - 1e-9), key
        # ... and the sample gets close, so the ideal is not an unreachable number either
        assert m[key].min() <= prob.ideal[key] * 1.05, key
    ref = prob.reference("mixed")
    assert m["J_mixed"].min() >= ref.fun * (1 - 1e-9)
    assert prob.objective("mixed")(ref.x)[0] == pytest.approx(ref.fun, rel=1e-9)


def test_reference_results_are_read_only(prob):
    with pytest.raises(ValueError, match="read-only"):
        prob.reference("HA").x[0] = 1.0


def test_reference_optima_lie_in_box(prob):
    for key in qcar_gym.OBJECTIVES:
        ref = prob.reference(key)
        assert np.all(ref.x >= prob.bounds[:, 0]) and np.all(ref.x <= prob.bounds[:, 1])


@pytest.mark.slow
def test_normalised_objective_independent_of_h_slow(prob):
    """Fresh ideal point for h = 0.2 (reference solver run again): J_mixed equals the h = 0.02 one."""
    big = qcar_gym.make_problem("paper", h=0.2)
    X = prob.bounds[:, 0] + np.random.default_rng(2).random((50, 4)) * np.ptp(prob.bounds, axis=1)
    np.testing.assert_allclose(big.evaluate(X)["J_mixed"], prob.evaluate(X)["J_mixed"], rtol=1e-6)


@pytest.mark.slow  # ~1 CPU-s; tests/model/test_model.py::test_scaling_with_step_height checks the metrics' scaling
def test_ideal_point_of_another_step_height_scales_as_its_metrics(prob):
    """The ideal point of h = 0.2 found by the reference solver scales as the metrics do (HA, SD ~ h^2)."""
    big = qcar_gym.make_problem("paper", h=0.2)
    solved = big.solve_references(["SD", "HA"])  # one grid and one batched polish for both
    for key, power in (("SD", 2), ("HA", 2)):
        fresh = solved[key]
        assert fresh.fun == pytest.approx(prob.ideal[key] * 10.0**power, rel=1e-6)


def test_overrides_flow_through(prob):
    heavy = qcar_gym.make_problem("paper", m=90.0, bounds=[[2500, 10000], [131.59, 1649.3], [8000, 24000],
                                                           [490, 1470]])
    assert heavy.params.m_t == pytest.approx(2 * 90 / 7)
    x = prob.classic["lower"]
    assert heavy.metrics(x)["HA"][0] != pytest.approx(prob.metrics(x)["HA"][0], rel=1e-3)
    with pytest.raises(ValueError, match="outside"):
        heavy.metrics(prob.classic["upper"])
    # a new parameter set must not use the paper's cached ideal point; the same problem spelled otherwise does
    assert heavy.fingerprint() != prob.fingerprint()
    assert qcar_gym.make_problem(road=qcar_gym.StepRoad(h=0.02)).fingerprint() == prob.fingerprint()
    assert qcar_gym.make_problem(road=qcar_gym.StepRoad(h=0.05)).fingerprint() == \
        qcar_gym.make_problem(h=0.05).fingerprint() != prob.fingerprint()
