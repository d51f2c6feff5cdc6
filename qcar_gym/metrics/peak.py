"""The largest sample ``max_k |a(t_k)|`` of a real sum of modes ``a(t) = Re sum_i r_i exp(lam_i t)``.

Only the modes with ``Im(lam) >= 0`` are summed, a conjugate pair's upper mode with weight 2. The samples
``t_k = k dt`` go in chunks of :data:`CHUNK_SAMPLES` = ``SUB * SUBS``: sample ``c CHUNK_SAMPLES + SUB b + j`` is
``Re sum_i W_cb,i P_ij`` with the powers ``P_ij = mu_i^j`` (``mu = exp(lam dt)``, ``j < SUB``) and the block
weights ``W_cb = r mu^(SUB b + CHUNK_SAMPLES c)``, both built by products (doubling within the first chunk, one
product per later chunk), so a chunk is one small real product per design. A design stops as soon as the
envelope ``sum_i |W_i|`` of the next chunk's weights (a bound on every later sample, with a margin for
rounding) is below its running maximum: most stop within the first one or two chunks.

Each sample is computed from its own row by the same operations whatever the batch (rows with fewer upper
modes are padded with zero weights, which add exact zeros in a sum taken in a fixed order), so a design's peak
does not depend on its neighbours.
"""

from __future__ import annotations

import numpy as np

from qcar_gym.model.modes import upper_modes
from qcar_gym.model.workspace import FRESH, Workspace

#: Samples per block (powers ``mu^j``, ``j < SUB``) and blocks per chunk.
SUB, SUBS = 16, 8
CHUNK_SAMPLES = SUB * SUBS
_FEW, _FIRST = 8, 4  # batches up to _FEW designs evaluate _FIRST chunks at once first (most stop within them)
_MARGIN = 1e-10  # relative margin of the envelope over the rounding of the samples


def sampled_peak(r: np.ndarray, lam: np.ndarray, dt: float, n_samples: int, ws: Workspace = FRESH
                 ) -> np.ndarray:
    """``max_k |Re sum_i r_i exp(lam_i k dt)|`` over ``k < n_samples`` for ``r``, ``lam`` ``(n, 8)`` complex
    (modes decaying, ``Re lam < 0``); returns ``(n,)``. ``ws``: scratch arrays reused across calls."""
    order, weight = upper_modes(lam)
    n, m = order.shape
    ix = np.arange(n)[:, None]
    W = ws.get("peak.W", (n, SUBS, m), complex)  # block weights of the first chunk
    np.multiply(r[ix, order], weight.astype(complex), out=W[:, 0])  # (complex: no conversion buffers)
    step = np.exp(lam[ix, order] * dt)
    P = ws.get("peak.P", (n, m, SUB), complex)  # mu^j, j < SUB, by doubling
    P[..., 0] = 1.0
    filled = 1
    while filled < SUB:
        P[..., filled : 2 * filled] = P[..., :filled] * step[..., None]
        filled *= 2
        step = step * step
    filled = 1  # step is mu^SUB: the block weights by doubling
    while filled < SUBS:
        W[:, filled : 2 * filled] = W[:, :filled] * step[:, None, :]
        filled *= 2
        step = step * step
    # step is mu^CHUNK_SAMPLES: chunk c's block weights are chunk c-1's times step (whether chunks are
    # evaluated one by one or several at once: the same numbers); Re(W P) = [Re W, Im W] . [Re P, -Im P]
    if n <= _FEW and n_samples > CHUNK_SAMPLES:
        first = min(_FIRST, -(-n_samples // CHUNK_SAMPLES))
        Wf = np.empty((n, first * SUBS, m), dtype=complex)
        Wf[:, :SUBS] = W
        for c in range(1, first):
            np.multiply(Wf[:, (c - 1) * SUBS : c * SUBS], step[:, None, :], out=Wf[:, c * SUBS : (c + 1) * SUBS])
        W = Wf
    Pr = np.concatenate([P.real, np.negative(P.imag)], axis=1, out=ws.get("peak.Pr", (n, 2 * m, SUB)))
    peak = np.zeros(n)
    rows = None  # every design
    k0 = 0
    while True:
        y = np.einsum("nbk,nkj->nbj", np.concatenate([W.real, W.imag], axis=2), Pr)
        span = y.shape[1] * SUB
        y = y.reshape(y.shape[0], span)
        if k0 + span > n_samples:
            y = y[:, : n_samples - k0]
        top = np.abs(y).max(axis=1)
        if rows is None:
            np.maximum(peak, top, out=peak)
        else:
            peak[rows] = np.maximum(peak[rows], top)
        k0 += span
        if k0 >= n_samples:
            return peak
        W = W[:, -SUBS:] * step[:, None, :]  # the next chunk's block weights
        # every later sample is below sum_i |W_0,i| (the next chunk's first weights; |mu| < 1)
        going = np.abs(W[:, 0]).sum(axis=1) * (1.0 + _MARGIN) > (peak if rows is None else peak[rows])
        if not going.all():
            rows = np.flatnonzero(going) if rows is None else rows[going]
            if not rows.size:
                return peak
            W, Pr, step = W[going], Pr[going], step[going]
