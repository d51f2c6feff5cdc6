"""``multistart``: a local search (scipy L-BFGS-B or Nelder-Mead) restarted from seeded uniform points.

The baseline a multimodal problem calls for (CF on the paper preset has a second basin ~15 % above the
optimum): each start is uniform in the box (drawn from the run's Generator), the local method runs in the unit
cube ``[0, 1]^d`` (box bounds passed to scipy, so every point it asks is inside) until scipy's own convergence
test stops it, then the next start follows, until the shared budget wrapper stops the run. Every evaluation
(including gradient steps) goes through that wrapper, so ``nfev == budget`` exactly.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .base import Optimizer
from .box import unit_to_box
from .checks import is_real
from .registry import register

_LOCAL = ("L-BFGS-B", "Nelder-Mead")
#: Forward-difference step in unit-cube coordinates (sqrt of float64 eps, scipy's '2-point' default scale).
FD_STEP = float(np.sqrt(np.finfo(float).eps))


@dataclasses.dataclass(frozen=True)
class MultistartOptions:
    """Options of ``multistart``.

    Attributes
    ----------
    local : str
        ``"L-BFGS-B"`` (default; gradient by one batched forward difference of ``d + 1`` points, backward at
        the upper bound) or ``"Nelder-Mead"`` (scipy's bounded Nelder-Mead, adaptive coefficients off).
    tol : float or None
        scipy's ``tol`` of each local run; ``None`` (default) keeps scipy's defaults.
    """

    local: str = "L-BFGS-B"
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

    Options = MultistartOptions

    def run(self, objective) -> str | None:
        from scipy.optimize import minimize as scipy_minimize  # lazily: 0.5 s of every import of the package

        d = self.dim
        unit_bounds = [(0.0, 1.0)] * d
        self.starts = 0

        def f_only(u: np.ndarray) -> float:
            return float(objective(unit_to_box(np.clip(u, 0.0, 1.0)[None, :], self.bounds))[0])

        def f_and_grad(u: np.ndarray) -> tuple[float, np.ndarray]:
            u = np.clip(u, 0.0, 1.0)
            step = np.where(u + FD_STEP <= 1.0, FD_STEP, -FD_STEP)
            U = np.repeat(u[None, :], d + 1, axis=0)
            U[np.arange(1, d + 1), np.arange(d)] += step
            fU = objective(unit_to_box(np.clip(U, 0.0, 1.0), self.bounds))
            if fU.shape[0] < d + 1:  # cannot happen: the wrapper raises when it cuts a batch
                raise RuntimeError("gradient batch cut without BudgetExhausted")
            return float(fU[0]), (fU[1:] - fU[0]) / step

        while True:
            u0 = self.rng.random(d)
            self.starts += 1
            if self.options.local == "L-BFGS-B":
                scipy_minimize(f_and_grad, u0, jac=True, method="L-BFGS-B", bounds=unit_bounds,
                               tol=self.options.tol)
            else:
                scipy_minimize(f_only, u0, method="Nelder-Mead", bounds=unit_bounds, tol=self.options.tol)
