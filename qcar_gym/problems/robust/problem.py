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

Accuracy (measured by ``tests/test_robust.py`` on 20 random designs of the ride problem, against a composite
Simpson rule over 2001 masses; for the normal, over mean +- 8 sd with the core evaluator): with the default 8
Gauss-Legendre nodes the mean of every ride metric is within :data:`QUADRATURE_RTOL` (1e-9; measured 7e-12, the
Simpson rule's own error) relative, 5 nodes give 1.5e-8 and 4 nodes 6e-7; with 5 Gauss-Hermite nodes (the default
for ``normal``, mean 80 kg, sd 10 kg) within :data:`HERMITE_RTOL` (1e-6; measured 2e-8) of the normal expectation.
The grid max (13 masses by default) is a lower bound of the true max over the support: exact (to rounding) when
the metric is monotone in mass, where the max sits at an end of the grid -- the comfort metrics are, over the
tested designs --, and within :data:`WORST_RTOL` (1e-4; measured 1.3e-5 on ``SD_rms``, 6e-7 m absolute on the
rattle constraint) otherwise.

>>> import qcar_gym
>>> prob = qcar_gym.make_problem("robust", statistic="mean")
>>> prob.evaluate(prob.classic["lower"])["AW_seat_mean"].shape
(1,)
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from qcar_gym.problems.conditions import MASS_RANGE, condition_space
from qcar_gym.model.state_space import as_designs
from qcar_gym.problems.penalty import exact_penalty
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


class RobustProblem:
    """A base problem's metrics as statistics over a driver-mass distribution (see the module docstring).

    Attributes
    ----------
    base : problem
        The base problem (its own ``m`` is ignored: the mass comes from the distribution).
    distribution : MassDistribution
    statistic : str
        ``"mean"`` or ``"worst"``: what :meth:`objective` of a base metric name returns.
    metric_names : tuple of str
        ``<metric>_mean`` and ``<metric>_worst`` of every base metric.
    objective_names : tuple of str
        The base metric names (with :attr:`statistic`) and every name of :attr:`metric_names`.
    constraint_names : tuple of str
        The base problem's (max over the masses).
    """

    problem_name = "robust"

    def __init__(self, base, distribution: MassDistribution, statistic: str = "mean", objective: str | None = None):
        if statistic not in STATISTICS:
            raise ValueError(f"statistic must be one of {list(STATISTICS)}, got {statistic!r}")
        if "m" not in condition_space(base.problem_name).names:
            raise ValueError(f"base problem {base.problem_name!r} has no driver-mass condition 'm'")
        self.base = base
        self.distribution = distribution
        self.statistic = statistic
        self._base_metrics = tuple(k for k in base.metric_names if k != "J_mixed")  # J_mixed needs per-mass ideals
        if objective is None:
            objective = self._base_metrics[0]
        self.default_objective = objective
        self.metric_names = tuple(f"{k}_{s}" for s in STATISTICS for k in self._base_metrics)
        self.objective_names = (*self._base_metrics, *self.metric_names)
        self.constraint_names = tuple(base.constraint_names)
        self._key(objective)
        mq, wq = distribution.quadrature()
        self.masses = np.concatenate([mq, distribution.grid()])  # every mass evaluated per design
        self.weights = wq
        self._last: tuple[np.ndarray, dict] | None = None

    def __repr__(self) -> str:
        return (f"RobustProblem(base={self.base!r}, distribution={self.distribution!r}, "
                f"statistic={self.statistic!r})")

    names = property(lambda self: self.base.names)
    bounds = property(lambda self: self.base.bounds)
    params = property(lambda self: self.base.params)
    classic = property(lambda self: self.base.classic)

    @property
    def units(self) -> dict[str, str]:
        u = getattr(self.base, "units", {})
        return {**{f"{k}_{s}": u.get(k, "") for s in STATISTICS for k in self._base_metrics},
                **{k: u.get(k, "") for k in self.constraint_names}}

    # Evaluation ---------------------------------------------------------------------------------
    def per_mass(self, X, masses=None) -> dict[str, np.ndarray]:
        """Every base metric and constraint of designs ``X`` (n, 4) at each mass, ``(n, q)`` arrays (one batched
        call); ``masses`` default :attr:`masses` (quadrature nodes then the worst-case grid)."""
        X = as_designs(X, self.params)
        M = self.masses if masses is None else np.asarray(masses, dtype=float)
        n, q = X.shape[0], M.size
        out: dict[str, list] = {}
        chunk = max(1, 65536 // q)  # bounded memory on large batches (the reference solver's grid)
        for s in range(0, n, chunk):
            Xs = X[s:s + chunk]
            rows = np.repeat(Xs, q, axis=0)
            cond = {"m": np.tile(M, Xs.shape[0])}
            m = self.base.metrics(rows, conditions=cond)
            if self.constraint_names:
                m = {**m, **self.base.constraints(rows, conditions=cond)}
            for k in (*self._base_metrics, *self.constraint_names):
                out.setdefault(k, []).append(np.asarray(m[k], dtype=float).reshape(Xs.shape[0], q))
        return {k: np.concatenate(v, axis=0) for k, v in out.items()}

    def _all(self, X) -> dict[str, np.ndarray]:
        X = as_designs(X, self.params)
        last = self._last
        if last is not None and last[0].shape == X.shape and np.array_equal(last[0], X):
            return last[1]
        pm = self.per_mass(X)
        nq = self.weights.size
        out = {}
        for k in self._base_metrics:
            out[f"{k}_mean"] = pm[k][:, :nq] @ self.weights
        for k in self._base_metrics:
            out[f"{k}_worst"] = pm[k].max(axis=1)
        for k in self.constraint_names:
            out[k] = pm[k].max(axis=1)
        for v in out.values():
            v.setflags(write=False)
        self._last = (X.copy(), out)
        return out

    def evaluate(self, X) -> dict[str, np.ndarray]:
        """``<metric>_mean`` and ``<metric>_worst`` of every base metric for designs ``X`` (n, 4), each (n,)."""
        m = self._all(X)
        return {k: m[k].copy() for k in self.metric_names}

    metrics = evaluate

    def constraints(self, X) -> dict[str, np.ndarray]:
        """Each base constraint's max over the masses (``<= 0``: feasible for every driver); ``{}`` without."""
        m = self._all(X)
        return {k: m[k].copy() for k in self.constraint_names}

    def constraint_function(self) -> Callable[[np.ndarray], np.ndarray] | None:
        """Batched ``g(X) -> (n, k)`` (columns :attr:`constraint_names`), or ``None`` when unconstrained."""
        if not self.constraint_names:
            return None
        return lambda X: np.column_stack([self._all(X)[k] for k in self.constraint_names])

    def violation(self, X) -> np.ndarray:
        """Total violation ``sum_j max(g_j, 0)`` (n,) (zeros when unconstrained)."""
        g = self.constraint_function()
        X = as_designs(X, self.params)
        return np.zeros(X.shape[0]) if g is None else np.maximum(g(X), 0.0).sum(axis=1)

    def canonical_objective(self, name: str) -> str:
        """The explicit name of objective ``name``: a base metric gets this problem's statistic (``"AW_seat"`` ->
        ``"AW_seat_mean"``), an explicit one is returned as is; ``ValueError`` for an unknown name."""
        return self._key(name)

    def _key(self, name: str) -> str:
        if name not in self.objective_names:
            raise ValueError(f"unknown objective {name!r} for the robust problem; available: {list(self.objective_names)}")
        return name if name in self.metric_names else f"{name}_{self.statistic}"

    def objective(self, name: str | None = None) -> Callable[[np.ndarray], np.ndarray]:
        """Batched ``f(X) -> (n,)``: a base metric name gives its :attr:`statistic`; ``<metric>_mean`` /
        ``<metric>_worst`` name one explicitly. Default: the problem's objective."""
        key = self._key(self.default_objective if name is None else name)
        return lambda X: self._all(X)[key].copy()

    def objectives(self, names) -> Callable[[np.ndarray], np.ndarray]:
        """Batched ``F(X) -> (n, k)``: the named objectives (as :meth:`objective` reads them) as columns of one
        evaluation over the masses."""
        keys = [self._key(n) for n in ([names] if isinstance(names, str) else list(names))]
        if not keys:
            raise ValueError("names must name at least one objective, got an empty sequence")
        return lambda X: np.column_stack([self._all(X)[k] for k in keys])

    @property
    def conditions(self) -> dict:
        """The base problem's conditions except the driver mass, which the distribution integrates out."""
        return {k: v for k, v in self.base.conditions.items() if k != "m"}

    # Reference -------------------------------------------------------------------------------------
    def reference(self, name: str | None = None) -> ReferenceResult:
        """Best (feasible for every driver) design of an objective by the project's deterministic constrained
        reference solver (:func:`qcar_gym.references.solver.constrained_reference_minimum`); solved once per fingerprint
        in this process, or taken from references imported with :func:`qcar_gym.problems.paper.problem.import_references` (as
        ``qcar bench`` shares them with its workers), under the explicit (``AW_seat_mean``) or the short name."""
        from qcar_gym.problems.paper.problem import known_reference, remember_reference

        name = self.default_objective if name is None else name
        key = self._key(name)
        fp = self.fingerprint()
        res = known_reference(fp, key)
        if res is None:
            res = known_reference(fp, name)
        if res is None:
            res = self.solve_reference(key)
        return remember_reference(fp, key, res)

    def default_penalty(self, name: str | None = None) -> float:
        """The default weight ``P`` of the total violation in ``f + P v`` (the design env's reward) for objective
        ``name`` (default: the problem's): the project's one exact-penalty rule, :func:`qcar_gym.problems.penalty.
        exact_penalty`, on this problem's robust objective and its max-over-masses constraints (``P = 10 max(r,
        s)`` over a 7^4 grid of the box, ``f*`` from :meth:`reference`); ``0.0`` without constraints (base
        ``"paper"``). Costs the reference solve and 2 401 robust evaluations; memoised."""
        return exact_penalty(self, self._key(self.default_objective if name is None else name))

    def solve_reference(self, name: str, **kwargs) -> ReferenceResult:
        """Run the reference solver now (ignoring the memo)."""
        return constrained_metric_minimum(self._all, self._key(name), self.constraint_names, self.bounds, **kwargs)

    def fingerprint(self) -> str:
        """Hash of the base problem, distribution, statistic and versions."""
        return self._fingerprint

    @functools.cached_property
    def _fingerprint(self) -> str:
        payload = json.dumps({"problem": "robust", "base": self.base.fingerprint(),
                              "distribution": self.distribution.to_dict(), "statistic": self.statistic,
                              "objective": self.default_objective, "robust": ROBUST_VERSION,
                              "solver": CONSTRAINED_SOLVER_VERSION}, sort_keys=True)
        return hashlib.sha256(payload.encode()).hexdigest()[:16]


def make_robust_problem(base: str = "ride", objective: str | None = None, statistic: str = "mean",
                        distribution: str | MassDistribution = "uniform", **base_kwargs) -> RobustProblem:
    """The robust problem over a driver-mass distribution.

    Parameters
    ----------
    base : str
        A registered problem with a mass condition (``"ride"``, ``"paper"``).
    objective : str, optional
        Default objective (a base metric; default ``AW_seat`` on ride, ``HA`` on paper).
    statistic : str
        ``"mean"`` or ``"worst"``.
    distribution : str or MassDistribution
        ``"uniform"`` (on [50, 110] kg, 8 Gauss-Legendre nodes), ``"normal"`` (mean 80, sd 10 kg, 5 Gauss-Hermite
        nodes) or a :class:`MassDistribution`.
    **base_kwargs
        Keywords of the base problem (``road_class=``, ``speed=``, ``s_max=``, Params overrides except ``m``).
    """
    from qcar_gym.problems.registry import make_problem

    if not isinstance(base, str) or base == "robust":
        raise ValueError(f"base must be the name of a registered problem with a mass condition, got {base!r}")
    if "m" in base_kwargs:
        raise ValueError("m is not a keyword of the robust problem: the driver mass comes from distribution=")
    if isinstance(distribution, str):
        distribution = MassDistribution(kind=distribution)
    if not isinstance(distribution, MassDistribution):
        raise ValueError(f"distribution must be 'uniform', 'normal' or a MassDistribution, got {distribution!r}")
    return RobustProblem(make_problem(base, **base_kwargs), distribution, statistic, objective)


# The price of robustness -----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PriceOfRobustness:
    """The robust designs evaluated at each mass against that mass's own optimum.

    Attributes
    ----------
    objective : str
        The base metric.
    masses : ndarray (k,)
        Masses of the table [kg].
    optimum : ndarray (k,)
        Each mass's own best feasible value ``f*(m)``.
    designs : dict
        ``label -> x (4,)``: ``mean`` and ``worst`` (the robust optima) and ``nominal`` (the optimum at the base
        problem's own mass).
    values : dict
        ``label -> (k,)``: the design's metric at each mass.
    feasible : dict
        ``label -> (k,) bool``: whether the design meets the constraints at each mass.
    """

    objective: str
    masses: np.ndarray
    optimum: np.ndarray
    designs: dict
    values: dict
    feasible: dict
    nominal_mass: float

    def excess(self, label: str) -> np.ndarray:
        """Relative excess ``f(x_label; m) / f*(m) - 1`` at each mass."""
        return self.values[label] / self.optimum - 1.0

    def to_rows(self) -> list[dict]:
        rows = []
        for i, m in enumerate(self.masses):
            row = {"m": float(m), "optimum": float(self.optimum[i])}
            for lab in self.designs:
                row[lab] = float(self.values[lab][i])
                row[f"{lab}_excess"] = float(self.excess(lab)[i])
                row[f"{lab}_feasible"] = bool(self.feasible[lab][i])
            rows.append(row)
        return rows


def price_of_robustness(objective: str = "AW_seat", masses=None, base: str = "ride",
                        distribution: str | MassDistribution = "uniform", **base_kwargs) -> PriceOfRobustness:
    """Solve the mean- and worst-case robust designs and each mass's own optimum, and evaluate every design at
    every mass (``masses`` default: 7 equally spaced over the distribution's support)."""
    from qcar_gym.problems.conditions import reference_for
    from qcar_gym.problems.registry import make_problem

    probs = {s: make_robust_problem(base, objective, s, distribution, **base_kwargs) for s in STATISTICS}
    dist = probs["mean"].distribution
    masses = np.linspace(*dist.support, 7) if masses is None else np.asarray(masses, dtype=float)
    designs = {s: np.asarray(p.reference(objective).x, dtype=float) for s, p in probs.items()}
    nominal = make_problem(base, **base_kwargs)
    designs["nominal"] = np.asarray(nominal.reference(objective).x, dtype=float)
    optimum = np.array([reference_for(base, {"m": float(m)}, objective, **base_kwargs).fun for m in masses])
    values, feasible = {}, {}
    for lab, x in designs.items():
        pm = probs["mean"].per_mass(x[None, :], masses)
        values[lab] = pm[objective][0]
        g = [pm[k][0] for k in probs["mean"].constraint_names]
        feasible[lab] = np.all(np.array(g) <= 0.0, axis=0) if g else np.ones(masses.size, bool)
    return PriceOfRobustness(objective, masses, optimum, designs, values, feasible, float(nominal.params.m))


__all__ = ["HERMITE_RTOL", "QUADRATURE_RTOL", "STATISTICS", "WORST_RTOL", "MassDistribution", "PriceOfRobustness",
           "RobustProblem", "make_robust_problem", "price_of_robustness"]
