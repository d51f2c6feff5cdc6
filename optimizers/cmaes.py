"""``cmaes``: pycma's CMA-ES in normalised coordinates with its bound transform."""

from __future__ import annotations

import dataclasses

import cma
import numpy as np

from .base import Optimizer
from .box import unit_to_box
from .checks import is_int, is_real
from .registry import register

_X0_CHOICES = ("random", "center")


@dataclasses.dataclass(frozen=True)
class CMAESOptions:
    """Options of ``cmaes``.

    Attributes
    ----------
    sigma0 : float
        Initial step size in normalised coordinates, i.e. a fraction of each box side (default 0.3, within
        Hansen's advice of about 1/4 .. 1/3 of the search interval).
    popsize : int or None
        Population size; ``None`` (default) is pycma's ``4 + floor(3 ln d)``.
    x0 : str
        ``"random"`` (default: a uniform point of the box drawn from the seed) or ``"center"``.
    """

    sigma0: float = 0.3
    popsize: int | None = None
    x0: str = "random"

    def __post_init__(self):
        if not is_real(self.sigma0) or not 0.0 < self.sigma0 <= 1.0:
            raise ValueError(f"sigma0={self.sigma0!r}; allowed: a float in (0, 1] (fraction of the box)")
        if self.popsize is not None and (not is_int(self.popsize) or self.popsize < 2):
            raise ValueError(f"popsize={self.popsize!r}; allowed: None (pycma default) or an int >= 2")
        if self.x0 not in _X0_CHOICES:
            raise ValueError(f"x0={self.x0!r}; allowed: {list(_X0_CHOICES)}")


@register("cmaes")
class CMAES(Optimizer):
    """CMA-ES (Hansen & Ostermeier 2001) through pycma's ``cma.CMAEvolutionStrategy``.

    Runs in the unit cube ``[0, 1]^d`` (each box side normalised) with pycma's ``bounds=[0, 1]`` option, i.e.
    its default ``BoundTransform`` boundary handling, so every asked point is feasible; points are mapped
    affinely onto the box. All of pycma's strategy parameters are Hansen's defaults (``popsize`` =
    ``4 + floor(3 ln d)``, weights, learning rates); ``sigma0`` = 0.3 of the box, ``x0`` uniform from the seed.
    Randomness: pycma's ``randn`` option is bound to the run's Generator (so pycma never touches numpy's
    global random state; its ``seed`` option is then unused and set to ``nan``). Nothing is written or
    printed (``verbose=-9, verb_log=0, verb_disp=0``). No restarts: if pycma's own termination criteria
    fire before the budget is spent the run ends there and ``message`` names them.
    """

    Options = CMAESOptions

    def __init__(self, bounds, budget, rng, options):
        super().__init__(bounds, budget, rng, options)
        x0 = rng.random(self.dim) if options.x0 == "random" else np.full(self.dim, 0.5)
        opts = {
            "bounds": [0.0, 1.0],
            "randn": lambda *shape: rng.standard_normal(shape),
            "seed": np.nan,
            "verbose": -9,
            "verb_log": 0,
            "verb_disp": 0,
            "maxfevals": budget,
        }
        if options.popsize is not None:
            opts["popsize"] = int(options.popsize)
        self.es = cma.CMAEvolutionStrategy(x0, float(options.sigma0), opts)
        self._asked: list | None = None

    def ask(self) -> np.ndarray:
        self._asked = self.es.ask()
        U = np.clip(np.array(self._asked, dtype=float), 0.0, 1.0)  # BoundTransform output is feasible;
        return unit_to_box(U, self.bounds)                          # clip only absorbs rounding

    def tell(self, X: np.ndarray, f: np.ndarray) -> None:
        self.es.tell(self._asked, [float(v) for v in f])

    def run(self, objective) -> str | None:
        while not self.es.stop():
            X = self.ask()
            self.tell(X, objective(X))
        return f"pycma stopped: {dict(self.es.stop())}"
