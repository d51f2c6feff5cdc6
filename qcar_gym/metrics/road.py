"""Metrics of the response to any sampled road, in modal coordinates: the fast path for non-step roads.

Each mode obeys ``xi' = lam xi + b u`` with ``b = k_y v_u / den`` (see :mod:`qcar_gym.model.modes`). With the road
linear between samples (first-order hold) the exact recursion is
``xi_k = mu xi_{k-1} + beta0 u_{k-1} + beta1 u_k``, ``xi_0 = 0``, ``mu = exp(lam dt)``,
``beta0 = b dt (phi1 - phi2)``, ``beta1 = b dt phi2``, ``phi1(z) = (e^z - 1) / z``,
``phi2(z) = (e^z - 1 - z) / z^2``, ``z = lam dt``: the same samples as :func:`qcar_gym.model.simulate.simulate`.

It is evaluated in blocks of ``B`` samples, so that nearly all the work is a few matrix products:

* inside block ``b`` (samples ``k = bB + i``, ``0 <= i < B``) ``xi_k = mu^i p_b + sum_{j<=i} a_j u_{k-j}``
  with the modal Markov parameters ``a_0 = beta1``, ``a_j = beta1 mu^j + beta0 mu^(j-1)`` and the block's
  pre-state ``p_b = mu xi_{bB-1} + beta0 u_{bB-1}`` (``p_0 = -beta1 u_0``: the system starts at rest);
* the pre-states follow ``p_{b+1} = mu^B p_b + sum_i a_{B-i} u_{bB+i}`` (one product with the road's blocks,
  then a short scalar recursion over blocks with ``|mu^B| <= 1``);
* every output ``y = Re sum_m c_m xi_m + D u`` is then, block by block, ``y_b = Wu u_b + Wp P_b`` with ``Wu``
  the lower-triangular Toeplitz matrix of the output's real Markov parameters and ``Wp`` the real form of
  ``c_m mu_m^i`` acting on ``P_b = (Re p_b, Im p_b)``;
* the head acceleration is formed sample by sample (its peak and fourth power need the samples): the Toeplitz
  parts of every design of a chunk in one product of their Markov parameters with the road's lagged samples
  (``u[bB + i - j]``, ``j <= i``), then each design's pre-state part; the other three outputs enter the metrics
  only through ``sum_k y_k^2``, which is summed over blocks without forming them:
  ``sum_b |Wu u_b + Wp P_b|^2 = tr(Wu Cuu Wu^T) + 2 tr(Wu Cup Wp^T) + tr(Wp Cpp Wp^T)`` with the road's
  own ``Cuu = sum_b u_b u_b^T`` (``tr(Wu Cuu Wu^T) = g^T H g``, ``H`` the road's) and two small per-design sums
  ``Cup``, ``Cpp``; the padding past the road's end is taken off exactly.

Outputs: head and sprung accelerations ``a_t, a_s`` (no feed-through), suspension and tyre deflections;
the metrics are the trapezoid formulas of :mod:`qcar_gym.metrics.definitions` on those samples. Every design is computed
from its own row only (no quantity mixes designs: the products shared by a chunk multiply the road by each
design's own columns), so a design's metrics do not depend on its batch neighbours (beyond the last bits: BLAS
picks its kernels by the shapes, and a chunk pads every design to its largest number of upper modes). Designs with an
ill-conditioned eigenvalue use ``simulate``. Large batches go in chunks of :data:`CHUNK` designs whose block
states live in buffers reused from chunk to chunk (:class:`~qcar_gym.model.workspace.Workspace`).
"""

from __future__ import annotations

import functools
from math import factorial

import numpy as np

from qcar_gym.metrics.definitions import METRICS, response_metrics
from qcar_gym.model import modes as _modes_module
from qcar_gym.model.modes import modes, upper_modes
from qcar_gym.model.params import Params
from qcar_gym.model.simulate import simulate
from qcar_gym.model.state_space import IS, IT, IU
from qcar_gym.model.workspace import Workspace, thread_workspace

_BLOCK = 16  # samples per block: the Toeplitz product costs ~B flops a sample, the block recursion ~1/B
#: Designs per chunk: modal decomposition and block recursion (the recursion's 313 steps are shared by a chunk).
CHUNK = 256
_OUT_CHUNK = 32  # designs whose head acceleration series is formed at once (~1.3 MB)
_SERIES = 1.0 / np.array([factorial(k + 2) for k in range(10)])  # phi2 = sum_k z^k / (k + 2)!, |z| < 0.1


def _phi12(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``phi1 = (e^z - 1)/z`` and ``phi2 = (e^z - 1 - z)/z^2`` (``phi1 = 1 + z phi2``), by their Taylor series
    where ``|z| < 0.1`` (10 terms: below 1e-16 there)."""
    powers = np.empty(z.shape + (_SERIES.size,), dtype=complex)
    powers[..., 0] = 1.0
    powers[..., 1:] = z[..., None]
    np.cumprod(powers, axis=-1, out=powers)
    phi2 = powers @ _SERIES
    large = np.abs(z) >= 0.1
    if large.any():
        zl = z[large]
        phi2[large] = (np.expm1(zl) - zl) / (zl * zl)
    phi1 = z * phi2
    phi1 += 1.0
    return phi1, phi2


@functools.lru_cache(maxsize=4)
def _toeplitz_gather(B: int) -> tuple[np.ndarray, np.ndarray]:
    """``idx[i, l] = max(i - l, 0)`` and the lower-triangular mask of ones ``(B, B)``: ``g[idx] * mask`` is the
    lower-triangular Toeplitz matrix of the first column ``g``."""
    i = np.arange(B)
    return np.maximum(i[:, None] - i[None, :], 0), np.tril(np.ones((B, B)))


class _RoadLift:
    """The road's samples arranged for the block products (shared by every design of a call)."""

    def __init__(self, z_r: np.ndarray, block: int):
        K = z_r.size
        nb = -(-K // block)
        u = np.zeros(nb * block)
        u[:K] = z_r
        self.K, self.nb, self.B = K, nb, block
        self.u = u
        self.U = u.reshape(nb, block)  # (nb, B): row b is block b
        gram = self.U.T @ self.U  # Cuu = sum_b u_b u_b^T (B, B)
        # within-block Toeplitz part of every output, for all designs at once: y[bB + i] = sum_j g_j u[bB + i - j]
        # (j <= i) = g . lagged[:, bB + i] with lagged[j, bB + i] = u[bB + i - j] (0 for j > i)
        i = np.arange(block)
        lag = i[None, :] - i[:, None]  # (j, i): i - j
        self.lagged = np.where(lag >= 0, self.U[:, np.maximum(lag, 0)], 0.0).transpose(1, 0, 2).reshape(
            block, nb * block).copy()  # (B, nb B)
        # tr(Wu Cuu Wu^T) = g^T H g for Wu the lower-triangular Toeplitz matrix of g:
        # H[j, l] = sum_{i >= max(j, l)} Cuu[i - j, i - l]
        H = np.zeros((block, block))
        for ii in range(block):
            H[: ii + 1, : ii + 1] += gram[ii - i[: ii + 1, None], ii - i[None, : ii + 1]]
        self.H = H
        for a in (self.u, self.U, self.lagged, self.H):
            a.setflags(write=False)


def _chunk_metrics(params: Params, X: np.ndarray, lift: _RoadLift, m: np.ndarray | None, ws: Workspace
                   ) -> tuple[dict, np.ndarray]:
    """Metrics of one chunk of designs and each design's largest eigenvalue condition number (``m`` ``(n,)``:
    each row's driver mass [kg], default ``params.m``)."""
    md = modes(params, X, m, ws=ws)
    # The response is real: only the modes with Im(lam) >= 0 are run, a conjugate pair weighted 2.
    order, weight = upper_modes(md.lam)
    n, M = order.shape
    rows = np.arange(n)[:, None]
    lam = md.lam[rows, order]  # (n, M)
    v = md.v[rows, order]  # (n, M, 4)
    dt, B, nb, K = params.dt, lift.B, lift.nb, lift.K
    b = params.k_y * v[..., IU] / md.den[rows, order] * weight
    z = lam * dt
    phi1, phi2 = _phi12(z)
    beta1 = b * dt * phi2
    beta0 = b * dt * phi1 - beta1  # b dt (phi1 - phi2)
    mu = np.exp(z)
    # mu^j for j = 0..B by doubling (|mu| <= 1, so no growth)
    powers = ws.get("road.powers", (n, M, B + 1), complex)
    powers[..., 0] = 1.0
    step, filled = mu, 1
    while filled <= B:
        s = min(filled, B + 1 - filled)
        np.multiply(powers[..., :s], step[..., None], out=powers[..., filled : filled + s])
        filled += s
        step = step * step
    a = ws.get("road.a", (n, M, B + 1), complex)  # modal Markov parameters a_0..a_B
    a[..., 0] = beta1
    np.multiply(beta1[..., None], powers[..., 1:], out=a[..., 1:])
    a[..., 1:] += np.multiply(beta0[..., None], powers[..., :-1], out=ws.get("road.t", (n, M, B), complex))
    # pre-states p_b, b = 0..nb-1, in Q: p_0 = -beta1 u_0 (rest), then the block input sums
    # E_b = sum_i a_{B-i} u_{bB+i} (one real product, road blocks x designs.modes.re/im) turned into
    # p_{b+1} = mu^B p_b + E_b in place (sequential over blocks only)
    A_ri = ws.get("A_ri", (B, n, M), complex)
    A_ri[...] = a[..., B:0:-1].transpose(2, 0, 1)
    Q = ws.get("Q", (nb, n, M), complex)
    np.multiply(beta1, -lift.u[0], out=Q[0])
    np.matmul(lift.U[: nb - 1], A_ri.view(float).reshape(B, 2 * n * M),
              out=Q[1:].view(float).reshape(nb - 1, 2 * n * M))
    muB = powers[..., B]
    carry = ws.get("carry", (n, M), complex)
    for blk in range(1, nb):
        np.multiply(muB, Q[blk - 1], out=carry)
        Q[blk] += carry
    P = Q.view(float)  # (nb, n, 2M): [Re p, Im p] interleaved
    # outputs a_t, a_s, z_s - z_u, z_u (tyre deflection subtracts u below) as Re sum_m coef_om xi_m
    lam2 = lam * lam
    coef = ws.get("road.coef", (n, 4, M), complex)
    np.multiply(lam2, v[..., IT], out=coef[:, 0])
    np.multiply(lam2, v[..., IS], out=coef[:, 1])
    np.subtract(v[..., IS], v[..., IU], out=coef[:, 2])
    coef[:, 3] = v[..., IU]
    g = np.einsum("nom,nmj->noj", coef, a[..., :B], out=ws.get("road.gc", (n, 4, B), complex)).real  # (n, 4, B)
    g[:, 3, 0] -= 1.0  # tyre deflection z_u - z_r: feed-through -u_k
    # Block b of output o: y[o, i] = sum_{l<=i} g[o, i-l] u[bB+l] + Re sum_m coef_om mu_m^i p_{m,b}, i.e.
    # Wu (B x B) @ u_b + Wp (B x 2M) @ [Re p_b, Im p_b]: Wu the lower-triangular Toeplitz matrix of g,
    # Wp[i] = (Re, -Im)(coef_om mu_m^i), interleaved like p viewed as real numbers.
    Wp = ws.get("road.Wp", (n, 4, B, M), complex)
    np.multiply(coef[:, :, None, :], powers.transpose(0, 2, 1)[:, None, :B, :], out=Wp)
    Wp = np.conj(Wp, out=Wp).view(float)  # (n, 4, B, 2M)
    U = lift.U  # (nb, B)
    # Sums of squares of a_s, z_s - z_u, z_u - z_r need no samples: over all blocks, sum_b |Wu u_b + Wp P_b|^2
    # = tr(Wu Cuu Wu^T) + 2 tr(Wu Cup Wp^T) + tr(Wp Cpp Wp^T) with Cuu = sum_b u_b u_b^T (the road's own:
    # tr(Wu Cuu Wu^T) = g^T H g), Cup = sum_b u_b P_b^T and Cpp = sum_b P_b P_b^T (two small products per
    # design, each design's own). Samples past the road's end, in the last block, are taken off below.
    Pd = P.transpose(1, 0, 2)  # (n, nb, 2M), design by design (strided views BLAS reads as they are)
    PdT = Pd.transpose(0, 2, 1)  # (n, 2M, nb)
    Cpu = np.matmul(PdT, U, out=ws.get("road.Cpu", (n, 2 * M, B)))[:, None]  # (n, 1, 2M, B)
    Cpp = np.matmul(PdT, Pd, out=ws.get("road.Cpp", (n, 2 * M, 2 * M)))[:, None]  # (n, 1, 2M, 2M)
    idx, lower = _toeplitz_gather(B)
    g3, Wp3 = g[:, 1:], Wp[:, 1:]
    Wu3 = np.take(g3, idx, axis=-1, out=ws.get("road.Wu3", (n, 3, B, B)))  # Wu[i, l] = g[i - l], l <= i
    Wu3 *= lower
    ss = np.empty((n, 4))  # sums of y^2 over the road's samples; the head acceleration's from its samples below
    ss[:, 1:] = np.einsum("noj,noj->no", np.matmul(g3, lift.H, out=ws.get("road.gH", (n, 3, B))), g3)
    ss[:, 1:] += 2.0 * np.einsum("nobl,nobl->no", np.matmul(Wp3, Cpu, out=ws.get("road.WpC", (n, 3, B, B))), Wu3)
    ss[:, 1:] += np.einsum("nobr,nobr->no", np.matmul(Wp3, Cpp, out=ws.get("road.WpP", (n, 3, B, 2 * M))), Wp3)
    # (all blocks, padding included)
    r = K - (nb - 1) * B  # samples of the road in the last block
    y_first = g[:, :, 0] * U[0, 0] + np.einsum("nor,nr->no", Wp[:, :, 0, :], P[0])  # (n, 4): sample k = 0
    y_last = g @ lift.lagged[:, (nb - 1) * B :] + np.einsum("nobr,nr->nob", Wp, P[-1])  # (n, 4, B): last block
    ss[:, 1:] -= np.sum(y_last[:, 1:, r:] ** 2, axis=-1)
    # the head acceleration itself, for its peak and fourth power: the within-block Toeplitz part of every
    # design in one product with the road's lagged samples, then each design's pre-state part P_b Wp^T
    peak, a4 = np.empty(n), np.empty(n)
    g0 = np.ascontiguousarray(g[:, 0])  # (n, B)
    WpT = ws.get("road.WpT", (n, 2 * M, B))  # (n, 2M, B)
    WpT[...] = Wp[:, 0].transpose(0, 2, 1)
    for i in range(0, n, _OUT_CHUNK):
        s = slice(i, min(i + _OUT_CHUNK, n))
        c = s.stop - s.start
        y = np.matmul(g0[s], lift.lagged, out=ws.get("y", (c, nb * B)))  # (c, nb B): sample k = bB + i
        y.reshape(c, nb, B)[...] += np.matmul(Pd[s], WpT[s], out=ws.get("y2", (c, nb, B)))
        a2 = np.multiply(y[:, :K], y[:, :K], out=ws.get("a2", (c, K)))
        peak[s] = a2.max(axis=-1)  # the largest square (its root below is the largest |y|: sqrt(fl(y^2)) = |y|)
        ss[s, 0] = a2.sum(axis=-1)
        a4[s] = np.einsum("ck,ck->c", a2, a2)
    np.sqrt(peak, out=peak)
    ends = 0.5 * (y_first ** 2 + y_last[:, :, r - 1] ** 2)
    half_trap = 0.5 * dt * (ss - ends)  # 1/2 int y^2 dt by the trapezoid rule, (n, 4)
    a_first, a_last = y_first[:, 0], y_last[:, 0, r - 1]
    out = {
        "HA": half_trap[:, 0],
        "CF": peak / np.sqrt(ss[:, 0] / K),
        "SD": half_trap[:, 2],
        "TD": half_trap[:, 3],
        "SMA": half_trap[:, 1],
        "VDV": (dt * (a4 - 0.5 * (a_first ** 4 + a_last ** 4))) ** 0.25,
    }
    return out, md.cond.max(axis=1)


@functools.lru_cache(maxsize=8)
def _lift_cached(key: bytes, block: int) -> _RoadLift:
    return _RoadLift(np.frombuffer(key, dtype=float), block)


def road_metrics(params: Params, X: np.ndarray, z_r: np.ndarray, m: np.ndarray | None = None
                 ) -> dict[str, np.ndarray]:
    """Metrics ``HA, CF, SD, TD, SMA, VDV`` for validated designs ``X`` ``(n, 4)`` on road samples ``z_r``
    (``m`` ``(n,)``: each row's driver mass [kg], default ``params.m``); each an ``(n,)`` array.

    Raises ``ValueError`` when ``z_r`` has not one value per sample of ``params.t``."""
    X = np.atleast_2d(X)
    z_r = np.asarray(z_r, dtype=float)
    if z_r.shape != params.t.shape:
        raise ValueError(f"z_r must have one value per sample, shape {params.t.shape}, got {z_r.shape}")
    lift = _lift_cached(np.ascontiguousarray(z_r).tobytes(), _BLOCK)
    n = X.shape[0]
    ws = thread_workspace("road")  # block states and series, reused from chunk to chunk and call to call
    out = None
    for i in range(0, n, CHUNK):
        Xc = X[i : i + CHUNK]
        mc = None if m is None else m[i : i + CHUNK]
        part, cond = _chunk_metrics(params, Xc, lift, mc, ws)
        bad = np.flatnonzero(~(cond < _modes_module.COND_LIMIT))
        if bad.size:
            row_m = () if mc is None else (mc[bad],)  # per-row driver masses, when given
            slow = response_metrics(simulate(params, Xc[bad], z_r, *row_m), params.dt)
            for key in part:
                part[key][bad] = slow[key]
        if n <= CHUNK:
            return {key: part[key] for key in METRICS}
        if out is None:
            out = {key: np.empty(n) for key in METRICS}
        for key in METRICS:
            out[key][i : i + CHUNK] = part[key]
    return out
