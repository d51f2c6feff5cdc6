"""``multistart``: a local search (scipy L-BFGS-B, Nelder-Mead or SLSQP) restarted from seeded uniform points.

The baseline a multimodal problem calls for (CF on the paper preset has a second basin ~15 % above the
optimum): each start is uniform in the box (drawn from the run's Generator), the local method runs in the unit
cube ``[0, 1]^d`` (box bounds passed to scipy, so every point it asks is inside) until scipy's own convergence
test stops it, then the next start follows, until the shared budget wrapper stops the run. Every evaluation
(including gradient steps) goes through that wrapper, so ``nfev == budget`` exactly. With constraints
``g(X) <= 0`` the local method is SLSQP, which keeps them as inequality constraints of every local run.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .base import Optimizer
from .box import unit_to_box
from .checks import is_real
from .registry import register

_LOCAL = ("auto", "L-BFGS-B", "Nelder-Mead", "SLSQP")
#: The local methods that use constraints.
_CONSTRAINED_LOCAL = ("auto", "SLSQP")
#: Forward-difference step in unit-cube coordinates (sqrt of float64 eps, scipy's '2-point' default scale).
FD_STEP = float(np.sqrt(np.finfo(float).eps))


@dataclasses.dataclass(frozen=True)
class MultistartOptions:
    """Options of ``multistart``.

    Attributes
    ----------
    local : str
        ``"auto"`` (default: L-BFGS-B, or SLSQP when the run has constraints), ``"L-BFGS-B"`` (gradient by one
        batched forward difference of ``d + 1`` points, backward at the upper bound), ``"Nelder-Mead"`` (scipy's
        bounded Nelder-Mead, adaptive coefficients off) or ``"SLSQP"`` (objective, constraints and their
        forward-difference gradients from the same batch of ``d + 1`` points; the constraints ``g <= 0`` are
        SLSQP's inequality constraints, scaled by their magnitude at the start). L-BFGS-B and Nelder-Mead
        cannot use constraints: a constrained run with them raises ``ValueError``.
    tol : float or None
        scipy's ``tol`` of each local run; ``None`` (default) keeps scipy's defaults.
    """

    local: str = "auto"
    tol: float | None = None

    def __post_init__(self):
        if self.local not in _LOCAL:
            raise ValueError(f"local={self.local!r}; allowed: {list(_LOCAL)}")
        if self.tol is not None and (not is_real(self.tol) or not 0.0 < self.tol < np.inf):
            raise ValueError(f"tol={self.tol!r}; allowed: None or a finite float > 0")


@register("multistart")
class Multistart(Optimizer):
    """Multistart local search (scipy ``minimize``: L-BFGS-B or Nelder-Mead) from uniform seeded starts.

    With L-BFGS-B the objective and its forward-difference gradient are one batched call of ``d + 1``
    designs (step :data:`FD_STEP` in unit coordinates, taken backwards where the forward point would leave
    the cube). The run's ``starts`` attribute counts the local runs begun.
    """

    constraint_handling = "SLSQP local runs (local='auto' picks SLSQP when constrained)"

    Options = MultistartOptions

    @classmethod
    def uses_constraints(cls, options) -> bool:
        return options.local in _CONSTRAINED_LOCAL

    def run(self, objective) -> str | None:
        from scipy.optimize import minimize as scipy_minimize  # lazily: 0.5 s of every import of the package

        local = self.options.local
        if local == "auto":
            local = "SLSQP" if objective.constrained else "L-BFGS-B"
        d = self.dim
        unit_bounds = [(0.0, 1.0)] * d
        self.starts = 0

        def f_only(u: np.ndarray) -> float:
            return float(objective(unit_to_box(np.clip(u, 0.0, 1.0)[None, :], self.bounds))[0])

        def batch(u: np.ndarray):
            """f, g of u and their forward differences, from one batch of d + 1 designs."""
            u = np.clip(u, 0.0, 1.0)
            step = np.where(u + FD_STEP <= 1.0, FD_STEP, -FD_STEP)
            U = np.repeat(u[None, :], d + 1, axis=0)
            U[np.arange(1, d + 1), np.arange(d)] += step
            ev = objective.evaluate(unit_to_box(np.clip(U, 0.0, 1.0), self.bounds))
            if ev.f.shape[0] < d + 1:  # cannot happen: the wrapper raises when it cuts a batch
                raise RuntimeError("gradient batch cut without BudgetExhausted")
            return (ev.f[0], (ev.f[1:] - ev.f[0]) / step, ev.g[0], (ev.g[1:] - ev.g[0]) / step[:, None])

        def f_and_grad(u: np.ndarray) -> tuple[float, np.ndarray]:
            f, df, _, _ = batch(u)
            return float(f), df

        while True:
            u0 = self.rng.random(d)
            self.starts += 1
            if local == "L-BFGS-B":
                scipy_minimize(f_and_grad, u0, jac=True, method="L-BFGS-B", bounds=unit_bounds,
                               tol=self.options.tol)
            elif local == "Nelder-Mead":
                scipy_minimize(f_only, u0, method="Nelder-Mead", bounds=unit_bounds, tol=self.options.tol)
            else:
                self._slsqp(scipy_minimize, batch, u0, unit_bounds)

    def _slsqp(self, scipy_minimize, batch, u0, unit_bounds) -> None:
        """One SLSQP run from ``u0``; every value and gradient comes from one cached :func:`batch` per point."""
        cache: dict[bytes, tuple] = {}

        def at(u):
            key = np.clip(np.asarray(u, dtype=float), 0.0, 1.0).tobytes()
            if key not in cache:
                cache.clear()
                cache[key] = batch(u)
            return cache[key]

        f0, _, g0, _ = at(u0)
        f_scale = max(abs(float(f0)), 1e-300)
        g_scale = np.maximum(np.abs(g0), 1e-300)
        constraints = ([{"type": "ineq", "fun": lambda u: -at(u)[2] / g_scale,
                         "jac": lambda u: -at(u)[3].T / g_scale[:, None]}] if g0.size else [])
        scipy_minimize(lambda u: float(at(u)[0]) / f_scale, u0, jac=lambda u: at(u)[1] / f_scale,
                       method="SLSQP", bounds=unit_bounds, constraints=constraints, tol=self.options.tol)
