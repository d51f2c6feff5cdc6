"""Exact linear-quadratic references of the control task: LQR, Kalman filter, LQG, finite horizon, Lyapunov costs.

All on one sampled plant ``x_{k+1} = Phi x_k + Gamma u_k + e_k`` (``e_k ~ N(0, Qd)``) with stage cost
``x^T Q x + r u^2`` (:class:`LQModel`, one row of a :class:`~qcar_gym.control.setup.DiscretePlant`). Costs are
positive; the env's rewards are minus the stage costs, so an expected episode return is minus an expected
episode cost.

* :func:`lqr` -- discrete algebraic Riccati equation (``scipy.linalg.solve_discrete_are``): the optimal
  stationary gain ``u = -K x`` and average cost per step ``tr(S Qd)``.
* :func:`finite_horizon_lqr` -- Riccati recursion over the ``T`` steps of an episode (no terminal cost):
  time-varying gains and the optimal expected episode cost ``tr(S_0 P0) + sum_k tr(S_{k+1} Qd)`` from
  ``x_0 ~ N(0, P0)``.
* :func:`closed_loop_cost` -- the expected cost of any linear closed loop ``z_{k+1} = F z_k + noise``, per step
  in the stationary state (discrete Lyapunov equation) or summed over ``T`` steps from ``z_0 ~ N(0, Z0)``
  (covariance recursion); :func:`linear_feedback_cost` applies it to ``u = -K x``.
* :func:`kalman_filter`, :func:`lqg` -- sensors ``y_k = C x_k + D u_{k-1} + v_k`` (``v_k ~ N(0, R)``): the
  stationary Kalman filter (measurement update with ``y_k`` before ``u_k``) and, by the separation principle,
  the LQG average cost ``tr(S Qd) + (r + Gamma^T S Gamma) K Sigma_f K^T``; :func:`lqg_closed_loop` gives the
  plant-and-filter closed loop whose Lyapunov cost is the independent check. :func:`kalman_gains` is the
  episode's time-varying filter from ``x_0 ~ N(0, P0)`` and :func:`finite_horizon_lqg` the optimal expected
  episode cost with the sensors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LQModel:
    """One sampled plant and its cost: ``Phi`` (N, N), ``Gamma`` (N,), ``Qd`` (N, N), ``Q`` (N, N), ``r``
    [1/N^2], the initial covariance ``P0`` (N, N) and sensors ``C`` (p, N), ``D`` (p,), noise covariance ``R``
    (p, p)."""

    Phi: np.ndarray
    Gamma: np.ndarray
    Qd: np.ndarray
    Q: np.ndarray
    r: float
    P0: np.ndarray
    C: np.ndarray
    D: np.ndarray
    R: np.ndarray


def lq_model(plant, sensor_noise, row: int = 0) -> LQModel:
    """Row ``row`` of a :class:`~qcar_gym.control.setup.DiscretePlant` as an :class:`LQModel`, with sensor noise
    standard deviations ``sensor_noise`` (4,)."""
    sd = np.asarray(sensor_noise, dtype=float)
    return LQModel(Phi=plant.Phi[row], Gamma=plant.Gamma[row], Qd=plant.Qd[row], Q=plant.Q[row], r=float(plant.r),
                   P0=plant.P0[row], C=plant.sensors[row], D=plant.sensor_feedthrough[row], R=np.diag(sd * sd))


def slowest_mode(F: np.ndarray) -> float:
    """Spectral radius of ``F`` (N, N): the modulus of its slowest mode per step."""
    return float(np.abs(np.linalg.eigvals(F)).max())


def check_stable(F: np.ndarray, what: str) -> None:
    """``ValueError`` unless every eigenvalue of ``F`` lies inside the unit circle."""
    rho = slowest_mode(F)
    if not rho < 1.0:
        raise ValueError(f"{what} is unstable (spectral radius {rho:.6g} >= 1): it has no stationary cost")


@dataclass(frozen=True)
class LQRSolution:
    """``K`` (N,) of ``u = -K x``, Riccati solution ``S`` (N, N), average cost per step ``tr(S Qd)``."""

    K: np.ndarray
    S: np.ndarray
    average_cost: float


def lqr(lq: LQModel) -> LQRSolution:
    """Optimal stationary state feedback by the discrete algebraic Riccati equation."""
    from scipy.linalg import solve_discrete_are

    B = lq.Gamma[:, None]
    S = solve_discrete_are(lq.Phi, B, lq.Q, np.array([[lq.r]]))
    S = 0.5 * (S + S.T)
    K = (lq.Gamma @ S @ lq.Phi) / (lq.r + lq.Gamma @ S @ lq.Gamma)
    return LQRSolution(K=K, S=S, average_cost=float(np.trace(S @ lq.Qd)))


@dataclass(frozen=True)
class FiniteHorizonLQR:
    """Time-varying gains ``(T, N)`` (``u_k = -K_k x_k``), the curvatures ``h_k = r + Gamma^T S_{k+1} Gamma``
    ``(T,)`` of the cost-to-go in ``u_k`` and the optimal expected episode cost from ``P0``."""

    gains: np.ndarray
    curvatures: np.ndarray
    expected_cost: float


def finite_horizon_lqr(lq: LQModel, T: int, P0: np.ndarray | None = None) -> FiniteHorizonLQR:
    """Riccati recursion ``S_T = 0``, ``K_k = Gamma^T S_{k+1} Phi / h_k``, ``S_k = Q + r K_k^T K_k + F_k^T S_{k+1}
    F_k`` (``F_k = Phi - Gamma K_k``; the Joseph form of ``Q + Phi^T S Phi - h_k K_k^T K_k``) over ``T`` steps;
    expected cost ``tr(S_0 P0) + sum_{k<T} tr(S_{k+1} Qd)`` (``P0`` default ``lq.P0``)."""
    P0 = lq.P0 if P0 is None else P0
    N = lq.Phi.shape[0]
    S = np.zeros((N, N))
    gains = np.empty((T, N))
    curv = np.empty(T)
    noise_cost = 0.0
    for k in range(T - 1, -1, -1):
        noise_cost += float(np.sum(S * lq.Qd))  # tr(S_{k+1} Qd), both symmetric
        SG = S @ lq.Gamma
        h = lq.r + lq.Gamma @ SG
        K = (SG @ lq.Phi) / h
        F = lq.Phi - np.outer(lq.Gamma, K)
        S = lq.Q + lq.r * np.outer(K, K) + F.T @ S @ F
        S = 0.5 * (S + S.T)
        gains[k], curv[k] = K, h
    return FiniteHorizonLQR(gains=gains, curvatures=curv, expected_cost=float(np.sum(S * P0)) + noise_cost)


def closed_loop_cost(F: np.ndarray, W: np.ndarray, Qz: np.ndarray, *, Z0: np.ndarray | None = None,
                     T: int | None = None) -> float:
    """Expected cost ``E z^T Qz z`` of ``z_{k+1} = F_k z_k + n_k`` (``n_k ~ N(0, W_k)`` independent).

    ``T=None``: per step in the stationary state of a constant ``F`` (M, M), ``tr(Qz Z)`` with ``Z = F Z F^T + W``
    (``scipy.linalg.solve_discrete_lyapunov``; ``ValueError`` for an unstable ``F``). Else summed over steps
    ``0..T-1`` from ``z_0 ~ N(0, Z0)``: ``sum_k tr(Qz Z_k)``, ``Z_{k+1} = F_k Z_k F_k^T + W_k``, with ``F``, ``W``
    constant or stacks ``(T - 1, M, M)`` (time-varying).
    """
    if T is None:
        from scipy.linalg import solve_discrete_lyapunov

        check_stable(F, "the closed loop")
        Z = solve_discrete_lyapunov(F, W)
        return float(np.sum(Qz * (0.5 * (Z + Z.T))))
    Fs = np.broadcast_to(F, (max(T - 1, 0),) + F.shape[-2:])
    Ws = np.broadcast_to(W, Fs.shape)
    Z = np.array(Z0, dtype=float)
    total = float(np.sum(Qz * Z))
    for k in range(T - 1):
        Z = Fs[k] @ Z @ Fs[k].T + Ws[k]
        total += float(np.sum(Qz * Z))
    return total


def linear_feedback_cost(lq: LQModel, K: np.ndarray, T: int | None = None) -> float:
    """Expected cost of ``u = -K x`` (unclipped): per step stationary (``T=None``) or over a ``T``-step episode
    from ``x_0 ~ N(0, P0)`` (:func:`closed_loop_cost`). ``K = 0`` is the passive car."""
    K = np.asarray(K, dtype=float)
    F = lq.Phi - np.outer(lq.Gamma, K)
    return closed_loop_cost(F, lq.Qd, lq.Q + lq.r * np.outer(K, K), Z0=lq.P0, T=T)


@dataclass(frozen=True)
class KalmanFilter:
    """Stationary filter gain ``L`` (N, p): ``x_hat = x_prior + L (y - C x_prior)``; prior and filtered error
    covariances ``Sigma_prior``, ``Sigma_filtered`` (N, N)."""

    L: np.ndarray
    Sigma_prior: np.ndarray
    Sigma_filtered: np.ndarray


def kalman_filter(lq: LQModel) -> KalmanFilter:
    """Stationary Kalman filter of ``x_{k+1} = Phi x_k + Gamma u_k + e_k``, ``y_k = C x_k + v_k`` (the known
    ``D u_{k-1}`` subtracted) by the dual Riccati equation."""
    from scipy.linalg import solve_discrete_are

    P = solve_discrete_are(lq.Phi.T, lq.C.T, lq.Qd, lq.R)
    P = 0.5 * (P + P.T)
    L = np.linalg.solve(lq.C @ P @ lq.C.T + lq.R, lq.C @ P).T
    Sf = P - L @ lq.C @ P
    return KalmanFilter(L=L, Sigma_prior=P, Sigma_filtered=0.5 * (Sf + Sf.T))


def kalman_gains(lq: LQModel, T: int) -> KalmanFilter:
    """The episode's time-varying Kalman filter from the prior ``x_0 ~ N(0, P0)``: gains ``L`` (T, N, p) of the
    updates with ``y_0 .. y_{T-1}`` and the priors / filtered covariances (T, N, N) (covariance recursion;
    it tends to :func:`kalman_filter`)."""
    N, p = lq.C.shape[1], lq.C.shape[0]
    L = np.empty((T, N, p))
    prior = np.empty((T, N, N))
    filtered = np.empty((T, N, N))
    P = np.array(lq.P0, dtype=float)
    for k in range(T):
        prior[k] = P
        L[k] = np.linalg.solve(lq.C @ P @ lq.C.T + lq.R, lq.C @ P).T
        Sf = P - L[k] @ lq.C @ P
        filtered[k] = Sf = 0.5 * (Sf + Sf.T)
        P = lq.Phi @ Sf @ lq.Phi.T + lq.Qd
    return KalmanFilter(L=L, Sigma_prior=prior, Sigma_filtered=filtered)


@dataclass(frozen=True)
class LQGSolution:
    """LQR and Kalman filter of the separation principle and the stationary LQG average cost per step."""

    lqr: LQRSolution
    kalman: KalmanFilter
    average_cost: float


def lqg(lq: LQModel) -> LQGSolution:
    """Stationary LQG: ``u_k = -K x_hat_k`` with the Kalman estimate after ``y_k``; average cost per step
    ``tr(S Qd) + (r + Gamma^T S Gamma) K Sigma_f K^T`` (separation principle)."""
    c = lqr(lq)
    kf = kalman_filter(lq)
    h = lq.r + lq.Gamma @ c.S @ lq.Gamma
    return LQGSolution(lqr=c, kalman=kf, average_cost=c.average_cost + float(h * (c.K @ kf.Sigma_filtered @ c.K)))


def finite_horizon_lqg(lq: LQModel, T: int) -> float:
    """Optimal expected episode cost with the sensors (separation principle over ``T`` steps, ``x_0 ~ N(0, P0)``):
    the finite-horizon LQR cost plus ``sum_k (r + Gamma^T S_{k+1} Gamma) K_k Sigma_f,k K_k^T`` with the
    time-varying Kalman filter's covariances (:func:`kalman_gains`)."""
    fh = finite_horizon_lqr(lq, T)
    Sf = kalman_gains(lq, T).Sigma_filtered
    return fh.expected_cost + float(np.einsum("k,ki,kij,kj->", fh.curvatures, fh.gains, Sf, fh.gains))


def lqg_closed_loop(lq: LQModel, K: np.ndarray, L: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The plant-and-filter closed loop of ``z = (x, x_hat)`` (2N) under ``u_k = -K x_hat_k``: ``F``, noise
    covariance ``W``, cost ``Qz`` and the initial covariance ``Z0`` of an episode (``x_0 ~ N(0, P0)``,
    ``x_hat_0 = L_0 y_0``, prior mean 0). ``L`` (N, p) a stationary gain, or (T, N, p) the episode's gains:
    then ``F``, ``W`` are stacks ``(T - 1, 2N, 2N)`` (step ``k`` updates with ``L_{k+1}``)."""
    Phi, G, C, K = lq.Phi, lq.Gamma, lq.C, np.asarray(K, dtype=float)
    N = Phi.shape[0]
    Ls = np.asarray(L, dtype=float)
    seq = Ls.ndim == 3
    L0, Lnext = (Ls[0], Ls[1:]) if seq else (Ls, Ls[None])
    GK = np.outer(G, K)
    LC = Lnext @ C  # (k, N, N)
    n = LC.shape[0]
    F = np.zeros((n, 2 * N, 2 * N))
    F[:, :N, :N], F[:, :N, N:] = Phi, -GK
    F[:, N:, :N] = LC @ Phi
    F[:, N:, N:] = Phi - GK - LC @ Phi
    W = np.zeros_like(F)
    W[:, :N, :N] = lq.Qd
    W[:, :N, N:] = lq.Qd @ np.swapaxes(LC, 1, 2)
    W[:, N:, :N] = LC @ lq.Qd
    W[:, N:, N:] = LC @ lq.Qd @ np.swapaxes(LC, 1, 2) + Lnext @ lq.R @ np.swapaxes(Lnext, 1, 2)
    Qz = np.zeros((2 * N, 2 * N))
    Qz[:N, :N] = lq.Q
    Qz[N:, N:] = lq.r * np.outer(K, K)
    L0C = L0 @ C
    Z0 = np.block([[lq.P0, lq.P0 @ L0C.T], [L0C @ lq.P0, L0C @ lq.P0 @ L0C.T + L0 @ lq.R @ L0.T]])
    return (F, W, Qz, Z0) if seq else (F[0], W[0], Qz, Z0)


def lqg_cost(lq: LQModel, K: np.ndarray, L: np.ndarray, T: int | None = None) -> float:
    """Expected cost of ``u = -K x_hat`` with filter gain(s) ``L`` by :func:`closed_loop_cost` on
    :func:`lqg_closed_loop`: per step stationary (``T=None``, stationary ``L``) or over a ``T``-step episode."""
    F, W, Qz, Z0 = lqg_closed_loop(lq, K, L)
    return closed_loop_cost(F, W, Qz, Z0=Z0, T=T)


__all__ = ["FiniteHorizonLQR", "KalmanFilter", "LQGSolution", "LQModel", "LQRSolution", "check_stable",
           "closed_loop_cost", "finite_horizon_lqg", "finite_horizon_lqr", "kalman_filter", "kalman_gains",
           "linear_feedback_cost", "lq_model", "lqg", "lqg_closed_loop", "lqg_cost", "lqr", "slowest_mode"]
