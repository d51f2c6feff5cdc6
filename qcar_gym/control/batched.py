"""Batched Riccati and Lyapunov solvers for many sampled plants at once (the co-design problem's evaluator).

* :func:`dare` -- the stabilising solution ``S`` of the discrete algebraic Riccati equation
  ``S = Q + Phi^T S Phi - Phi^T S G (r + G^T S G)^{-1} G^T S Phi`` for every row, by the structure-preserving
  doubling algorithm (Chu, Fan & Lin 2005): ``A_0 = Phi``, ``G_0 = G G^T / r``, ``H_0 = Q`` and
  ``W = I + G_k H_k``, ``A_{k+1} = A_k W^{-1} A_k``, ``G_{k+1} = G_k + A_k W^{-1} G_k A_k^T``,
  ``H_{k+1} = H_k + A_k^T H_k W^{-1} A_k``; ``H_k -> S`` quadratically for a stabilisable and detectable plant.
* :func:`dlyap` -- the stationary covariance ``P = F P F^T + W`` of a stable closed loop by the doubling (squared
  Smith) iteration ``P <- P + F P F^T``, ``F <- F^2``.

Both are iterations of a few batched solves and products per step: no per-row Python loop. ``scipy.linalg``'s
``solve_discrete_are`` and ``solve_discrete_lyapunov`` are the tests' independent check.
"""

from __future__ import annotations

import numpy as np

#: Relative change of the solution below which the doubling iterations stop.
RTOL = 1e-13
#: Doublings at most (each squares the slowest mode: 60 covers any spectral radius below 1 - 1e-15).
MAX_DOUBLINGS = 60


def dare(Phi: np.ndarray, G: np.ndarray, Q: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
    """Stabilising Riccati solutions ``S`` ``(b, N, N)`` and LQR gains ``K`` ``(b, N)`` (``u = -K x``) of plants
    ``Phi`` ``(b, N, N)``, scalar-input ``G`` ``(b, N)``, state weights ``Q`` ``(b, N, N)`` and input weight
    ``r > 0``. Raises ``ValueError`` when a row does not converge within :data:`MAX_DOUBLINGS`."""
    b, N = Phi.shape[0], Phi.shape[-1]
    eye = np.eye(N)
    A = Phi.copy()
    Gm = np.einsum("bi,bj->bij", G, G) / r
    H = 0.5 * (Q + np.swapaxes(Q, 1, 2))
    for _ in range(MAX_DOUBLINGS):
        WAG = np.linalg.solve(eye + Gm @ H, np.concatenate([A, Gm], axis=2))  # W^{-1} [A, G]: one factorisation
        WA, WG = WAG[:, :, :N], WAG[:, :, N:]
        At = np.swapaxes(A, 1, 2)
        H_next = H + At @ H @ WA
        Gm = Gm + A @ WG @ At
        A = A @ WA
        change = np.abs(H_next - H).max(axis=(1, 2)) / np.abs(H_next).max(axis=(1, 2))
        H = H_next
        if (change <= RTOL).all():
            break
    else:
        raise ValueError(f"the doubling Riccati iteration did not converge in {MAX_DOUBLINGS} doublings "
                         f"(largest relative change {change.max():.3g}): a plant is not stabilisable")
    H = 0.5 * (H + np.swapaxes(H, 1, 2))
    SG = np.einsum("bij,bj->bi", H, G)
    K = np.einsum("bi,bij->bj", SG, Phi) / (r + np.einsum("bi,bi->b", G, SG))[:, None]
    return H, K


def dlyap(F: np.ndarray, W: np.ndarray) -> np.ndarray:
    """Stationary covariances ``P`` ``(b, N, N)`` of ``z_{k+1} = F z_k + e_k``, ``E e e^T = W``, for stable ``F``
    ``(b, N, N)``; ``ValueError`` for a row that does not converge (an unstable closed loop)."""
    P = 0.5 * (W + np.swapaxes(W, 1, 2))
    A = F.copy()
    for _ in range(MAX_DOUBLINGS):
        step = A @ P @ np.swapaxes(A, 1, 2)
        P = P + step
        A = A @ A
        if (np.abs(step).max(axis=(1, 2)) <= RTOL * np.abs(P).max(axis=(1, 2))).all():
            break
    else:
        raise ValueError(f"the doubling Lyapunov iteration did not converge in {MAX_DOUBLINGS} doublings: a "
                         "closed loop is unstable")
    return 0.5 * (P + np.swapaxes(P, 1, 2))



#: Norm of ``A h`` at which the Taylor series of the sampling start (then doubled up to ``dt``).
TAYLOR_NORM = 0.05
#: Terms of those Taylor series (truncation below 1e-16 of the leading term at :data:`TAYLOR_NORM`).
TAYLOR_TERMS = 9


def sample_plants(A: np.ndarray, B_u: np.ndarray, B_w: np.ndarray, dt: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact zero-order-hold sampling of ``x' = A x + B_u u + B_w w`` (``w`` white of unit two-sided density):
    ``Phi = e^{A dt}`` ``(b, N, N)``, ``Gamma = int_0^dt e^{A s} ds B_u`` ``(b, N)`` and the noise covariance
    ``Qd = int_0^dt e^{A s} B_w B_w^T e^{A^T s} ds`` ``(b, N, N)``, batched.

    By balancing (one diagonal similarity for the batch) and scaling and squaring: the Taylor series of the three at ``h = dt / 2^s`` (``||A h||_1 <=``
    :data:`TAYLOR_NORM`, :data:`TAYLOR_TERMS` terms; ``Qd(h) = sum_k L_k h^{k+1} / (k+1)!`` with ``L_0 = W``,
    ``L_{k+1} = A L_k + L_k A^T``), then ``s`` doublings ``Qd <- Qd + Phi Qd Phi^T``, ``Gamma <- Gamma + Phi
    Gamma``, ``Phi <- Phi^2``. Tested against :func:`qcar_gym.control.plant.zoh_matrices` and
    :func:`~qcar_gym.control.plant.van_loan_noise` (matrix exponentials)."""
    from scipy.linalg import matrix_balance

    A = np.asarray(A, dtype=float)
    b, N = A.shape[0], A.shape[-1]
    # one diagonal similarity for the batch (LAPACK's balancing of its first row): a smaller ||A dt||, fewer
    # doublings; undone at the end
    _, (d, _) = matrix_balance(A[0], permute=False, separate=True)
    A = A / d[None, :, None] * d[None, None, :]
    B_u = np.asarray(B_u, dtype=float) / d
    B_w = np.asarray(B_w, dtype=float) / d
    norm = float(np.abs(A).sum(axis=1).max()) * dt
    s = max(0, int(np.ceil(np.log2(norm / TAYLOR_NORM)))) if norm > 0 else 0
    h = dt / 2.0**s
    Phi = np.broadcast_to(np.eye(N), A.shape).copy()
    term = Phi.copy()  # (A h)^k / k!
    g = np.asarray(B_u, dtype=float) * h  # A^k h^(k+1) / (k+1)! B_u
    Gamma = g.copy()
    L = np.broadcast_to(np.outer(B_w, B_w), A.shape).copy()
    Qd = L * h
    coef = h
    for k in range(1, TAYLOR_TERMS + 1):
        term = (A @ term) * (h / k)
        Phi += term
        g = np.einsum("bij,bj->bi", A, g) * (h / (k + 1))
        Gamma += g
        AL = A @ L  # L stays symmetric: A L + L A^T = AL + AL^T
        L = AL + np.swapaxes(AL, 1, 2)
        coef *= h / (k + 1)
        Qd += L * coef
    for _ in range(s):
        Qd = Qd + Phi @ Qd @ np.swapaxes(Phi, 1, 2)
        Gamma = Gamma + np.einsum("bij,bj->bi", Phi, Gamma)
        Phi = Phi @ Phi
    Qd = 0.5 * (Qd + np.swapaxes(Qd, 1, 2))
    return Phi * d[None, :, None] / d[None, None, :], Gamma * d, Qd * d[None, :, None] * d[None, None, :]


__all__ = ["MAX_DOUBLINGS", "RTOL", "TAYLOR_NORM", "TAYLOR_TERMS", "dare", "dlyap", "sample_plants"]
