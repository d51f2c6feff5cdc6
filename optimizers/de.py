"""``de``: scipy's differential evolution, run until the budget stops it."""

from __future__ import annotations

import dataclasses
import numbers

import numpy as np
from scipy.optimize import differential_evolution

from .base import Optimizer
from .box import unit_to_box
from .checks import is_int, is_real
from .registry import register

_STRATEGIES = ("best1bin", "best1exp", "rand1bin", "rand1exp", "rand2bin", "rand2exp", "randtobest1bin",
               "randtobest1exp", "currenttobest1bin", "currenttobest1exp", "best2exp", "best2bin")
_INITS = ("latinhypercube", "sobol", "halton", "random")


@dataclasses.dataclass(frozen=True)
class DEOptions:
    """Options of ``de`` (scipy's names and defaults).

    Attributes
    ----------
    strategy : str
        Default ``"best1bin"``.
    popsize : int
        Population multiplier: ``popsize * d`` individuals (default 15).
    mutation : float or (float, float)
        Differential weight ``F``, or a dithering range (default ``(0.5, 1)``).
    recombination : float
        Crossover probability ``CR`` (default 0.7).
    init : str
        Initial population: ``"latinhypercube"`` (default), ``"sobol"``, ``"halton"``, ``"random"``.
    """

    strategy: str = "best1bin"
    popsize: int = 15
    mutation: float | tuple = (0.5, 1.0)
    recombination: float = 0.7
    init: str = "latinhypercube"

    def __post_init__(self):
        if self.strategy not in _STRATEGIES:
            raise ValueError(f"strategy={self.strategy!r}; allowed: {list(_STRATEGIES)}")
        if not is_int(self.popsize) or self.popsize < 1:
            raise ValueError(f"popsize={self.popsize!r}; allowed: an int >= 1 (multiplier of d)")
        m = self.mutation
        ok = (is_real(m) and 0.0 <= m <= 2.0) or (
            isinstance(m, tuple) and len(m) == 2 and all(isinstance(v, numbers.Real) for v in m)
            and 0.0 <= m[0] <= m[1] <= 2.0)
        if not ok:
            raise ValueError(f"mutation={m!r}; allowed: a float in [0, 2] or a tuple (lo, hi), 0 <= lo <= hi <= 2")
        r = self.recombination
        if not is_real(r) or not 0.0 <= r <= 1.0:
            raise ValueError(f"recombination={r!r}; allowed: a float in [0, 1]")
        if self.init not in _INITS:
            raise ValueError(f"init={self.init!r}; allowed: {list(_INITS)}")


@register("de")
class DifferentialEvolution(Optimizer):
    """Differential evolution (Storn & Price 1997) through ``scipy.optimize.differential_evolution``.

    scipy's defaults (``best1bin``, population ``15 d``, ``F`` dithered in ``[0.5, 1)``, ``CR = 0.7``, Latin
    hypercube init), run in the unit cube and mapped affinely onto the box, with ``vectorized=True``
    (``updating="deferred"``: one batch per generation), ``polish=False``, ``tol=0``, ``atol=0`` and a
    ``maxiter`` that cannot bind, so the budget decides when it stops: the shared wrapper evaluates the part
    of the generation that fits and raises, and the result is the best design seen. ``rng`` is the run's
    Generator (scipy >= 1.15's ``rng=`` argument). If scipy stops by itself first (a population of equal
    energies meets ``tol=0``), ``message`` says so.
    """

    Options = DEOptions

    def run(self, objective) -> str | None:
        o = self.options

        def f_unit(U_T: np.ndarray) -> np.ndarray:
            return objective(unit_to_box(np.atleast_2d(U_T.T), self.bounds))

        res = differential_evolution(
            f_unit, [(0.0, 1.0)] * self.dim, strategy=o.strategy, maxiter=self.budget + 1, popsize=o.popsize,
            tol=0.0, atol=0.0, mutation=o.mutation, recombination=o.recombination, rng=self.rng,
            polish=False, init=o.init, updating="deferred", vectorized=True)
        return f"scipy DE stopped before the budget: {res.message}"
