"""The certified references (LQR, finite horizon, Kalman, LQG, passive), each against a second method."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import qcar_gym
from qcar_gym.control.evaluate import exact_return, monte_carlo_return
from qcar_gym.control.policies import FiniteHorizonPolicy, LQGPolicy, PassivePolicy, lqr_policy
from qcar_gym.control.riccati import (closed_loop_cost, finite_horizon_lqg, finite_horizon_lqr, kalman_filter,
                                      kalman_gains, linear_feedback_cost, lq_model, lqg, lqg_closed_loop, lqg_cost,
                                      lqr)
from qcar_gym.control.setup import ControlSetup
from qcar_gym.envs.control import SeatSuspensionControlVectorEnv

#: Episodes of the Monte Carlo checks (one per sub-env) and their length: 192 x 2 000 = 0.38 M steps each.
MC_EPISODES = 192


@pytest.fixture(scope="module", params=["suspension", "seat"])
def lq(request):
    setup = ControlSetup(actuator=request.param)
    return lq_model(setup.nominal_plant, setup.sensor_noise)


def test_lqr_average_cost_is_the_closed_loop_lyapunov_cost_and_the_riccati_recursion_limit(lq):
    sol = lqr(lq)
    # second method 1: the stationary covariance of the closed loop under the DARE gain
    assert linear_feedback_cost(lq, sol.K) == pytest.approx(sol.average_cost, rel=1e-9)
    # second method 2: value iteration (the finite-horizon Riccati recursion, no DARE): the cost of one more
    # step far from the end is the average cost, and the first gain is the stationary one
    a, b = finite_horizon_lqr(lq, 3000), finite_horizon_lqr(lq, 4000)
    assert (b.expected_cost - a.expected_cost) / 1000 == pytest.approx(sol.average_cost, rel=1e-9)
    np.testing.assert_allclose(b.gains[0], sol.K, rtol=0, atol=1e-8 * np.abs(sol.K).max())


def test_lqr_gain_is_a_minimum_of_the_stationary_cost(lq):
    sol = lqr(lq)
    rng = np.random.default_rng(1)
    for _ in range(5):
        d = rng.standard_normal(sol.K.shape) * np.abs(sol.K) * 1e-4
        assert linear_feedback_cost(lq, sol.K + d) > sol.average_cost
        assert linear_feedback_cost(lq, sol.K - d) > sol.average_cost
    assert linear_feedback_cost(lq, np.zeros_like(sol.K)) > sol.average_cost  # better than passive


def test_finite_horizon_optimum_of_two_steps_is_the_direct_minimum(lq):
    # T = 2: u_1 = 0 (x_2 is not costed) and u_0 = -K x_0; the expected cost J(K) is quadratic in K: identify
    # it from evaluations (exact for a quadratic) and take its minimum -- no Riccati equation involved
    scale = np.sqrt(np.diag(lq.P0))

    def cost(k):
        K = k / scale
        F = lq.Phi - np.outer(lq.Gamma, K)
        P1 = F @ lq.P0 @ F.T + lq.Qd
        return np.sum(lq.Q * lq.P0) + lq.r * K @ lq.P0 @ K + np.sum(lq.Q * P1)

    E = np.eye(16) * 1e3
    J0 = cost(np.zeros(16))
    g = np.array([(cost(e) - cost(-e)) / 2 for e in E])
    H = np.array([[cost(a + b) - cost(a) - cost(b) + J0 for b in E] for a in E])
    best = J0 - 0.5 * g @ np.linalg.solve(H, g)
    assert finite_horizon_lqr(lq, 2).expected_cost == pytest.approx(best, rel=1e-7)
    assert finite_horizon_lqr(lq, 1).expected_cost == pytest.approx(np.sum(lq.Q * lq.P0), rel=1e-12)


def test_finite_horizon_optimum_bounds_every_linear_law_over_the_episode(lq):
    T = 2000
    best = finite_horizon_lqr(lq, T).expected_cost
    stationary = linear_feedback_cost(lq, lqr(lq).K, T)
    passive = linear_feedback_cost(lq, np.zeros(16), T)
    assert best < stationary < passive
    assert passive == pytest.approx(T * np.sum(lq.Q * lq.P0), rel=1e-9)  # the start is stationary already


def test_kalman_filter_error_covariance_is_the_closed_loop_one(lq):
    kf = kalman_filter(lq)
    sol = lqg(lq)
    # the stationary covariance of z = (x, x_hat) of the closed loop, by Lyapunov: E (x - x_hat)(..)^T
    from scipy.linalg import solve_discrete_lyapunov

    F, W, _, _ = lqg_closed_loop(lq, sol.lqr.K, kf.L)
    Z = solve_discrete_lyapunov(F, W)
    N = 16
    E = Z[:N, :N] - Z[:N, N:] - Z[N:, :N] + Z[N:, N:]
    np.testing.assert_allclose(E, kf.Sigma_filtered, rtol=0, atol=1e-7 * np.abs(kf.Sigma_filtered).max())
    # the covariance recursion of the time-varying filter has the DARE's prior as its fixed point
    tv = kalman_gains(dataclasses.replace(lq, P0=kf.Sigma_prior), 3)
    for k in range(3):
        np.testing.assert_allclose(tv.L[k], kf.L, rtol=0, atol=1e-8 * np.abs(kf.L).max())


def test_lqg_separation_cost_is_the_plant_and_filter_lyapunov_cost(lq):
    sol = lqg(lq)
    assert lqg_cost(lq, sol.lqr.K, sol.kalman.L) == pytest.approx(sol.average_cost, rel=1e-9)
    assert sol.lqr.average_cost < sol.average_cost < linear_feedback_cost(lq, np.zeros(16))


def test_finite_horizon_lqg_is_a_direct_covariance_propagation(lq):
    # second method: propagate E[(x, x_hat)(x, x_hat)^T] step by step under the time-varying LQR gains and
    # Kalman gains, summing the expected stage costs (written out here, not through lqg_closed_loop)
    T = 300
    N = 16
    K = finite_horizon_lqr(lq, T).gains
    L = kalman_gains(lq, T).L
    Phi, G, C = lq.Phi, lq.Gamma, lq.C
    # z = (x, x_hat); x_hat_0 = L_0 (C x_0 + v_0)
    Z = np.zeros((2 * N, 2 * N))
    Z[:N, :N] = lq.P0
    Z[N:, :N] = L[0] @ C @ lq.P0
    Z[:N, N:] = Z[N:, :N].T
    Z[N:, N:] = L[0] @ (C @ lq.P0 @ C.T + lq.R) @ L[0].T
    total = 0.0
    for k in range(T):
        total += np.sum(lq.Q * Z[:N, :N]) + lq.r * K[k] @ Z[N:, N:] @ K[k]
        if k == T - 1:
            break
        A1 = np.hstack([Phi, -np.outer(G, K[k])])  # x_{k+1} = A1 z + e
        A2 = np.hstack([np.zeros((N, N)), Phi - np.outer(G, K[k])])  # prior of x_hat_{k+1}
        Ln = L[k + 1]
        # x_hat_{k+1} = prior + Ln (C x_{k+1} + v - C prior)
        H = np.vstack([A1, A2 + Ln @ C @ (A1 - A2)])
        Ne = np.vstack([np.eye(N), Ln @ C])
        Nv = np.vstack([np.zeros((N, 4)), Ln])
        Z = H @ Z @ H.T + Ne @ lq.Qd @ Ne.T + Nv @ lq.R @ Nv.T
    assert finite_horizon_lqg(lq, T) == pytest.approx(total, rel=1e-9)
    # with the sensors the optimum is worse than with the state, better than the stationary-gain LQG
    assert finite_horizon_lqr(lq, T).expected_cost < total < lqg_cost(lq, lqr(lq).K, L, T)


def test_closed_loop_cost_refuses_an_unstable_loop():
    with pytest.raises(ValueError, match="unstable"):
        closed_loop_cost(np.array([[1.01]]), np.eye(1), np.eye(1))


def _mc(policy, **kwargs):
    envs = SeatSuspensionControlVectorEnv(MC_EPISODES, **kwargs)
    return monte_carlo_return(envs, policy, seed=123)


@pytest.mark.parametrize("actuator", ["suspension", "seat"])
def test_lqr_monte_carlo_return_matches_its_exact_value(actuator):
    # u_max large: the clip never acts, the closed loop is linear and its exact return is the Lyapunov one
    setup = ControlSetup(actuator=actuator, u_max=1e6)
    policy = lqr_policy(setup)
    mc = _mc(policy, actuator=actuator, u_max=1e6)
    exact = exact_return(policy)
    assert mc.saturation_fraction == 0.0
    assert abs(mc.mean - exact) < 3 * mc.se, (mc.mean, mc.se, exact)
    assert exact == pytest.approx(-linear_feedback_cost(lq_model(setup.nominal_plant, setup.sensor_noise),
                                                        policy.linear_gain, setup.T), rel=1e-12)


def test_passive_and_finite_horizon_monte_carlo_returns_match_their_exact_values():
    setup = ControlSetup(u_max=1e6)
    for policy in (PassivePolicy(setup), FiniteHorizonPolicy(setup)):
        mc = _mc(policy, u_max=1e6)
        assert abs(mc.mean - exact_return(policy)) < 3 * mc.se, (policy.name, mc.mean, mc.se)
    ride = qcar_gym.make_problem("ride").evaluate(setup.design)
    passive = -setup.T * (ride["AW_seat"][0] ** 2 + 0.1 * (3 * ride["SD_rms"][0] / 0.035) ** 2
                          + 0.1 * (3 * ride["DTL"][0]) ** 2)
    assert exact_return(PassivePolicy(setup)) == pytest.approx(passive, rel=1e-9)


def test_lqg_monte_carlo_return_on_the_sensors_matches_its_exact_value():
    kwargs = dict(observation="sensors", u_max=1e6)
    policy = LQGPolicy(ControlSetup(**kwargs))
    mc = _mc(policy, **kwargs)
    exact = exact_return(policy)
    assert abs(mc.mean - exact) < 3 * mc.se, (mc.mean, mc.se, exact)
    lq = policy.lq
    assert -exact > finite_horizon_lqg(lq, policy.setup.T)  # the optimum with sensors is a bound
