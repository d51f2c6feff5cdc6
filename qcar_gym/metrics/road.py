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
* the head acceleration is formed sample by sample (its peak and fourth power need the samples); the other
  three outputs enter the metrics only through ``sum_k y_k^2``, which is summed over blocks without forming
  them: ``sum_b |Wu u_b + Wp P_b|^2 = tr(Wu Cuu Wu^T) + 2 tr(Wu Cup Wp^T) + tr(Wp Cpp Wp^T)`` with the road's
  own ``Cuu = sum_b u_b u_b^T`` and two small per-design sums ``Cup``, ``Cpp``; the padding past the road's
  end is taken off exactly.

Outputs: head and sprung accelerations ``a_t, a_s`` (no feed-through), suspension and tyre deflections;
the metrics are the trapezoid formulas of :mod:`qcar_gym.metrics.definitions` on those samples. Every design is computed
from its own row only (no quantity mixes designs), so a design's metrics do not depend on its batch neighbours.
Designs with an ill-conditioned eigenvalue use ``simulate``.
"""

from __future__ import annotations

import functools

import numpy as np

from qcar_gym.metrics.definitions import response_metrics
from qcar_gym.model.state_space import IS, IT, IU
from qcar_gym.model import modes as _modes_module
from qcar_gym.model.modes import modes, real_signal_modes
from qcar_gym.model.params import Params
from qcar_gym.model.simulate import simulate

_BLOCK = 16  # samples per block: the Toeplitz product costs ~B flops a sample, the block recursion ~1/B
_CHUNK = 128  # designs per modal decomposition and block recursion (~2.5 MB of block states: stays in cache)
_OUT_CHUNK = 16  # designs whose head acceleration series is formed at once (~0.6 MB: stays in cache)


def _phi12(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``phi1 = (e^z - 1)/z`` and ``phi2 = (e^z - 1 - z)/z^2``, by Taylor series where ``|z|`` is small."""
    small = np.abs(z) < 0.1
    zs = np.where(small, 1.0, z)
    em1 = np.expm1(zs)
    phi1 = em1 / zs
    phi2 = (em1 - zs) / (zs * zs)
    # series: phi1 = sum z^k/(k+1)!, phi2 = sum z^k/(k+2)!; 12 terms reach 1e-16 at |z| = 0.1
    t1 = np.zeros_like(z)
    t2 = np.zeros_like(z)
    fact1, fact2, zk = 1.0, 2.0, np.ones_like(z)
    for k in range(12):
        t1 = t1 + zk / fact1
        t2 = t2 + zk / fact2
        zk = zk * z
        fact1 *= k + 2
        fact2 *= k + 3
    return np.where(small, t1, phi1), np.where(small, t2, phi2)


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
        self.blocks = u.reshape(nb, block).T.copy()  # (B, nb): column b is block b
        self.gram = self.blocks @ self.blocks.T  # sum_b u_b u_b^T (B, B)


def _chunk_metrics(params: Params, X: np.ndarray, lift: _RoadLift, m: np.ndarray | None = None
                   ) -> tuple[dict, np.ndarray]:
    """Metrics of one chunk of designs and each design's largest eigenvalue condition number (``m`` ``(n,)``:
    each row's driver mass [kg], default ``params.m``)."""
    md = modes(params, X, m)
    # The response is real: only the modes with Im(lam) >= 0 are run, a conjugate pair weighted 2.
    order, weight = real_signal_modes(md.lam)
    lam = np.take_along_axis(md.lam, order, axis=1)  # (n, M)
    v = np.take_along_axis(md.v, order[..., None], axis=1)
    dt, B, nb, K = params.dt, lift.B, lift.nb, lift.K
    b = params.k_y * v[..., IU] / np.take_along_axis(md.den, order, axis=1) * weight
    z = lam * dt
    phi1, phi2 = _phi12(z)
    beta0 = b * dt * (phi1 - phi2)
    beta1 = b * dt * phi2
    mu = np.exp(z)
    n, M = lam.shape
    # mu^j for j = 0..B, by repeated products (|mu| <= 1, so no growth)
    powers = np.empty((n, M, B + 1), dtype=complex)
    powers[..., 0] = 1.0
    for j in range(1, B + 1):
        powers[..., j] = powers[..., j - 1] * mu
    a = np.empty((n, M, B + 1), dtype=complex)  # modal Markov parameters a_0..a_B
    a[..., 0] = beta1
    a[..., 1:] = beta1[..., None] * powers[..., 1:] + beta0[..., None] * powers[..., :-1]
    # block input sums E_b = sum_i a_{B-i} u_{bB+i}: one real product (blocks x B) @ (B x designs.modes.re/im)
    a_rev = a[..., B:0:-1]
    A_ri = np.empty((B, n, M, 2))
    A_ri[..., 0] = a_rev.real.transpose(2, 0, 1)
    A_ri[..., 1] = a_rev.imag.transpose(2, 0, 1)
    Et = (lift.blocks.T @ A_ri.reshape(B, -1)).reshape(nb, n, M, 2).view(complex)[..., 0]
    # pre-states p_b, b = 0..nb-1 (sequential over blocks only)
    p = np.empty((nb, n, M), dtype=complex)
    p[0] = -beta1 * lift.u[0]
    muB = powers[..., B]
    for blk in range(1, nb):
        np.multiply(muB, p[blk - 1], out=p[blk])
        p[blk] += Et[blk - 1]
    # outputs a_t, a_s, z_s - z_u, z_u (tyre deflection subtracts u below) as Re sum_m coef_om xi_m
    lam2 = lam * lam
    coef = np.stack([lam2 * v[..., IT], lam2 * v[..., IS], v[..., IS] - v[..., IU], v[..., IU]], axis=1)
    g = np.einsum("nom,nmj->noj", coef, a[..., :B]).real  # real Markov parameters (n, 4, B)
    g[:, 3, 0] -= 1.0  # tyre deflection z_u - z_r: feed-through -u_k
    # Block b of output o: y[o, i] = sum_{l<=i} g[o, i-l] u[bB+l] + Re sum_m coef_om mu_m^i p_{m,b}, i.e.
    # Wu (B x B) @ u_b + Wp (B x 2M) @ [Re p_b, Im p_b]: Wu the lower-triangular Toeplitz matrix of g,
    # Wp[i] = (Re, -Im)(coef_om mu_m^i), interleaved like p viewed as real numbers.
    idx, lower = _toeplitz_gather(B)
    Wu = g[..., idx] * lower  # (n, 4, B, B): Wu[i, l] = g[i - l], l <= i
    Wp = np.empty((n, 4, B, M), dtype=complex)
    np.multiply(coef[:, :, None, :], powers.transpose(0, 2, 1)[:, None, :B, :], out=Wp)
    Wp = np.conj(Wp, out=Wp).view(float)  # (n, 4, B, 2M)
    P = p.view(float).reshape(nb, n, 2 * M)  # (nb, n, 2M), a view
    U = lift.blocks  # (B, nb)
    # Sums of squares of a_s, z_s - z_u, z_u - z_r need no samples: over all blocks, sum_b |Wu u_b + Wp P_b|^2
    # = tr(Wu Cuu Wu^T) + 2 tr(Wu Cup Wp^T) + tr(Wp Cpp Wp^T) with Cuu = sum_b u_b u_b^T (the road's own,
    # shared), Cup = sum_b u_b P_b^T and Cpp = sum_b P_b P_b^T (two small products per design). Samples past
    # the road's end, in the last block, are taken off below.
    Cpu = (P.reshape(nb, n * 2 * M).T @ U.T).reshape(n, 1, 2 * M, B)
    Cpp = (P.transpose(1, 2, 0) @ P.transpose(1, 0, 2))[:, None]
    Wu3, Wp3 = Wu[:, 1:], Wp[:, 1:]
    ss = np.empty((n, 4))  # sums of y^2 over the road's samples; the head acceleration's from its samples below
    ss[:, 1:] = (np.einsum("nobl,nobl->no", Wu3 @ lift.gram, Wu3) + 2.0 * np.einsum("nobl,nobl->no", Wp3 @ Cpu, Wu3)
                 + np.einsum("nobr,nobr->no", Wp3 @ Cpp, Wp3))  # all blocks, padding included
    r = K - (nb - 1) * B  # samples of the road in the last block
    y_first = Wu[:, :, 0, 0] * U[0, 0] + np.einsum("nor,nr->no", Wp[:, :, 0, :], P[0])  # (n, 4): sample k = 0
    y_last = Wu @ U[:, -1] + np.einsum("nobr,nr->nob", Wp, P[-1])  # (n, 4, B): the last block
    ss[:, 1:] -= np.sum(y_last[:, 1:, r:] ** 2, axis=-1)
    # the head acceleration itself, for its peak and fourth power: u_b^T Wu^T + P_b^T Wp^T for all blocks
    peak, a4 = np.empty(n), np.empty(n)
    for i in range(0, n, _OUT_CHUNK):
        s = slice(i, min(i + _OUT_CHUNK, n))
        y = U.T @ Wu[s, 0].transpose(0, 2, 1)  # (c, nb, B): sample k = bB + i at [b, i]
        y += P[:, s].transpose(1, 0, 2) @ Wp[s, 0].transpose(0, 2, 1)
        flat = y.reshape(y.shape[0], nb * B)[:, :K]
        peak[s] = np.maximum(flat.max(axis=-1), -flat.min(axis=-1))
        a2 = flat * flat
        ss[s, 0] = a2.sum(axis=-1)
        a4[s] = np.einsum("ck,ck->c", a2, a2)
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
    (``m`` ``(n,)``: each row's driver mass [kg], default ``params.m``)."""
    X = np.atleast_2d(X)
    z_r = np.asarray(z_r, dtype=float)
    if z_r.shape != params.t.shape:
        raise ValueError(f"z_r must have one value per sample, shape {params.t.shape}, got {z_r.shape}")
    lift = _lift_cached(np.ascontiguousarray(z_r).tobytes(), _BLOCK)
    parts = []
    for i in range(0, X.shape[0], _CHUNK):
        Xc = X[i : i + _CHUNK]
        mc = None if m is None else m[i : i + _CHUNK]
        out, cond = _chunk_metrics(params, Xc, lift, mc)
        bad = np.flatnonzero(~(cond < _modes_module.COND_LIMIT))
        if bad.size:
            row_m = () if mc is None else (mc[bad],)  # per-row driver masses, when given
            slow = response_metrics(simulate(params, Xc[bad], z_r, *row_m), params.dt)
            for key in out:
                out[key][bad] = slow[key]
        parts.append(out)
    return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
