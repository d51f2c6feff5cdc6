"""The control task's plant: continuous model, exact sampling, noise, and the passive stationary moments."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm, solve_discrete_lyapunov
from scipy.signal import cont2discrete

import qcar_gym
from qcar_gym.control.plant import V_REL_ROW, continuous_model
from qcar_gym.control.setup import ControlSetup
from qcar_gym.metrics.iso2631 import wk_state_space
from qcar_gym.metrics.stationary import G
from qcar_gym.model.state_space import IP, IS, IT, IU

RIDE = qcar_gym.make_problem("ride")
X_REF = RIDE.reference("AW_seat").x
X_OTHER = np.array([9_000.0, 800.0, 15_000.0, 700.0])  # a design away from the optimum


def _moments_from_discrete(plant, row=0):
    """AW_seat, SD_rms, DTL of the sampled passive chain by scipy's discrete Lyapunov solver (not the
    continuous solver that built P0)."""
    P = solve_discrete_lyapunov(plant.Phi[row], plant.Qd[row])
    o = plant.outputs[row]
    return [float(np.sqrt(o[j] @ P @ o[j])) for j in range(3)]


@pytest.mark.parametrize("condition", [{}, {"m": 80.0, "road_class": "B", "speed": 15.0}])
@pytest.mark.parametrize("design", [X_REF, X_OTHER], ids=["reference", "other"])
def test_passive_stationary_moments_are_the_ride_problems(condition, design):
    # the sampling is exact, so the sampled passive process has the continuous stationary moments that the ride
    # problem computes by its modal closed form
    setup = ControlSetup(design=design, **condition)
    plant = setup.nominal_plant
    prob = qcar_gym.make_problem("ride", **condition)
    ride = prob.evaluate(design)
    aw, sd, dtl = _moments_from_discrete(plant)
    np.testing.assert_allclose([aw, sd, dtl], [ride["AW_seat"][0], ride["SD_rms"][0], ride["DTL"][0]], rtol=1e-9)
    # the initial law P0 (continuous Lyapunov) is the discrete stationary one too
    P = solve_discrete_lyapunov(plant.Phi[0], plant.Qd[0])
    np.testing.assert_allclose(plant.P0[0], P, rtol=0, atol=1e-9 * np.abs(P).max())
    # the expected passive stage cost is the ride problem's weighted sum
    expected = (ride["AW_seat"][0] ** 2 + setup.rho_sd * (3 * ride["SD_rms"][0] / setup.s_max) ** 2
                + setup.rho_td * (3 * ride["DTL"][0]) ** 2)
    assert np.sum(plant.Q[0] * plant.P0[0]) == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("actuator", ["suspension", "seat"])
def test_zero_order_hold_is_scipy_cont2discrete_and_the_integrated_ode(actuator):
    setup = ControlSetup(actuator=actuator, design=X_OTHER)
    plant = setup.nominal_plant
    model = continuous_model(setup.params, X_OTHER[None], np.array([setup.m]), actuator)
    Phi, Gam, *_ = cont2discrete((model.A[0], model.B_u[0][:, None], np.eye(16), np.zeros((16, 1))), setup.dt,
                                 method="zoh")
    np.testing.assert_allclose(plant.Phi[0], Phi, rtol=0, atol=1e-12)
    np.testing.assert_allclose(plant.Gamma[0], Gam[:, 0], rtol=0, atol=1e-12 * np.abs(Gam).max())
    # an independent integration of x' = A x + B_u u over one period from a random state, force held
    rng = np.random.default_rng(0)
    x0 = rng.standard_normal(16) * setup.state_scale
    u = 300.0
    sol = solve_ivp(lambda t, x: model.A[0] @ x + model.B_u[0] * u, (0.0, setup.dt), x0, method="DOP853",
                    rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(plant.Phi[0] @ x0 + plant.Gamma[0] * u, sol.y[:, -1], rtol=0,
                               atol=1e-9 * np.abs(sol.y[:, -1]).max())


def test_van_loan_noise_covariance_is_the_quadrature_of_its_integral():
    setup = ControlSetup(design=X_OTHER)
    plant = setup.nominal_plant
    model = continuous_model(setup.params, X_OTHER[None], np.array([setup.m]), "suspension")
    A, b = model.A[0], model.B_w
    s = np.linspace(0.0, setup.dt, 401)  # Simpson's rule on int_0^dt e^{A s} b b^T e^{A^T s} ds
    vals = np.array([np.outer(expm(A * t) @ b, expm(A * t) @ b) for t in s])
    w = np.ones_like(s)
    w[1:-1:2], w[2:-1:2] = 4.0, 2.0
    Q = plant.q[0] * np.tensordot(w, vals, axes=1) * (s[1] - s[0]) / 3.0
    np.testing.assert_allclose(plant.Qd[0], Q, rtol=0, atol=1e-8 * np.abs(Q).max())
    # the noise factor reproduces Qd
    L = plant.noise[0]
    np.testing.assert_allclose(L @ L.T, plant.Qd[0], rtol=0, atol=1e-14 * np.abs(plant.Qd[0]).max())


@pytest.mark.parametrize("actuator", ["suspension", "seat"])
def test_a_constant_force_deflects_its_own_spring_only(actuator):
    # statics, Newton: an internal force u pushes apart the two masses it acts on by u / (their link's stiffness)
    # and leaves every other link (and the tyre) unloaded
    k_c, _, k_s, _ = X_OTHER
    model = continuous_model(qcar_gym.make_params(), X_OTHER[None], np.array([65.0]), actuator)
    u = 400.0
    x = np.linalg.solve(model.A[0], -model.B_u[0] * u)
    y = x[:4]
    if actuator == "suspension":
        expected = {"seat": 0.0, "cushion": 0.0, "suspension": u / k_s}
    else:
        expected = {"seat": 0.0, "cushion": u / k_c, "suspension": 0.0}
    assert y[IT] - y[IP] == pytest.approx(expected["seat"], abs=1e-12)
    assert y[IP] - y[IS] == pytest.approx(expected["cushion"], rel=1e-10, abs=1e-12)
    assert y[IS] - y[IU] == pytest.approx(expected["suspension"], rel=1e-10, abs=1e-12)
    assert y[IU] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(x[4:], 0.0, atol=1e-12)  # at rest, Wk filter (high-pass) included


def test_seat_force_reaches_the_wk_filter_directly_and_outputs_have_their_definitions():
    params = qcar_gym.make_params()
    m = 65.0
    model = continuous_model(params, X_OTHER[None], np.array([m]), "seat")
    wk = wk_state_space()
    # pelvis acceleration per newton: 1 / m_p; the filter is driven by it
    np.testing.assert_allclose(model.B_u[0, 8:], wk.b / (5 * m / 7), rtol=1e-15)
    np.testing.assert_allclose(model.sensor_feedthrough[0], [-1 / params.m_s, 1 / (5 * m / 7), 0, 0], rtol=1e-15)
    susp = continuous_model(params, X_OTHER[None], np.array([m]), "suspension")
    np.testing.assert_array_equal(susp.B_u[0, 8:], 0.0)  # the suspension force does not touch the pelvis
    x = np.arange(1.0, 17.0)
    a_w, sd, dtl = model.outputs[0] @ x
    assert a_w == pytest.approx(wk.c @ x[8:], rel=1e-15)
    assert sd == x[IS] - x[IU]
    assert dtl == pytest.approx(-params.k_y * x[IU] / ((m + params.m_s + params.m_u) * G), rel=1e-15)
    assert V_REL_ROW @ x == x[4 + IS] - x[4 + IU]


def test_plants_of_other_conditions_have_their_own_moments():
    setup = ControlSetup()
    c = {"m": np.array([55.0, 100.0]), "speed": np.array([12.0, 30.0]), "road_class": np.array(["A", "D"])}
    plant = setup.plant(c)
    ride = RIDE.evaluate(np.tile(setup.design, (2, 1)), conditions=c)
    for i in range(2):
        aw, sd, dtl = _moments_from_discrete(plant, i)
        np.testing.assert_allclose([aw, sd, dtl], [ride["AW_seat"][i], ride["SD_rms"][i], ride["DTL"][i]],
                                   rtol=1e-9)
