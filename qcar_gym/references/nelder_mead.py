"""The batched pieces of the reference solver (:mod:`qcar_gym.references.solver`): lock-step bounded Nelder-Mead of
many starts at once, duplicate starts, and the KKT test of coordinates on a face of the box."""

from __future__ import annotations

import numpy as np

#: Steps inwards (normalised) that test whether a coordinate on a face of the box should leave it: it does when
#: one lowers f by more than KKT_RTOL of it (a minimum closer to the face than that is worth less than 1e-9).
KKT_STEPS, KKT_RTOL = np.array([1e-6, 1e-4]), 1e-10
#: Steps inwards (normalised) of the line search along a released coordinate.
LINE_STEPS = 1e-6 * 4.0 ** np.arange(10)


def batched_nelder_mead(f_rows, U0: np.ndarray, F0: np.ndarray, scale: np.ndarray, free: np.ndarray, *,
                         xatol: float, frtol: float, maxiter: int, face_stop: np.ndarray | None = None):
    """Lock-step bounded Nelder-Mead from starts ``U0`` ``(S, d)`` (values ``F0``), initial step ``scale``, each in
    the face of the box spanned by its ``free`` coordinates ``(S, d)`` (the others stay where they are).

    A start with ``k`` free coordinates has a simplex of ``k + 1`` vertices (vertex ``j + 1`` steps the ``j``-th
    free coordinate inwards); every Nelder-Mead point is an affine combination of them, so the fixed coordinates
    never move. ``f_rows(U, rows)`` evaluates points ``U`` ``(m, d)`` in ``[0, 1]^d``, row ``i`` for start
    ``rows[i]``. Each simplex stops when its spread in ``x`` is ``<= xatol`` or in ``f`` is ``<= frtol |f_best|``,
    or when its best vertex reaches a face of the box along a coordinate marked in ``face_stop`` ``(S, d)`` (a
    simplex squashed against a face crawls; the caller restarts it in that face).
    Returns the best vertex and value of every start, the evaluations used and whether each start stopped on
    the tolerances (rather than on a face or at ``maxiter``).
    """
    S, d = U0.shape
    face_stop = np.zeros((S, d), dtype=bool) if face_stop is None else face_stop
    nv = d + 1
    k = free.sum(axis=1)
    used = np.arange(nv)[None, :] <= k[:, None]  # vertices 0..k of each start
    sign = np.where(U0 < 0.5, 1.0, -1.0)
    sim = np.repeat(U0[:, None, :], nv, axis=1)
    rows, cols = np.nonzero(free)
    verts = (np.cumsum(free, axis=1) - 1)[rows, cols] + 1
    sim[rows, verts, cols] = np.clip(U0[rows, cols] + scale[rows] * sign[rows, cols], 0.0, 1.0)
    fs = np.full((S, nv), np.inf)  # unused vertices stay at +inf: sorted last, never touched
    fs[:, 0] = F0
    if rows.size:
        fs[rows, verts] = f_rows(sim[rows, verts], rows)
    nfev = int(rows.size)
    active = k > 0
    face_hit = np.zeros(S, dtype=bool)
    for _ in range(maxiter):
        order = np.argsort(fs, axis=1, kind="stable")
        sim = np.take_along_axis(sim, order[..., None], axis=1)
        fs = np.take_along_axis(fs, order, axis=1)
        xspread = np.where(used[..., None], np.abs(sim - sim[:, :1]), 0.0).max(axis=(1, 2))
        fspread = fs[np.arange(S), k] - fs[:, 0]  # worst used vertex minus best
        on_face = (face_stop & ((sim[:, 0] <= 0.0) | (sim[:, 0] >= 1.0))).any(axis=1)
        face_hit |= active & on_face
        active &= ~((xspread <= xatol) | (fspread <= frtol * np.abs(fs[:, 0])) | on_face)
        A = np.flatnonzero(active)
        if A.size == 0:
            break
        kA = k[A]
        below = np.arange(nv)[None, :] < kA[:, None]  # all but the worst
        c = (sim[A] * below[..., None]).sum(axis=1) / kA[:, None]
        xw, fw = sim[A, kA], fs[A, kA]
        f0, fsec = fs[A, 0], fs[A, kA - 1]
        xr = np.clip(2.0 * c - xw, 0.0, 1.0)
        fr = f_rows(xr, A)
        nfev += A.size
        expand = fr < f0
        accept_r = (fr >= f0) & (fr < fsec)
        contract = fr >= fsec
        outside = contract & (fr < fw)
        # expansions and contractions in one batch
        x2 = np.where(expand[:, None], c + 2.0 * (xr - c),
                      np.where(outside[:, None], c + 0.5 * (xr - c), c + 0.5 * (xw - c)))
        x2 = np.clip(x2, 0.0, 1.0)
        need2 = expand | contract
        f2 = np.full(A.size, np.inf)
        if need2.any():
            f2[need2] = f_rows(x2[need2], A[need2])
            nfev += int(need2.sum())
        new_x, new_f = xr.copy(), fr.copy()
        take_e = expand & (f2 < fr)
        new_x[take_e], new_f[take_e] = x2[take_e], f2[take_e]
        ok_c = contract & np.where(outside, f2 <= fr, f2 < fw)
        new_x[ok_c], new_f[ok_c] = x2[ok_c], f2[ok_c]
        replace = expand | accept_r | ok_c
        sim[A[replace], kA[replace]], fs[A[replace], kA[replace]] = new_x[replace], new_f[replace]
        shrink = A[contract & ~ok_c]
        if shrink.size:
            sr, sv = np.nonzero(used[shrink] & (np.arange(nv)[None, :] > 0))
            sr = shrink[sr]
            sim[sr, sv] = sim[sr, 0] + 0.5 * (sim[sr, sv] - sim[sr, 0])
            fs[sr, sv] = f_rows(sim[sr, sv], sr)
            nfev += int(sr.size)
    best = np.argmin(fs, axis=1)
    converged = ~active & ~face_hit  # stopped by the tolerances, not by a face or maxiter
    return sim[np.arange(S), best], fs[np.arange(S), best], nfev, converged


def duplicate_starts(u: np.ndarray, fu: np.ndarray, owner: np.ndarray, alive: np.ndarray, dist: float) -> np.ndarray:
    """Starts of ``alive`` within ``dist`` (max-norm) of a better (or equal, earlier) live start of the same
    objective: the same basin, polished once."""
    dup = np.zeros(len(u), dtype=bool)
    for o in np.unique(owner):
        idx = np.flatnonzero(alive & (owner == o))
        idx = idx[np.argsort(fu[idx], kind="stable")]
        kept: list[int] = []
        for i in idx:
            if kept and np.abs(u[kept] - u[i]).max(axis=1).min() <= dist:
                dup[i] = True
            else:
                kept.append(i)
    return dup


def kkt_release(f_rows, u: np.ndarray, fu: np.ndarray, fixed: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The KKT test of coordinates on a face of the box, with a line search inwards along those that fail it.

    A fixed coordinate is released when a step inwards of :data:`KKT_STEPS` lowers ``f`` by more than
    :data:`KKT_RTOL` of it; along each released coordinate the steps :data:`LINE_STEPS` are tried (one call for
    all probes, one for all line points) and each start moves to its lowest line point. Returns the released
    coordinates ``(S, d)``, the new points and values, and each start's distance moved (``inf``: not moved)."""
    rows, cols = np.nonzero(fixed)
    release = np.zeros_like(fixed)
    u, fu = u.copy(), fu.copy()
    moved = np.full(len(u), np.inf)
    if rows.size == 0:
        return release, u, fu, moved

    def inwards(r, c, t):
        pts = u[r].copy()
        pts[np.arange(len(r)), c] = np.where(u[r, c] < 0.5, t, 1.0 - t)
        return pts

    k = len(KKT_STEPS)
    at = np.repeat(np.arange(rows.size), k)
    lower = (f_rows(inwards(rows[at], cols[at], np.tile(KKT_STEPS, rows.size)), rows[at])
             < fu[rows[at]] - KKT_RTOL * np.abs(fu[rows[at]])).reshape(rows.size, k).any(axis=1)
    rows, cols = rows[lower], cols[lower]
    release[rows, cols] = True
    if rows.size:
        k = len(LINE_STEPS)
        at = np.repeat(np.arange(rows.size), k)
        t = np.tile(LINE_STEPS, rows.size)
        pts = inwards(rows[at], cols[at], t)
        f = f_rows(pts, rows[at])
        for i in np.unique(rows):
            mine = np.flatnonzero(rows[at] == i)
            j = mine[np.argmin(f[mine])]
            if f[j] < fu[i]:
                u[i], fu[i], moved[i] = pts[j], f[j], t[j]
    return release, u, fu, moved


__all__ = ["KKT_RTOL", "KKT_STEPS", "LINE_STEPS", "batched_nelder_mead", "duplicate_starts", "kkt_release"]
