"""``cmaes``: pycma's CMA-ES in normalised coordinates with its bound transform, its augmented-Lagrangian
constraint handling and IPOP / BIPOP restarts.

``cma`` is imported when a ``cmaes`` run is built, not with :mod:`optimizers` (it pulls in ``scipy.stats``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .base import Optimizer
from .box import unit_to_box
from .checks import is_int, is_real
from .registry import register

_X0_CHOICES = ("random", "center")
_RESTART_STRATEGIES = ("ipop", "bipop")
#: Population growth factor per IPOP restart (pycma's ``incpopsize`` default, Auger & Hansen 2005).
INCPOPSIZE = 2


@dataclasses.dataclass(frozen=True)
class CMAESOptions:
    """Options of ``cmaes``.

    Attributes
    ----------
    sigma0 : float
        Initial step size in normalised coordinates, i.e. a fraction of each box side (default 0.3, within
        Hansen's advice of about 1/4 .. 1/3 of the search interval).
    popsize : int or None
        Population size (of the first run); ``None`` (default) is pycma's ``4 + floor(3 ln d)``.
    x0 : str
        ``"random"`` (default: a uniform point of the box drawn from the seed; every restart draws a new one)
        or ``"center"``.
    restarts : int
        Number of restarts with an increased population after pycma's own termination criteria fire
        (pycma's ``fmin(restarts=...)``; default 0: one run). The budget is shared by all runs and never
        exceeded: the run in progress when it is spent is cut.
    restart_strategy : str
        ``"ipop"`` (default; Auger & Hansen 2005: population doubled at each restart) or ``"bipop"``
        (Hansen 2009: large-population restarts interleaved with small-population, small-step-size runs
        that are not counted in ``restarts``), following pycma's ``fmin(bipop=True)`` rules.
    """

    sigma0: float = 0.3
    popsize: int | None = None
    x0: str = "random"
    restarts: int = 0
    restart_strategy: str = "ipop"

    def __post_init__(self):
        if not is_real(self.sigma0) or not 0.0 < self.sigma0 <= 1.0:
            raise ValueError(f"sigma0={self.sigma0!r}; allowed: a float in (0, 1] (fraction of the box)")
        if self.popsize is not None and (not is_int(self.popsize) or self.popsize < 2):
            raise ValueError(f"popsize={self.popsize!r}; allowed: None (pycma default) or an int >= 2")
        if self.x0 not in _X0_CHOICES:
            raise ValueError(f"x0={self.x0!r}; allowed: {list(_X0_CHOICES)}")
        if not is_int(self.restarts) or self.restarts < 0:
            raise ValueError(f"restarts={self.restarts!r}; allowed: an int >= 0")
        if self.restart_strategy not in _RESTART_STRATEGIES:
            raise ValueError(f"restart_strategy={self.restart_strategy!r}; allowed: {list(_RESTART_STRATEGIES)}")


class _BatchValues:
    """Per-point ``fun``/``constraints`` for ``cma.ConstrainedFitnessAL`` served from one evaluated batch.

    pycma's constraint wrapper calls ``constraints(x)`` then ``fun(x)`` point by point; the batch was already
    evaluated once (f and g together) by the shared wrapper, so these return the stored row ``i``.
    """

    def __init__(self):
        self.f = np.empty(0)
        self.g = np.empty((0, 0))
        self.i = 0

    def fun(self, _x) -> float:
        return float(self.f[self.i])

    def constraints(self, _x) -> list:
        return self.g[self.i].tolist()


def _silent_augmented_lagrangian(cma, dim: int):
    """pycma's ``AugmentedLagrangian`` without its data loggers.

    ``AugmentedLagrangian.__init__`` sets ``logging = 1`` and builds six file loggers, which create
    ``outcmaes/._outauglag*.logdata`` in the working directory at once (setting ``logging = 0`` afterwards, as
    pycma's docs do, stops the writing but not the files). This subclass builds them with ``logging = 0``:
    no loggers, nothing written; the algorithm is unchanged.
    """

    class SilentAugmentedLagrangian(cma.constraints_handler.AugmentedLagrangian):
        def _init_(self):
            self.logging = 0
            self.logger_mu_conditions = None
            super()._init_()

    return SilentAugmentedLagrangian(dim)


@register("cmaes")
class CMAES(Optimizer):
    """CMA-ES (Hansen & Ostermeier 2001) through pycma's ``cma.CMAEvolutionStrategy``.

    Runs in the unit cube ``[0, 1]^d`` (each box side normalised) with pycma's ``bounds=[0, 1]`` option, i.e.
    its default ``BoundTransform`` boundary handling, so every asked point is feasible; points are mapped
    affinely onto the box. All of pycma's strategy parameters are Hansen's defaults (``popsize`` =
    ``4 + floor(3 ln d)``, weights, learning rates); ``sigma0`` = 0.3 of the box, ``x0`` uniform from the seed.
    Randomness: pycma's ``randn`` option is bound to the run's Generator (so pycma never touches numpy's
    global random state; its ``seed`` option is then unused and set to ``nan``). Nothing is written or
    printed (``verbose=-9, verb_log=0, verb_disp=0``).

    Constraints: pycma's augmented Lagrangian ``cma.ConstrainedFitnessAL`` (Atamna, Auger & Hansen 2016-2020):
    CMA-ES ranks ``f + sum_i (lam_i g_i + mu_i g_i^2 / 2)`` (with ``g_i`` clipped at ``-lam_i / mu_i``) and the
    coefficients are adapted after every iteration (``update``); one instance per (re)start. ``res.x`` is the
    best feasible design evaluated (the shared wrapper's Deb rule), not pycma's ``xfavorite``.

    Restarts (option ``restarts > 0``): when pycma's termination criteria fire, a new run starts from a new
    ``x0`` with ``sigma0`` and a larger population, by pycma's ``fmin`` rules: IPOP doubles the population each
    restart (``popsize0 * 2**i``); BIPOP alternates that with small runs (population
    ``int(popsize0 * (2**i)**(u**2))``, step size ``sigma0 * 0.01**u``, ``maxiter`` at most half the
    evaluations of all large runs over the population) whenever the small runs have spent fewer evaluations
    than the large ones. pycma's ``fmin`` draws those ``u ~ U[0, 1)`` from numpy's global state, so this loop
    re-implements its rules with the run's Generator instead. Without restarts, if pycma stops before the
    budget is spent the run ends there and ``message`` names the criteria.
    """

    constraint_handling = "pycma's augmented Lagrangian (cma.ConstrainedFitnessAL)"

    Options = CMAESOptions

    def __init__(self, bounds, budget, rng, options):
        super().__init__(bounds, budget, rng, options)
        import cma  # lazily: importing it costs about a second (scipy.stats)

        self._cma = cma
        self.es = self._new_es(float(options.sigma0), options.popsize, None, budget)
        self._asked: list | None = None

    def _new_es(self, sigma: float, popsize: int | None, maxiter: int | None, maxfevals: int):
        x0 = self.rng.random(self.dim) if self.options.x0 == "random" else np.full(self.dim, 0.5)
        rng = self.rng
        opts = {
            "bounds": [0.0, 1.0],
            "randn": lambda *shape: rng.standard_normal(shape),
            "seed": np.nan,
            "verbose": -9,
            "verb_log": 0,
            "verb_disp": 0,
            "maxfevals": maxfevals,
        }
        if popsize is not None:
            opts["popsize"] = int(popsize)
        if maxiter is not None:
            opts["maxiter"] = int(maxiter)
        return self._cma.CMAEvolutionStrategy(x0, sigma, opts)

    def ask(self) -> np.ndarray:
        self._asked = self.es.ask()
        U = np.clip(np.array(self._asked, dtype=float), 0.0, 1.0)  # BoundTransform output is feasible;
        return unit_to_box(U, self.bounds)                          # clip only absorbs rounding

    def tell(self, X: np.ndarray, f: np.ndarray) -> None:
        self.es.tell(self._asked, [float(v) for v in f])

    def _run_once(self, objective) -> None:
        """Iterate the current ``self.es`` until pycma's termination criteria (or the budget) stop it."""
        if not objective.constrained:
            while not self.es.stop():
                X = self.ask()
                self.tell(X, objective(X))
            return
        batch = _BatchValues()
        cfun = self._cma.ConstrainedFitnessAL(batch.fun, batch.constraints, dimension=self.dim, archives=False)
        cfun._al = _silent_augmented_lagrangian(self._cma, self.dim)  # else it writes outcmaes/ in the cwd
        while not self.es.stop():
            X = self.ask()
            ev = objective.evaluate(X)
            batch.f, batch.g = ev.f, ev.g
            values = []
            for i, u in enumerate(self._asked):
                batch.i = i
                values.append(cfun(u))
            self.es.tell(self._asked, values)
            cfun.update(self.es)

    def run(self, objective) -> str | None:
        o = self.options
        bipop = o.restart_strategy == "bipop"
        popsize0 = self.es.popsize
        maxiter0 = float(self.es.opts["maxiter"])
        small_evals: list[int] = []
        large_evals: list[int] = []
        irun = runs_with_small = 0
        poptype = "small"  # pycma's fmin counts the first run with the small ones (BIPOP bookkeeping)
        stops = []
        while True:
            start = objective.nfev
            self._run_once(objective)
            stops.append(dict(self.es.stop()))
            (small_evals if poptype == "small" else large_evals).append(objective.nfev - start)
            irun += 1
            if irun - runs_with_small > o.restarts:
                break
            sigma = float(o.sigma0)
            maxiter = None
            if bipop and sum(small_evals) < max(1, sum(large_evals)):
                poptype = "small"
                runs_with_small += 1
                sigma *= 0.01 ** self.rng.uniform()
                multiplier = INCPOPSIZE ** (irun - runs_with_small)
                popsize = int(popsize0 * multiplier ** (self.rng.uniform() ** 2))
                maxiter = max(1, int(min(maxiter0, 0.5 * sum(large_evals) / popsize)))
            else:
                poptype = "large"
                popsize = popsize0 * INCPOPSIZE ** (irun - runs_with_small)
            self.es = self._new_es(sigma, popsize, maxiter, objective.remaining)
        if len(stops) == 1:
            return f"pycma stopped: {stops[0]}"
        return (f"pycma stopped after {len(stops) - 1} restart(s) ({o.restart_strategy}; "
                f"{runs_with_small} small): last {stops[-1]}")
