"""The design problem: pick ``(k_c, c_c, k_s, c_s)`` in a box to minimise a ride/handling objective.

>>> import qcar_gym
>>> prob = qcar_gym.make_problem("paper")
>>> m = prob.evaluate(prob.classic["lower"])
>>> round(float(m["CF"][0]), 2)
3.26
"""

from __future__ import annotations

import functools
import hashlib
import json
from typing import Callable

import numpy as np

from qcar_gym.utils.fileio import atomic_write_text, package_data_path, read_package_json
from qcar_gym.metrics.definitions import METRICS, MIXED_TERMS, mixed_objective
from qcar_gym.model.state_space import as_designs
from qcar_gym.model.params import DESIGN_NAMES, Params, ParamsDesignBox, make_params
from qcar_gym.model.resolution import check_resolved
from qcar_gym.references.solver import SOLVER_VERSION, GridValues, ReferenceResult, grid_values, reference_minima
from qcar_gym.metrics.road import road_metrics
from qcar_gym.model.roads import Road, StepRoad, make_road
from qcar_gym.model.simulate import simulate
from qcar_gym.metrics.step import step_metrics

#: Objectives a caller can minimise; ``"mixed"`` is ``J_mixed`` (paper eq. 5).
OBJECTIVES: tuple[str, ...] = ("mixed", "HA", "CF", "SD", "TD", "SMA")
_ALIASES = {"J_mixed": "mixed"}
_CACHE_FILE = "reference_paper.json"


def objective_key(name: str) -> str:
    """Canonical objective name (``"J_mixed"`` -> ``"mixed"``); unknown names raise ``ValueError``."""
    key = _ALIASES.get(name, name)
    if key not in OBJECTIVES:
        raise ValueError(f"unknown objective {name!r}; available: {list(OBJECTIVES)}")
    return key


def _metric_of(objective: str) -> str:
    return "J_mixed" if objective == "mixed" else objective


class Problem(ParamsDesignBox):
    """Seat-and-suspension design problem for one parameter set and road.

    Attributes
    ----------
    params : Params
        Physical parameters, time grid and design box.
    road : Road
        The road scenario (:class:`~qcar_gym.model.roads.StepRoad` for the paper).
    names : tuple of str
        ``("k_c", "c_c", "k_s", "c_s")``.
    bounds : ndarray (4, 2)
        Design box [SI units].
    classic : dict
        ``{"lower": x, "upper": x}``: Table 1's classic designs.
    ideal : dict
        ``{"HA": J*, "CF": J*, "SD": J*, "TD": J*}``: each objective's global minimum over the box.
    """

    names = DESIGN_NAMES
    #: Keys of :meth:`evaluate` (every metric and ``J_mixed``).
    metric_names: tuple[str, ...] = METRICS + ("J_mixed",)
    #: Canonical objective names :meth:`objective` accepts (``"J_mixed"`` is an alias of ``"mixed"``).
    objective_names: tuple[str, ...] = OBJECTIVES
    #: The paper problem is box-bounded only.
    constraint_names: tuple[str, ...] = ()
    #: Registry name (:func:`qcar_gym.make_problem`); its conditions are :func:`qcar_gym.condition_space` ``("paper")``.
    problem_name: str = "paper"

    def __init__(self, params: Params, road: Road):
        check_resolved(params, road)  # degenerate or unresolved problems are refused here, not as NaN metrics
        self.params = params
        self.road = road
        self._z_r = None if isinstance(road, StepRoad) else road.profile(params.t, params.h)

    def __repr__(self) -> str:
        return f"Problem(params={self.params!r}, road={self.road!r})"

    @property
    def ideal(self) -> dict[str, float]:
        return dict(self._ideal)

    @functools.cached_property
    def _ideal(self) -> dict[str, float]:
        # computed once per problem (params and road are immutable); the individual references missing from
        # the caches are solved together, from one grid
        return {k: self.reference(k).fun for k in MIXED_TERMS}

    # Conditions ---------------------------------------------------------------------------------
    @property
    def conditions(self) -> dict[str, float]:
        """This problem's condition values (``{"m": driver mass [kg]}``; see :mod:`qcar_gym.problems.conditions`)."""
        return {"m": self.params.m}

    def with_conditions(self, **conditions) -> "Problem":
        """The same problem (road, other parameters) at another condition, e.g. ``with_conditions(m=80.0)``
        (checked against :func:`qcar_gym.condition_space` ``("paper")``)."""
        from qcar_gym.problems.conditions import condition_space

        c = condition_space(self.problem_name).check(conditions, 1)
        return Problem(self.params.replace(m=float(c["m"][0])) if "m" in c else self.params, self.road)

    def _ideal_rows(self, m: np.ndarray) -> dict[str, np.ndarray]:
        """Per-row ideal points ``{"HA", "CF", "SD", "TD"} -> (n,)``: one reference solve per DISTINCT driver mass
        (memoised by fingerprint, like :meth:`reference`)."""
        values, inverse = np.unique(m, return_inverse=True)
        ideals = [self._ideal if v == self.params.m else self.with_conditions(m=float(v))._condition_ideal()
                  for v in values]
        return {k: np.array([d[k] for d in ideals])[inverse] for k in MIXED_TERMS}

    def _condition_ideal(self) -> dict[str, float]:
        """The ideal point, from the shipped dataset of optimal designs when it holds this problem (same
        fingerprint: parameters, road and solver version), else :attr:`ideal` (solved and memoised)."""
        from qcar_gym.problems.datasets import shipped_dataset

        data = shipped_dataset(self.problem_name)
        if data is not None and all(f"ideal_{k}" in data.columns for k in MIXED_TERMS):
            idx = np.flatnonzero(data.columns["fingerprint"] == self.fingerprint())
            if idx.size:
                return {k: float(data.columns[f"ideal_{k}"][idx[0]]) for k in MIXED_TERMS}
        return self._ideal

    # Evaluation ---------------------------------------------------------------------------------
    def metrics(self, X, conditions: dict | None = None) -> dict[str, np.ndarray]:
        """Individual metrics ``HA, CF, SD, TD, SMA, VDV`` for designs ``X`` ``(n, 4)`` or ``(4,)``.

        ``conditions``: optional per-row conditions ``{"m": (n,) or scalar}`` (driver mass [kg] in the range of
        :func:`qcar_gym.condition_space`); row ``i`` is evaluated at condition ``i`` in the same batched call.
        """
        from qcar_gym.problems.conditions import per_row

        X = as_designs(X, self.params)
        c = per_row(self, conditions, X.shape[0])
        masses = None if c is None else c["m"]
        if self._z_r is None:
            m = step_metrics(self.params, X, self.road.h, masses)
        else:
            m = road_metrics(self.params, X, self._z_r, masses)
        return _check_finite(m, X)

    def evaluate(self, X, conditions: dict | None = None) -> dict[str, np.ndarray]:
        """Every metric and ``J_mixed`` for designs ``X`` (physical units), each an ``(n,)`` array.

        With per-row ``conditions`` (``{"m": (n,)}``) the metrics are evaluated row by row at their own driver
        mass in one batched call; ``J_mixed`` uses each row's own ideal point, solved once per DISTINCT mass by the
        reference solver and memoised (cheap for a few distinct masses, a solve each otherwise).

        Raises ``ValueError`` on a wrong shape, non-finite values, a design outside the box or a condition outside
        its range.
        """
        m = self.metrics(X, conditions)
        ideal = self._ideal if conditions is None else self._ideal_rows(self._row_masses(X, conditions))
        m["J_mixed"] = mixed_objective(m, ideal)
        return m

    def _row_masses(self, X, conditions: dict) -> np.ndarray:
        from qcar_gym.problems.conditions import per_row

        return per_row(self, conditions, as_designs(X, self.params).shape[0])["m"]

    def response(self, X):
        """Sampled time series (:class:`~qcar_gym.model.simulate.Response`) of designs ``X`` for plotting.

        ``X`` of shape ``(n, 4)`` gives series ``(n, n_samples)``; ONE design of shape ``(4,)`` gives 1-D series
        ``(n_samples,)`` like ``resp.t``, so ``plt.plot(resp.t, resp.z_t)`` works.
        """
        single = np.ndim(X) == 1
        X = as_designs(X, self.params)
        resp = simulate(self.params, X, self._profile())
        return resp.single(0) if single else resp

    def weighted_response(self, X):
        """The sampled response with the exact ISO 2631-1 Wk-weighted seat and head accelerations
        (:class:`~qcar_gym.metrics.weighted.WeightedResponse`: ``.response``, ``.aw_seat``, ``.aw_head`` and
        ``.metrics()`` -> ``AW``, ``VDV``, ``MTVV`` of each) on this problem's road (step, bump or ISO)."""
        from qcar_gym.metrics.weighted import weighted_response

        X = as_designs(X, self.params)
        return weighted_response(self.params, X, self._profile())

    def _profile(self) -> np.ndarray:
        return self.road.profile(self.params.t, self.params.h) if self._z_r is None else self._z_r

    def constraints(self, X) -> dict[str, np.ndarray]:
        """``{}``: the paper problem has no constraints besides the box (``X`` is still validated)."""
        as_designs(X, self.params)
        return {}

    def constraint_function(self) -> None:
        """``None``: unconstrained (box only)."""
        return None

    def objective(self, name: str = "mixed") -> Callable[[np.ndarray], np.ndarray]:
        """Batched ``f(X, conditions=None) -> (n,)`` of one objective (``"mixed"``/``"J_mixed"``, ``"HA"``, ...);
        ``conditions`` as in :meth:`evaluate` (per-row driver masses)."""
        key = objective_key(name)
        ideal = self.ideal if key == "mixed" else None  # computed once, not per call
        return ProblemObjective(self, _metric_of(key), ideal)

    def objectives(self, names) -> Callable[[np.ndarray], np.ndarray]:
        """Batched ``F(X) -> (n, k)``: the columns of :meth:`evaluate` named by ``names``, in that order.

        ``names`` is a sequence of metric names (``"HA", "CF", "SD", "TD", "SMA", "VDV"``, ``"J_mixed"``/
        ``"mixed"``); an empty, repeated or unknown name raises ``ValueError``. One simulation per call.
        ``F(X, conditions=None)`` takes per-row conditions as :meth:`evaluate` does.
        """
        names = [names] if isinstance(names, str) else list(names)
        allowed = [*METRICS, "J_mixed"]
        cols = ["J_mixed" if n == "mixed" else n for n in names]
        if not cols:
            raise ValueError(f"names={names!r} is empty; allowed: one or more of {allowed}")
        bad = [n for n in cols if n not in allowed]
        if bad:
            raise ValueError(f"unknown objective name(s) {bad}; allowed: {allowed}")
        if len(set(cols)) != len(cols):
            raise ValueError(f"names={names!r} repeats a name; allowed: distinct names of {allowed}")
        evaluate = self.evaluate if "J_mixed" in cols else self.metrics

        def F(X, conditions=None):  # conditions: per-row, as in evaluate
            m = evaluate(X, conditions)
            return np.stack([m[c] for c in cols], axis=1)
        return F

    # Reference optima ---------------------------------------------------------------------------
    def reference(self, name: str = "mixed", *, x0=None) -> ReferenceResult:
        """Global minimum of one objective over the box by the deterministic reference solver.

        Taken from the package cache for the paper preset and step road, else from the references this process
        holds (solved before, or loaded with :func:`import_references`); otherwise solved now and kept. An
        individual objective missing from both is solved together with every other missing individual
        objective (one shared grid, one batched polishing); ``x0`` adds warm starts (e.g. a neighbouring
        condition's optimum) to such a solve.
        """
        key = objective_key(name)
        fp = self.fingerprint()
        cached = _load_cache().get(fp, {}).get(key)
        if cached is not None:
            return _result_from_json(cached)
        known = _SOLVED.setdefault(fp, {})
        if key not in known:
            if key == "mixed":
                known[key] = self.solve_reference(key, x0=x0)
            else:
                missing = [k for k in OBJECTIVES if k != "mixed" and k not in known
                           and _load_cache().get(fp, {}).get(k) is None]
                for k, res in self.solve_references(missing, x0=x0).items():
                    known.setdefault(k, res)
        return known[key]

    def solve_reference(self, name: str, **kwargs) -> ReferenceResult:
        """Run the reference solver now for one objective, ignoring any cache of optima (for checks and cache
        regeneration); keyword arguments go to :func:`~qcar_gym.references.solver.reference_minima`."""
        return self.solve_references([name], **kwargs)[objective_key(name)]

    def solve_references(self, names, *, ideal: dict | None = None, **kwargs) -> dict[str, ReferenceResult]:
        """Solve several objectives at once from one shared grid of all metrics and one batched polishing.

        ``"mixed"`` is solved after the others, with ``ideal`` (default: the ideal point solved in this call when
        all four terms are among ``names``, else :attr:`ideal`), from the same grid, with the four ideal designs as
        extra starts (when they are known: solved in this call or by the default ideal point).
        """
        keys = [objective_key(n) for n in names]
        grid = kwargs.setdefault("grid", self.reference_grid)
        # VDV is a quarter of a step evaluation: leave it out unless an objective is VDV
        vdv = "VDV" in keys
        metrics_fn = self.metrics if vdv else self._metrics_without_vdv
        gv = self._reference_grid(grid, vdv)
        singles = {k: (lambda m, metric=_metric_of(k): m[metric]) for k in keys if k != "mixed"}
        out = reference_minima(metrics_fn, singles, self.bounds, grid_vals=gv, **kwargs) if singles else {}
        if "mixed" in keys:
            # the ideal point: given, or just solved in this call, or the problem's own
            if ideal is None and all(k in out for k in MIXED_TERMS):
                ideal = {k: out[k].fun for k in MIXED_TERMS}
            point = dict(self.ideal if ideal is None else ideal)
            # the four ideal designs are warm starts: J_mixed's minimum is a compromise between them
            terms_x = [out[k].x for k in MIXED_TERMS if k in out]
            if ideal is None or len(terms_x) == len(MIXED_TERMS):
                terms_x = terms_x or [self.reference(k).x for k in MIXED_TERMS]
            kw = dict(kwargs)
            x0 = kw.pop("x0", None)
            warm = [] if x0 is None else [np.atleast_2d(np.asarray(x0, dtype=float))]
            if terms_x:
                warm.append(np.vstack(terms_x))
            out.update(reference_minima(metrics_fn, {"mixed": lambda m: mixed_objective(m, point)}, self.bounds,
                                        grid_vals=gv, x0=np.vstack(warm) if warm else None, **kw))
        return {k: out[k] for k in keys}

    @property
    def reference_grid(self) -> int:
        """Grid points per axis of the reference solver's first phase: 9 on the step (its metrics vary smoothly
        with the design), 11 on sampled roads, whose crest factor has basins narrower than a 9-point cell
        (measured: the ISO C road at 20 m/s, seed 1)."""
        return 9 if self._z_r is None else 11

    def _metrics_without_vdv(self, X) -> dict[str, np.ndarray]:
        # the reference solver's evaluator when no objective needs VDV (the step's VDV is its costliest part)
        if self._z_r is not None:
            return self.metrics(X)
        # the solver's points are float (n, 4) arrays pinned into the box (reference.unit_to_box): no validation
        X = np.asarray(X, dtype=float)
        return _check_finite(step_metrics(self.params, X, self.road.h, vdv=False), X)

    def _reference_grid(self, grid: int, vdv: bool = True) -> GridValues:
        # every metric on the solver's grid, evaluated once per problem and grid size (a grid with VDV serves
        # both kinds of call)
        cache = self.__dict__.setdefault("_reference_grids", {})
        if (grid, True) in cache:
            return cache[(grid, True)]
        if (grid, vdv) not in cache:
            cache[(grid, vdv)] = grid_values(self.metrics if vdv else self._metrics_without_vdv, self.bounds, grid)
        return cache[(grid, vdv)]

    def fingerprint(self) -> str:
        """Hash of parameters, road and solver version: the cache key."""
        return self._fingerprint

    @functools.cached_property
    def _fingerprint(self) -> str:
        # Equal problems hash equal: the step's height is params.h unless the road sets it, and h means
        # nothing on other roads.
        params = self.params.to_dict()
        if isinstance(self.road, StepRoad):
            params["h"] = self.road.h if self.road.h is not None else self.params.h
            road = "step"
        else:
            params["h"] = None
            road = repr(self.road)
        payload = json.dumps({"params": params, "road": road, "solver": SOLVER_VERSION}, sort_keys=True)
        return hashlib.sha256(payload.encode()).hexdigest()[:16]


def _check_finite(m: dict[str, np.ndarray], X: np.ndarray) -> dict[str, np.ndarray]:
    """``m`` itself, or ``ValueError`` naming the first design and metric that is not finite."""
    for key, values in m.items():
        if np.isfinite(values).all():  # the usual case, cheaply
            continue
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            i = int(bad[0])
            raise ValueError(
                f"metric {key} of design {i} {dict(zip(DESIGN_NAMES, X[i].tolist()))} is not finite "
                f"({values[i]!r}; {bad.size} design(s) affected): the problem is degenerate for this design"
            )
    return m


class ProblemObjective:
    """Batched objective ``f(X, conditions=None) -> (n,)`` of a problem: one metric, or ``J_mixed`` with a fixed ideal point.

    A small object rather than a closure so that it (and what holds it, e.g. the SB3 adapter) pickles with the
    standard :mod:`pickle`, for process pools and ``SubprocVecEnv``.
    """

    def __init__(self, problem: Problem, metric: str, ideal: dict[str, float] | None = None):
        self.problem = problem
        self.metric = metric
        self.ideal = None if ideal is None else dict(ideal)

    def __call__(self, X, conditions: dict | None = None) -> np.ndarray:
        """Values at ``X``; ``conditions`` as in :meth:`Problem.evaluate` (per-row driver masses; ``J_mixed`` then
        uses each row's own ideal point)."""
        if conditions is not None:
            return self.problem.evaluate(X, conditions)[self.metric]
        m = self.problem.metrics(X)
        if self.metric == "J_mixed":
            return mixed_objective(m, self.ideal)
        return m[self.metric]

    def __repr__(self) -> str:
        return f"ProblemObjective({self.metric!r}, fingerprint={self.problem.fingerprint()!r})"


# Reference optima solved (or imported) in this process, by problem fingerprint and objective, for EVERY
# registered problem (fingerprints differ between problems; the ride problem keeps its references here too).
_SOLVED: dict[str, dict[str, ReferenceResult]] = {}


def known_reference(fingerprint: str, name: str) -> ReferenceResult | None:
    """The reference optimum of objective ``name`` of the problem with this fingerprint held by this process
    (solved before or imported), or ``None``."""
    return _SOLVED.get(fingerprint, {}).get(name)


def remember_reference(fingerprint: str, name: str, result: ReferenceResult) -> ReferenceResult:
    """Keep a solved reference optimum for this process (the first one kept wins); returns the kept one."""
    return _SOLVED.setdefault(fingerprint, {}).setdefault(name, result)


def _result_from_json(entry: dict) -> ReferenceResult:
    return ReferenceResult(x=np.array(entry["x"]), fun=float(entry["fun"]), nfev=int(entry["nfev"]))


def _canonical_objective(prob, name: str) -> str:
    """``name`` as the problem's own objective name (``"J_mixed"`` -> ``"mixed"``), checked against
    ``prob.objective_names``."""
    key = _ALIASES.get(name, name) if isinstance(name, str) else name
    if key not in prob.objective_names:
        raise ValueError(f"unknown objective {name!r} for {type(prob).__name__}; available: "
                         f"{list(prob.objective_names)}")
    return key


def export_references(prob, names=None) -> dict:
    """``{fingerprint: {objective: {"x", "fun", "nfev"}}}`` of a problem's reference optima (solving any missing),
    JSON-serialisable, for another process to :func:`import_references` instead of solving them again.

    Parameters
    ----------
    prob
        Any registered problem (``make_problem("paper")``, ``make_problem("ride", ...)``): it needs
        ``objective_names``, ``reference(name)`` and ``fingerprint()``.
    names : sequence of str, optional
        Objectives to export (default: every one of ``prob.objective_names``). For a constrained problem each
        reference is its best FEASIBLE design; one that has none raises the problem's ``ValueError``.
    """
    names = prob.objective_names if names is None else ([names] if isinstance(names, str) else list(names))
    entry = {}
    for name in names:
        key = _canonical_objective(prob, name)
        res = prob.reference(key)
        entry[key] = {"x": np.asarray(res.x, dtype=float).tolist(), "fun": float(res.fun), "nfev": int(res.nfev)}
    return {prob.fingerprint(): entry}


def _checked_entry(where: str, entry) -> ReferenceResult:
    if not isinstance(entry, dict) or not {"x", "fun", "nfev"} <= set(entry):
        raise ValueError(f"{where} must be an object with keys 'x', 'fun', 'nfev', got {entry!r}")
    try:
        x = np.array(entry["x"], dtype=float)
    except (TypeError, ValueError):
        x = None
    if x is None or x.ndim != 1 or x.size == 0 or not np.isfinite(x).all():
        raise ValueError(f"{where}.x must be a non-empty list of finite numbers, got {entry['x']!r}")
    fun, nfev = entry["fun"], entry["nfev"]
    if isinstance(fun, bool) or not isinstance(fun, (int, float)) or not np.isfinite(fun):
        raise ValueError(f"{where}.fun must be a finite number, got {fun!r}")
    if isinstance(nfev, bool) or not isinstance(nfev, int) or nfev < 0:
        raise ValueError(f"{where}.nfev must be a non-negative integer, got {nfev!r}")
    return ReferenceResult(x=x, fun=float(fun), nfev=nfev)


def import_references(data: dict) -> None:
    """Make reference optima exported by :func:`export_references` known to this process (by fingerprint, so
    an entry only ever serves the problem it was solved for, whichever registered problem that is).

    Everything is checked before anything is kept: a malformed entry raises ``ValueError`` naming it.
    """
    if not isinstance(data, dict):
        raise ValueError(f"references must be an object by problem fingerprint, got {type(data).__name__}")
    checked = []
    for fp, entries in data.items():
        if not isinstance(entries, dict):
            raise ValueError(f"references[{fp!r}] must be an object by objective name, got {entries!r}")
        for key, entry in entries.items():
            if not isinstance(key, str):
                raise ValueError(f"references[{fp!r}] has a non-string objective name {key!r}")
            name = _ALIASES.get(key, key)
            checked.append((fp, name, _checked_entry(f"references[{fp!r}][{key!r}]", entry)))
    for fp, name, res in checked:
        remember_reference(fp, name, res)


@functools.lru_cache(maxsize=1)
def _load_cache() -> dict:
    return read_package_json(_CACHE_FILE)


def write_reference_cache(path=None, progress=print) -> str:
    """Recompute the paper preset's reference optima (every objective) and write the package cache."""
    import pathlib

    prob = make_problem("paper")
    entry = {}
    singles = ("HA", "CF", "SD", "TD", "SMA")
    solved = prob.solve_references(singles)
    for key in singles:
        res = solved[key]
        entry[key] = {"x": res.x.tolist(), "fun": res.fun, "nfev": res.nfev}
        progress(f"{key}: J* = {res.fun:.12g} at {np.array2string(res.x, precision=6)}")
    _load_cache.cache_clear()
    # J_mixed needs the ideal point just computed: solve it with that ideal (same grid).
    ideal = {k: entry[k]["fun"] for k in MIXED_TERMS}
    res = prob.solve_references(["mixed"], ideal=ideal)["mixed"]
    entry["mixed"] = {"x": res.x.tolist(), "fun": res.fun, "nfev": res.nfev}
    progress(f"mixed: J* = {res.fun:.12g} at {np.array2string(res.x, precision=6)}")
    if path is None:
        path = package_data_path(_CACHE_FILE)
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = {prob.fingerprint(): entry}
    atomic_write_text(path, json.dumps(data, indent=1) + "\n")
    _load_cache.cache_clear()
    return str(path)


def make_paper_problem(preset: str = "paper", *, road: "str | Road" = "step", road_kwargs: dict | None = None,
                       **overrides) -> Problem:
    """The paper's design problem of a parameter preset, with any parameter overridden by keyword.

    Parameters
    ----------
    preset : str
        ``"paper"`` (the reading of the paper in ``docs/problem.md``).
    road : str or Road
        ``"step"`` (the paper's scenario, height ``h``), ``"bump"``, ``"iso8608"``, or a road object.
    road_kwargs : dict, optional
        Arguments of the named road (e.g. ``{"road_class": "C", "speed": 20, "seed": 1}``).
    **overrides
        Any :class:`~qcar_gym.model.params.Params` field: ``m, m_s, m_u, k_y, c_t, k_t, h, T, dt, bounds, ...``.

    Raises
    ------
    ValueError
        For an unknown name or a bad value, and for a problem its grid does not resolve: fewer than 10 samples per
        period of the fastest mode or of the road's shortest feature, or a horizon shorter than the slowest mode's
        time constant (:mod:`qcar_gym.model.resolution`).
    """
    params = make_params(preset, **overrides)
    return Problem(params, make_road(road, **(road_kwargs or {})))


def make_problem(name: str = "paper", **kwargs):
    """A registered design problem by name (:func:`qcar_gym.problems.registry.make_problem`): ``"paper"`` (keywords
    ``road=, road_kwargs=, **Params overrides``) or ``"ride"`` (``road_class=, speed=, s_max=, **overrides``)."""
    from qcar_gym.problems.registry import make_problem as _make

    return _make(name, **kwargs)


__all__ = ["METRICS", "OBJECTIVES", "Problem", "ProblemObjective", "export_references", "import_references",
           "known_reference", "make_paper_problem", "make_problem", "remember_reference",
           "objective_key", "write_reference_cache"]
