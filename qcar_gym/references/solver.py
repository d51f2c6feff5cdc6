"""The project's deterministic reference solver: global minimum of objectives over the design box.

Method (no randomness), solver version 3:

1. **One grid for every objective.** A full-factorial grid of ``grid**d`` designs (normalised coordinates) is
   evaluated once, as one batch of *all metrics*; every objective of a problem (the ideal-point terms, SMA, and
   ``J_mixed`` from the same metrics once the ideal point is known) reads its values from it.
2. **Starts.** For each objective: the ``starts`` best grid local minima (no worse than any of their ``3**d - 1``
   neighbours), the ``best`` lowest grid points whatever their neighbours, and the ``refine`` lowest points of a
   half-cell stencil (``3**d - 1`` points) around its ``refine`` lowest grid points, evaluated for all objectives
   in one batch: a basin narrower than a grid cell shows up next to a low grid point, not as one (measured: the
   crest factor on an ISO 8608 road, below). Warm starts ``x0`` (e.g. the ideal designs for ``J_mixed``, or a
   neighbouring condition's optimum) are added; duplicates removed.
3. **Active-set Nelder-Mead, batched.** Every start of every objective runs bounded Nelder-Mead *in lock step*
   (each iteration evaluates the reflections of all simplices as one batch, then all expansions/contractions,
   then any shrinks). The first run, in the whole box, goes to a loose tolerance: it finds each start's basin
   and the face of the box it lies on (most optima here have two or three coordinates on a bound). Later runs
   go on *in that face*, with a simplex of ``k + 1`` vertices over the ``k`` free coordinates, to the tight
   tolerance (``XATOL`` in ``x`` or ``FRTOL`` relative in ``f``), each restart with a simplex ten times smaller.
   A run whose best point reaches a new face stops there (a simplex squashed against a face crawls: that was
   most of version 2's time); a coordinate that ends within ``SNAP`` of a face is tried on it; a coordinate on
   a face is sent back inside (once) when a step of ``1e-6`` or ``1e-4`` inwards lowers ``f`` (a KKT test).
   A start stops when a run no longer improves it by more than ``RESTART_RTOL`` and its face is unchanged, or
   when its run converged at a value well above its objective's best (5 % after the loose run, 1 % after a tight
   one: restarts with smaller simplices cannot take a settled local minimum below the best); after the loose
   run, starts within ``DUPLICATE_DIST`` of a better start of the same objective are dropped (same basin).
4. The best polished point of each objective is its answer.

What makes it global is the grid, the refined stencil and the many starts; a basin narrower than half a cell
and away from every low grid point could in principle still be missed, so the tests check answers against dense
seeded random samples and CMA-ES at off-preset conditions, and on the ISO 8608 C road at 20 m/s (seed 1), where
version 1 missed the crest factor's basin (version 3 finds it through the refined stencil). The grid is
``Problem.reference_grid`` per axis: 9 on the step, 11 on sampled roads (with 9, that ISO basin is missed).
``method="legacy"`` runs version 1 (one grid per objective, one scipy Nelder-Mead start at a time) for
benchmarks.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np

SOLVER_VERSION = 3

#: Each Nelder-Mead run stops at this simplex spread in x (normalised) or relative spread in f ...
XATOL, FRTOL = 1e-9, 1e-10
#: ... except the first of each start, which only has to find the face of the box the minimum lies on.
FIRST_XATOL, FIRST_FRTOL = 1e-5, 1e-4
#: Steps inwards (normalised) that test whether a coordinate on a face of the box should leave it: it does when
#: one lowers f by more than KKT_RTOL of it (a minimum closer to the face than that is worth less than 1e-9).
KKT_STEPS, KKT_RTOL = np.array([1e-6, 1e-4]), 1e-10
#: Steps inwards (normalised) of the line search along a released coordinate.
LINE_STEPS = 1e-6 * 4.0 ** np.arange(10)
#: After the loose run, a start this close (normalised, max-norm) to a better one of its objective is dropped.
DUPLICATE_DIST = 1e-3
#: How often a coordinate may be sent back inside by the KKT test.
MAX_RELEASES = 2
#: A coordinate that ends a run this close (normalised) to a face is tried on the face.
SNAP = 1e-3
#: A start is restarted (simplex ten times smaller) while a run lowers it by more than this fraction.
RESTART_RTOL = 1e-10
#: A settled start this far (relative) above its objective's best is not refined further (after a run to the
#: loose tolerance, after one to the tight one).
FIRST_SETTLED_MARGIN, SETTLED_MARGIN = 5e-2, 1e-2
#: Nelder-Mead runs per start at most.
MAX_RUNS = 12

Metrics = Mapping[str, np.ndarray]


@dataclass(frozen=True)
class ReferenceResult:
    """Result of :func:`reference_minimum`: ``x`` (physical units), ``fun``, evaluations used ``nfev``."""

    x: np.ndarray
    fun: float
    nfev: int
    starts: list = field(default_factory=list, repr=False)  # (x, fun) of every polished start

    def __post_init__(self) -> None:
        # results are memoised and shared: make the design read-only so no caller can alter the cache
        x = np.array(self.x, dtype=float)
        x.setflags(write=False)
        object.__setattr__(self, "x", x)


def _grid_local_minima(F: np.ndarray) -> np.ndarray:
    """Flat indices of grid points no worse than any neighbour (incl. diagonals), best first."""
    d = F.ndim
    pad = np.pad(F, 1, mode="constant", constant_values=np.inf)
    is_min = np.ones(F.shape, dtype=bool)
    for off in itertools.product((-1, 0, 1), repeat=d):
        if not any(off):
            continue
        sl = tuple(slice(1 + o, 1 + o + s) for o, s in zip(off, F.shape))
        is_min &= F <= pad[sl]
    idx = np.flatnonzero(is_min.ravel())
    return idx[np.argsort(F.ravel()[idx], kind="stable")]


@dataclass(frozen=True)
class GridValues:
    """The solver's grid: normalised points ``U`` ``(grid**d, d)``, every metric on them, evaluations used."""

    grid: int
    U: np.ndarray
    metrics: Metrics
    nfev: int


def unit_grid(d: int, grid: int) -> np.ndarray:
    """The solvers' full-factorial grid: ``grid**d`` points ``(grid**d, d)`` of the unit cube, ``grid`` per axis
    (``np.linspace(0, 1, grid)``), the last coordinate varying fastest."""
    axes = np.linspace(0.0, 1.0, grid)
    return np.stack(np.meshgrid(*([axes] * d), indexing="ij"), axis=-1).reshape(-1, d)


def unit_to_box(u: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """Normalised designs ``u`` (in ``[0, 1]^d``) -> physical designs in the box ``bounds`` ``(d, 2)`` (an
    array), pinned into the box so rounding never leaves it."""
    return np.clip(bounds[:, 0] + np.asarray(u) * (bounds[:, 1] - bounds[:, 0]), bounds[:, 0], bounds[:, 1])


class _Box:
    def __init__(self, bounds: np.ndarray):
        self.bounds = np.asarray(bounds, dtype=float)
        if self.bounds.ndim != 2 or self.bounds.shape[1] != 2 or not np.all(self.bounds[:, 1] > self.bounds[:, 0]):
            raise ValueError(f"bounds must be (d, 2) with upper > lower, got {self.bounds.tolist()}")
        self.lo = self.bounds[:, 0]
        self.span = self.bounds[:, 1] - self.bounds[:, 0]

    def to_x(self, u: np.ndarray) -> np.ndarray:
        return unit_to_box(u, self.bounds)

    def to_u(self, x: np.ndarray) -> np.ndarray:
        return np.clip((np.asarray(x, dtype=float) - self.lo) / self.span, 0.0, 1.0)


def grid_values(metrics_fn: Callable[[np.ndarray], Metrics], bounds: np.ndarray, grid: int = 11) -> GridValues:
    """Evaluate every metric of ``metrics_fn`` on the solver's full-factorial grid, once."""
    box = _Box(bounds)
    if not (isinstance(grid, int) and grid >= 2):
        raise ValueError(f"grid must be an integer >= 2, got {grid!r}")
    U = unit_grid(box.bounds.shape[0], grid)
    M = {k: np.asarray(v, dtype=float) for k, v in metrics_fn(box.to_x(U)).items()}
    return GridValues(grid=grid, U=U, metrics=M, nfev=U.shape[0])


def _batched_nelder_mead(f_rows, U0: np.ndarray, F0: np.ndarray, scale: np.ndarray, free: np.ndarray, *,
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


def _duplicates(u: np.ndarray, fu: np.ndarray, owner: np.ndarray, alive: np.ndarray, dist: float) -> np.ndarray:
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


def _kkt_release(f_rows, u: np.ndarray, fu: np.ndarray, fixed: np.ndarray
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


def reference_minima(
    metrics_fn: Callable[[np.ndarray], Metrics],
    objectives: Mapping[str, Callable[[Metrics], np.ndarray]],
    bounds: np.ndarray,
    *,
    grid: int = 11,
    starts: int = 4,
    best: int = 8,
    refine: int = 4,
    x0: np.ndarray | None = None,
    grid_vals: GridValues | None = None,
    maxiter: int = 2000,
    progress: Callable[[str], None] | None = None,
) -> dict[str, ReferenceResult]:
    """Deterministic global minima of several objectives of one batched evaluator, from one shared grid.

    Parameters
    ----------
    metrics_fn : callable
        ``metrics_fn(X) -> {name: (n,)}`` for designs ``X`` ``(n, d)`` in physical units.
    objectives : mapping
        ``{objective: g}`` with ``g(metrics) -> (n,)``, e.g. ``{"HA": lambda m: m["HA"]}``.
    bounds : ndarray ``(d, 2)``
        The design box.
    grid, starts, best, refine : int
        Grid points per axis; local minima and lowest grid points polished per objective; lowest grid points
        refined on a half-cell stencil per objective, whose lowest ``refine`` points are polished too.
    x0 : ndarray ``(d,)`` or ``(k, d)``, optional
        Warm starts (physical units) polished for every objective besides the grid's.
    grid_vals : GridValues, optional
        A grid already evaluated by :func:`grid_values` (same box and ``grid``) to reuse.
    maxiter : int
        Nelder-Mead iterations per run.

    Returns
    -------
    dict
        ``{objective: ReferenceResult}``; ``nfev`` counts the grid once for every objective, plus the
        evaluations of that objective's polishing.
    """
    box = _Box(bounds)
    d = box.bounds.shape[0]
    for name, value in (("starts", starts), ("best", best), ("refine", refine), ("maxiter", maxiter)):
        if not (isinstance(value, int) and value >= 0):
            raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
    if grid_vals is None:
        grid_vals = grid_values(metrics_fn, box.bounds, grid)
    elif grid_vals.grid != grid or grid_vals.U.shape[1] != d:
        raise ValueError(f"grid_vals was evaluated with grid={grid_vals.grid}, d={grid_vals.U.shape[1]}; "
                         f"asked for grid={grid}, d={d}")
    U, G = grid_vals.U, grid_vals.grid
    warm = np.empty((0, d)) if x0 is None else np.atleast_2d(np.asarray(x0, dtype=float))
    if warm.ndim != 2 or warm.shape[1] != d or not np.all(np.isfinite(warm)):
        raise ValueError(f"x0 must be finite with {d} coordinates per start, got shape {np.shape(x0)}")
    warm = box.to_u(warm)
    names = list(objectives)
    fns = [objectives[k] for k in names]
    nfev_obj = np.zeros(len(names), dtype=int)

    def f_objs(Upts: np.ndarray, objs: np.ndarray) -> np.ndarray:
        # values of points Upts (m, d), point i for objective objs[i], in one call of the evaluator
        M = metrics_fn(box.to_x(Upts))
        present = np.unique(objs)
        if present.size == 1:  # one objective's points: no slicing
            nfev_obj[present[0]] += len(objs)
            return np.asarray(fns[present[0]](M), dtype=float)
        out = np.empty(len(objs))
        for o in present:
            sel = objs == o
            out[sel] = np.asarray(fns[o]({k: v[sel] for k, v in M.items()}), dtype=float)
            nfev_obj[o] += int(sel.sum())
        return out

    grid_F = [np.asarray(g(grid_vals.metrics), dtype=float) for g in fns]
    # A basin narrower than a grid cell shows up next to a low grid point: around each objective's `refine`
    # lowest grid points, a stencil of half a cell (3^d - 1 points) is evaluated, all objectives in one batch,
    # and its `refine` lowest points become starts too.
    refined = [np.empty((0, d)) for _ in names]
    if refine:
        offsets = 0.5 / (G - 1) * np.array(list(itertools.product((-1.0, 0.0, 1.0), repeat=d)))
        offsets = offsets[np.any(offsets != 0, axis=1)]
        pts, objs = [], []
        for o, F in enumerate(grid_F):
            around = U[np.argsort(F, kind="stable")[:refine]]
            P = np.unique(np.clip((around[:, None, :] + offsets).reshape(-1, d), 0.0, 1.0), axis=0)
            pts.append(P)
            objs.append(np.full(len(P), o))
        P, objs = np.vstack(pts), np.concatenate(objs)
        FP = f_objs(P, objs)
        for o in range(len(names)):
            mine = np.flatnonzero(objs == o)
            refined[o] = P[mine[np.argsort(FP[mine], kind="stable")[:refine]]]
    start_u, start_obj = [], []
    for o, F in enumerate(grid_F):
        idx = list(_grid_local_minima(F.reshape((G,) * d))[:starts])
        for k in np.argsort(F, kind="stable")[:best]:
            if k not in idx:
                idx.append(k)
        pts = np.vstack([U[idx], refined[o], warm])
        start_u.append(np.unique(pts, axis=0) if len(pts) else pts)
        start_obj.append(np.full(len(start_u[-1]), o))
    U0 = np.vstack(start_u)
    owner = np.concatenate(start_obj)

    def f_rows(Upts: np.ndarray, rows: np.ndarray) -> np.ndarray:
        return f_objs(Upts, owner[rows])

    F0 = f_rows(U0, np.arange(len(U0)))
    u, fu = U0.copy(), F0
    scale = np.full(len(U0), 1.0 / (G - 1))
    free = np.ones(U0.shape, dtype=bool)
    n_released = np.zeros(U0.shape, dtype=int)  # times the KKT test sent a coordinate back inside
    still = np.ones(len(U0), dtype=bool)
    for run in range(MAX_RUNS):
        S = np.flatnonzero(still)
        if S.size == 0:
            break

        def f_sub(Upts, rows, S=S):
            return f_rows(Upts, S[rows])

        # the first run to a loose tolerance (it finds each start's basin and face), the others to the tight one;
        # a run whose best point reaches a face (along a coordinate that started inside) stops there: a simplex
        # squashed against a face crawls; the next run goes on in the face
        xatol, frtol = (FIRST_XATOL, FIRST_FRTOL) if run == 0 else (XATOL, FRTOL)
        face_stop = free[S] & (u[S] > 0.0) & (u[S] < 1.0)
        un, fn, _, converged = _batched_nelder_mead(f_sub, u[S], fu[S], scale[S], free[S], xatol=xatol,
                                                    frtol=frtol, maxiter=maxiter, face_stop=face_stop)
        improved = fu[S] - fn > RESTART_RTOL * np.abs(fu[S])
        better = fn < fu[S]
        u[S[better]], fu[S[better]] = np.clip(un[better], 0, 1), fn[better]
        # coordinates that ended within SNAP of a face are tried on it (all of a start's at once); kept if no worse
        near = free[S] & (np.minimum(u[S], 1.0 - u[S]) < SNAP) & (u[S] > 0.0) & (u[S] < 1.0)
        ns = np.flatnonzero(near.any(axis=1))
        if ns.size:
            snapped = np.where(near[ns], np.round(u[S[ns]]), u[S[ns]])
            f_snap = f_sub(snapped, ns)
            ok = f_snap <= fu[S[ns]]
            u[S[ns[ok]]], fu[S[ns[ok]]] = snapped[ok], f_snap[ok]
        # active set: coordinates on a face stay there, unless a small step inwards lowers f (once per
        # coordinate: one that a run brings back to its face after that stays there)
        on_face = (u[S] <= 0.0) | (u[S] >= 1.0)
        release, u[S], fu[S], moved = _kkt_release(f_sub, u[S], fu[S], on_face & (n_released[S] < MAX_RELEASES))
        new_free = ~on_face | release
        n_released[S] += release
        changed = (new_free != free[S]).any(axis=1)
        free[S] = new_free
        still[S] = (improved | changed | (run == 0)) & new_free.any(axis=1)
        # A start whose run converged (not stopped on a face) at a point well above its objective's best has
        # settled in a poorer basin: restarts with ever smaller simplices cannot take it below the best.
        settled = np.zeros(len(U0), dtype=bool)
        settled[S] = converged
        margin = FIRST_SETTLED_MARGIN if run == 0 else SETTLED_MARGIN
        best_of = np.array([fu[owner == o].min() for o in range(len(names))])
        still &= ~(settled & (fu > best_of[owner] + margin * np.abs(best_of[owner])))
        if run == 0:
            still &= ~_duplicates(u, fu, owner, still, DUPLICATE_DIST)
        # next simplex: ten times smaller; on a new face, a tenth of a cell; after a move off a face, no larger
        # than the distance moved (a larger one would clip back onto the face)
        scale[S] = np.where(changed, np.maximum(scale[S], 0.1 / (G - 1)), np.maximum(scale[S] * 0.1, 1e-6))
        scale[S] = np.minimum(scale[S], moved)
        if progress is not None:
            progress(f"run {run + 1}: {int(still.sum())} of {len(U0)} starts still improving")
    results = {}
    for o, name in enumerate(names):
        mine = np.flatnonzero(owner == o)
        polished = [(box.to_x(u[i]), float(fu[i])) for i in mine]
        k = mine[int(np.argmin(fu[mine]))]
        results[name] = ReferenceResult(x=box.to_x(u[k]), fun=float(fu[k]),
                                        nfev=int(grid_vals.nfev + nfev_obj[o]), starts=polished)
    return results


def reference_minimum(
    f: Callable[[np.ndarray], np.ndarray],
    bounds: np.ndarray,
    *,
    grid: int = 11,
    starts: int = 4,
    best: int = 4,
    x0: np.ndarray | None = None,
    method: str = "batched",
    maxfev: int = 3000,
    progress: Callable[[str], None] | None = None,
) -> ReferenceResult:
    """Deterministic global minimum of a batched ``f: (n, d) -> (n,)`` over the box ``bounds`` ``(d, 2)``.

    ``method="batched"`` (default) is :func:`reference_minima` with one objective; ``"legacy"`` is solver
    version 1 (``maxfev`` Nelder-Mead evaluations per restart, ``best`` and ``x0`` not supported).
    """
    if method == "legacy":
        if x0 is not None:
            raise ValueError("x0 (warm starts) is not supported by method='legacy'")
        return _legacy_reference_minimum(f, bounds, grid=grid, starts=starts, maxfev=maxfev, progress=progress)
    if method != "batched":
        raise ValueError(f"method must be 'batched' or 'legacy', got {method!r}")
    res = reference_minima(lambda X: {"f": f(X)}, {"f": lambda m: m["f"]}, bounds, grid=grid, starts=starts,
                           best=best, x0=x0, progress=progress)
    return res["f"]


def _legacy_reference_minimum(
    f: Callable[[np.ndarray], np.ndarray],
    bounds: np.ndarray,
    *,
    grid: int = 11,
    starts: int = 4,
    maxfev: int = 3000,
    progress: Callable[[str], None] | None = None,
) -> ReferenceResult:
    """Solver version 1 (per-objective grid, one Nelder-Mead start at a time), kept for benchmarks."""
    bounds = np.asarray(bounds, dtype=float)
    d = bounds.shape[0]

    def to_x(u: np.ndarray) -> np.ndarray:
        return unit_to_box(u, bounds)

    U = unit_grid(d, grid)
    F = np.asarray(f(to_x(U)), dtype=float)
    nfev = U.shape[0]
    minima = _grid_local_minima(F.reshape((grid,) * d))[:starts]

    def f1(u: np.ndarray) -> float:
        return float(f(to_x(u)[None, :])[0])

    from scipy.optimize import minimize  # here, not at import: `import qcar_gym` stays light (qcar evaluate)

    polished = []
    step = 1.0 / (grid - 1)
    for i, k in enumerate(minima):
        u, fu = U[k].copy(), float(F[k])
        scale = step
        for _ in range(8):
            simplex = np.vstack([u] + [np.clip(u + scale * e * (1 if u[j] < 0.5 else -1), 0, 1)
                                       for j, e in enumerate(np.eye(d))])
            res = minimize(
                f1, u, method="Nelder-Mead", bounds=[(0.0, 1.0)] * d,
                options=dict(initial_simplex=simplex, xatol=1e-12, fatol=0.0, maxfev=maxfev),
            )
            nfev += res.nfev
            improved = fu - res.fun > 1e-14 * abs(fu)
            if res.fun < fu:
                u, fu = np.clip(res.x, 0, 1), float(res.fun)
            if not improved:
                break
            scale = max(scale * 0.1, 1e-6)
        polished.append((to_x(u), fu))
        if progress is not None:
            progress(f"start {i + 1}/{len(minima)}: f = {fu:.10g}")
    x, fun = min(polished, key=lambda p: p[1])
    return ReferenceResult(x=x, fun=fun, nfev=nfev, starts=polished)


#: Version of :func:`constrained_reference_minimum` (part of the ride problem's fingerprint). 2: a 9^4 grid (was
#: 11^4: the same feasibility and optima, to 3e-11, at the 150 shipped and 240 random ride conditions) and answers
#: feasible with a margin (:data:`FEASIBILITY_MARGIN`).
CONSTRAINED_SOLVER_VERSION = 2

#: Every constraint of a constrained reference optimum satisfies ``g <= -FEASIBILITY_MARGIN`` (the ride problem's
#: ``g`` are relative: ``rms / limit - 1``). An optimum on a constraint's boundary then stays feasible when another
#: CPU or BLAS build recomputes it (measured: +6e-15 on the boundary); the objective pays about 1e-12 relative.
FEASIBILITY_MARGIN = 1e-12


#: Grid points per axis of :func:`constrained_reference_minimum` (version 2).
CONSTRAINED_SOLVER_GRID = 9


def constrained_reference_minimum(
    fg: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    bounds: np.ndarray,
    *,
    grid: int = CONSTRAINED_SOLVER_GRID,
    starts: int = 4,
    step: float = 1e-6,
    maxiter: int = 200,
) -> ReferenceResult:
    """Deterministic best FEASIBLE design of a smooth batched objective under smooth constraints in a box.

    ``fg(X) -> (f (n,), g (n, k))``, ``g <= 0`` feasible; here "feasible" means ``g <= -FEASIBILITY_MARGIN``
    (:data:`FEASIBILITY_MARGIN`, 1e-12), so that the answer stays feasible under another machine's rounding.
    Method (no randomness): evaluate a full-factorial ``grid**d`` grid in normalised coordinates; among its FEASIBLE
    points take the local minima (no worse than any feasible neighbour, infeasible neighbours count as worse), best
    first; polish the best ``starts`` of them with SLSQP (objective scaled by its start value, gradients by central
    differences of ``step`` in normalised coordinates, each stencil one batched call of ``fg``). A polished point
    that ends outside the feasible set by rounding (an active constraint met to ~1e-12) is pulled back along the
    segment to its feasible start by bisection, so the answer is always feasible. The best polished point is the
    answer.

    Raises ``ValueError`` when no grid point is feasible.
    """
    from scipy.optimize import minimize as _minimize

    bounds = np.asarray(bounds, dtype=float)
    d = bounds.shape[0]

    def to_x(u: np.ndarray) -> np.ndarray:
        return unit_to_box(u, bounds)

    U = unit_grid(d, grid)
    F, Gc = fg(to_x(U))
    F, Gc = np.asarray(F, dtype=float), np.asarray(Gc, dtype=float).reshape(U.shape[0], -1)
    nfev = U.shape[0]
    margin = FEASIBILITY_MARGIN
    feasible = (Gc <= -margin).all(axis=1)
    if not feasible.any():
        raise ValueError(f"no feasible design on the {grid}^{d} grid of the box {bounds.tolist()}: every design "
                         f"violates a constraint (least total violation {float(np.maximum(Gc, 0).sum(1).min())!r})")
    Fm = np.where(feasible, F, np.inf)
    minima = _grid_local_minima(Fm.reshape((grid,) * d))
    minima = minima[np.isfinite(Fm[minima])][:starts]

    cache: dict[bytes, tuple[float, np.ndarray, np.ndarray, np.ndarray]] = {}

    def stencil(u: np.ndarray):
        nonlocal nfev
        key = np.asarray(u, dtype=float).tobytes()
        if key not in cache:
            u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
            up = np.clip(u + step * np.eye(d), 0.0, 1.0)
            dn = np.clip(u - step * np.eye(d), 0.0, 1.0)
            f, g = fg(to_x(np.vstack([u[None], up, dn])))
            f, g = np.asarray(f, dtype=float), np.asarray(g, dtype=float).reshape(2 * d + 1, -1)
            nfev += 2 * d + 1
            h = (np.diag(up) - np.diag(dn))[:, None]
            cache.clear()  # SLSQP asks for f, g and their gradients at one point at a time
            cache[key] = (f[0], (f[1:d + 1] - f[d + 1:]) / h[:, 0], g[0], ((g[1:d + 1] - g[d + 1:]) / h).T)
        return cache[key]

    polished = []
    for k in minima:
        u0 = U[k].copy()
        scale = abs(float(F[k])) or 1.0
        res = _minimize(
            lambda u: stencil(u)[0] / scale, u0, jac=lambda u: stencil(u)[1] / scale, method="SLSQP",
            bounds=[(0.0, 1.0)] * d,
            constraints=[{"type": "ineq", "fun": lambda u: -stencil(u)[2] - margin,
                          "jac": lambda u: -stencil(u)[3]}],
            options=dict(ftol=1e-15, maxiter=maxiter),
        )
        u = np.clip(res.x, 0.0, 1.0)
        f, g = fg(to_x(u)[None])
        nfev += 1
        fu, gu = float(np.asarray(f)[0]), np.asarray(g, dtype=float).ravel()
        if not (gu <= -margin).all():
            # bisection on the segment u0 (feasible) -> u: keep the feasible end
            a, b = 0.0, 1.0
            for _ in range(60):
                mid = 0.5 * (a + b)
                fm, gm = fg(to_x(u0 + mid * (u - u0))[None])
                nfev += 1
                if (np.asarray(gm) <= -margin).all():
                    a = mid
                else:
                    b = mid
            u = u0 + a * (u - u0)
            f, g = fg(to_x(u)[None])
            nfev += 1
            fu = float(np.asarray(f)[0])
        if fu > float(F[k]):  # never worse than the feasible grid point it started from
            u, fu = u0, float(F[k])
        polished.append((to_x(u), fu))
    x, fun = min(polished, key=lambda p: p[1])
    return ReferenceResult(x=x, fun=fun, nfev=nfev, starts=polished)


def constrained_metric_minimum(
    metrics_fn: Callable[[np.ndarray], Metrics],
    key: str,
    constraint_names: tuple[str, ...],
    bounds: np.ndarray,
    **kwargs,
) -> ReferenceResult:
    """:func:`constrained_reference_minimum` of metric ``key`` of a batched ``metrics_fn(X) -> {name: (n,)}``
    under its metrics ``constraint_names`` as ``g`` (``<= 0`` feasible; with none, one always-feasible column)."""
    k = len(constraint_names)

    def fg(X):
        m = metrics_fn(X)
        g = np.column_stack([m[c] for c in constraint_names]) if k else np.full((m[key].size, 1), -1.0)
        return m[key], g

    return constrained_reference_minimum(fg, bounds, **kwargs)


def memoised_reference(memo: dict[str, dict[str, ReferenceResult]], problem, key: str) -> ReferenceResult:
    """``problem.solve_reference(key)``, solved once per ``(problem.fingerprint(), key)`` and kept in ``memo``."""
    known = memo.setdefault(problem.fingerprint(), {})
    if key not in known:
        known[key] = problem.solve_reference(key)
    return known[key]
