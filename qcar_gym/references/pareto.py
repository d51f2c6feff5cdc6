"""Reference Pareto fronts of two objectives, by ε-constraint sweeps with certified constrained optima.

Method (deterministic, no randomness). For a pair ``(f_a, f_b)`` of batched objectives over the box:

1. Each objective's global minimum by the project's reference solver (:func:`~qcar_gym.references.solver.reference_minimum`)
   gives the two anchors of the front (``x_a* = argmin f_a``, ``x_b*``) and the range of each objective on the
   front, ``[f_b(x_b*), f_b(x_a*)]`` and ``[f_a(x_a*), f_a(x_b*)]``.
2. Two sweeps: ``min f_a s.t. f_b <= ε`` for ``n_eps`` values of ``ε`` evenly spaced over ``f_b``'s range, and
   the same with the roles swapped (so that the steep and the flat parts of the front are both sampled).
3. Each constrained problem is solved globally like the reference solver: a full-factorial grid of ``grid**d``
   designs (evaluated once for the whole sweep), the grid's local minima of the objective among grid points that
   satisfy the constraint (the infeasible ones count as ``+inf``), best first, plus two warm starts (the previous
   ε's solution and the anchor that satisfies every ε); the best ``starts`` grid minima and the warm starts are
   polished with SLSQP on the constrained problem in normalised coordinates (finite-difference gradients, one
   batched call per gradient). The answer is the best start or polished point that satisfies the constraint.
4. Refinement: every sub-problem is solved again from the designs of its ``neighbours`` nearest front points
   (of either sweep, in normalised objective space), pass after pass until no point improves (at most
   ``refine`` passes): a continuation along the front that catches a polish stuck on a bound.
5. Points dominated by another point of either sweep are removed.
6. Coverage: the gaps between neighbours are filled by more ε-constraint solves until all of them together can
   hide at most ``coverage`` of the front's hypervolume (:mod:`qcar_gym.references.front_coverage`: a gap's bound
   is the area of the rectangle its two neighbours leave open, in the MO report's normalised objectives).

A problem with its own constraints (``g(X) <= 0``, e.g. the ride problem's rattle space and road holding) adds
them to every constrained problem of the sweep, to the grid's feasibility mask, and to the anchors, which are then
found by the same grid-seeded constrained multistart instead of the (unconstrained) reference solver.

**What "certified" means here.** Each front point ``x`` with values ``(a, b) = (f_a(x), f_b(x))`` is claimed to
solve ``min f_a s.t. f_b <= b`` (or the swapped problem) over the whole box, to the accuracy of the polish: it
is the best of a grid-seeded multistart over the feasible set. The claim is *checked*, not proven: the tests
draw an independent dense uniform sample of the box and verify that no sampled design is feasible for a front
point's constraint and better in its objective (beyond a small relative tolerance), and that the anchors equal
the reference solver's optima. As for the reference optimum, a feasible basin narrower than a grid cell could in
principle be missed.

The fronts a problem declares (``front_pairs``: the paper preset's HA-SD, HA-TD, CF-HA, the default ride
problem's AW_seat-SD_rms) ship with the package; :mod:`qcar_gym.problems.fronts` serves and regenerates them.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Sequence

import numpy as np

from qcar_gym.references.dominance import nondominated_mask
from qcar_gym.references.front_coverage import fill_gaps
from qcar_gym.references.solver import grid_local_minima, reference_minimum, unit_grid, unit_to_box

#: Version of the front method; part of every cache key (bump when the method changes).
FRONT_VERSION = 3


@dataclasses.dataclass(frozen=True)
class FrontOptions:
    """Settings of :func:`epsilon_front`.

    Attributes
    ----------
    n_eps : int
        ε values per sweep (two sweeps; the front has at most ``2 * n_eps`` points before filtering).
    grid : int
        Grid points per coordinate of the seeding grid (``grid**d`` designs, evaluated once).
    starts : int
        Grid local minima polished per ε (besides the two warm starts).
    refine : int
        At most this many refinement passes (each sub-problem re-solved from its nearest front points' designs).
    neighbours : int
        Front points whose designs start each refinement.
    coverage : float
        Largest share of the front's hypervolume that the gaps between neighbours may hide together (step 6).
    max_points : int
        Step 6 stops at this many points even when the gaps' bound is still above ``coverage``.
    """

    n_eps: int = 30
    grid: int = 11
    starts: int = 3
    refine: int = 3
    neighbours: int = 4
    coverage: float = 1e-3
    max_points: int = 2000

    def __post_init__(self) -> None:
        for name, low in (("n_eps", 2), ("grid", 2), ("starts", 1), ("refine", 0), ("neighbours", 1),
                          ("max_points", 2)):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < low:
                raise ValueError(f"{name}={v!r}; allowed: an int >= {low}")
        c = self.coverage
        if isinstance(c, bool) or not isinstance(c, (int, float, np.floating)) or not 0 < c < 1:
            raise ValueError(f"coverage={c!r}; allowed: a number in (0, 1)")


@dataclasses.dataclass(frozen=True)
class FrontProgress:
    """What :func:`epsilon_front` reports after each step: the stage (``"sweep"``: the ε sub-problems of both
    sweeps, ``"refine"``: the refinement passes, at most ``total``; ``"gaps"``: the coverage solves, ``total`` an
    estimate that the stage revises), steps done in it, and a line for people (``str()`` of the event)."""

    stage: str
    done: int
    total: int
    message: str

    def __str__(self) -> str:
        return self.message


@dataclasses.dataclass(frozen=True)
class Front:
    """A reference Pareto front of two objectives.

    Attributes
    ----------
    pair : tuple of str
        The objectives' names ``(a, b)``.
    F : ndarray (m, 2)
        Non-dominated objective vectors, sorted by increasing ``a`` (so decreasing ``b``).
    X : ndarray (m, d)
        Their designs (physical units).
    ideal, nadir : ndarray (2,)
        Component-wise minimum and maximum of ``F`` (the anchors' values).
    nfev : int
        Evaluations the computation used.
    gap_bound, hv_bound : float
        The largest share of the front's hypervolume (normalised objectives, reference point ``(1.1, 1.1)``) that
        a gap between two neighbours can hide, and the sum over the gaps (a bound on how much the true front's
        hypervolume exceeds this one's); ``nan`` when unknown.
    """

    pair: tuple[str, str]
    F: np.ndarray
    X: np.ndarray
    nfev: int
    gap_bound: float = float("nan")
    hv_bound: float = float("nan")

    def __post_init__(self) -> None:
        for name in ("F", "X"):
            a = np.array(getattr(self, name), dtype=float)
            a.setflags(write=False)  # fronts are memoised and shared
            object.__setattr__(self, name, a)

    @property
    def ideal(self) -> np.ndarray:
        return self.F.min(axis=0)

    @property
    def nadir(self) -> np.ndarray:
        return self.F.max(axis=0)

    def to_json(self) -> dict:
        return {"pair": list(self.pair), "F": self.F.tolist(), "X": self.X.tolist(), "nfev": int(self.nfev),
                **{k: (None if math.isnan(v) else v) for k, v in (("gap_bound", self.gap_bound),
                                                                   ("hv_bound", self.hv_bound))}}

    @classmethod
    def from_json(cls, entry: dict) -> "Front":
        return cls(pair=tuple(entry["pair"]), F=np.array(entry["F"]), X=np.array(entry["X"]),
                   nfev=int(entry["nfev"]), gap_bound=_float_or_nan(entry.get("gap_bound")),
                   hv_bound=_float_or_nan(entry.get("hv_bound")))


def _float_or_nan(value) -> float:
    return float("nan") if value is None else float(value)


def _solve_constrained(f_obj, f_cons, starts_u, scale_obj, scale_cons, nfev_box):
    """Best of the starts and their SLSQP polish for ``min f_obj s.t. f_cons <= 0`` in unit coordinates.

    ``f_obj(U) -> (n,)``, ``f_cons(U) -> (n, m)``; returns ``None`` when no start nor polish is feasible.
    """
    from scipy.optimize import minimize  # lazily: half a second of every import of optimizers.mo

    d = starts_u.shape[1]
    h = 1e-7
    cache: dict[bytes, tuple] = {}

    def fv(U):
        return np.column_stack([f_obj(U), f_cons(U)])

    def values(u):
        # objective, constraints and their forward-difference gradients from one batched call (steps inwards)
        u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
        key = u.tobytes()
        if key not in cache:
            steps = np.where(u + h <= 1.0, h, -h)
            V = fv(np.vstack([u, u + np.diag(steps)]))
            nfev_box[0] += d + 1
            cache.clear()
            cache[key] = (V[0], (V[1:] - V[0]) / steps[:, None])
        return cache[key]

    best_u, best = None, np.inf
    for u0 in starts_u:
        v0 = fv(u0[None])[0]
        nfev_box[0] += 1
        cands = [(u0, v0)]
        res = minimize(
            lambda u: values(u)[0][0] / scale_obj, u0, jac=lambda u: values(u)[1][:, 0] / scale_obj,
            method="SLSQP", bounds=[(0.0, 1.0)] * d,
            constraints=[{"type": "ineq", "fun": lambda u: -values(u)[0][1:] / scale_cons,
                          "jac": lambda u: -(values(u)[1][:, 1:] / scale_cons).T}],
            options={"maxiter": 200, "ftol": 1e-14},
        )
        u1 = np.clip(res.x, 0.0, 1.0)
        cands.append((u1, values(u1)[0]))
        for u, v in cands:
            if np.all(v[1:] <= 0.0) and v[0] < best:
                best_u, best = u.copy(), float(v[0])
    return best_u


def epsilon_front(F: Callable[[np.ndarray], np.ndarray], bounds, *, pair: Sequence[str] = ("f1", "f2"),
                  constraints: Callable[[np.ndarray], np.ndarray] | None = None,
                  options: FrontOptions = FrontOptions(), progress: Callable[["FrontProgress"], None] | None = None
                  ) -> Front:
    """Reference Pareto front of a batched bi-objective ``F(X) -> (n, 2)`` over ``bounds`` ``(d, 2)``.

    ``constraints``: optional ``g(X) -> (n, m)``, ``g <= 0`` feasible; every front point then satisfies them
    and each constrained problem of the sweep includes them. Without constraints the anchors come from the
    reference solver; with them, from the same grid-seeded constrained multistart as the sweep. See the
    module docstring for the method and what "certified" means. Deterministic.
    """
    bounds = np.asarray(bounds, dtype=float)
    d = bounds.shape[0]
    lo, span = bounds[:, 0], bounds[:, 1] - bounds[:, 0]

    def to_x(U):
        return unit_to_box(U, bounds)

    def fu(U):
        return np.asarray(F(to_x(np.atleast_2d(U))), dtype=float)

    def gu(U):
        U = np.atleast_2d(U)
        if constraints is None:
            return np.zeros((U.shape[0], 0))
        return np.asarray(constraints(to_x(U)), dtype=float).reshape(U.shape[0], -1)

    nfev = [0]
    # the grid, evaluated once for the anchors and both sweeps
    G = unit_grid(d, options.grid)
    FG, GG = fu(G), gu(G)
    nfev[0] += G.shape[0]
    feasible_grid = np.all(GG <= 0.0, axis=1)
    g_scale = np.maximum(np.abs(GG).max(axis=0), 1e-300) if GG.shape[1] else np.ones(0)

    def grid_starts(obj, mask):
        masked = np.where(mask, FG[:, obj], np.inf)
        minima = [k for k in grid_local_minima(masked.reshape((options.grid,) * d)) if np.isfinite(masked[k])]
        return G[minima[: options.starts]].reshape(-1, d)

    # 1. anchors: each objective's minimum over the (feasible) box
    anchors = []
    for j in range(2):
        if constraints is None:
            res = reference_minimum(lambda X, j=j: np.asarray(F(X), dtype=float)[:, j], bounds)
            nfev[0] += res.nfev
            u = np.clip((res.x - lo) / span, 0.0, 1.0)
        else:
            scale_j = max(float(np.ptp(FG[feasible_grid, j])) if feasible_grid.any() else 1.0, 1e-300)
            u = _solve_constrained(lambda U, j=j: fu(U)[:, j], gu, grid_starts(j, feasible_grid),
                                   scale_j, g_scale, nfev)
            if u is None:
                raise ValueError("no feasible design found on the grid or by the polish: the constraints "
                                 "exclude the whole box (or a finer grid is needed)")
        anchors.append((u, fu(u)[0]))
        nfev[0] += 1
    points = [(anchors[0][0], anchors[0][1]), (anchors[1][0], anchors[1][1])]
    scale = np.maximum(np.abs(anchors[1][1] - anchors[0][1]), 1e-300)
    # 2.-3. the two sweeps; every sub-problem is kept for the refinement pass
    problems = []  # (obj, con, eps, index into points)

    def solve(obj, con, eps, starts):
        return _solve_constrained(lambda U: fu(U)[:, obj],
                                  lambda U: np.column_stack([fu(U)[:, con] - eps, gu(U)]),
                                  starts, scale[obj], np.concatenate([[scale[con]], g_scale]), nfev)

    for obj, con in ((0, 1), (1, 0)):
        a_u = anchors[con][0]  # minimises the constrained objective: feasible for every ε
        eps_values = np.linspace(anchors[con][1][con], anchors[obj][1][con], options.n_eps)
        prev = anchors[obj][0]
        for i, eps in enumerate(eps_values):
            starts = np.vstack([grid_starts(obj, feasible_grid & (FG[:, con] <= eps)), prev, a_u])
            u = solve(obj, con, eps, starts)
            if u is None:  # cannot happen: the anchor a_u satisfies every ε >= its own value
                continue
            prev = u
            problems.append((obj, con, eps, len(points)))
            points.append((u, fu(u)[0]))
            nfev[0] += 1
            if progress is not None:
                progress(FrontProgress("sweep", len(problems), 2 * options.n_eps,
                                       f"{pair[obj]} s.t. {pair[con]} <= {eps:.6g}: {i + 1}/{options.n_eps}"))
    # 4. refinement: each sub-problem again from the designs of its nearest front points (of either sweep), until
    # no point improves; a continuation along the front that a grid start or its own sweep's warm start missed
    for sweep in range(options.refine):
        V = np.array([p[1] for p in points])
        Z = (V - V.min(axis=0)) / np.maximum(np.ptp(V, axis=0), 1e-300)
        improved = 0
        for obj, con, eps, k in problems:
            near = np.argsort(np.hypot(*(Z - Z[k]).T))[1: options.neighbours + 1]
            u = solve(obj, con, eps, np.vstack([points[k][0]] + [points[j][0] for j in near]))
            v = fu(u)[0]
            nfev[0] += 1
            if v[obj] < points[k][1][obj] * (1 - 1e-12) - 1e-300:
                points[k] = (u, v)
                improved += 1
        if progress is not None:
            progress(FrontProgress("refine", sweep + 1, options.refine,
                                   f"refinement pass {sweep + 1}: {improved} points improved"))
        if not improved:
            break
    keep = nondominated_mask(np.array([p[1] for p in points]))
    points = [p for p, k in zip(points, keep) if k]

    # 6. coverage: fill the gaps until none can hide more than `coverage` of the hypervolume
    def value(u):
        nfev[0] += 1
        return fu(u)[0]

    points, gap_bound, hv_bound = fill_gaps(points, solve, value, coverage=options.coverage,
                                            max_points=options.max_points, pair=pair,
                                            progress=None if progress is None else lambda done, total, msg:
                                            progress(FrontProgress("gaps", done, total, msg)))
    U = np.array([p[0] for p in points])
    V = np.array([p[1] for p in points])
    return Front(pair=(str(pair[0]), str(pair[1])), F=V, X=to_x(U), nfev=nfev[0], gap_bound=gap_bound,
                 hv_bound=hv_bound)


__all__ = ["FRONT_VERSION", "Front", "FrontOptions", "FrontProgress", "epsilon_front", "nondominated_mask"]
