"""The constrained reference solver (version :data:`CONSTRAINED_SOLVER_VERSION`): best feasible design of a smooth
objective under smooth constraints in a box, from a full-factorial grid and SLSQP polishing."""

from __future__ import annotations

from typing import Callable

import numpy as np

from qcar_gym.references.common import Metrics, ReferenceResult, grid_local_minima, unit_grid, unit_to_box

#: Version of :func:`constrained_reference_minimum` (part of the ride problem's fingerprint). 2: a 9^4 grid (was
#: 11^4: the same feasibility and optima, to 3e-11, at the 150 shipped and 240 random ride conditions) and answers
#: feasible with a margin (:data:`FEASIBILITY_MARGIN`).
CONSTRAINED_SOLVER_VERSION = 2

#: Every constraint of a constrained reference optimum satisfies ``g <= -FEASIBILITY_MARGIN`` (the ride problem's
#: ``g`` are relative: ``rms / limit - 1``). An optimum on a constraint's boundary then stays feasible when another
#: CPU or BLAS build recomputes it (measured: +6e-15 on the boundary); the objective pays about 1e-12 relative.
FEASIBILITY_MARGIN = 1e-12


class InfeasibleBox(ValueError):
    """The constrained solver found no feasible design in the box (a problem turns it into
    :class:`qcar_gym.problems.store.NoFeasibleDesign`, naming itself and its condition)."""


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
        raise InfeasibleBox(f"no feasible design on the {grid}^{d} grid of the box {bounds.tolist()}: every design "
                         f"violates a constraint (least total violation {float(np.maximum(Gc, 0).sum(1).min())!r})")
    Fm = np.where(feasible, F, np.inf)
    minima = grid_local_minima(Fm.reshape((grid,) * d))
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



__all__ = ["CONSTRAINED_SOLVER_GRID", "CONSTRAINED_SOLVER_VERSION", "FEASIBILITY_MARGIN", "InfeasibleBox",
           "constrained_metric_minimum",
           "constrained_reference_minimum"]
