"""Robust design over a driver population: one seat for every driver mass of a distribution.

The ``"robust"`` problem wraps a base problem that has a driver-mass condition ``m`` (``"ride"`` by default, or
``"paper"``) and replaces each metric ``f(x; m)`` by a statistic over a mass distribution:

* ``mean``: ``E_m[f(x; m)]`` by Gaussian quadrature -- Gauss-Legendre on ``[lo, hi]`` for a uniform distribution,
  Gauss-Hermite for a normal one (``mean + sqrt(2) sd t_i``, weights ``w_i / sqrt(pi)``);
* ``worst``: ``max_m f(x; m)`` over the *mass grid*: ``worst_points`` equally spaced masses over the support
  (uniform: ``[lo, hi]``; normal: ``mean +- 3 sd``), ends included, together with the quadrature nodes.

Constraints are required for every driver: each constraint value is the max over the same masses (grid and
nodes). One robust evaluation of a design is ONE batched call of the base evaluator over ``n x (masses)`` rows
(per-row driver masses, :mod:`qcar_gym.problems.conditions`); an optimiser's ``nfev`` counts robust evaluations.

Accuracy (tested in ``tests/problems/test_robust.py`` on random designs of the ride problem, against a composite
Simpson rule over 2001 masses; for the normal, over mean +- 8 sd with the core evaluator): with the default 8
Gauss-Legendre nodes the mean of every ride metric is within :data:`QUADRATURE_RTOL` relative; with 5
Gauss-Hermite nodes (the default for ``normal``, mean 80 kg, sd 10 kg) within :data:`HERMITE_RTOL` of the normal
expectation. The grid max (13 masses by default) is a lower bound of the true max over the support: exact (to
rounding) when the metric is monotone in mass, where the max sits at an end of the grid -- the comfort metrics are,
over the tested designs --, and within :data:`WORST_RTOL` otherwise.

>>> import qcar_gym
>>> prob = qcar_gym.make_problem("robust", statistic="mean")
>>> prob.evaluate(prob.classic["lower"])["AW_seat_mean"].shape
(1,)
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from qcar_gym.problems.base import Problem
from qcar_gym.problems.conditions import MASS_RANGE, ConditionSpace
from qcar_gym.references.solver import CONSTRAINED_SOLVER_VERSION, ReferenceResult, constrained_metric_minimum

#: Relative accuracy of the default Gauss-Legendre mean (8 nodes) of every ride metric (tested).
QUADRATURE_RTOL = 1e-9
#: Relative accuracy of the default Gauss-Hermite mean (5 nodes, sd 10 kg) of every ride metric (tested).
HERMITE_RTOL = 1e-6
#: The default mass grid's max is within this relative distance of a dense max over the support (tested).
WORST_RTOL = 1e-4
#: Statistics of the robust objective.
STATISTICS: tuple[str, ...] = ("mean", "worst")
#: Version of the robust construction (enters the fingerprint: change it when quadrature or grid change).
ROBUST_VERSION = 1


@dataclass(frozen=True)
class MassDistribution:
    """A driver-mass distribution and how its statistics are computed.

    Attributes
    ----------
    kind : str
        ``"uniform"`` on ``[lo, hi]`` or ``"normal"`` with ``mean``, ``sd``.
    lo, hi : float
        Uniform support [kg], inside the mass range of the problems (``[50, 110]``).
    mean, sd : float
        Normal parameters [kg]; ``mean +- 3 sd`` and every quadrature node must lie in ``[50, 110]``.
    nodes : int
        Quadrature nodes (default: 8 Gauss-Legendre for uniform, 5 Gauss-Hermite for normal).
    worst_points : int
        Equally spaced masses of the worst-case / constraint grid over the support (ends included), >= 2.
    """

    kind: str = "uniform"
    lo: float = MASS_RANGE[0]
    hi: float = MASS_RANGE[1]
    mean: float = 80.0
    sd: float = 10.0
    nodes: int | None = None
    worst_points: int = 13

    def __post_init__(self) -> None:
        if self.kind not in ("uniform", "normal"):
            raise ValueError(f"mass distribution kind must be 'uniform' or 'normal', got {self.kind!r}")
        for name in ("lo", "hi", "mean", "sd"):
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)) \
                    or not math.isfinite(float(v)):
                raise ValueError(f"mass distribution {name} must be a finite number [kg], got {v!r}")
            object.__setattr__(self, name, float(v))
        if self.nodes is None:
            object.__setattr__(self, "nodes", 8 if self.kind == "uniform" else 5)
        for name, low in (("nodes", 1), ("worst_points", 2)):
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or v < low:
                raise ValueError(f"mass distribution {name} must be an integer >= {low}, got {v!r}")
        if self.kind == "uniform" and not (MASS_RANGE[0] <= self.lo < self.hi <= MASS_RANGE[1]):
            raise ValueError(f"uniform mass support [lo, hi] = [{self.lo}, {self.hi}] kg must satisfy "
                             f"{MASS_RANGE[0]} <= lo < hi <= {MASS_RANGE[1]} kg")
        if self.kind == "normal":
            if self.sd <= 0:
                raise ValueError(f"normal mass sd must be > 0 kg, got {self.sd!r}")
            lo, hi = self.support
            m, _ = self.quadrature()
            if lo < MASS_RANGE[0] or hi > MASS_RANGE[1] or m.min() < MASS_RANGE[0] or m.max() > MASS_RANGE[1]:
                raise ValueError(f"normal masses mean +- 3 sd = [{lo:g}, {hi:g}] kg and the {self.nodes} Gauss-Hermite "
                                 f"nodes [{m.min():g}, {m.max():g}] kg must lie in {list(MASS_RANGE)} kg: use a "
                                 f"smaller sd, fewer nodes or another mean")

    @property
    def expected_mass(self) -> float:
        """The distribution's mean driver mass [kg] (``(lo + hi) / 2`` uniform, ``mean`` normal)."""
        return 0.5 * (self.lo + self.hi) if self.kind == "uniform" else self.mean

    @property
    def support(self) -> tuple[float, float]:
        """Masses the worst case and the constraints range over [kg]."""
        if self.kind == "uniform":
            return self.lo, self.hi
        return self.mean - 3.0 * self.sd, self.mean + 3.0 * self.sd

    def quadrature(self) -> tuple[np.ndarray, np.ndarray]:
        """``(masses (q,), weights (q,))`` with weights summing to 1: ``E[f] ~ sum_i w_i f(m_i)``."""
        if self.kind == "uniform":
            t, w = np.polynomial.legendre.leggauss(self.nodes)
            return 0.5 * (self.lo + self.hi) + 0.5 * (self.hi - self.lo) * t, 0.5 * w
        t, w = np.polynomial.hermite.hermgauss(self.nodes)
        return self.mean + math.sqrt(2.0) * self.sd * t, w / math.sqrt(math.pi)

    def grid(self) -> np.ndarray:
        """The worst-case mass grid (``worst_points`` equally spaced over :attr:`support`) [kg]."""
        return np.linspace(*self.support, self.worst_points)

    def to_dict(self) -> dict:
        d = {"kind": self.kind, "nodes": self.nodes, "worst_points": self.worst_points}
        d.update({"lo": self.lo, "hi": self.hi} if self.kind == "uniform" else {"mean": self.mean, "sd": self.sd})
        return d


class RobustProblem(Problem):
    """A base problem's metrics as statistics over a driver-mass distribution (see the module docstring).

    Attributes
    ----------
    base : Problem
        The base problem (its own ``m`` is ignored: the mass comes from the distribution).
    distribution : MassDistribution
    statistic : str
        ``"mean"`` or ``"worst"``: what a base metric name means as an objective.
    metric_names : tuple of str
        ``<metric>_mean`` and ``<metric>_worst`` of every base metric.
    objective_names : tuple of str
        The default objective (explicit, e.g. ``AW_seat_mean``) first, then every explicit name; a base metric
        name is an alias read with :attr:`statistic`.
    constraint_names : tuple of str
        The base problem's (max over the masses).
    """

    name = "robust"

    def __init__(self, base: Problem, distribution: MassDistribution, statistic: str = "mean",
                 objective: str | None = None):
        if statistic not in STATISTICS:
            raise ValueError(f"statistic must be one of {list(STATISTICS)}, got {statistic!r}")
        space = base.condition_space
        if space is None or "m" not in space.names or isinstance(base, RobustProblem):
            raise ValueError(f"the base of a robust problem must be a problem with a driver-mass condition 'm', "
                             f"got problem {base.name!r}")
        self.base = base
        self.distribution = distribution
        self.statistic = statistic
        self._base_metrics = tuple(k for k in base.metric_names if k != "J_mixed")  # J_mixed needs per-mass ideals
        self.metric_names = tuple(f"{k}_{s}" for s in STATISTICS for k in self._base_metrics)
        self.aliases = {k: f"{k}_{statistic}" for k in self._base_metrics}
        self.objective_names = self.metric_names
        default = self.canonical(self._base_metrics[0] if objective is None else objective)
        self.objective_names = (default, *(k for k in self.metric_names if k != default))
        self.constraint_names = tuple(base.constraint_names)
        self.design_names, self.design_units = base.design_names, base.design_units
        rest = [i for i, k in enumerate(space.names) if k != "m"]
        self.condition_space = None if not rest else ConditionSpace(
            self.name, tuple(space.names[i] for i in rest), tuple(space.bounds[i] for i in rest),
            tuple(space.units[i] for i in rest))
        mq, wq = distribution.quadrature()
        self.masses = np.concatenate([mq, distribution.grid()])  # every mass evaluated per design
        self.weights = wq

    def __repr__(self) -> str:
        return (f"RobustProblem(base={self.base!r}, distribution={self.distribution!r}, "
                f"statistic={self.statistic!r})")

    bounds = property(lambda self: self.base.bounds)
    params = property(lambda self: self.base.params)
    classic = property(lambda self: self.base.classic)

    @property
    def units(self) -> dict[str, str]:
        u = self.base.units
        return {**{f"{k}_{s}": u.get(k, "") for s in STATISTICS for k in self._base_metrics},
                **{k: u.get(k, "") for k in self.constraint_names}}

    def validate(self, X) -> np.ndarray:
        return self.base.validate(X)

    # Identity, configuration and conditions --------------------------------------------------------------------
    def _fingerprint_payload(self) -> dict:
        return {"problem": "robust", "base": self.base.fingerprint(), "distribution": self.distribution.to_dict(),
                "statistic": self.statistic, "objective": self.default_objective, "robust": ROBUST_VERSION,
                "solver": CONSTRAINED_SOLVER_VERSION}

    def to_config(self) -> dict:
        base = {k: v for k, v in self.base.to_config().items() if k != "m"}
        return {"base": self.base.name, "objective": self.default_objective, "statistic": self.statistic,
                "distribution": self.distribution.to_dict(), **base}

    def describe(self) -> str:
        d = self.distribution
        dist = (f"uniform on [{d.lo:g}, {d.hi:g}] kg" if d.kind == "uniform"
                else f"normal, mean {d.mean:g} kg, sd {d.sd:g} kg")
        cons = " (its constraints hold for every driver)" if self.constraint_names else ""
        return (f"robust problem: objective {self.default_objective} over driver masses {dist} ({d.nodes} "
                f"quadrature nodes, {d.worst_points}-mass worst-case grid), base {self.base.describe()}{cons}")

    @property
    def conditions(self) -> dict[str, Any]:
        """The base problem's conditions except the driver mass, which the distribution integrates out."""
        return {k: v for k, v in self.base.conditions.items() if k != "m"}

    def _with_conditions(self, conditions: dict[str, Any]) -> "RobustProblem":
        return RobustProblem(self.base.with_conditions(**conditions), self.distribution, self.statistic,
                             self.default_objective)

    # Evaluation ---------------------------------------------------------------------------------------------
    def per_mass(self, X, masses=None) -> dict[str, np.ndarray]:
        """Every base metric and constraint of designs ``X`` (n, d) at each mass, ``(n, q)`` arrays (one batched
        call); ``masses`` default :attr:`masses` (quadrature nodes then the worst-case grid)."""
        X = self.validate(X)
        M = self.masses if masses is None else np.asarray(masses, dtype=float)
        n, q = X.shape[0], M.size
        keys = (*self._base_metrics, *self.constraint_names)
        out: dict[str, list] = {}
        chunk = max(1, 65536 // q)  # bounded memory on large batches (the reference solver's grid)
        for s in range(0, n, chunk):
            Xs = X[s:s + chunk]
            rows = np.repeat(Xs, q, axis=0)
            m = self.base.values(rows, {"m": np.tile(M, Xs.shape[0])}, keys)
            for k in keys:
                out.setdefault(k, []).append(np.asarray(m[k], dtype=float).reshape(Xs.shape[0], q))
        return {k: np.concatenate(v, axis=0) for k, v in out.items()}

    def _evaluate(self, X, conditions, names) -> dict[str, np.ndarray]:
        if conditions is not None:  # per-row conditions (the base's, but its mass): one evaluation per distinct one
            keys = list(zip(*(conditions[k].tolist() for k in self.condition_space.names)))
            out: dict[str, np.ndarray] = {}
            for key in dict.fromkeys(keys):
                rows = np.array([k == key for k in keys])
                part = self.with_conditions(**dict(zip(self.condition_space.names, key)))._evaluate(X[rows], None, names)
                for k, v in part.items():
                    out.setdefault(k, np.empty(X.shape[0]))[rows] = v
            return out
        pm = self.per_mass(X)
        nq = self.weights.size
        out = {}
        for k in self._base_metrics:
            out[f"{k}_mean"] = pm[k][:, :nq] @ self.weights
        for k in self._base_metrics:
            out[f"{k}_worst"] = pm[k].max(axis=1)
        for k in self.constraint_names:
            out[k] = pm[k].max(axis=1)
        return out

    metrics = Problem.evaluate

    def canonical_objective(self, name: str) -> str:
        """The explicit name of objective ``name`` (``"AW_seat"`` -> ``"AW_seat_mean"``): :meth:`canonical`."""
        return self.canonical(name)

    # Layers above -------------------------------------------------------------------------------------------
    def mean_mass_problem(self) -> Problem:
        """The base problem at the distribution's mean driver mass."""
        return self.base.with_conditions(m=self.distribution.expected_mass)

    def observation(self) -> np.ndarray:
        """The base problem's observation at the distribution's mean driver mass."""
        return self.mean_mass_problem().observation()

    @property
    def observation_names(self) -> tuple[str, ...]:
        return self.base.observation_names

    def observation_high(self) -> np.ndarray:
        return self.base.observation_high()

    def response_problem(self) -> Problem:
        return self.mean_mass_problem()

    def named_designs(self) -> dict[str, np.ndarray]:
        return self.base.named_designs()

    @classmethod
    def report_section(cls, entries):
        from qcar_gym.problems.robust.report import robust_section

        return robust_section(entries)

    # Reference ----------------------------------------------------------------------------------------------
    def _solve_reference(self, objective: str) -> ReferenceResult:
        """Best (feasible for every driver) design by the constrained reference solver."""
        return self.solve_reference(objective)

    def solve_reference(self, name: str, **kwargs) -> ReferenceResult:
        """Run the constrained reference solver now, ignoring the memo."""
        fn = lambda X: self.values(X)  # noqa: E731 - the solver's batched metrics
        return constrained_metric_minimum(fn, self.canonical(name), self.constraint_names, self.bounds, **kwargs)


def make_robust_problem(base: str = "ride", objective: str | None = None, statistic: str = "mean",
                        distribution: "str | dict | MassDistribution" = "uniform", **base_kwargs) -> RobustProblem:
    """The robust problem over a driver-mass distribution.

    Parameters
    ----------
    base : str
        A registered problem with a driver-mass condition ``m`` (``"ride"``, ``"paper"``).
    objective : str, optional
        Default objective (a base metric, read with ``statistic``, or an explicit ``<metric>_mean`` /
        ``<metric>_worst``; default the base's first metric: ``AW_seat`` on ride, ``HA`` on paper).
    statistic : str
        ``"mean"`` or ``"worst"``.
    distribution : str, dict or MassDistribution
        ``"uniform"`` (on [50, 110] kg, 8 Gauss-Legendre nodes), ``"normal"`` (mean 80, sd 10 kg, 5 Gauss-Hermite
        nodes), a table of :class:`MassDistribution` fields, or a :class:`MassDistribution`.
    **base_kwargs
        Keywords of the base problem (``road_class=``, ``speed=``, ``s_max=``, Params overrides except ``m``).
    """
    from qcar_gym.problems.registry import make_problem

    if not isinstance(base, str):
        raise ValueError(f"base must be the name of a registered problem with a mass condition, got {base!r}")
    if "m" in base_kwargs:
        raise ValueError("m is not a keyword of the robust problem: the driver mass comes from distribution=")
    if isinstance(distribution, str):
        distribution = MassDistribution(kind=distribution)
    elif isinstance(distribution, dict):
        fields = [f.name for f in dataclasses.fields(MassDistribution)]
        unknown = sorted(set(distribution) - set(fields))
        if unknown:
            raise ValueError(f"unknown distribution key(s) {unknown}; allowed: {fields}")
        distribution = MassDistribution(**distribution)
    if not isinstance(distribution, MassDistribution):
        raise ValueError(f"distribution must be 'uniform', 'normal', a table of {MassDistribution.__name__} fields "
                         f"or a MassDistribution, got {distribution!r}")
    return RobustProblem(make_problem(base, **base_kwargs), distribution, statistic, objective)


__all__ = ["HERMITE_RTOL", "QUADRATURE_RTOL", "STATISTICS", "WORST_RTOL", "MassDistribution", "RobustProblem",
           "make_robust_problem"]
