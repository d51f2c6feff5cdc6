"""Exact sampled response of the model to any road sampled at ``dt`` (first-order hold), batched.

The input between samples is the straight line through them, so the discretisation
``x_{k+1} = Phi x_k + G0 u_k + G1 u_{k+1}`` (from one matrix exponential of the augmented system
``[x, u, u']``) gives the continuous solution at the samples, not an integrator's estimate. For the step the
line is the road itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qcar_gym.model.state_space import IP, IS, IT, IU, N_STATE, state_space
from qcar_gym.model.params import Params


@dataclass(frozen=True)
class Response:
    """Sampled time series of a batch of designs, all shaped ``(n, n_samples)`` except ``t`` ``(n_samples,)``.

    ``z`` holds displacements ``(n, 4, n_samples)`` in the order thorax, pelvis, sprung, unsprung [m];
    ``v`` and ``a`` the velocities [m/s] and accelerations [m/s^2] in that order. A response of ONE design
    (:meth:`single`, what ``Problem.response(x)`` returns for ``x`` of shape ``(4,)``) drops the leading axis:
    series ``(n_samples,)``, ``z`` ``(4, n_samples)``.
    """

    t: np.ndarray
    z_r: np.ndarray
    z: np.ndarray
    v: np.ndarray
    a: np.ndarray
    m_t: float | np.ndarray  # (n, 1) with a driver mass per row

    def single(self, i: int = 0) -> "Response":
        """The response of design ``i`` alone: 1-D series (no batch axis)."""
        return Response(t=self.t, z_r=self.z_r[i], z=self.z[i], v=self.v[i], a=self.a[i], m_t=self.m_t)

    @property
    def z_t(self) -> np.ndarray:
        """Thorax/head displacement [m]."""
        return self.z[..., IT, :]

    @property
    def a_t(self) -> np.ndarray:
        """Head (thorax) acceleration [m/s^2]."""
        return self.a[..., IT, :]

    @property
    def a_s(self) -> np.ndarray:
        """Sprung mass acceleration [m/s^2]."""
        return self.a[..., IS, :]

    @property
    def suspension_deflection(self) -> np.ndarray:
        """``z_s - z_u`` [m]."""
        return self.z[..., IS, :] - self.z[..., IU, :]

    @property
    def tyre_deflection(self) -> np.ndarray:
        """``z_u - z_r`` [m]."""
        return self.z[..., IU, :] - self.z_r

    @property
    def force(self) -> np.ndarray:
        """Force transmitted pelvis -> thorax ``k_t (z_t - z_p) + c_t (z_t' - z_p') = -m_t a_t`` [N]."""
        return -self.m_t * self.a_t


def foh_discretize(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact first-order-hold discretisation of batched ``(A, B)``: returns ``Phi, G0, G1``."""
    n = A.shape[0]
    M = np.zeros((n, N_STATE + 2, N_STATE + 2))
    M[:, :N_STATE, :N_STATE] = A
    M[:, :N_STATE, N_STATE] = B
    M[:, N_STATE, N_STATE + 1] = 1.0
    from scipy.linalg import expm  # here, not at import: `import qcar_gym` stays light

    E = expm(M * dt)
    Phi = E[:, :N_STATE, :N_STATE]
    F1 = E[:, :N_STATE, N_STATE]  # response to u_k held
    F2 = E[:, :N_STATE, N_STATE + 1]  # response to slope u' = (u_{k+1} - u_k) / dt
    return Phi, F1 - F2 / dt, F2 / dt


_FOH_CHUNK = 8192  # (steps x rows) of input terms formed at once by foh_recurrence: 0.5 MB per term


def foh_recurrence(Phi: np.ndarray, G0: np.ndarray, G1: np.ndarray, u: np.ndarray) -> np.ndarray:
    """States ``(K, rows, N)`` of ``x[k+1] = Phi x[k] + G0 u[k] + G1 u[k+1]``, ``x[0] = 0``, for inputs ``u``
    ``(K, rows)`` (or ``(K, 1)``: one record for every row).

    ``Phi`` is one ``(N, N)`` matrix for every row or one per row ``(rows, N, N)``; ``G0, G1`` ``(N,)`` or
    ``(rows, N)``. The input terms of a chunk of steps are formed together (the same products as one step at a
    time) and each step writes into its own slot: three numpy calls per step, the additions in the recurrence's
    order, so the same bits as stepping one sample at a time.
    """
    K = u.shape[0]
    rows = max(u.shape[1], Phi.shape[0] if Phi.ndim == 3 else 1)
    N = Phi.shape[-1]
    xs = np.empty((K, rows, N))
    xs[0] = 0.0
    PhiT = np.ascontiguousarray(np.swapaxes(Phi, -1, -2))
    chunk = max(1, _FOH_CHUNK // rows)
    for k0 in range(0, K - 1, chunk):
        k1 = min(k0 + chunk, K - 1)
        u0 = G0 * u[k0:k1, :, None]  # (steps, rows, N)
        u1 = G1 * u[k0 + 1 : k1 + 1, :, None]
        for j, k in enumerate(range(k0, k1)):
            x = xs[k + 1]
            if PhiT.ndim == 3:
                np.einsum("ni,nij->nj", xs[k], PhiT, out=x)
            else:
                np.matmul(xs[k], PhiT, out=x)
            x += u0[j]
            x += u1[j]
    return xs


def foh_states(Phi: np.ndarray, G0: np.ndarray, G1: np.ndarray, z_r: np.ndarray) -> np.ndarray:
    """States ``(n, K, N)`` of ``n`` discretised systems driven by one input record ``z_r`` ``(K,)``, from rest.

    The first-order-hold recurrence ``x[k+1] = Phi x[k] + G0 z_r[k] + G1 z_r[k+1]``, ``x[0] = 0``, with ``Phi``
    ``(n, N, N)`` and ``G0, G1`` ``(n, N)`` (as :func:`foh_discretize` gives them), all rows in one batched step
    (:func:`foh_recurrence`).
    """
    return np.moveaxis(foh_recurrence(Phi, G0, G1, z_r[:, None]), 0, 1)


def simulate(params: Params, X: np.ndarray, z_r: np.ndarray, m: np.ndarray | None = None) -> Response:
    """Response of designs ``X`` ``(n, 4)`` (already validated) to road samples ``z_r`` ``(n_samples,)``.

    The system starts at rest at zero displacement; ``z_r[0]`` may be non-zero (a step at ``t = 0``).
    ``m`` ``(n,)``: each row's driver mass [kg] (default ``params.m``); ``Response.m_t`` is then ``(n, 1)``.
    """
    X = np.atleast_2d(X)
    z_r = np.asarray(z_r, dtype=float)
    t = params.t
    if z_r.shape != t.shape:
        raise ValueError(f"z_r must have one value per sample, shape {t.shape}, got {z_r.shape}")
    A, B = state_space(params, X, m)
    Phi, G0, G1 = foh_discretize(A, B, params.dt)
    n, K = X.shape[0], t.size
    xs = foh_states(Phi, G0, G1, z_r)  # (n, K, 8)
    acc = np.einsum("nij,nkj->nki", A[:, 4:, :], xs) + B[:, None, 4:] * z_r[None, :, None]
    return Response(
        t=t,
        z_r=np.broadcast_to(z_r, (n, K)).copy(),
        z=np.moveaxis(xs[:, :, :4], 2, 1).copy(),
        v=np.moveaxis(xs[:, :, 4:], 2, 1).copy(),
        a=np.moveaxis(acc, 2, 1).copy(),
        m_t=params.m_t if m is None else (2.0 / 7.0) * np.asarray(m, dtype=float)[:, None],
    )


__all__ = ["Response", "foh_discretize", "foh_recurrence", "foh_states", "simulate", "IT", "IP", "IS", "IU"]
