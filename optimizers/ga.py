"""``ga``: Goldberg's simple genetic algorithm, as the paper (Gündoğdu 2007) used it."""

from __future__ import annotations

import dataclasses
import numbers

import numpy as np

from .base import Optimizer
from .checks import is_int, is_real
from .feasibility import deb_order, deb_scalar
from .ga_operators import (
    MAX_BITS,
    bit_flip_mutation,
    decode,
    minimisation_fitness,
    roulette_select,
    single_point_crossover,
)
from .registry import register

#: Presets. ``paper``: the reading of the paper in docs/model.md (30 bits/parameter, P_c 0.1, P_m 0.02; its population
#: size is lost, Goldberg's 30 is used). ``goldberg``: Goldberg's (1989) SGA example settings (population 30,
#: P_c 0.6) with his mutation rule P_m = 1/L: his 0.0333 is 1/L for *his* 30-bit string; here a string is
#: L = d * bits = 120 bits on the paper's 4-D problem, so P_m = 1/120 ~ 0.0083 (one flip per string on
#: average, as in his example). ``matlab``: a reading of MATLAB ``ga``'s documented defaults (Global
#: Optimization Toolbox, ``optimoptions('ga')``): PopulationSize 50 (for <= 5 variables; 200 above),
#: EliteCount ceil(0.05 * PopulationSize) = 3, CrossoverFraction 0.8 (here P_c = 0.8: the expected fraction of
#: non-elite children made by crossover), with 30 bits/parameter and P_m = 1/L. It is not MATLAB's operator
#: set: MATLAB's ``ga`` is real-coded with rank fitness scaling (``fitscalingrank``), stochastic uniform
#: selection (``selectionstochunif``), scattered crossover (``crossoverscattered``) and Gaussian /
#: adaptive-feasible mutation of the 20 % mutation children only; this binary GA keeps Goldberg's linear
#: fitness, roulette wheel, single-point crossover and bit-flip mutation of every child. ``"1/L"`` as
#: ``p_mutation`` resolves to ``1 / (d * bits)`` once the dimension is known.
GA_PRESETS: dict[str, dict] = {
    "paper": {"population": 30, "bits": 30, "p_crossover": 0.1, "p_mutation": 0.02, "elitism": 0},
    "goldberg": {"population": 30, "bits": 30, "p_crossover": 0.6, "p_mutation": "1/L", "elitism": 0},
    "matlab": {"population": 50, "bits": 30, "p_crossover": 0.8, "p_mutation": "1/L", "elitism": 3},
}
#: The ``p_mutation`` value meaning one over the string length ``L = d * bits``.
ONE_OVER_L = "1/L"


@dataclasses.dataclass(frozen=True)
class GAOptions:
    """Options of ``ga``; ``None`` fields take the preset's value.

    Attributes
    ----------
    preset : str
        ``"paper"`` (default), ``"goldberg"`` or ``"matlab"``, see :data:`GA_PRESETS`.
    population : int
        Population size (even or odd, >= 2).
    bits : int
        Bits per parameter (1 .. 52).
    p_crossover, p_mutation : float
        Crossover probability per pair and flip probability per bit, in [0, 1]; ``p_mutation="1/L"`` is
        ``1 / (d * bits)``.
    elitism : int
        Best individuals copied unchanged (and not re-evaluated) into the next generation; 0 (presets
        ``paper``, ``goldberg``) is Goldberg's simple GA, 3 in preset ``matlab``.
    fitness_offset : float
        ``offset`` of :func:`~optimizers.ga_operators.minimisation_fitness` (default 0.01: the worst individual
        keeps a 1 %-of-spread slice of the wheel).
    """

    preset: str = "paper"
    population: int | None = None
    bits: int | None = None
    p_crossover: float | None = None
    p_mutation: float | str | None = None
    elitism: int | None = None
    fitness_offset: float = 0.01

    def __post_init__(self):
        if self.preset not in GA_PRESETS:
            raise ValueError(f"preset={self.preset!r}; allowed: {list(GA_PRESETS)}")
        for key, value in GA_PRESETS[self.preset].items():
            if getattr(self, key) is None:
                object.__setattr__(self, key, value)
        if not is_int(self.population) or self.population < 2:
            raise ValueError(f"population={self.population!r}; allowed: an int >= 2")
        if not is_int(self.bits) or not 1 <= self.bits <= MAX_BITS:
            raise ValueError(f"bits={self.bits!r}; allowed: an int in 1 .. {MAX_BITS}")
        for key in ("p_crossover", "p_mutation"):
            v = getattr(self, key)
            if key == "p_mutation" and v == ONE_OVER_L:
                continue
            if not is_real(v) or not 0.0 <= v <= 1.0:
                raise ValueError(f"{key}={v!r}; allowed: a probability in [0, 1]"
                                 + (f" or {ONE_OVER_L!r}" if key == "p_mutation" else ""))
        if not is_int(self.elitism) or not 0 <= self.elitism < self.population:
            raise ValueError(f"elitism={self.elitism!r}; allowed: an int in 0 .. population-1 "
                             f"({self.population - 1})")
        if not isinstance(self.fitness_offset, numbers.Real) or not 0.0 <= self.fitness_offset < np.inf \
                or isinstance(self.fitness_offset, bool):
            raise ValueError(f"fitness_offset={self.fitness_offset!r}; allowed: a finite float >= 0")


@register("ga")
class GeneticAlgorithm(Optimizer):
    """Goldberg's (1989) simple GA on binary strings, as used by Gündoğdu (2007).

    Each parameter is a ``bits``-bit plain binary gene decoded onto ``2**bits`` equally spaced levels of its
    interval (both bounds included). Generation loop: evaluate, fitness for minimisation
    ``g = f_max - f + offset * (f_max - f_min)`` (Goldberg's ``C_max - f`` with ``C_max`` the population's
    worst; all-equal populations select uniformly), roulette-wheel selection of parents, single-point
    crossover of consecutive pairs with probability ``p_crossover``, bit-flip mutation with probability
    ``p_mutation`` per bit, optional elitism. The initial population is uniform random bits.

    Defaults: preset ``"paper"`` = 30 bits/parameter, P_c 0.1, P_m 0.02 (the reading of the paper in docs/model.md),
    population 30 (lost in the paper; Goldberg's SGA value). Preset ``"goldberg"``: population 30,
    P_c 0.6, P_m = 1/L (Goldberg 1989's SGA example and mutation rule; 1/120 ~ 0.0083 for 4 x 30 bits).
    Preset ``"matlab"``: a reading of MATLAB ``ga``'s defaults (population 50, 3 elites, P_c 0.8, P_m = 1/L;
    see :data:`GA_PRESETS` for what differs). Explicit options override the preset. The resolved flip
    probability is :attr:`p_mutation`.

    Constraints: Deb's (2000) rule (:mod:`optimizers.feasibility`). The roulette wheel spins on Deb's
    penalty-free scalar of the population (``f`` if feasible, worst feasible ``f`` of the population plus the
    total violation if not), turned into fitness as above; elites are the best by Deb's rule.
    """

    constraint_handling = "Deb's feasibility rule in selection (penalty-free scalar) and elitism"

    Options = GAOptions

    def __init__(self, bounds, budget, rng, options):
        super().__init__(bounds, budget, rng, options)
        o = options
        self._length = self.dim * o.bits
        #: Flip probability per bit actually used (``"1/L"`` resolved).
        self.p_mutation = 1.0 / self._length if o.p_mutation == ONE_OVER_L else float(o.p_mutation)
        self._pop = rng.integers(0, 2, size=(o.population, self._length), dtype=np.uint8)
        self._f = np.full(o.population, np.nan)
        self._v = np.zeros(o.population)  # total constraint violation of each individual (0 unconstrained)
        self._n_kept = 0  # leading individuals (elites) whose value is known and not re-evaluated
        self.generation = 0

    def ask(self) -> np.ndarray:
        return decode(self._pop[self._n_kept:], self.bounds, self.options.bits)

    def run(self, objective) -> str | None:
        """The ask/tell loop; with constraints ``tell`` also gets each design's total violation."""
        while True:
            X = self.ask()
            ev = objective.evaluate(X)  # raises BudgetExhausted when the budget is spent
            self.tell(X, ev.f, ev.violation)

    def tell(self, X: np.ndarray, f: np.ndarray, violation: np.ndarray | None = None) -> None:
        o = self.options
        self._f[self._n_kept:] = f
        self._v[self._n_kept:] = 0.0 if violation is None else violation
        order = deb_order(self._f, self._v)  # == argsort(f, stable) when every individual is feasible
        elites = self._pop[order[: o.elitism]]
        elite_f = self._f[order[: o.elitism]]
        elite_v = self._v[order[: o.elitism]]
        n_children = o.population - o.elitism
        fitness = minimisation_fitness(deb_scalar(self._f, self._v), o.fitness_offset)
        parents = self._pop[roulette_select(fitness, n_children, self.rng)]
        children = bit_flip_mutation(single_point_crossover(parents, o.p_crossover, self.rng),
                                     self.p_mutation, self.rng)
        self._pop = np.concatenate([elites, children])
        self._f = np.concatenate([elite_f, np.full(n_children, np.nan)])
        self._v = np.concatenate([elite_v, np.zeros(n_children)])
        self._n_kept = o.elitism
        self.generation += 1
