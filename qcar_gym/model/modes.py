"""Modal decomposition of the model, batched: eigenvalues, mode shapes and their left-eigenvector scaling.

``M z'' + C z' + K z = f`` with diagonal ``M`` and symmetric tridiagonal ``K, C`` (a chain of links). The
eigenvalues come from the 8x8 first-order form (batched LAPACK, no eigenvectors); each mode shape ``v`` solves
the tridiagonal ``Q(lam) v = 0``, ``Q = lam^2 M + lam C + K``, by forward substitution from the thorax. The
first-order eigenvector is ``x = [v, lam v]`` and, as ``K, C`` are symmetric, the left one is
``y = [-K v / lam, M v]`` with ``y^T x = v^T (2 lam M + C) v`` (``den``). So modal amplitudes need no matrix
inverse: a state ``x0 = [z0, w0]`` has amplitude ``(y^T x0) / den`` on mode ``i``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qcar_gym.model.state_space import first_order_matrix, mass_stiffness_damping
from qcar_gym.model.params import Params


#: Designs with an eigenvalue condition number above this are evaluated on the 8x8 sampled response instead
#: of modal sums (near-repeated modes, where modal sums would lose digits).
COND_LIMIT = 1e6


@dataclass(frozen=True)
class Modes:
    """``lam`` (n, 8) eigenvalues, ``v`` (n, 8, 4) mode shapes (unit 2-norm), ``Mv``, ``Kv`` (n, 8, 4) the
    products ``M v`` and ``K v``, ``den`` (n, 8) ``= y^T x`` and ``cond`` (n, 8) each eigenvalue's condition
    number ``||x|| ||y|| / |y^T x|``."""

    lam: np.ndarray
    v: np.ndarray
    Mv: np.ndarray
    Kv: np.ndarray
    den: np.ndarray
    cond: np.ndarray


def cmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Complex product ``a b`` (broadcast) computed in real arithmetic, each real product and sum rounded once.

    numpy's complex multiply rounds differently in its vectorised and scalar loops (fused multiply-add) and
    swaps commutative operands when it reuses a temporary, so ``a * b`` for one design can differ in the last bit
    with the size and layout of its batch; in the ill-conditioned modal sums (VDV) such a bit grew to 1e-9.
    """
    ar, ai, br, bi = a.real, a.imag, b.real, b.imag
    re = ar * br
    re -= ai * bi
    out = np.empty(re.shape, dtype=complex)
    out.real = re
    out.imag = ar * bi + ai * br
    return out


def real_signal_modes(lam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which modes a real signal ``Re sum_i r_i exp(lam_i t)`` needs: ``order`` (n, m) indexes the modes with
    ``Im(lam) >= 0`` (first in each row, ``m`` the most any row has) and ``weight`` (n, m) is 2 for a conjugate
    pair (twice the real part of its upper mode), 1 for a real mode, 0 for padding. Relies on LAPACK returning
    conjugate pairs with the positive imaginary part first and real eigenvalues with imaginary part exactly 0."""
    w = np.where(lam.imag > 0, 2.0, np.where(lam.imag == 0, 1.0, 0.0))
    order = np.argsort(-w, axis=1, kind="stable")[:, : int((w > 0).sum(axis=1).max())]
    return order, np.take_along_axis(w, order, axis=1)


def modes(params: Params, X: np.ndarray, m: np.ndarray | None = None) -> Modes:
    """Modal decomposition of designs ``X`` ``(n, 4)`` (validated); ``m`` ``(n,)``: each row's driver mass [kg]
    (default ``params.m`` for every row)."""
    Mdiag, K, C = mass_stiffness_damping(params, X, m)  # masses (4,) or (n, 4)
    lam = np.linalg.eigvals(first_order_matrix(Mdiag, K, C))  # (n, 8)
    L = lam[:, :, None, None]
    Mmat = Mdiag[..., None, None, :] * np.eye(4) if Mdiag.ndim == 2 else np.diag(Mdiag)  # (n, 1, 4, 4) or (4, 4)
    Q = L * L * Mmat + L * C[:, None] + K[:, None]  # (n, 8, 4, 4)
    v = np.empty(lam.shape + (4,), dtype=complex)
    v[..., 0] = 1.0
    v[..., 1] = -Q[..., 0, 0] / Q[..., 0, 1]
    v[..., 2] = -(Q[..., 1, 0] + Q[..., 1, 1] * v[..., 1]) / Q[..., 1, 2]
    v[..., 3] = -(Q[..., 2, 1] * v[..., 1] + Q[..., 2, 2] * v[..., 2]) / Q[..., 2, 3]
    v /= np.sqrt(np.sum(np.abs(v) ** 2, axis=-1, keepdims=True))
    Mv = (Mdiag[:, None, :] if Mdiag.ndim == 2 else Mdiag) * v
    Cv = np.einsum("nij,nmj->nmi", C, v)
    Kv = np.einsum("nij,nmj->nmi", K, v)
    # v^T (2 lam M + C) v (no conjugate), complex products in real arithmetic (cmul) and the 4 terms added in a
    # fixed order, so that a design's value does not depend on how numpy lays out its batch (see cmul).
    p = cmul(v, cmul(2.0 * lam[..., None], Mv) + Cv)
    den = ((p[..., 0] + p[..., 1]) + p[..., 2]) + p[..., 3]
    nx = np.sqrt(1.0 + np.abs(lam) ** 2)
    ny = np.sqrt(np.sum(np.abs(Kv / lam[..., None]) ** 2 + np.abs(Mv) ** 2, axis=-1))
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = nx * ny / np.abs(den)
    cond = np.where(np.isfinite(cond), cond, np.inf)
    return Modes(lam=lam, v=v, Mv=Mv, Kv=Kv, den=den, cond=cond)
