"""Modal decomposition of the model, batched: eigenvalues, mode shapes and their left-eigenvector scaling.

``M z'' + C z' + K z = f`` with diagonal ``M`` and symmetric tridiagonal ``K, C`` (a chain of links). The
eigenvalues come from the 8x8 first-order form (batched LAPACK, no eigenvectors); each mode shape ``v`` solves
the tridiagonal ``Q(lam) v = 0``, ``Q = lam^2 M + lam C + K``, by forward substitution from the thorax. The
first-order eigenvector is ``x = [v, lam v]`` and, as ``K, C`` are symmetric, the left one is
``y = [-K v / lam, M v]`` with ``y^T x = v^T (2 lam M + C) v`` (``den``). So modal amplitudes need no matrix
inverse: a state ``x0 = [z0, w0]`` has amplitude ``(y^T x0) / den`` on mode ``i``.

Every quantity is computed elementwise from its own design's row (no product mixes designs, no reduction runs
across the batch), by one sequence of operations whatever the batch size: a design's numbers do not depend on
its batch. Complex products that must round the same in every layout go through :func:`cmul`.
"""

from __future__ import annotations

import cmath
from dataclasses import dataclass

import numpy as np

from qcar_gym.model.params import Params
from qcar_gym.model.state_space import chain_matrices, chain_state_matrix, mass_vector

#: Designs with an eigenvalue condition number above this are evaluated on the 8x8 sampled response instead
#: of modal sums (near-repeated modes, where modal sums would lose digits).
COND_LIMIT = 1e6

try:  # the gufunc behind np.linalg.eigvals (one LAPACK dgeev per matrix), without that wrapper's casts
    from numpy.linalg import _umath_linalg as _numpy_linalg_gufuncs

    _EIGVALS = _numpy_linalg_gufuncs.eigvals
except (ImportError, AttributeError):  # another numpy layout: the public function, same LAPACK call
    _EIGVALS = None


@dataclass(frozen=True)
class Modes:
    """``lam`` (n, 8) eigenvalues (complex, LAPACK's order: a conjugate pair positive imaginary part first),
    ``v`` (n, 8, 4) mode shapes (unit 2-norm; coordinates thorax, pelvis, sprung, unsprung), ``den`` (n, 8)
    ``= y^T x`` and ``cond`` (n, 8) each eigenvalue's condition number ``||x|| ||y|| / |y^T x|`` (``inf`` or
    ``NaN`` where it is not finite: compare it as ``cond < limit``, false for both)."""

    lam: np.ndarray
    v: np.ndarray
    den: np.ndarray
    cond: np.ndarray


def eigenvalues(A: np.ndarray) -> np.ndarray:
    """Eigenvalues ``(n, k)`` (complex) of real matrices ``A`` ``(n, k, k)``: the numbers of
    ``np.linalg.eigvals`` (the same LAPACK call), always complex.

    Raises
    ------
    numpy.linalg.LinAlgError
        When ``A`` is not finite or LAPACK does not converge (as ``np.linalg.eigvals``).
    """
    if _EIGVALS is not None:
        with np.errstate(all="ignore"):
            lam = _EIGVALS(A, signature="d->D")
        if cmath.isfinite(lam.sum()):  # else: not finite, or not converged (NaN): numpy says which, and raises
            return lam
    return np.linalg.eigvals(A).astype(complex, copy=False)


def cmul(a: np.ndarray, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Complex product ``a b`` (broadcast) computed in real arithmetic, each real product and sum rounded once:
    ``(a.re b.re - a.im b.im) + i (a.re b.im + a.im b.re)``, into ``out`` (complex, the broadcast shape) if given.

    numpy's complex multiply rounds differently in its vectorised and scalar loops (fused multiply-add) and
    swaps commutative operands when it reuses a temporary, so ``a * b`` for one design can differ in the last bit
    with the size and layout of its batch; in the ill-conditioned modal sums (VDV) such a bit grew to 1e-9.
    """
    ar, ai, br, bi = a.real, a.imag, b.real, b.imag
    if out is None:
        out = np.empty(np.broadcast_shapes(a.shape, b.shape), dtype=complex)
    re, im = out.real, out.imag
    np.multiply(ar, br, out=re)
    re -= ai * bi
    np.multiply(ar, bi, out=im)
    im += ai * br
    return out


def upper_modes(lam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which modes a real signal ``Re sum_i r_i exp(lam_i t)`` needs: ``order`` (n, m) indexes the modes with
    ``Im(lam) >= 0`` (first in each row, in LAPACK's order; ``m`` the most any row has) and ``weight`` (n, m) is 2
    for a conjugate pair (twice the real part of its upper mode), 1 for a real mode, 0 for padding. Relies on
    LAPACK returning conjugate pairs with the positive imaginary part first and real eigenvalues with imaginary
    part exactly 0."""
    im = lam.imag
    if (im[:, 0::2] > 0).all():  # four conjugate pairs in every row: the even columns
        order = np.broadcast_to(np.arange(0, lam.shape[1], 2), (lam.shape[0], lam.shape[1] // 2))
        return order, np.full(order.shape, 2.0)
    w = np.where(im > 0, 2.0, np.where(im == 0, 1.0, 0.0))
    order = np.argsort(-w, axis=1, kind="stable")[:, : int(np.count_nonzero(w, axis=1).max())]
    return order, w[np.arange(lam.shape[0])[:, None], order]


# Entries of chain_matrices' rows (n, 32): index 8 i + 4 t + j for row i, matrix t (0: K, 1: C), column j.
# Diagonals (i, i) and upper off-diagonals (i, i + 1), i = 0..2, of K and C: (n, 4 kinds, 1, 3).
_Q_ENTRIES = np.array([[9 * i for i in range(3)], [9 * i + 4 for i in range(3)],
                       [9 * i + 1 for i in range(3)], [9 * i + 5 for i in range(3)]]).ravel()


def modes(params: Params, X: np.ndarray, m: np.ndarray | None = None) -> Modes:
    """Modal decomposition of designs ``X`` ``(n, 4)`` (validated); ``m`` ``(n,)``: each row's driver mass [kg]
    (default ``params.m`` for every row)."""
    X = np.asarray(X, dtype=float)
    n = X.shape[0]
    M = mass_vector(params, m)  # (4,) or (n, 4)
    KC = chain_matrices(params, X)  # (n, 4, 2, 4): K and C side by side
    lam = eigenvalues(chain_state_matrix(M, KC))  # (n, 8)
    # Q(lam) = lam^2 M + lam C + K: its diagonal and upper off-diagonal entries (symmetric) of rows 0..2, the
    # products and sums in the order ((lam^2 M) + lam C) + K
    kc = KC.reshape(n, 32)[:, _Q_ENTRIES].reshape(n, 4, 1, 3)
    k_diag, c_diag, k_off, c_off = kc[:, 0], kc[:, 1], kc[:, 2], kc[:, 3]  # (n, 1, 3)
    L = lam[:, :, None]
    Qd = (lam * lam)[:, :, None] * (M[:3] if M.ndim == 1 else M[:, None, :3])
    Qd += L * c_diag
    Qd += k_diag
    Qo = L * c_off
    Qo += k_off
    # forward substitution from the thorax: v_0 = 1, row i of Q v = 0 gives v_{i+1}
    v = np.empty((n, 8, 4), dtype=complex)
    v[..., 0] = 1.0
    np.divide(np.negative(Qd[..., 0]), Qo[..., 0], out=v[..., 1])
    t = Qd[..., 1] * v[..., 1]
    t += Qo[..., 0]
    np.divide(np.negative(t, out=t), Qo[..., 1], out=v[..., 2])
    t = Qo[..., 1] * v[..., 1]
    t += Qd[..., 2] * v[..., 2]
    np.divide(np.negative(t, out=t), Qo[..., 2], out=v[..., 3])
    norm = np.abs(v)
    norm *= norm
    norm = norm.sum(axis=-1, keepdims=True)
    v /= np.sqrt(norm, out=norm)
    # y = [-K v / lam, M v] of each mode side by side (the condition number's ||y||), M v first
    y = np.empty((n, 8, 8), dtype=complex)
    Mv = np.multiply(M[:, None, :] if M.ndim == 2 else M, v, out=y[..., 4:])
    Cv = np.einsum("nij,nmj->nmi", np.ascontiguousarray(KC[:, :, 1]), v)
    # v^T (2 lam M + C) v (no conjugate), complex products in real arithmetic (cmul) and the 4 terms added in a
    # fixed order, so that a design's value does not depend on how numpy lays out its batch (see cmul).
    p = cmul(2.0 * L, Mv)
    p += Cv
    p = cmul(v, p)
    den = p[..., 0] + p[..., 1]
    den += p[..., 2]
    den += p[..., 3]
    # condition number ||x|| ||y|| / |y^T x| with ||x||^2 = 1 + |lam|^2 (||v|| = 1)
    np.einsum("nij,nmj->nmi", np.ascontiguousarray(KC[:, :, 0]), v, out=y[..., :4])
    y[..., :4] /= L
    yf = y.view(float)
    y2 = np.einsum("nmk,nmk->nm", yf, yf)
    lf = lam.view(float).reshape(n, 8, 2)
    x2 = np.einsum("nmk,nmk->nm", lf, lf)
    x2 += 1.0
    x2 *= y2
    df = den.view(float).reshape(n, 8, 2)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        x2 /= np.einsum("nmk,nmk->nm", df, df)
    cond = np.sqrt(x2, out=x2)  # inf where |y^T x| = 0, NaN where something is not finite
    return Modes(lam=lam, v=v, den=den, cond=cond)
