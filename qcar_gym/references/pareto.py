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

The fronts of the paper preset (HA-SD, HA-TD, CF-HA) and of the default ride problem (AW_seat-SD_rms, under its
rattle and road-holding constraints) ship with the package (``data/fronts.json``);
:func:`reference_front` returns a shipped front when its problem fingerprint matches, else computes it once per
process (memoised by fingerprint, pair and settings). ``qcar front --problem paper --pair HA,SD --out F`` and
:func:`write_front_cache` regenerate them.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import pathlib
from typing import Callable, Sequence

import numpy as np

from qcar_gym.utils.fileio import atomic_write_text, package_data_path, read_package_json
from qcar_gym.references.solver import grid_local_minima as _grid_local_minima, reference_minimum, unit_grid, unit_to_box

#: Version of the front method; part of every cache key (bump when the method changes).
FRONT_VERSION = 2
#: The paper preset's pairs shipped in ``data/fronts.json``.
PAPER_PAIRS: tuple[tuple[str, str], ...] = (("HA", "SD"), ("HA", "TD"), ("CF", "HA"))
#: The default ride problem's pairs shipped there too (comfort against rattle space).
RIDE_PAIRS: tuple[tuple[str, str], ...] = (("AW_seat", "SD_rms"),)
#: Problem name (default scenario) -> its shipped pairs.
SHIPPED_PAIRS: dict[str, tuple[tuple[str, str], ...]] = {"paper": PAPER_PAIRS, "ride": RIDE_PAIRS}
_CACHE_FILE = "fronts.json"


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
    """

    n_eps: int = 30
    grid: int = 11
    starts: int = 3
    refine: int = 3
    neighbours: int = 4

    def __post_init__(self) -> None:
        for name, low in (("n_eps", 2), ("grid", 2), ("starts", 1), ("refine", 0), ("neighbours", 1)):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < low:
                raise ValueError(f"{name}={v!r}; allowed: an int >= {low}")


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
    """

    pair: tuple[str, str]
    F: np.ndarray
    X: np.ndarray
    nfev: int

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
        return {"pair": list(self.pair), "F": self.F.tolist(), "X": self.X.tolist(), "nfev": int(self.nfev)}

    @classmethod
    def from_json(cls, entry: dict) -> "Front":
        return cls(pair=tuple(entry["pair"]), F=np.array(entry["F"]), X=np.array(entry["X"]),
                   nfev=int(entry["nfev"]))


def nondominated_mask(F: np.ndarray) -> np.ndarray:
    """Boolean mask of the rows of ``F`` ``(n, k)`` (minimised) that no other row dominates.

    Of identical rows only the first is kept. Two objectives: ``O(n log n)`` (a sweep over the rows sorted by
    ``(f1, f2)``: a row survives when its ``f2`` is below every ``f2`` before it); more: ``O(n^2 k)``.
    """
    F = np.asarray(F, dtype=float)
    if F.ndim != 2:
        raise ValueError(f"F has shape {F.shape}; allowed: (n, k)")
    n = F.shape[0]
    if F.shape[1] == 2 and n:
        order = np.lexsort((F[:, 1], F[:, 0]))  # stable: of identical rows the first comes first
        f2 = F[order, 1]
        before = np.concatenate([[np.inf], np.minimum.accumulate(f2)[:-1]])
        keep = np.zeros(n, dtype=bool)
        keep[order] = f2 < before
        return keep
    keep = np.ones(n, dtype=bool)
    for i in range(n):
        le = np.all(F <= F[i], axis=1)
        lt = np.any(F < F[i], axis=1)
        if np.any(le & lt):
            keep[i] = False
            continue
        same = np.flatnonzero(np.all(F == F[i], axis=1))
        if same[0] != i:
            keep[i] = False
    return keep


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
                  options: FrontOptions = FrontOptions(), progress: Callable[[str], None] | None = None) -> Front:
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
        minima = [k for k in _grid_local_minima(masked.reshape((options.grid,) * d)) if np.isfinite(masked[k])]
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
                progress(f"{pair[obj]} s.t. {pair[con]} <= {eps:.6g}: {i + 1}/{options.n_eps}")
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
            progress(f"refinement pass {sweep + 1}: {improved} points improved")
        if not improved:
            break
    U = np.array([p[0] for p in points])
    V = np.array([p[1] for p in points])
    keep = nondominated_mask(V)
    U, V = U[keep], V[keep]
    order = np.lexsort((V[:, 1], V[:, 0]))
    return Front(pair=(str(pair[0]), str(pair[1])), F=V[order], X=to_x(U[order]), nfev=nfev[0])


# Cache ----------------------------------------------------------------------------------------------------------
_SOLVED: dict[tuple, Front] = {}


def _pair_key(pair: Sequence[str]) -> str:
    return ",".join(pair)


def _cache_key(prob, pair: Sequence[str], options: FrontOptions) -> str:
    return (f"{prob.fingerprint()}|v{FRONT_VERSION}|{options.n_eps},{options.grid},{options.starts},"
            f"{options.refine},{options.neighbours}")


@functools.lru_cache(maxsize=1)
def _load_cache() -> dict:
    return read_package_json(_CACHE_FILE)


def _check_pair(prob, pair) -> tuple[str, str]:
    pair = tuple(pair.split(",")) if isinstance(pair, str) else tuple(pair)
    if len(pair) != 2 or pair[0] == pair[1]:
        raise ValueError(f"pair={pair!r}; allowed: two distinct objective names, e.g. ('HA', 'SD')")
    prob.objectives(pair)  # validates the names
    return pair


def compute_front(prob, pair, *, options: FrontOptions = FrontOptions(), progress=None) -> Front:
    """Compute the reference front of ``prob`` for ``pair`` now (no cache), subject to the problem's own
    constraints when it has any (``prob.constraint_function()``, ``g <= 0`` feasible)."""
    pair = _check_pair(prob, pair)
    g = prob.constraint_function() if getattr(prob, "constraint_names", ()) else None
    return epsilon_front(prob.objectives(pair), prob.bounds, pair=pair, constraints=g, options=options,
                         progress=progress)


def reference_front(prob, pair, *, options: FrontOptions = FrontOptions(), progress=None) -> Front:
    """The reference front of ``prob`` for ``pair``: shipped (paper preset), memoised, or computed now."""
    pair = _check_pair(prob, pair)
    key = _cache_key(prob, pair, options)
    shipped = _load_cache().get(key, {}).get(_pair_key(pair))
    if shipped is not None:
        return Front.from_json(shipped)
    if (key, pair) not in _SOLVED:
        _SOLVED[(key, pair)] = compute_front(prob, pair, options=options, progress=progress)
    return _SOLVED[(key, pair)]


def write_front_cache(path=None, problems=tuple(SHIPPED_PAIRS), options: FrontOptions = FrontOptions(),
                      progress=print) -> str:
    """Recompute the shipped fronts of ``problems`` (names of :data:`SHIPPED_PAIRS`, default scenarios) and write
    them into the package's front file (or ``path``), keeping the entries of the problems not recomputed. A
    recomputed problem's older entries go: those of its fingerprint (other options or front version) and those of
    an earlier fingerprint of it (a changed solver version or preset), recognised by holding the same pairs."""
    from qcar_gym.problems.registry import make_problem

    unknown = sorted(set(problems) - set(SHIPPED_PAIRS))
    if unknown:
        raise ValueError(f"problems {unknown} have no shipped fronts; allowed: {list(SHIPPED_PAIRS)}")
    path = pathlib.Path(path) if path is not None else package_data_path(_CACHE_FILE)
    data = json.loads(path.read_text()) if path.is_file() else {}
    for name in problems:
        prob = make_problem(name)
        entry = {}
        for pair in SHIPPED_PAIRS[name]:
            front = compute_front(prob, pair, options=options)
            entry[_pair_key(pair)] = front.to_json()
            if progress is not None:
                progress(f"{name} {_pair_key(pair)}: {front.F.shape[0]} points, {front.nfev} evaluations")
        stale = [k for k, v in data.items() if k.split("|")[0] == prob.fingerprint() or set(v) == set(entry)]
        for k in stale:
            del data[k]
        data[_cache_key(prob, (), options)] = entry
    atomic_write_text(path, json.dumps(data, indent=1) + "\n")
    _load_cache.cache_clear()
    return str(path)


__all__ = ["FRONT_VERSION", "PAPER_PAIRS", "RIDE_PAIRS", "SHIPPED_PAIRS", "Front", "FrontOptions", "compute_front", "epsilon_front",
           "nondominated_mask", "reference_front", "write_front_cache"]
