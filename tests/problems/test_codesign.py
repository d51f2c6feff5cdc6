"""The co-design problem against second methods: scipy's DARE and Lyapunov solvers and matrix exponentials, the
ride problem's exact passive moments, LQR optimality (never worse than no control), the batched solvers alone."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are, solve_discrete_lyapunov

import qcar_gym
from qcar_gym.control.batched import dare, dlyap, sample_plants
from qcar_gym.control.plant import continuous_model, van_loan_noise, zoh_matrices
from qcar_gym.control.riccati import lq_model, lqr
from qcar_gym.control.setup import ControlSetup


@pytest.fixture(scope="module")
def prob():
    return qcar_gym.make_problem("codesign")


def _designs(prob, n, seed=0):
    b = prob.bounds
    return b[:, 0] + np.random.default_rng(seed).random((n, 4)) * (b[:, 1] - b[:, 0])


@pytest.mark.parametrize("actuator", ["suspension", "seat"])
def test_sampling_matches_the_matrix_exponentials(prob, actuator):
    X = _designs(prob, 40, 1)
    model = continuous_model(prob.params, X, np.full(40, 65.0), actuator)
    Phi, Gamma, Qd = sample_plants(model.A, model.B_u, model.B_w, 0.005)
    P2, G2 = zoh_matrices(model.A, model.B_u, 0.005)
    Q2 = van_loan_noise(model.A, model.B_w, 0.005)
    assert np.abs(Phi - P2).max() <= 1e-12 * np.abs(P2).max()
    assert np.abs(Gamma - G2).max() <= 1e-12 * np.abs(G2).max()
    assert (np.abs(Qd - Q2).max(axis=(1, 2)) <= 1e-10 * np.abs(Q2).max(axis=(1, 2))).all()


def test_batched_riccati_and_lyapunov_match_scipy(prob):
    X = _designs(prob, 6, 2)
    model = continuous_model(prob.params, X, np.full(6, 80.0), "suspension")
    Phi, Gamma, Qd = sample_plants(model.A, model.B_u, model.B_w, 0.005)
    Q = np.einsum("bji,bjk->bik", model.outputs, model.outputs) + 1e-3 * np.eye(16)
    S, K = dare(Phi, Gamma, Q, 1e-6)
    F = Phi - Gamma[:, :, None] * K[:, None, :]
    P = dlyap(F, Qd)
    for i in range(6):
        ref = solve_discrete_are(Phi[i], Gamma[i][:, None], Q[i], np.array([[1e-6]]))
        assert np.abs(S[i] - ref).max() <= 1e-9 * np.abs(ref).max()
        lyap = solve_discrete_lyapunov(F[i], Qd[i])
        assert np.abs(P[i] - lyap).max() <= 1e-8 * np.abs(lyap).max()


def test_the_lqr_cost_is_the_control_references(prob):
    """At the env's own design and condition: the control layer's DARE (scipy) gives the same average cost."""
    setup = ControlSetup()
    x = np.array(setup.design)
    ref = lqr(lq_model(setup.nominal_plant, setup.sensor_noise))
    assert prob.evaluate(x)["lqr_cost"][0] == pytest.approx(ref.average_cost, rel=1e-9)


def test_the_passive_cost_is_the_ride_problems_moments(prob):
    """u = 0: the average stage cost from the ride problem's exact stationary AW_seat, SD_rms and DTL."""
    X = _designs(prob, 5, 3)
    ride = qcar_gym.make_problem("ride").evaluate(X)
    w = prob.weights
    want = ride["AW_seat"] ** 2 + w.rho_sd * (ride["SD_rms"] / (0.035 / 3)) ** 2 + w.rho_td * (3 * ride["DTL"]) ** 2
    np.testing.assert_allclose(prob.evaluate(X)["passive_cost"], want, rtol=1e-8)


def test_control_never_costs_more_than_none(prob):
    """u = 0 is one causal policy: the optimal one's cost is at most the passive cost, design by design."""
    m = prob.evaluate(_designs(prob, 200, 4))
    assert (m["lqr_cost"] <= m["passive_cost"] * (1 + 1e-12)).all()
    assert (m["lqr_cost"] < m["passive_cost"]).mean() > 0.99


def test_per_row_conditions_equal_the_problem_at_each_condition(prob):
    X = _designs(prob, 3, 5)
    cond = {"m": np.array([55.0, 80.0, 100.0]), "speed": np.array([12.0, 20.0, 30.0]),
            "road_class": np.array(["A", "B", "C"])}
    rows = prob.evaluate(X, conditions=cond)
    for i in range(3):
        one = prob.with_conditions(m=float(cond["m"][i]), speed=float(cond["speed"][i]),
                                   road_class=str(cond["road_class"][i])).evaluate(X[i])
        for k in prob.metric_names:
            assert rows[k][i] == pytest.approx(float(one[k][0]), rel=1e-10)


def test_keywords_are_checked():
    with pytest.raises(ValueError, match="semi-active"):
        qcar_gym.make_problem("codesign", actuator="semi-active")
    with pytest.raises(ValueError, match="rho_u"):
        qcar_gym.make_problem("codesign", rho_u=0.0)
    with pytest.raises(ValueError, match="colour"):
        qcar_gym.make_problem("codesign", colour=1)


def test_the_reference_optimum_beats_a_dense_sample(prob):
    """The constrained reference (grid + polish) is feasible and no feasible design of 3 000 face-or-inside samples
    (the optima sit on faces of the box) beats it; the co-design optimum beats the LQR on the passive optimum."""
    from tests.support.sampling import face_or_inside

    ref = prob.reference()
    assert prob.violation(ref.x)[0] == 0.0
    X = face_or_inside(prob.bounds, 3000, np.random.default_rng(11))
    m = prob.evaluate(X)
    ok = prob.violation(X) == 0
    assert ok.any() and m["lqr_cost"][ok].min() >= ref.fun * (1 - 1e-9)
    passive_opt = qcar_gym.make_problem("ride").reference("AW_seat").x
    assert ref.fun <= prob.evaluate(passive_opt)["lqr_cost"][0]
