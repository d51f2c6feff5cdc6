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

The batched Nelder-Mead and the KKT test live in :mod:`qcar_gym.references.nelder_mead`, the grid and the result
type in :mod:`qcar_gym.references.common`, the constrained solver in :mod:`qcar_gym.references.constrained`; every
name of theirs that other modules use is importable from here too.
"""

from __future__ import annotations

import itertools
from typing import Callable, Mapping

import numpy as np

from qcar_gym.references.common import (Box, GridValues, Metrics, ReferenceResult, grid_local_minima, grid_values,
                                        unit_grid, unit_to_box)
from qcar_gym.references.constrained import (CONSTRAINED_SOLVER_GRID, CONSTRAINED_SOLVER_VERSION, FEASIBILITY_MARGIN,
                                             constrained_metric_minimum, constrained_reference_minimum)
from qcar_gym.references.nelder_mead import (KKT_RTOL, KKT_STEPS, LINE_STEPS, batched_nelder_mead, duplicate_starts,
                                             kkt_release)

SOLVER_VERSION = 3

#: Each Nelder-Mead run stops at this simplex spread in x (normalised) or relative spread in f ...
XATOL, FRTOL = 1e-9, 1e-10
#: ... except the first of each start, which only has to find the face of the box the minimum lies on.
FIRST_XATOL, FIRST_FRTOL = 1e-5, 1e-4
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
    box = Box(bounds)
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
        idx = list(grid_local_minima(F.reshape((G,) * d))[:starts])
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
        un, fn, _, converged = batched_nelder_mead(f_sub, u[S], fu[S], scale[S], free[S], xatol=xatol,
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
        release, u[S], fu[S], moved = kkt_release(f_sub, u[S], fu[S], on_face & (n_released[S] < MAX_RELEASES))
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
            still &= ~duplicate_starts(u, fu, owner, still, DUPLICATE_DIST)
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
    progress: Callable[[str], None] | None = None,
) -> ReferenceResult:
    """Deterministic global minimum of a batched ``f: (n, d) -> (n,)`` over the box ``bounds`` ``(d, 2)``:
    :func:`reference_minima` with one objective. ``method`` is ``"batched"`` (the one method; solver version 1,
    ``"legacy"``, is gone).

    Raises ``ValueError`` for another ``method`` and as :func:`reference_minima`."""
    if method != "batched":
        raise ValueError(f"method must be 'batched', got {method!r}")
    res = reference_minima(lambda X: {"f": f(X)}, {"f": lambda m: m["f"]}, bounds, grid=grid, starts=starts,
                           best=best, x0=x0, progress=progress)
    return res["f"]


def memoised_reference(memo: dict[str, dict[str, ReferenceResult]], problem, key: str) -> ReferenceResult:
    """``problem.solve_reference(key)``, solved once per ``(problem.fingerprint(), key)`` and kept in ``memo``."""
    known = memo.setdefault(problem.fingerprint(), {})
    if key not in known:
        known[key] = problem.solve_reference(key)
    return known[key]


__all__ = ["CONSTRAINED_SOLVER_GRID", "CONSTRAINED_SOLVER_VERSION", "DUPLICATE_DIST", "FEASIBILITY_MARGIN",
           "FIRST_FRTOL", "FIRST_SETTLED_MARGIN", "FIRST_XATOL", "FRTOL", "GridValues", "KKT_RTOL", "KKT_STEPS",
           "LINE_STEPS", "MAX_RELEASES", "MAX_RUNS", "Metrics", "ReferenceResult", "RESTART_RTOL", "SETTLED_MARGIN",
           "SNAP", "SOLVER_VERSION", "XATOL", "constrained_metric_minimum", "constrained_reference_minimum",
           "grid_local_minima", "grid_values", "memoised_reference", "reference_minima", "reference_minimum",
           "unit_grid", "unit_to_box"]
