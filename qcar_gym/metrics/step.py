"""Closed-form metrics of the step response, batched: the fast evaluator of the paper scenario.

After the step the deviation from the new equilibrium ``x~ = x - h (1,1,1,1,0,0,0,0)`` obeys ``x~' = A x~``,
so every output used by the metrics is a sum of modes ``y(t) = sum_i r_i exp(lam_i t)`` with
``A = V diag(lam) V^-1`` and ``r_i = (c V)_i (V^-1 x~(0))_i``. Then, exactly:

* ``int_0^T y^2 dt = sum_ij r_i r_j (exp((lam_i+lam_j) T) - 1) / (lam_i+lam_j)``  (HA, SD, TD, SMA)
* ``int_0^T a^4 dt`` likewise over the 330 multisets ``i<=j<=k<=l`` with multinomial weights  (VDV)
* ``sum_k a(t_k)^2`` as a geometric series in ``exp((lam_i+lam_j) dt)``  (CF's RMS over the samples)
* ``max_k |a(t_k)|`` by evaluating the samples in blocks and stopping once the envelope
  ``sum_i |r_i| |exp(lam_i t_k)|`` (an upper bound on every later sample) is below the running maximum
  (:func:`qcar_gym.metrics.peak.sampled_peak`).

Designs with an ill-conditioned eigenvalue (near-repeated modes, where modal sums lose digits) are
evaluated instead on the exact sampled response (:func:`qcar_gym.model.simulate.simulate`), so the result is exact
either way.

Every design is computed from its own row by the same operations whatever its batch (complex products in real
arithmetic, sums along contiguous rows, the fourth-power integral's terms chosen by the row's own mode pattern),
so its numbers do not depend on its neighbours, to the last bit. The integrals' arithmetic is that of the first
version of this module, operation for operation (the fourth power's modal sum cancels heavily: a last-bit change
of its inputs moved VDV by up to 1e-11), so the numbers are those it gave. Large batches go in chunks of
:data:`CHUNK` designs whose arrays live in one :class:`~qcar_gym.model.workspace.Workspace`.
"""

from __future__ import annotations

import itertools
from math import factorial

import numpy as np

from qcar_gym.metrics.definitions import METRICS, response_metrics
from qcar_gym.metrics.peak import sampled_peak
from qcar_gym.model import modes as _modes_module
from qcar_gym.model.modes import cmul, modes
from qcar_gym.model.params import Params
from qcar_gym.model.roads import StepRoad
from qcar_gym.model.simulate import simulate
from qcar_gym.model.state_space import IS, IT, IU
from qcar_gym.model.workspace import FRESH, Workspace, thread_workspace

#: Designs per chunk of a large batch (the (designs, 4, 8, 8) quadratic forms stay about 1 MB).
CHUNK = 256
_KEEP_FROM = 32  # batches from this size keep their arrays in the thread's workspace (below: plain arrays)
_VDV_ROWS = 64  # designs per block of the fourth-power integral: its (rows, 170, 4) arrays stay in cache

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
_SWAP = np.array([1, 0, 3, 2])  # (re, im) of two complex numbers -> (im, re)
_SYM = np.array([_PAIRS.index((min(i, j), max(i, j))) for i in range(8) for j in range(8)])  # (i, j) -> pair


def _exp_integral_of(em1: np.ndarray, S: np.ndarray, T: float, slow_floor: float) -> np.ndarray:
    """``int_0^T exp(S t) dt = (exp(S T) - 1) / S`` given ``exp(S T) - 1`` (``em1``, overwritten with the result);
    expm1 where ``|S T|`` is small. ``slow_floor``: a lower bound of ``|S|`` over the array (the sum of its terms'
    ``|Re lam|``): when ``slow_floor T`` clears 1 no element is small and the test is skipped (the same numbers)."""
    em1 /= S
    if slow_floor * T < 1.0 + 1e-9:
        small = np.abs(S) * T < 1.0
        if small.any():
            s = S[small]
            tiny = np.abs(s) * T < 1e-12
            s_safe = np.where(tiny, 1.0, s)
            em1[small] = np.where(tiny, T, np.expm1(s_safe * T) / s_safe)
    return em1


def _expm1_complex(z: np.ndarray, out: np.ndarray | None = None, ws: Workspace = FRESH) -> np.ndarray:
    """``exp(z) - 1`` for complex ``z`` in real arithmetic, accurate for small ``|z|`` (into ``out``)."""
    a, b = z.real, z.imag
    em1 = np.expm1(a, out=ws.get("expm1.a", z.shape))
    sin_half = np.sin(np.multiply(b, 0.5, out=ws.get("expm1.b", z.shape)), out=ws.get("expm1.b", z.shape))
    out = np.empty(z.shape, dtype=complex) if out is None else out
    t = np.cos(b, out=ws.get("expm1.c", z.shape))
    re = np.multiply(em1, t, out=out.real)
    sin_half *= np.multiply(sin_half, 2.0, out=t)
    re -= sin_half
    em1 += 1.0
    np.multiply(em1, np.sin(b, out=t), out=out.imag)
    return out


def _sum_exp(S: np.ndarray, num: np.ndarray, dt: float, n_samples: int, slow_floor: float,
             out: np.ndarray, den: np.ndarray) -> np.ndarray:
    """``sum_{k=0}^{K-1} exp(S k dt) = (exp(S K dt) - 1) / (exp(S dt) - 1)`` given ``exp(S K dt) - 1`` (``num``,
    overwritten) and ``exp(S dt) - 1`` (``den``, :func:`_expm1_complex`), into ``out`` (``slow_floor`` a lower
    bound of ``|Re S|``, as :func:`_exp_integral_of`)."""
    if slow_floor * dt * n_samples < 1.0 + 1e-9:
        small = np.abs(S) * dt * n_samples < 1.0
        if small.any():
            num[small] = _expm1_complex(S[small] * dt * n_samples)
    # |exp(S dt) - 1| >= 1 - exp(Re S dt): no denominator can vanish when the modes decay
    if -np.expm1(-slow_floor * dt) < 1e-290:
        tiny = np.abs(den) < 1e-300
        out[...] = np.where(tiny, float(n_samples), num / np.where(tiny, 1.0, den))
        return out
    return np.divide(num, den, out=out)


def _row_sums(terms: np.ndarray, axes: int) -> np.ndarray:
    """Sum over the last ``axes`` axes, one row at a time: ``np.sum`` along a contiguous last axis adds each row
    pairwise in the same order whatever the number of rows, so a design's value does not depend on its batch
    (``einsum`` and BLAS contractions pick kernels, blockings and threads by the batch shape)."""
    terms = np.ascontiguousarray(terms)
    return terms.reshape(terms.shape[:-axes] + (-1,)).sum(axis=-1)


def step_metrics(params: Params, X: np.ndarray, h: float | None = None, m: np.ndarray | None = None, *,
                 vdv: bool = True) -> dict[str, np.ndarray]:
    """Metrics ``HA, CF, SD, TD, SMA, VDV`` of the step response for validated designs ``X`` ``(n, 4)``.

    ``h`` defaults to ``params.h``. Integrals are exact; CF uses the samples ``t_k = k dt``, ``k = 0..T/dt``.
    ``m`` ``(n,)``: each row's driver mass [kg] (default ``params.m`` for every row). ``vdv=False`` leaves
    ``VDV`` out (a quarter of the work; the reference solver needs it only for the VDV objective).
    Returns a dict of ``(n,)`` arrays.
    """
    X = np.atleast_2d(X)
    n = X.shape[0]
    # the chunks' arrays, reused from chunk to chunk and call to call (tiny batches: fresh, fewer steps)
    ws = FRESH if n < _KEEP_FROM else thread_workspace("step")
    if n <= CHUNK:  # one chunk (the reference solver's small batches): nothing to join
        return _step_metrics_chunk(params, X, h, m, vdv, ws)
    out = None
    for i in range(0, n, CHUNK):
        part = _step_metrics_chunk(params, X[i : i + CHUNK], h, None if m is None else m[i : i + CHUNK], vdv, ws)
        if out is None:
            out = {key: np.empty(n) for key in part}
        for key, value in part.items():
            out[key][i : i + CHUNK] = value
    return out


def _step_metrics_chunk(params: Params, X: np.ndarray, h: float | None, m: np.ndarray | None, vdv: bool,
                        ws: Workspace) -> dict[str, np.ndarray]:
    h = params.h if h is None else float(h)
    T, dt = params.T, params.dt
    md = modes(params, X, m, ws=ws)
    lam, v, cond = md.lam, md.v, md.cond
    n = lam.shape[0]
    slow = float(-lam.real.max())  # the slowest decay rate of the chunk: |Re lam| >= slow for every mode
    c8, r8 = ws.get("step.c8", (n, 8), complex), ws.get("step.r8", (n, 8))
    # Step at t = 0 from rest: the deviation from the new equilibrium starts at z0 = -h (1,1,1,1), z0' = 0,
    # whose amplitude on mode i is y^T x0 / den = -(K v)^T z0 / lam / den; K 1 = (0,0,0,k_y) (only the tyre
    # is grounded), so it is h k_y v_u / (lam den).
    # complex products through cmul (real arithmetic): batch-independent to the last bit, see modes.cmul
    alpha = np.multiply(v[..., IU], h * params.k_y, out=ws.get("step.alpha", (n, 8), complex))
    alpha /= cmul(lam, md.den, out=c8, tmp=r8)
    acc = cmul(cmul(alpha, lam, out=c8, tmp=r8), lam, out=ws.get("step.acc", (n, 8), complex), tmp=r8)
    # modal coefficients of each output, y(t) = sum_i r_i exp(lam_i t): a_t, z_s - z_u, z_u - z_r, a_s
    coef = ws.get("step.coef", (n, 4, 8), complex)
    coef[:, 0], coef[:, 3] = acc, acc
    coef[:, 1], coef[:, 2] = alpha, alpha
    shape = ws.get("step.shape", (n, 4, 8), complex)
    shape[:, 0], shape[:, 3], shape[:, 2] = v[..., IT], v[..., IS], v[..., IU]
    np.subtract(v[..., IS], v[..., IU], out=shape[:, 1])
    r = cmul(coef, shape, out=ws.get("step.r", (n, 4, 8), complex), tmp=ws.get("step.r48", (n, 4, 8)))
    r_at = r[:, 0]
    eT = np.exp(np.multiply(lam, T, out=ws.get("step.eT", (n, 8), complex)), out=ws.get("step.eT", (n, 8), complex))
    mu = np.exp(np.multiply(lam, dt, out=c8), out=c8)
    # The (i, j) kernels are symmetric to the last bit (lam_i + lam_j, and cmul's products and sum, commute):
    # computed on the 36 pairs i <= j, then spread over the 8 x 8 grid
    c36a, c36b = ws.get("step.c36a", (n, 36), complex), ws.get("step.c36b", (n, 36), complex)
    S36 = np.add(np.take(lam, _PAIR_I, axis=1, out=c36a), np.take(lam, _PAIR_J, axis=1, out=c36b),
                 out=ws.get("step.S36", (n, 36), complex))
    eT36 = cmul(np.take(eT, _PAIR_I, axis=1, out=c36a), np.take(eT, _PAIR_J, axis=1, out=c36b),
                out=ws.get("step.eT36", (n, 36), complex), tmp=ws.get("step.r36", (n, 36)))
    n_samples = params.n_steps + 1
    # int_0^T y^2 for the four outputs and sum_k a_t(t_k)^2 (samples to t = T: K = n_steps + 1 terms, and
    # exp(S K dt) = exp(S T) mu_i mu_j): Re sum_ij r_i r_j kernel_ij, in real arithmetic, row by row
    kernels = ws.get("step.kernels", (n, 2, 8, 8), complex)
    pair36 = ws.get("step.pair36", (n, 2, 36), complex)  # the integral's kernel, exp(S dt) - 1
    _exp_integral_of(np.subtract(eT36, 1.0, out=pair36[:, 0]), S36, T, 2.0 * slow)
    _expm1_complex(np.multiply(S36, dt, out=c36a), out=pair36[:, 1], ws=ws)
    grid = np.take(pair36, _SYM, axis=2, out=ws.get("step.grid", (n, 2, 64), complex)).reshape(n, 2, 8, 8)
    kernels[:, 0] = grid[:, 0]
    eT2 = np.take(eT36, _SYM, axis=1, out=ws.get("step.eT2", (n, 64), complex)).reshape(n, 8, 8)
    r88 = ws.get("step.r88", (n, 8, 8))
    c88 = ws.get("step.c88", (n, 8, 8), complex)
    eSK = cmul(cmul(eT2, mu[:, :, None], out=c88, tmp=r88), mu[:, None, :], out=eT2, tmp=r88)
    eSK -= 1.0
    _sum_exp(np.take(S36, _SYM, axis=1, out=c88.reshape(n, 64)).reshape(n, 8, 8), eSK, dt, n_samples, 2.0 * slow,
             kernels[:, 1], grid[:, 1])
    r4 = ws.get("step.r4888", (n, 4, 8, 8))
    rr = cmul(r[:, :, :, None], r[:, :, None, :], out=ws.get("step.rr", (n, 4, 8, 8), complex), tmp=r4)
    terms = ws.get("step.terms", (n, 5, 8, 8))
    quad = np.multiply(rr.real, kernels[:, :1].real, out=terms[:, :4])
    quad -= np.multiply(rr.imag, kernels[:, :1].imag, out=r4)
    ms = np.multiply(rr[:, 0].real, kernels[:, 1].real, out=terms[:, 4])
    ms -= np.multiply(rr[:, 0].imag, kernels[:, 1].imag, out=r88)
    sums = _row_sums(terms, 2)  # (n, 5)
    out = {"HA": 0.5 * sums[:, 0], "SD": 0.5 * sums[:, 1], "TD": 0.5 * sums[:, 2], "SMA": 0.5 * sums[:, 3]}
    peak = sampled_peak(r_at, lam, dt, n_samples, ws)
    out["CF"] = peak / np.sqrt(sums[:, 4] / n_samples)
    if vdv:
        out["VDV"] = _vdv(r_at, lam, eT, T, slow, ws)
    bad = np.flatnonzero(~(cond.max(axis=1) < _modes_module.COND_LIMIT))
    if bad.size:
        row_m = () if m is None else (m[bad],)  # per-row driver masses, when given
        resp = simulate(params, X[bad], StepRoad(h).profile(params.t, h), *row_m)
        slow_metrics = response_metrics(resp, params.dt)
        for key in out:
            out[key][bad] = slow_metrics[key]
    return {key: out[key] for key in METRICS if key in out}


def _vdv(r_at: np.ndarray, lam: np.ndarray, eT: np.ndarray, T: float, slow: float, ws: Workspace = FRESH
         ) -> np.ndarray:
    """``(int_0^T a^4 dt)^(1/4)`` of ``a = Re sum_i r_i exp(lam_i t)``, exactly (``eT = exp(lam T)``, ``slow`` a
    lower bound of every ``|Re lam|``)."""
    n = lam.shape[0]
    # int a^4: pairs first (36), then products of two pairs (330 multisets), in real arithmetic on the real and
    # imaginary parts (batch-independent like cmul, and no complex BLAS call: see _row_sums)
    pairs = ws.get("vdv.pairs", (n, 36, 2), complex)  # per pair: (coefficient, exponential)
    c36a, c36b = ws.get("vdv.c36a", (n, 36), complex), ws.get("vdv.c36b", (n, 36), complex)
    r36 = ws.get("vdv.r36", (n, 36))
    cmul(np.take(r_at, _PAIR_I, axis=1, out=c36a), np.take(r_at, _PAIR_J, axis=1, out=c36b), out=pairs[..., 0], tmp=r36)
    cmul(np.take(eT, _PAIR_I, axis=1, out=c36a), np.take(eT, _PAIR_J, axis=1, out=c36b), out=pairs[..., 1], tmp=r36)
    packed = pairs.view(float)  # (n, 36, 4): coefficient re, im, exponential re, im
    swapped = np.take(packed, _SWAP, axis=2, out=ws.get("vdv.swapped", (n, 36, 4)))  # im, re, im, re
    s2 = np.add(np.take(lam, _PAIR_I, axis=1, out=c36a), np.take(lam, _PAIR_J, axis=1, out=c36b),
                out=ws.get("vdv.s2", (n, 36), complex))
    paired = np.all(lam.imag[:, 0::2] > 0, axis=1) & np.all(lam[:, 1::2] == lam[:, 0::2].conj(), axis=1)
    a4 = np.empty(n)
    if paired.all():
        groups = ((slice(None), _HALF_I, _HALF_W),)
    else:
        groups = ((np.flatnonzero(paired), _HALF_I, _HALF_W), (np.flatnonzero(~paired), slice(None), _QUAD_W))
    for rows, terms, weights in groups:
        U, V = _QUAD_U[terms], _QUAD_V[terms]
        idx = np.arange(n)[rows]
        for i in range(0, idx.size, _VDV_ROWS):
            sel = idx[i : i + _VDV_ROWS] if idx.size > _VDV_ROWS or idx.size < n else slice(None)
            p, q, s = (packed, swapped, s2) if isinstance(sel, slice) else (packed[sel], swapped[sel], s2[sel])
            rows_, nt = p.shape[0], len(U)
            pu = np.take(p, U, axis=1, out=ws.get("vdv.pu", (rows_, nt, 4)))  # (rows, terms, 4)
            same = np.multiply(pu, np.take(p, V, axis=1, out=ws.get("vdv.pv", (rows_, nt, 4))),
                               out=ws.get("vdv.same", (rows_, nt, 4))).reshape(rows_, nt, 2, 2)  # re re, im im, ..
            cross = np.multiply(pu, np.take(q, V, axis=1, out=ws.get("vdv.pv", (rows_, nt, 4))),
                                out=pu).reshape(rows_, nt, 2, 2)  # re im, im re, of coefficients and exponentials
            re = np.subtract(same[..., 0], same[..., 1], out=ws.get("vdv.re", (rows_, nt, 2)))  # coefficient, exp.
            im = np.add(cross[..., 0], cross[..., 1], out=ws.get("vdv.im", (rows_, nt, 2)))
            E4 = ws.get("vdv.E4", (rows_, nt), complex)  # exp(S T) - 1, then / S
            np.subtract(re[..., 1], 1.0, out=E4.real)
            E4.imag = im[..., 1]
            S4 = np.add(np.take(s, U, axis=1, out=ws.get("vdv.sU", (rows_, nt), complex)),
                        np.take(s, V, axis=1, out=ws.get("vdv.sV", (rows_, nt), complex)),
                        out=ws.get("vdv.sU", (rows_, nt), complex))
            E4 = _exp_integral_of(E4, S4, T, 4.0 * slow)
            t = np.multiply(re[..., 0], E4.real, out=ws.get("vdv.t", (rows_, nt)))
            t -= np.multiply(im[..., 0], E4.imag, out=ws.get("vdv.t2", (rows_, nt)))
            t *= weights
            a4[sel] = t.sum(axis=1)  # Re(rr E4), weighted, summed row by row
    return np.maximum(a4, 0.0) ** 0.25
