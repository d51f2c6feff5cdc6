"""Closed-form metrics of the step response, batched: the fast evaluator of the paper scenario.

After the step the deviation from the new equilibrium ``x~ = x - h (1,1,1,1,0,0,0,0)`` obeys ``x~' = A x~``,
so every output used by the metrics is a sum of modes ``y(t) = sum_i r_i exp(lam_i t)`` with
``A = V diag(lam) V^-1`` and ``r_i = (c V)_i (V^-1 x~(0))_i``. Then, exactly:

* ``int_0^T y^2 dt = sum_ij r_i r_j (exp((lam_i+lam_j) T) - 1) / (lam_i+lam_j)``  (HA, SD, TD, SMA)
* ``int_0^T a^4 dt`` likewise over the 330 multisets ``i<=j<=k<=l`` with multinomial weights  (VDV)
* ``sum_k a(t_k)^2`` as a geometric series in ``exp((lam_i+lam_j) dt)``  (CF's RMS over the samples)
* ``max_k |a(t_k)|`` by evaluating the samples in blocks and stopping once the envelope
  ``sum_i |r_i| |exp(lam_i t_k)|`` (an upper bound on every later sample) is below the running maximum.

Designs with an ill-conditioned eigenvalue (near-repeated modes, where modal sums lose digits) are
evaluated instead on the exact sampled response (:func:`qcar_gym.model.simulate.simulate`), so the result is exact
either way.
"""

from __future__ import annotations

import itertools
from math import factorial

import numpy as np

from qcar_gym.metrics.definitions import METRICS, response_metrics
from qcar_gym.model.state_space import IS, IT, IU
from qcar_gym.model import modes as _modes_module
from qcar_gym.model.modes import cmul, modes, real_signal_modes
from qcar_gym.model.params import Params
from qcar_gym.model.roads import StepRoad
from qcar_gym.model.simulate import simulate

_BLOCK_SAMPLES = 4096  # peak search: samples x designs evaluated per block (a small batch takes long blocks)
_BLOCK = 32  # shortest block [samples] of the peak search

_CHUNK = 512  # designs per chunk: keeps the (designs, 330) temporaries in cache
# a^4 = sum over multisets i<=j<=k<=l of 8 modes, with multinomial weights; each multiset is written as a
# product of two pairs (i, j), (k, l) so one complex product per term builds its coefficient.
_PAIRS = list(itertools.combinations_with_replacement(range(8), 2))  # 36 pairs
_PAIR_I, _PAIR_J = np.array(_PAIRS).T
_QUAD = list(itertools.combinations_with_replacement(range(8), 4))  # 330 multisets
_QUAD_U = np.array([_PAIRS.index((q[0], q[1])) for q in _QUAD])
_QUAD_V = np.array([_PAIRS.index((q[2], q[3])) for q in _QUAD])
_QUAD_W = np.array([factorial(4) / np.prod([factorial(q.count(m)) for m in set(q)]) for q in _QUAD])
# When the modes are four conjugate pairs in LAPACK's order (0,1), (2,3), ..., the term of a multiset's
# conjugate is the conjugate term: keep one of each such couple with weight x2 (the real part is what counts).
_CONJ = (1, 0, 3, 2, 5, 4, 7, 6)
_HALF = [(i, 1.0 if q == c else 2.0) for i, q in enumerate(_QUAD) if q <= (c := tuple(sorted(_CONJ[m] for m in q)))]
_HALF_I = np.array([i for i, _ in _HALF])
_HALF_W = _QUAD_W[_HALF_I] * np.array([f for _, f in _HALF])


def _exp_integral(S: np.ndarray, expST: np.ndarray, T: float) -> np.ndarray:
    """``int_0^T exp(S t) dt = (exp(S T) - 1) / S`` given ``exp(S T)``; expm1 where ``|S T|`` is small."""
    out = (expST - 1.0) / S
    small = np.abs(S) * T < 1.0
    if small.any():
        s = S[small]
        tiny = np.abs(s) * T < 1e-12
        s_safe = np.where(tiny, 1.0, s)
        out[small] = np.where(tiny, T, np.expm1(s_safe * T) / s_safe)
    return out


def _expm1_complex(z: np.ndarray) -> np.ndarray:
    """``exp(z) - 1`` for complex ``z`` in real arithmetic, accurate for small ``|z|``."""
    a, b = z.real, z.imag
    em1 = np.expm1(a)
    sin_half = np.sin(0.5 * b)
    return (em1 * np.cos(b) - 2.0 * sin_half * sin_half) + 1j * ((em1 + 1.0) * np.sin(b))


def _sum_exp(S: np.ndarray, expSK: np.ndarray, dt: float, n_samples: int) -> np.ndarray:
    """``sum_{k=0}^{K-1} exp(S k dt) = (exp(S K dt) - 1) / (exp(S dt) - 1)`` given ``exp(S K dt)``."""
    den = _expm1_complex(S * dt)
    small = np.abs(S) * dt * n_samples < 1.0
    num = expSK - 1.0
    if small.any():
        num[small] = _expm1_complex(S[small] * dt * n_samples)
    tiny = np.abs(den) < 1e-300
    return np.where(tiny, float(n_samples), num / np.where(tiny, 1.0, den))


def _row_sum(terms: np.ndarray) -> np.ndarray:
    """Sum over every axis but the first, one row at a time: ``np.sum`` along a contiguous last axis adds each
    row pairwise in the same order whatever the number of rows, so a design's value does not depend on its batch
    (``einsum`` and BLAS contractions pick kernels, blockings and threads by the batch shape)."""
    return np.ascontiguousarray(terms).reshape(terms.shape[0], -1).sum(axis=1)


def _quad(r: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """``Re sum_ij r_i K_ij r_j`` per design, in real arithmetic (row-wise, batch-independent)."""
    rr = cmul(r[:, :, None], r[:, None, :])
    return _row_sum(rr.real * kernel.real - rr.imag * kernel.imag)


def _peak(r: np.ndarray, lam: np.ndarray, dt: float, n_samples: int) -> np.ndarray:
    """``max_k |Re sum_i r_i exp(lam_i k dt)|`` over ``k < n_samples``, stopping on the envelope bound.

    The signal is real, so each conjugate pair counts once with weight 2 (:func:`~qcar_gym.model.modes.real_signal_modes`).
    """
    n = r.shape[0]
    block = int(np.clip(2 ** int(np.log2(max(_BLOCK_SAMPLES // n, 1))), _BLOCK, 512))
    order, weight = real_signal_modes(lam)
    r = np.take_along_axis(r, order, axis=1) * weight
    lam = np.take_along_axis(lam, order, axis=1)
    # mu^j, j < BLOCK, by doubling: P[j + m] = P[j] mu^m (products, no per-sample exp)
    P = np.empty(lam.shape + (block,), dtype=complex)
    P[..., 0] = 1.0
    step = np.exp(lam * dt)
    filled = 1
    while filled < block:
        m = min(filled, block - filled)
        P[..., filled : filled + m] = P[..., :m] * step[..., None]
        filled += m
        step = step * step
    P_real = np.concatenate([P.real, -P.imag], axis=1)  # Re(w P) = [Re w, Im w] @ P_real
    mu_block = np.exp(lam * (dt * block))
    peak = np.zeros(n)
    w = r
    active = np.arange(n)
    k0 = 0
    while active.size and k0 < n_samples:
        wa = w[active]
        wr = np.concatenate([wa.real, wa.imag], axis=1)
        # einsum, not matmul: a stack of tiny products that matmul hands to (threaded) BLAS one by one
        a = np.einsum("nk,nkb->nb", wr, P_real[active])
        if k0 + block > n_samples:
            a = a[:, : n_samples - k0]
        peak[active] = np.maximum(peak[active], np.abs(a).max(axis=1))
        w[active] = wa * mu_block[active]
        k0 += block
        envelope = np.abs(w[active]).sum(axis=1)
        active = active[envelope > peak[active]]
    return peak


def step_metrics(params: Params, X: np.ndarray, h: float | None = None, m: np.ndarray | None = None, *,
                 vdv: bool = True) -> dict[str, np.ndarray]:
    """Metrics ``HA, CF, SD, TD, SMA, VDV`` of the step response for validated designs ``X`` ``(n, 4)``.

    ``h`` defaults to ``params.h``. Integrals are exact; CF uses the samples ``t_k = k dt``, ``k = 0..T/dt``.
    ``m`` ``(n,)``: each row's driver mass [kg] (default ``params.m`` for every row). ``vdv=False`` leaves
    ``VDV`` out (a quarter of the work; the reference solver needs it only for the VDV objective).
    """
    X = np.atleast_2d(X)
    if X.shape[0] <= _CHUNK:  # one chunk (the reference solver's small batches): nothing to join
        return _step_metrics_chunk(params, X, h, m, vdv)
    parts = [_step_metrics_chunk(params, X[i : i + _CHUNK], h, None if m is None else m[i : i + _CHUNK], vdv)
             for i in range(0, X.shape[0], _CHUNK)]
    return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}


def _step_metrics_chunk(params: Params, X: np.ndarray, h: float | None, m: np.ndarray | None, vdv: bool = True
                        ) -> dict[str, np.ndarray]:
    h = params.h if h is None else float(h)
    T = params.T
    md = modes(params, X, m)
    lam, v, cond = md.lam, md.v, md.cond
    n = lam.shape[0]
    # Step at t = 0 from rest: the deviation from the new equilibrium starts at z0 = -h (1,1,1,1), z0' = 0,
    # whose amplitude on mode i is y^T x0 / den = -(K v)^T z0 / lam / den; K 1 = (0,0,0,k_y) (only the tyre
    # is grounded), so it is h k_y v_u / (lam den).
    # complex products through cmul (real arithmetic): batch-independent to the last bit, see modes.cmul
    alpha = h * params.k_y * v[..., IU] / cmul(lam, md.den)
    acc = cmul(cmul(alpha, lam), lam)
    r_at = cmul(acc, v[..., IT])  # modal coefficients of each output: y(t) = sum_i r_i exp(lam_i t)
    r_as = cmul(acc, v[..., IS])
    r_sd = cmul(alpha, v[..., IS] - v[..., IU])
    r_td = cmul(alpha, v[..., IU])
    eT = np.exp(lam * T)

    S2 = lam[:, :, None] + lam[:, None, :]
    mu = np.exp(lam * params.dt)
    eT2 = cmul(eT[:, :, None], eT[:, None, :])
    E2 = _exp_integral(S2, eT2, T)
    n_samples = params.n_steps + 1
    out = {
        "HA": 0.5 * _quad(r_at, E2),
        "SD": 0.5 * _quad(r_sd, E2),
        "TD": 0.5 * _quad(r_td, E2),
        "SMA": 0.5 * _quad(r_as, E2),
    }
    # samples run to t = T, so sum_k exp(S k dt) has K = n_steps + 1 terms: exp(S K dt) = exp(S T) mu_i mu_j
    ms = _quad(r_at, _sum_exp(S2, cmul(cmul(eT2, mu[:, :, None]), mu[:, None, :]), params.dt, n_samples)) / n_samples
    peak = _peak(r_at, lam, params.dt, n_samples)
    out["CF"] = peak / np.sqrt(ms)
    if vdv:
        out["VDV"] = _vdv(r_at, lam, eT, T)
    bad = np.flatnonzero(~(cond.max(axis=1) < _modes_module.COND_LIMIT))
    if bad.size:
        row_m = () if m is None else (m[bad],)  # per-row driver masses, when given
        resp = simulate(params, X[bad], StepRoad(h).profile(params.t, h), *row_m)
        slow = response_metrics(resp, params.dt)
        for key in out:
            out[key][bad] = slow[key]
    return {key: out[key] for key in METRICS if key in out}


def _vdv(r_at: np.ndarray, lam: np.ndarray, eT: np.ndarray, T: float) -> np.ndarray:
    """``(int_0^T a^4 dt)^(1/4)`` of ``a = Re sum_i r_i exp(lam_i t)``, exactly (``eT = exp(lam T)``)."""
    n = lam.shape[0]
    # int a^4: pairs first (36), then products of two pairs (330 multisets), in real arithmetic on contiguous
    # real and imaginary parts (batch-independent like cmul, and no complex BLAS call: see _row_sum)
    r2 = cmul(r_at[:, _PAIR_I], r_at[:, _PAIR_J])
    e2 = cmul(eT[:, _PAIR_I], eT[:, _PAIR_J])
    s2 = lam[:, _PAIR_I] + lam[:, _PAIR_J]
    paired = np.all(lam.imag[:, 0::2] > 0, axis=1) & np.all(lam[:, 1::2] == lam[:, 0::2].conj(), axis=1)
    a4 = np.empty(n)
    for rows, terms, weights in ((paired, _HALF_I, _HALF_W), (~paired, slice(None), _QUAD_W)):
        if rows.any():
            U, V = _QUAD_U[terms], _QUAD_V[terms]
            rr_re, rr_im = r2.real[rows], r2.imag[rows]
            ee_re, ee_im = e2.real[rows], e2.imag[rows]
            e4 = np.empty((rr_re.shape[0], len(U)), dtype=complex)
            e4.real = ee_re[:, U] * ee_re[:, V] - ee_im[:, U] * ee_im[:, V]
            e4.imag = ee_re[:, U] * ee_im[:, V] + ee_im[:, U] * ee_re[:, V]
            E4 = _exp_integral(s2[rows][:, U] + s2[rows][:, V], e4, T)
            re = rr_re[:, U] * rr_re[:, V] - rr_im[:, U] * rr_im[:, V]
            im = rr_re[:, U] * rr_im[:, V] + rr_im[:, U] * rr_re[:, V]
            a4[rows] = _row_sum((re * E4.real - im * E4.imag) * weights)  # Re(rr E4), weighted
    return np.maximum(a4, 0.0) ** 0.25
