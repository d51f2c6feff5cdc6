"""``de``: scipy's differential evolution, run until the budget stops it."""

from __future__ import annotations

import dataclasses
import numbers

import numpy as np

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

    Constraints: scipy's ``NonlinearConstraint(g, -inf, 0)`` (vectorised: scipy calls it with ``(d, S)`` and
    wants ``(k, S)``), i.e. Lampinen's (2002) selection: feasible beats infeasible, among feasible lower ``f``,
    an infeasible trial replaces an infeasible target only if no constraint is violated more. scipy calls
    the constraint on a whole generation first and then ``f`` on its feasible members only; here the
    constraint call evaluates ``f`` and ``g`` together through the shared wrapper (one evaluation per design)
    and the following ``f`` call is answered from those values, so nothing is evaluated or counted twice.

    Errors raised by the objective (or the constraints) come out as they are: scipy turns a ``TypeError`` or
    ``ValueError`` of a vectorised objective into a ``RuntimeError`` about "map-like callables", so they are
    carried through scipy and re-raised.
    """

    constraint_handling = "scipy's NonlinearConstraint (Lampinen's feasibility rule)"

    Options = DEOptions

    def run(self, objective) -> str | None:
        o = self.options
        # f and g of the designs of the last constraint call, keyed by their unit coordinates
        seen: dict[bytes, tuple[float, np.ndarray]] = {}

        def to_box(U_T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            U = np.atleast_2d(np.asarray(U_T, dtype=float).T)
            return U, unit_to_box(U, self.bounds)

        def f_unit(U_T: np.ndarray) -> np.ndarray:
            U, X = to_box(U_T)
            if not objective.constrained:
                return _carried(objective, X)
            known = [seen.get(u.tobytes()) for u in U]
            if all(v is not None for v in known):
                return np.array([v[0] for v in known], dtype=float)
            return _carried(objective, X)  # not met in scipy 1.15-1.17: f follows g on the same designs

        def g_unit(U_T: np.ndarray) -> np.ndarray:
            # scipy first probes the constraint at one design (population[0], a (d,) array) to learn k, then
            # calls it on whole generations (d, S) -> (k, S); a design of the previous call is served again
            # (the probed one comes back in the initial population) so that it is evaluated once.
            U, X = to_box(U_T)
            keys = [u.tobytes() for u in U]
            new = [i for i, key in enumerate(keys) if key not in seen]
            if new:
                ev = _carried(objective.evaluate, X[new])
                fresh = {keys[i]: (float(ev.f[j]), ev.g[j]) for j, i in enumerate(new)}
            else:
                fresh = {}
            values = [seen.get(key) or fresh[key] for key in keys]
            seen.clear()
            seen.update(zip(keys, values))
            G = np.stack([v[1] for v in values])
            return G[0] if np.ndim(U_T) == 1 else G.T

        from scipy.optimize import NonlinearConstraint, differential_evolution  # lazily: 0.5 s of every import

        constraints = ()
        if objective.constrained:
            constraints = (NonlinearConstraint(g_unit, -np.inf, 0.0),)
        try:
            res = differential_evolution(
                f_unit, [(0.0, 1.0)] * self.dim, strategy=o.strategy, maxiter=self.budget + 1,
                popsize=o.popsize, tol=0.0, atol=0.0, mutation=o.mutation, recombination=o.recombination,
                rng=self.rng, polish=False, init=o.init, updating="deferred", vectorized=True,
                constraints=constraints)
        except _CarriedError as carried:
            raise carried.error.with_traceback(carried.error.__traceback__) from None
        return f"scipy DE stopped before the budget: {res.message}"


class _CarriedError(Exception):
    """Carries the objective's own exception through scipy, which rewraps ``TypeError``/``ValueError``."""

    def __init__(self, error: BaseException):
        super().__init__(repr(error))
        self.error = error


def _carried(fn, X):
    """``fn(X)``, with any exception except the budget's stop carried through scipy in a ``_CarriedError``."""
    from .budget import BudgetExhausted

    try:
        return fn(X)
    except BudgetExhausted:
        raise
    except Exception as error:  # noqa: BLE001 - re-raised unchanged by DifferentialEvolution.run
        raise _CarriedError(error) from None
