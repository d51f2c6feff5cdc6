"""The ``"paper"`` problem: Gündoğdu's (2007) seat-and-suspension design on a road step (or a bump, or a sampled
ISO 8608 road), minimising one ride metric or the normalised mixed objective ``J_mixed``.

>>> import qcar_gym
>>> prob = qcar_gym.make_problem("paper")
>>> m = prob.evaluate(prob.classic["lower"])
>>> round(float(m["CF"][0]), 2)
3.26
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from qcar_gym.metrics.definitions import METRIC_UNITS, METRICS, MIXED_TERMS, mixed_objective
from qcar_gym.metrics.road import road_metrics
from qcar_gym.metrics.step import step_metrics
from qcar_gym.model.params import Params, make_params
from qcar_gym.model.resolution import check_resolved
from qcar_gym.model.roads import ISO8608Road, Road, StepRoad, make_road
from qcar_gym.model.simulate import simulate
from qcar_gym.problems import store
from qcar_gym.problems.conditions import MASS_RANGE, ConditionSpace
from qcar_gym.problems.quarter_car import QuarterCarProblem, params_overrides
from qcar_gym.references.solver import SOLVER_VERSION, GridValues, ReferenceResult, grid_values, reference_minima

#: Objectives a caller can minimise; ``"mixed"`` is ``J_mixed`` (paper eq. 5).
OBJECTIVES: tuple[str, ...] = ("mixed", "HA", "CF", "SD", "TD", "SMA")
#: Road seeds of a random ISO road are drawn uniformly from ``[0, ROAD_SEED_HIGH)``.
ROAD_SEED_HIGH: int = 2**31 - 1


class PaperProblem(QuarterCarProblem):
    """The paper's design problem for one parameter set and road.

    Attributes
    ----------
    params : Params
        Physical parameters, time grid and design box.
    road : Road
        The road scenario (:class:`~qcar_gym.model.roads.StepRoad` for the paper).
    ideal : dict
        ``{"HA": J*, "CF": J*, "SD": J*, "TD": J*}``: each objective's global minimum over the box.
    """

    name = "paper"
    metric_names = METRICS + ("J_mixed",)
    objective_names = OBJECTIVES
    constraint_names = ()
    units = {k: ("1" if u == "-" else u) for k, u in METRIC_UNITS.items()}  # dimensionless: "1", as everywhere
    aliases = {"J_mixed": "mixed"}
    costly_metrics = ("J_mixed",)
    default_mo_objectives = MIXED_TERMS
    front_pairs = (("HA", "SD"), ("HA", "TD"), ("CF", "HA"))
    condition_space = ConditionSpace("paper", ("m",), (MASS_RANGE,), ("kg",))

    def __init__(self, params: Params, road: Road, *, preset: str = "paper", random_road: bool = False):
        check_resolved(params, road)  # degenerate or unresolved problems are refused here, not as NaN metrics
        self.params = params
        self.road = road
        self.preset = preset
        #: Whether each episode of a design env draws a new seed for this ISO road (:meth:`draw_instance`).
        self.draws_instances = bool(random_road)
        self._z_r = None if isinstance(road, StepRoad) else road.profile(params.t, params.h)

    def __repr__(self) -> str:
        return f"PaperProblem(params={self.params!r}, road={self.road!r})"

    # Identity and configuration -----------------------------------------------------------------------
    def _fingerprint_payload(self) -> dict:
        # Equal problems hash equal: the step's height is params.h unless the road sets it; h means nothing on
        # other roads.
        params = self.params.to_dict()
        if isinstance(self.road, StepRoad):
            params["h"] = self.road.h if self.road.h is not None else self.params.h
            road = "step"
        else:
            params["h"] = None
            road = repr(self.road)
        return {"params": params, "road": road, "solver": SOLVER_VERSION}

    def to_config(self) -> dict:
        road = {k: v for k, v in vars(self.road).items()}
        if self.draws_instances:
            road.pop("seed", None)
        return {"preset": self.preset, "road": self.road.name, "road_kwargs": road,
                **params_overrides(self.params, self.preset)}

    def describe(self) -> str:
        return f"paper problem: {self.road.name} road"

    @property
    def conditions(self) -> dict[str, Any]:
        """``{"m": driver mass [kg]}``."""
        return {"m": self.params.m}

    def _with_conditions(self, conditions: dict[str, Any]) -> "PaperProblem":
        return PaperProblem(self.params.replace(m=float(conditions["m"])), self.road, preset=self.preset,
                            random_road=self.draws_instances)

    def observed_road(self):
        return self.road

    def draw_instance(self, rng: np.random.Generator) -> tuple["PaperProblem", dict]:
        """A random ISO road's episode: a new road seed drawn from ``rng`` (``info = {"road_seed": seed}``)."""
        if not self.draws_instances:
            return self, {}
        seed = int(rng.integers(0, ROAD_SEED_HIGH))
        road = ISO8608Road(**{**vars(self.road), "seed": seed})
        return PaperProblem(self.params, road, preset=self.preset), {"road_seed": seed}

    # Evaluation ---------------------------------------------------------------------------------------------
    def metric_of(self, objective: str) -> str:
        return "J_mixed" if objective == "mixed" else objective

    def _evaluate(self, X, conditions, names) -> dict[str, np.ndarray]:
        masses = None if conditions is None else conditions["m"]
        vdv = names is None or "VDV" in names  # VDV is a quarter of a step evaluation: only when asked for
        if self._z_r is None:
            m = step_metrics(self.params, X, self.road.h, masses, vdv=vdv)
        else:
            m = road_metrics(self.params, X, self._z_r, masses)
        if names is None or "J_mixed" in names:
            ideal = self.ideal if conditions is None else self._ideal_rows(conditions["m"])
            m["J_mixed"] = mixed_objective(m, ideal)
        return m

    def metrics(self, X, conditions: dict | None = None) -> dict[str, np.ndarray]:
        """The individual metrics ``HA, CF, SD, TD, SMA, VDV`` (no ``J_mixed``, so no ideal point is needed)."""
        return self.evaluate(X, conditions, METRICS)

    @property
    def ideal(self) -> dict[str, float]:
        """``{"HA", "CF", "SD", "TD"} -> J*``: each term's global minimum over the box (the mixed objective's
        ideal point), solved once per problem."""
        return dict(self._ideal)

    @functools.cached_property
    def _ideal(self) -> dict[str, float]:
        return {k: self.reference(k).fun for k in MIXED_TERMS}

    def _ideal_rows(self, m: np.ndarray) -> dict[str, np.ndarray]:
        """Per-row ideal points ``(n,)`` each: one reference solve per DISTINCT driver mass (memoised), the shipped
        dataset's ideal columns where it holds that problem."""
        values, inverse = np.unique(m, return_inverse=True)
        ideals = [self._ideal if v == self.params.m else self.with_conditions(m=float(v))._condition_ideal()
                  for v in values]
        return {k: np.array([d[k] for d in ideals])[inverse] for k in MIXED_TERMS}

    def _condition_ideal(self) -> dict[str, float]:
        found = store.shipped_row(self.fingerprint())
        if found is not None and all(f"ideal_{k}" in found[0].columns for k in MIXED_TERMS):
            data, i = found
            return {k: float(data.columns[f"ideal_{k}"][i]) for k in MIXED_TERMS}
        return self._ideal

    def optimum(self, objective: str | None = None) -> float:
        """``f*`` of an objective; an ideal-point term at a shipped dataset condition comes from its columns."""
        key = self.canonical(objective)
        if key in MIXED_TERMS and store.known_reference(self.fingerprint(), key) is None:
            found = store.shipped_row(self.fingerprint())
            if found is not None and f"ideal_{key}" in found[0].columns:
                return float(found[0].columns[f"ideal_{key}"][found[1]])
        return super().optimum(key)

    @classmethod
    def report_section(cls, entries):
        """The paper's Table 1 (:func:`qcar_gym.problems.paper.report.table1_section`)."""
        from qcar_gym.problems.paper.report import table1_section

        return table1_section(entries)

    def shared_references(self, objective: str) -> tuple[str, ...]:
        """The ideal-point terms (Table 1 shows every design's ``J_mixed``)."""
        return MIXED_TERMS

    def dataset_columns(self, objective: str) -> dict[str, float]:
        """A ``J_mixed`` row also holds the ideal point it was normalised by (``ideal_HA`` ...)."""
        return {f"ideal_{k}": float(self.ideal[k]) for k in MIXED_TERMS} if objective == "mixed" else {}

    def response(self, X):
        """Sampled time series (:class:`~qcar_gym.model.simulate.Response`) of designs ``X`` for plotting: series
        ``(n, n_samples)`` for ``(n, 4)``, 1-D series for ONE design ``(4,)`` (so ``plt.plot(resp.t, resp.z_t)``)."""
        single = np.ndim(X) == 1
        resp = simulate(self.params, self.validate(X), self._profile())
        return resp.single(0) if single else resp

    def weighted_response(self, X):
        """The sampled response with the exact ISO 2631-1 Wk-weighted seat and head accelerations
        (:class:`~qcar_gym.metrics.weighted.WeightedResponse`) on this problem's road."""
        from qcar_gym.metrics.weighted import weighted_response

        return weighted_response(self.params, self.validate(X), self._profile())

    def _profile(self) -> np.ndarray:
        return self.road.profile(self.params.t, self.params.h) if self._z_r is None else self._z_r

    # Reference optima ---------------------------------------------------------------------------------------
    def _solve_reference(self, objective: str) -> ReferenceResult:
        """``J_mixed`` alone; an individual objective together with every other one this process does not hold
        yet (one shared grid, one batched polish), each of them kept."""
        if objective == "mixed":
            return self.solve_references(["mixed"])["mixed"]
        fp = self.fingerprint()
        missing = [k for k in OBJECTIVES if k != "mixed" and store.known_reference(fp, k) is None
                   and store.shipped_reference(fp, k, self.design_names) is None]
        solved = self.solve_references(missing)
        for k, res in solved.items():
            store.remember_reference(fp, k, res)
        return solved[objective]

    def solve_reference(self, name: str, **kwargs) -> ReferenceResult:
        """Run the reference solver now for one objective, ignoring every memo and shipped value."""
        return self.solve_references([name], **kwargs)[self.canonical(name)]

    def solve_references(self, names, *, ideal: dict | None = None, **kwargs) -> dict[str, ReferenceResult]:
        """Solve several objectives at once from one shared grid of all metrics and one batched polishing.

        ``"mixed"`` is solved after the others, with ``ideal`` (default: the ideal point solved in this call when
        all four terms are among ``names``, else :attr:`ideal`), from the same grid, with the four ideal designs as
        extra starts (when they are known: solved in this call or by the default ideal point). Keyword arguments
        go to :func:`~qcar_gym.references.solver.reference_minima` (``grid=``, ``x0=`` warm starts, ...).
        """
        keys = [self.canonical(n) for n in names]
        grid = kwargs.setdefault("grid", self.reference_grid)
        vdv = "VDV" in keys
        metrics_fn = self._solver_metrics(vdv)
        gv = self._reference_grid(grid, vdv)
        singles = {k: (lambda m, metric=k: m[metric]) for k in keys if k != "mixed"}
        out = reference_minima(metrics_fn, singles, self.bounds, grid_vals=gv, **kwargs) if singles else {}
        if "mixed" in keys:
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

    def shipped_reference_entries(self) -> dict[str, ReferenceResult]:
        """Every objective solved afresh the way the shipped reference file was made: the individual objectives
        from one grid, then ``J_mixed`` with that ideal point (what ``qcar reference`` writes)."""
        singles = [k for k in OBJECTIVES if k != "mixed"]
        out = self.solve_references(singles)
        out.update(self.solve_references(["mixed"], ideal={k: out[k].fun for k in MIXED_TERMS}))
        return out

    @property
    def reference_grid(self) -> int:
        """Grid points per axis of the reference solver's first phase: 9 on the step (its metrics vary smoothly
        with the design), 11 on sampled roads, whose crest factor has basins narrower than a 9-point cell."""
        return 9 if self._z_r is None else 11

    def _solver_metrics(self, vdv: bool):
        """The reference solver's evaluator: the metrics (with VDV only when asked) of its float ``(n, 4)`` points,
        which are pinned into the box already."""
        names = METRICS if vdv else tuple(k for k in METRICS if k != "VDV")
        # writable copies: values() hands out the read-only arrays it keeps, and the solver updates its own
        return lambda X: {k: v.copy() for k, v in self.values(X, None, names).items()}

    def _reference_grid(self, grid: int, vdv: bool = True) -> GridValues:
        # every metric on the solver's grid, once per problem and grid size (a grid with VDV serves both kinds)
        cache = self.__dict__.setdefault("_reference_grids", {})
        if (grid, True) in cache:
            return cache[(grid, True)]
        if (grid, vdv) not in cache:
            cache[(grid, vdv)] = grid_values(self._solver_metrics(vdv), self.bounds, grid)
        return cache[(grid, vdv)]


def make_paper_problem(preset: str = "paper", *, road: "str | Road" = "step", road_kwargs: dict | None = None,
                       **overrides) -> PaperProblem:
    """The paper's design problem of a parameter preset, with any parameter overridden by keyword.

    Parameters
    ----------
    preset : str
        ``"paper"`` (the reading of the paper in ``docs/model.md``).
    road : str or Road
        ``"step"`` (the paper's scenario, height ``h``), ``"bump"``, ``"iso8608"``, or a road object.
    road_kwargs : dict, optional
        Arguments of the named road (e.g. ``{"road_class": "C", "speed": 20, "seed": 1}``). An ``"iso8608"``
        road without a ``"seed"`` is random: a design env draws a new seed per episode (:meth:`PaperProblem.
        draw_instance`); evaluated directly it is the road of seed 0.
    **overrides
        Any :class:`~qcar_gym.model.params.Params` field: ``m, m_s, m_u, k_y, c_t, k_t, h, T, dt, bounds, ...``.

    Raises
    ------
    ValueError
        For an unknown name or a bad value, and for a problem its grid does not resolve: fewer than 10 samples per
        period of the fastest mode or of the road's shortest feature, or a horizon shorter than the slowest mode's
        time constant (:mod:`qcar_gym.model.resolution`).
    """
    if road_kwargs is not None and not isinstance(road_kwargs, dict):
        raise ValueError(f"road_kwargs must be a dict or None, got {road_kwargs!r}")
    params = make_params(preset, **overrides)
    kw = dict(road_kwargs or {})
    random_road = road == "iso8608" and "seed" not in kw
    return PaperProblem(params, make_road(road, **kw), preset=preset, random_road=random_road)


__all__ = ["OBJECTIVES", "PaperProblem", "ROAD_SEED_HIGH", "make_paper_problem"]
