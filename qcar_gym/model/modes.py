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
from qcar_gym.model.workspace import FRESH, Workspace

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


def eigenvalues(A: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Eigenvalues ``(n, k)`` (complex) of real matrices ``A`` ``(n, k, k)``: the numbers of
    ``np.linalg.eigvals`` (the same LAPACK call), always complex (into ``out``, complex ``(n, k)``, if given).

    Raises
    ------
    numpy.linalg.LinAlgError
        When ``A`` is not finite or LAPACK does not converge (as ``np.linalg.eigvals``).
    """
    if _EIGVALS is not None:
        with np.errstate(all="ignore"):
            lam = _EIGVALS(A, signature="d->D", out=out)
        if cmath.isfinite(lam.sum()):  # else: not finite, or not converged (NaN): numpy says which, and raises
            return lam
    lam = np.linalg.eigvals(A).astype(complex, copy=False)
    if out is None:
        return lam
    out[...] = lam
    return out


def cmul(a: np.ndarray, b: np.ndarray, out: np.ndarray | None = None, tmp: np.ndarray | None = None
         ) -> np.ndarray:
    """Complex product ``a b`` (broadcast) computed in real arithmetic, each real product and sum rounded once:
    ``(a.re b.re - a.im b.im) + i (a.re b.im + a.im b.re)``, into ``out`` (complex, the broadcast shape; not
    ``a`` or ``b``) if given, ``tmp`` (real, the broadcast shape) a scratch array if given.

    numpy's complex multiply rounds differently in its vectorised and scalar loops (fused multiply-add) and
    swaps commutative operands when it reuses a temporary, so ``a * b`` for one design can differ in the last bit
    with the size and layout of its batch; in the ill-conditioned modal sums (VDV) such a bit grew to 1e-9.
    """
    ar, ai, br, bi = a.real, a.imag, b.real, b.imag
    if out is None:
        out = np.empty(np.broadcast_shapes(a.shape, b.shape), dtype=complex)
    re, im = out.real, out.imag
    np.multiply(ar, br, out=re)
    if tmp is None:
        re -= ai * bi
        np.multiply(ar, bi, out=im)
        im += ai * br
    else:
        re -= np.multiply(ai, bi, out=tmp)
        np.multiply(ar, bi, out=im)
        im += np.multiply(ai, br, out=tmp)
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


def modes(params: Params, X: np.ndarray, m: np.ndarray | None = None, *, ws: Workspace = FRESH) -> Modes:
    """Modal decomposition of designs ``X`` ``(n, 4)`` (validated); ``m`` ``(n,)``: each row's driver mass [kg]
    (default ``params.m`` for every row). With a :class:`~qcar_gym.model.workspace.Workspace` ``ws`` the arrays
    (those of the result too) live in its buffers, valid until its next use."""
    X = np.asarray(X, dtype=float)
    n = X.shape[0]
    M = mass_vector(params, m)  # (4,) or (n, 4)
    KC = chain_matrices(params, X, out=ws.get("modes.KC", (n, 4, 2, 4)))  # K and C side by side
    A = chain_state_matrix(M, KC, out=ws.get("modes.A", (n, 8, 8)))
    lam = eigenvalues(A, out=ws.get("modes.lam", (n, 8), complex))
    # Q(lam) = lam^2 M + lam C + K: its diagonal and upper off-diagonal entries (symmetric) of rows 0..2, the
    # products and sums in the order ((lam^2 M) + lam C) + K
    # (the real coefficients as complex numbers with zero imaginary parts: numpy would convert them operation by
    # operation, through buffers; the products and sums are the same)
    kc = ws.get("modes.kc", (n, 4, 1, 3), complex)
    kc.reshape(n, 12)[...] = np.take(KC.reshape(n, 32), _Q_ENTRIES, axis=1)
    k_diag, c_diag, k_off, c_off = kc[:, 0], kc[:, 1], kc[:, 2], kc[:, 3]  # (n, 1, 3)
    Mc = M.astype(complex)
    L = lam[:, :, None]
    c8 = ws.get("modes.c8", (n, 8), complex)
    Qd = np.multiply(np.multiply(lam, lam, out=c8)[:, :, None], Mc[:3] if M.ndim == 1 else Mc[:, None, :3],
                     out=ws.get("modes.Qd", (n, 8, 3), complex))
    Qo = np.multiply(L, c_off, out=ws.get("modes.Qo", (n, 8, 3), complex))
    Qd += np.multiply(L, c_diag, out=ws.get("modes.Qt", (n, 8, 3), complex))
    Qd += k_diag
    Qo += k_off
    # forward substitution from the thorax: v_0 = 1, row i of Q v = 0 gives v_{i+1}
    v = ws.get("modes.v", (n, 8, 4), complex)
    v[..., 0] = 1.0
    np.divide(np.negative(Qd[..., 0], out=c8), Qo[..., 0], out=v[..., 1])
    t = np.multiply(Qd[..., 1], v[..., 1], out=c8)
    t += Qo[..., 0]
    np.divide(np.negative(t, out=t), Qo[..., 1], out=v[..., 2])
    t = np.multiply(Qo[..., 1], v[..., 1], out=c8)
    t += np.multiply(Qd[..., 2], v[..., 2], out=ws.get("modes.c8b", (n, 8), complex))
    np.divide(np.negative(t, out=t), Qo[..., 2], out=v[..., 3])
    norm = np.abs(v, out=ws.get("modes.r84", (n, 8, 4)))
    norm *= norm
    norm = norm.sum(axis=-1, keepdims=True, out=ws.get("modes.norm", (n, 8, 1)))
    normc = ws.get("modes.normc", (n, 8, 1), complex)
    normc.real = np.sqrt(norm, out=norm)
    normc.imag = 0.0
    v /= normc
    # y = [-K v / lam, M v] of each mode side by side (the condition number's ||y||), M v first
    y = ws.get("modes.y", (n, 8, 8), complex)
    Mv = np.multiply(Mc[:, None, :] if M.ndim == 2 else Mc, v, out=y[..., 4:])
    KCc = ws.get("modes.KCc", (n, 2, 4, 4), complex)  # K and C each contiguous (einsum sums in its own order
    KCc[...] = KC.transpose(0, 2, 1, 3)  # by strides), as complex numbers
    Cv = np.einsum("nij,nmj->nmi", KCc[:, 1], v, out=ws.get("modes.Cv", (n, 8, 4), complex))
    # v^T (2 lam M + C) v (no conjugate), complex products in real arithmetic (cmul) and the 4 terms added in a
    # fixed order, so that a design's value does not depend on how numpy lays out its batch (see cmul).
    tmp = ws.get("modes.r84", (n, 8, 4))
    p = cmul(np.multiply(L, 2.0, out=ws.get("modes.c81", (n, 8, 1), complex)), Mv,
             out=ws.get("modes.p", (n, 8, 4), complex), tmp=tmp)
    p += Cv
    p = cmul(v, p, out=Cv, tmp=tmp)
    den = np.add(p[..., 0], p[..., 1], out=ws.get("modes.den", (n, 8), complex))
    den += p[..., 2]
    den += p[..., 3]
    # condition number ||x|| ||y|| / |y^T x| with ||x||^2 = 1 + |lam|^2 (||v|| = 1)
    np.einsum("nij,nmj->nmi", KCc[:, 0], v, out=y[..., :4])
    y[..., :4] /= L
    yf = y.view(float)
    y2 = np.einsum("nmk,nmk->nm", yf, yf, out=ws.get("modes.y2", (n, 8)))
    lf = lam.view(float).reshape(n, 8, 2)
    x2 = np.einsum("nmk,nmk->nm", lf, lf, out=ws.get("modes.cond", (n, 8)))
    x2 += 1.0
    x2 *= y2
    df = den.view(float).reshape(n, 8, 2)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        x2 /= np.einsum("nmk,nmk->nm", df, df, out=y2)
    cond = np.sqrt(x2, out=x2)  # inf where |y^T x| = 0, NaN where something is not finite
    return Modes(lam=lam, v=v, den=den, cond=cond)
