"""Declarative benchmark configuration: a TOML file parsed into frozen, validated dataclasses.

A config names the problems (objective x road scenario x preset overrides), the optimisers (a label, the
registered method and its options), the budget in evaluations, the number of seeds, the master seed and the
output folder::

    [experiment]
    budget = 2000        # evaluations per run
    seeds = 15           # runs per (problem, optimiser)
    master_seed = 2007   # every per-run seed derives from it
    out = "results/bench"

    [[problems]]
    objective = "mixed"  # or HA, CF, SD, TD, SMA ("J_mixed" is an alias)
    road = "step"        # optional (default "step"); "bump", "iso8608"
    # name = "mixed"     # optional label (default: objective, plus "-road" off the step road)
    # preset = "paper"
    # [problems.road_kwargs]   e.g. road_class = "C"
    # [problems.overrides]     any Params field, e.g. m = 80.0

    [[problems]]
    problem = "robust"   # one seat for a driver-mass distribution (qcar_gym.problems.robust.problem)
    objective = "AW_seat"  # a base metric (read with statistic) or explicit: AW_seat_mean, AW_seat_worst, ...
    statistic = "mean"   # or "worst"; optional: base = "ride" (default) or "paper", the base's scenario keys
    distribution = "uniform"   # or "normal", or a table {kind, lo, hi, mean, sd, nodes, worst_points}

    [[problems]]
    problem = "ride"     # the constrained random-road problem (default problem: "paper")
    objective = "AW_seat"  # or AW_head, HA_rms, SMA_rms, SD_rms, TD_rms, DTL
    road_class = "C"     # optional scenario keywords: road_class (ISO 8608 A-H), speed [m/s], s_max [m]
    speed = 25.0
    # name = "AW_seat"   # optional label (default: objective)
    # [problems.overrides]     any Params field

    [[optimizers]]
    name = "cmaes"       # label (file names, tables); method defaults to it
    # method = "cmaes"
    # [optimizers.options]     passed to optimizers.minimize(**options)

Unknown keys at any level raise ``ValueError`` naming them; so do bad types and values.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import re
import tomllib
import types
import typing
from dataclasses import dataclass
from importlib import resources
from typing import Any

from qcar_gym.problems.paper.problem import OBJECTIVES, objective_key

#: Path of the default config (the paper's comparison) inside the package.
DEFAULT_CONFIG = "default.toml"

_LABEL = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*")  # re.fullmatch: "$" would accept a trailing newline
_EXPERIMENT_KEYS = ("budget", "seeds", "master_seed", "out", "name")
_PROBLEM_KEYS = ("name", "objective", "road", "road_kwargs", "overrides", "preset", "problem")
#: Keys only the paper problem takes (its road scenario and preset).
_PAPER_KEYS = ("road", "road_kwargs", "preset")


#: Keys of a robust ``[[problems]]`` table besides its base problem's scenario keys.
_ROBUST_KEYS = ("base", "statistic", "distribution")
#: Base problems the robust problem takes in a config (those with a driver-mass condition).
_ROBUST_BASES = ("ride", "paper")


def _scenario_keys(problem: str, table: dict | None = None) -> tuple[str, ...]:
    """Scenario keywords a ``[[problems]]`` table of a registered problem may give beside ``overrides`` (for
    the robust problem: ``base, statistic, distribution`` and its base problem's own, ride by default)."""
    if problem == "ride":
        from qcar_gym.problems.ride.problem import SCENARIO_FIELDS

        return SCENARIO_FIELDS
    if problem == "robust":
        base = (table or {}).get("base", "ride")
        return (*_ROBUST_KEYS, *(_scenario_keys(base) if base == "ride" else _PAPER_KEYS if base == "paper" else ()))
    return ()


_OPTIMIZER_KEYS = ("name", "method", "options")
_TOP_KEYS = ("experiment", "problems", "optimizers", "amortised")

Scalar = bool | int | float | str


def _check_keys(where: str, table: Any, allowed: tuple[str, ...]) -> None:
    if not isinstance(table, dict):
        raise ValueError(f"{where} must be a table, got {type(table).__name__} {table!r}")
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise ValueError(f"unknown key(s) {unknown} in {where}; allowed: {list(allowed)}")


def _positive_int(where: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{where} must be a positive integer, got {value!r}")
    return value


def _label(where: str, value: Any) -> str:
    if not isinstance(value, str) or not _LABEL.fullmatch(value):
        raise ValueError(
            f"{where} must be a non-empty string of letters, digits and _.+- (used in file names), got {value!r}"
        )
    return value


def _matches(value: Any, hint: Any) -> bool | None:
    """Whether a TOML value has the type ``hint`` names (``None``: a type this check does not know).

    ``float`` accepts ints and floats (not bools), ``int`` only ints (not ``400.0``, ``inf`` or bools),
    ``tuple[X, ...]`` / ``tuple[X, Y]`` arrays of such values, ``X | None`` either.
    """
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint is str:
        return isinstance(value, str)
    if origin in (typing.Union, types.UnionType):
        known = [_matches(value, a) for a in args]
        return True if any(known) else (None if None in known else False)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            return False
        if len(args) == 2 and args[1] is Ellipsis:
            parts = [_matches(v, args[0]) for v in value]
        elif args:
            if len(value) != len(args):
                return False
            parts = [_matches(v, a) for v, a in zip(value, args)]
        else:
            return None
        return False if False in parts else (None if None in parts else True)
    return None


def _check_field_types(where: str, table: dict, cls: type) -> None:
    """Refuse values of the wrong type for the fields of dataclass ``cls`` (e.g. ``n_waves = 400.0``,
    ``bounds = {a = 1}``, a bound given as a string or a bool), naming the field. Unknown names and value
    ranges are the dataclass's own checks."""
    hints = typing.get_type_hints(cls)
    for key, value in table.items():
        if key in hints and _matches(value, hints[key]) is False:
            hint = hints[key]
            want = hint.__name__ if isinstance(hint, type) else str(hint).replace("typing.", "")
            raise ValueError(f"{where}.{key} must be of type {want}, got {type(value).__name__} {value!r}")


class Table(tuple):
    """A frozen TOML table: a sorted tuple of ``(key, value)`` pairs (hashable, picklable)."""


_NO_ENTRIES = Table()


def _freeze(where: str, value: Any):
    """TOML value -> hashable (tables become :class:`Table`, arrays tuples)."""
    if isinstance(value, dict):
        return Table(sorted((str(k), _freeze(f"{where}.{k}", v)) for k, v in value.items()))
    if isinstance(value, list):
        return tuple(_freeze(f"{where}[{i}]", v) for i, v in enumerate(value))
    if isinstance(value, (bool, int, float, str)):
        return value
    raise ValueError(f"{where} must be a number, string, boolean, array or table, got {value!r}")


def _thaw(value: Any):
    """Inverse of :func:`_freeze` for keyword arguments (tables -> dict; arrays stay tuples)."""
    if isinstance(value, Table):
        return {k: _thaw(v) for k, v in value}
    if isinstance(value, tuple):
        return tuple(_thaw(v) for v in value)
    return value


def _mapping(where: str, value: Any) -> tuple:
    if not isinstance(value, dict):
        raise ValueError(f"{where} must be a table, got {value!r}")
    return _freeze(where, value)


@dataclass(frozen=True)
class ProblemSpec:
    """One design problem: a registered problem (``"paper"`` or ``"ride"``), its objective, scenario and
    parameter overrides.

    Attributes
    ----------
    name : str
        Label used in file names and tables (unique in a config).
    objective : str
        Canonical objective name (one of the problem's ``objective_names``: :data:`qcar_gym.OBJECTIVES` for the
        paper problem, the stationary ride metrics ``AW_seat, ...`` for the ride problem).
    road : str
        Road scenario name of the paper problem (``"step"``, ``"bump"``, ``"iso8608"``); ``"iso8608"`` for
        the ride problem (its road is always the stationary ISO 8608 one).
    road_kwargs, overrides : Table
        Road arguments (paper problem) and :class:`~qcar_gym.model.params.Params` overrides (frozen mappings).
    preset : str
        Parameter preset of the paper problem (``"paper"``).
    problem : str
        Registered problem name (:func:`qcar_gym.problem_names`): ``"paper"`` (default), ``"ride"`` or
        ``"robust"``.
    scenario : Table
        The ride problem's scenario keywords ``road_class``, ``speed``, ``s_max`` (those given; the rest take
        the problem's defaults); the robust problem's ``base``, ``statistic``, ``distribution`` (a name or a
        table of :class:`qcar_gym.problems.robust.problem.MassDistribution` fields) and its base's scenario keywords. Empty for
        the paper problem. The robust problem's ``objective`` is stored explicit (``AW_seat_mean``).
    """

    name: str
    objective: str
    road: str = "step"
    road_kwargs: Table = _NO_ENTRIES
    overrides: Table = _NO_ENTRIES
    preset: str = "paper"
    problem: str = "paper"
    scenario: Table = _NO_ENTRIES

    def make(self):
        """The problem object this spec describes (raises ``ValueError`` on bad scenario values or overrides)."""
        import qcar_gym

        if self.problem == "paper":
            return qcar_gym.make_problem("paper", preset=self.preset, road=self.road,
                                         road_kwargs=_thaw(self.road_kwargs) or None, **_thaw(self.overrides))
        kw = _thaw(self.scenario) or {}
        if self.problem == "robust" and isinstance(kw.get("distribution"), dict):
            from qcar_gym.problems.robust.problem import MassDistribution

            kw["distribution"] = MassDistribution(**kw["distribution"])
        return qcar_gym.make_problem(self.problem, **kw, **(_thaw(self.overrides) or {}))

    @property
    def constrained(self) -> bool:
        """Whether the problem has constraints besides the box (ride; robust on the ride base)."""
        return self.problem != "paper" and bool(self.make().constraint_names)

    def describe(self) -> str:
        """A short human description: objective and scenario (report headings)."""
        if self.problem == "paper":
            return f"objective {self.objective}, road {self.road}"
        prob = self.make()
        if self.problem == "robust":
            d = prob.distribution
            dist = (f"uniform on [{d.lo:g}, {d.hi:g}] kg" if d.kind == "uniform"
                    else f"normal, mean {d.mean:g} kg, sd {d.sd:g} kg")
            base = prob.base
            sc = getattr(base, "scenario", None)
            where = (f"ISO 8608 class {sc.road_class} at {sc.speed:g} m/s, s_max {sc.s_max:g} m" if sc is not None
                     else f"road {self.road}")
            cons = (f"; constraints {', '.join(prob.constraint_names)} <= 0 for every driver"
                    if prob.constraint_names else "")
            return (f"robust problem: objective {self.objective} over driver masses {dist} ({d.nodes} quadrature "
                    f"nodes, {d.worst_points}-mass worst-case grid), base {base.problem_name}: {where}{cons}")
        sc = prob.scenario
        return (f"{self.problem} problem: objective {self.objective}, ISO 8608 class {sc.road_class} at "
                f"{sc.speed:g} m/s, s_max {sc.s_max:g} m; constraints {', '.join(prob.constraint_names)} <= 0")

    def to_dict(self) -> dict:
        """Plain data that :func:`config_from_dict` reads back (the paper problem's keys are those of every
        earlier version, so saved runs keep their fingerprints)."""
        if self.problem == "paper":
            return {"name": self.name, "objective": self.objective, "road": self.road,
                    "road_kwargs": _thaw(self.road_kwargs) or {}, "overrides": _thaw(self.overrides) or {},
                    "preset": self.preset}
        return {"name": self.name, "problem": self.problem, "objective": self.objective,
                **(_thaw(self.scenario) or {}), "overrides": _thaw(self.overrides) or {}}


@dataclass(frozen=True)
class OptimizerSpec:
    """One optimiser of the comparison: a label, the registered method and its options.

    Attributes
    ----------
    name : str
        Label used in file names and tables (unique in a config).
    method : str
        A method name: a built-in of :func:`optimizers.available`, a peer (``"nevergrad:NGOpt"``), user code
        (``"package.module:callable"``) or an entry point, as :func:`optimizers.get_optimizer` resolves it.
    options : Table
        Keyword options of :func:`optimizers.minimize` (frozen mapping; checked against the method's
        ``Options`` when the config is loaded).
    """

    name: str
    method: str
    options: Table = _NO_ENTRIES

    @property
    def kwargs(self) -> dict:
        """The options as keyword arguments."""
        return _thaw(self.options) or {}

    def to_dict(self) -> dict:
        return {"name": self.name, "method": self.method, "options": self.kwargs}


_AMORTISED_KEYS = ("name", "problem", "objective", "test_size", "budget", "methods", "dataset_sizes", "ranges",
                   "penalty", "seeds", "options")
#: Methods of the amortised track besides the registered optimisers (run per test condition).
AMORTISED_SPECIAL = ("rl", "dataset", "dataset-idw")
#: Options of the amortised ``rl`` method (PPO on the contextual env; see :func:`experiments.amortised.run_rl`).
AMORTISED_RL_OPTIONS = ("n_envs", "rollouts", "learning_rate", "net_arch", "n_epochs", "log_std_init")


@dataclass(frozen=True)
class AmortisedSpec:
    """One ``[[amortised]]`` track: amortised vs per-condition design on a held-out test set of conditions.

    ::

        [[amortised]]
        name = "ride-abc"             # label (file names, report)
        problem = "ride"              # a problem with conditions (qcar_gym.condition_space)
        objective = "AW_seat"         # default: the problem's default
        test_size = 32                # held-out test conditions (seeded from experiment.master_seed)
        budget = 3200                 # total evaluations per method (rl: training; others: budget/test_size each)
        methods = ["rl", "cmaes", "dataset"]   # rl = PPO on the contextual env; dataset(-idw) = solved conditions;
                                      # any other registered optimiser runs per test condition
        dataset_sizes = [1, 2, 4, 8]  # K solved conditions of the dataset baselines (nested; charged their nfev)
        seeds = 1                     # repetitions of each method (different seeds, same test set)
        # penalty = 10.0              # weight of the total violation in the score (default: see experiments.amortised)
        [amortised.ranges]            # condition ranges (inside the problem's): train and test draw from them
        road_class = ["A", "B", "C"]
        speed = [10.0, 25.0]
        [amortised.options.rl]        # per-method options (rl: n_envs, rollouts, learning_rate, net_arch)
        rollouts = 16

    Attributes mirror the keys; ``ranges`` and ``options`` are frozen tables.
    """

    name: str = "amortised"
    problem: str = "ride"
    objective: str | None = None
    test_size: int = 32
    budget: int = 3200
    methods: tuple[str, ...] = ("rl", "cmaes", "dataset")
    dataset_sizes: tuple[int, ...] = (1, 2, 4, 8)
    ranges: Table = _NO_ENTRIES
    penalty: float | None = None
    seeds: int = 1
    options: Table = _NO_ENTRIES

    def __post_init__(self) -> None:
        from qcar_gym.problems.conditions import condition_space

        _label("amortised.name", self.name)
        if not isinstance(self.problem, str):
            raise ValueError(f"amortised.problem must be a problem name string, got {self.problem!r}")
        condition_space(self.problem)
        if self.objective is not None and not isinstance(self.objective, str):
            raise ValueError(f"amortised.objective must be a string, got {self.objective!r}")
        _positive_int("amortised.test_size", self.test_size)
        _positive_int("amortised.seeds", self.seeds)
        _positive_int("amortised.budget", self.budget)
        if self.budget < self.test_size:
            raise ValueError(f"amortised.budget ({self.budget}) must be at least test_size ({self.test_size}): "
                             "per-condition methods get budget // test_size evaluations each")
        if not isinstance(self.methods, tuple) or not self.methods or len(set(self.methods)) != len(self.methods):
            raise ValueError(f"amortised.methods must be a non-empty list of distinct names, got {self.methods!r}")
        for m in self.methods:
            _label("amortised.methods[]", m)
        if not isinstance(self.dataset_sizes, tuple) or not self.dataset_sizes or sorted(set(self.dataset_sizes)) != \
                list(self.dataset_sizes):
            raise ValueError(f"amortised.dataset_sizes must be increasing distinct positive integers, got "
                             f"{self.dataset_sizes!r}")
        for k in self.dataset_sizes:
            _positive_int("amortised.dataset_sizes[]", k)
        if self.penalty is not None and (isinstance(self.penalty, bool) or not isinstance(self.penalty, (int, float))
                                         or not self.penalty >= 0 or self.penalty == float("inf")):
            raise ValueError(f"amortised.penalty must be a finite number >= 0, got {self.penalty!r}")
        self.space()  # ranges inside the problem's
        unknown = sorted(set(dict(self.options)) - set(self.methods))
        if unknown:
            raise ValueError(f"amortised.options names methods {unknown} that are not in methods {list(self.methods)}")
        bad = sorted(set(self.method_options("rl")) - set(AMORTISED_RL_OPTIONS))
        if bad:
            raise ValueError(f"unknown amortised.options.rl key(s) {bad}; allowed: {list(AMORTISED_RL_OPTIONS)}")
        for m in ("dataset", "dataset-idw"):
            if self.method_options(m):
                raise ValueError(f"amortised.options.{m}: the dataset baselines take no options, got "
                                 f"{self.method_options(m)!r}")

    def space(self):
        """The condition space train and test conditions are drawn from (the problem's, restricted)."""
        from qcar_gym.problems.conditions import condition_space

        try:
            return condition_space(self.problem).restrict(**(_thaw(self.ranges) or {}))
        except ValueError as exc:
            raise ValueError(f"amortised.ranges: {exc}") from None

    def method_options(self, method: str) -> dict:
        """Options of one method (``{}`` when none)."""
        return (_thaw(self.options) or {}).get(method, {})

    def to_dict(self) -> dict:
        return {"name": self.name, "problem": self.problem, "objective": self.objective, "test_size": self.test_size,
                "budget": self.budget, "methods": list(self.methods), "dataset_sizes": list(self.dataset_sizes),
                "ranges": {k: list(v) for k, v in (_thaw(self.ranges) or {}).items()}, "penalty": self.penalty,
                "seeds": self.seeds, "options": _plain(_thaw(self.options) or {})}


def _plain(value):
    """Tuples back to lists (TOML arrays), recursively, so :func:`config_from_dict` reads ``to_dict`` back."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


def _amortised(i: int, table: Any, available: tuple[str, ...] | None) -> AmortisedSpec:
    where = f"amortised[{i}]"
    _check_keys(where, table, _AMORTISED_KEYS)
    kw = {k: v for k, v in table.items() if k not in ("ranges", "options")}
    for key in ("methods", "dataset_sizes"):
        if key in kw:
            if not isinstance(kw[key], (list, tuple)):
                raise ValueError(f"{where}.{key} must be an array, got {kw[key]!r}")
            kw[key] = tuple(kw[key])
    options = table.get("options", {})
    if not isinstance(options, dict) or not all(isinstance(v, dict) for v in options.values()):
        raise ValueError(f"{where}.options must be a table of per-method tables, got {options!r}")
    try:
        spec = AmortisedSpec(**kw, ranges=_mapping(f"{where}.ranges", table.get("ranges", {})),
                             options=_mapping(f"{where}.options", options))
    except TypeError as exc:
        raise ValueError(f"{where}: {exc}") from None
    if available is not None:
        bad = [m for m in spec.methods if m not in AMORTISED_SPECIAL and m not in available]
        if bad:
            raise ValueError(f"{where}.methods {bad} are neither {list(AMORTISED_SPECIAL)} nor registered optimisers "
                             f"{list(available)}")
    return spec


@dataclass(frozen=True)
class ExperimentConfig:
    """A whole sweep: every problem x optimiser x seed index, each run with ``budget`` evaluations.

    Attributes
    ----------
    problems : tuple of ProblemSpec
    optimizers : tuple of OptimizerSpec
    budget : int
        Evaluations per run.
    seeds : int
        Runs (seed indices ``0 .. seeds-1``) per (problem, optimiser).
    master_seed : int
        Root of every per-run seed (see :func:`experiments.runner.run_seed`).
    out : str
        Output folder.
    name : str
        Title of the experiment (report heading).
    """

    problems: tuple[ProblemSpec, ...]
    optimizers: tuple[OptimizerSpec, ...]
    budget: int = 2000
    seeds: int = 15
    master_seed: int = 2007
    out: str = "results/bench"
    name: str = "qcar-gym benchmark"
    amortised: tuple[AmortisedSpec, ...] = ()

    def __post_init__(self) -> None:
        _positive_int("experiment.budget", self.budget)
        _positive_int("experiment.seeds", self.seeds)
        if isinstance(self.master_seed, bool) or not isinstance(self.master_seed, int) or self.master_seed < 0:
            raise ValueError(f"experiment.master_seed must be a non-negative integer, got {self.master_seed!r}")
        if not isinstance(self.out, str) or not self.out:
            raise ValueError(f"experiment.out must be a non-empty path string, got {self.out!r}")
        if not self.problems and not self.amortised:
            raise ValueError("problems must name at least one problem ([[problems]] tables), got none")
        if not self.optimizers and not self.amortised:
            raise ValueError("optimizers must name at least one optimiser ([[optimizers]] tables), got none")
        for kind, items in (("problems", self.problems), ("optimizers", self.optimizers),
                            ("amortised", self.amortised)):
            names = [s.name for s in items]
            dup = sorted({n for n in names if names.count(n) > 1})
            if dup:
                raise ValueError(f"{kind} names must be unique, got duplicates {dup}")

    def to_dict(self) -> dict:
        """Plain data (JSON serialisable); :func:`config_from_dict` reads it back."""
        return {"experiment": {"name": self.name, "budget": self.budget, "seeds": self.seeds,
                               "master_seed": self.master_seed, "out": self.out},
                "problems": [p.to_dict() for p in self.problems],
                "optimizers": [o.to_dict() for o in self.optimizers],
                **({"amortised": [a.to_dict() for a in self.amortised]} if self.amortised else {})}

    def replace(self, **changes) -> ExperimentConfig:
        """A validated copy with some fields replaced."""
        return dataclasses.replace(self, **changes)


def _problem(i: int, table: Any) -> ProblemSpec:
    where = f"problems[{i}]"
    if not isinstance(table, dict):
        raise ValueError(f"{where} must be a table, got {type(table).__name__} {table!r}")
    problem = table.get("problem", "paper")
    import qcar_gym

    if not isinstance(problem, str) or problem not in qcar_gym.problem_names():
        raise ValueError(f"{where}.problem must be a registered problem name, one of "
                         f"{list(qcar_gym.problem_names())}, got {problem!r}")
    if problem != "paper":
        return _other_problem(where, problem, table)
    _check_keys(where, table, _PROBLEM_KEYS)
    if "objective" not in table:
        raise ValueError(f"{where}.objective is required; allowed: objective names such as 'mixed', 'HA'")
    if not isinstance(table["objective"], str):
        raise ValueError(f"{where}.objective must be an objective name string such as 'mixed' or 'HA', got "
                         f"{type(table['objective']).__name__} {table['objective']!r}")
    try:
        objective = objective_key(table["objective"])
    except ValueError as exc:
        from qcar_gym.problems.ride.problem import RideProblem

        hint = (f" ({table['objective']!r} is an objective of the ride problem: add problem = \"ride\")"
                if table["objective"] in RideProblem.objective_names else "")
        raise ValueError(f"{where}.objective: {exc}{hint}") from None
    road = table.get("road", "step")
    if not isinstance(road, str):
        raise ValueError(f"{where}.road must be a road name string, got {road!r}")
    from qcar_gym.model.params import Params
    from qcar_gym.model.roads import ROADS

    for key, cls in (("overrides", Params), ("road_kwargs", ROADS.get(road))):
        if isinstance(table.get(key), dict) and cls is not None:
            _check_field_types(f"{where}.{key}", table[key], cls)
    preset = table.get("preset", "paper")
    if not isinstance(preset, str):
        raise ValueError(f"{where}.preset must be a preset name string, got {preset!r}")
    default_name = objective if road == "step" else f"{objective}-{road}"
    spec = ProblemSpec(
        name=_label(f"{where}.name", table.get("name", default_name)),
        objective=objective,
        road=road,
        road_kwargs=_mapping(f"{where}.road_kwargs", table.get("road_kwargs", {})),
        overrides=_mapping(f"{where}.overrides", table.get("overrides", {})),
        preset=preset,
    )
    try:
        spec.make()  # validates road name/arguments, preset and overrides now, not mid-sweep
    except (ValueError, TypeError) as exc:  # TypeError: e.g. a value numpy cannot take as a number
        raise ValueError(f"{where}: {exc}") from None
    return spec


def _other_problem(where: str, problem: str, table: dict) -> ProblemSpec:
    """A ``[[problems]]`` table of a registered problem other than the paper's (ride, robust): scenario
    keywords at the table's top level, ``Params`` overrides in ``overrides``, the objective one of the problem's
    own ``objective_names`` (stored explicit for the robust problem: ``AW_seat`` -> ``AW_seat_mean``)."""
    if problem == "robust":
        _check_robust_keys(where, table)
    scenario_keys = _scenario_keys(problem, table)
    allowed = ("name", "objective", "problem", "overrides", *scenario_keys)
    paper_only = sorted((set(table) & set(_PAPER_KEYS)) - set(scenario_keys))
    if paper_only:
        raise ValueError(f"{where}: key(s) {paper_only} belong to the paper problem, not to problem {problem!r}; "
                         f"allowed: {list(allowed)}")
    _check_keys(where, table, allowed)
    if "objective" not in table:
        raise ValueError(f"{where}.objective is required for problem {problem!r}")
    objective = table["objective"]
    if not isinstance(objective, str):
        raise ValueError(f"{where}.objective must be an objective name string, got "
                         f"{type(objective).__name__} {objective!r}")
    from qcar_gym.model.params import Params

    if isinstance(table.get("overrides"), dict):
        _check_field_types(f"{where}.overrides", table["overrides"], Params)
    if problem == "ride" or (problem == "robust" and table.get("base", "ride") == "ride"):
        from qcar_gym.problems.ride.problem import SCENARIO_FIELDS, RideScenario

        _check_field_types(where, {k: table[k] for k in SCENARIO_FIELDS if k in table}, RideScenario)
    road = "iso8608"
    if problem == "robust" and table.get("base") == "paper":
        road = table.get("road", "step")
        if not isinstance(road, str):
            raise ValueError(f"{where}.road must be a road name string, got {road!r}")
        if "road_kwargs" in table and not isinstance(table["road_kwargs"], dict):
            raise ValueError(f"{where}.road_kwargs must be a table, got {table['road_kwargs']!r}")
    spec = ProblemSpec(
        name=_label(f"{where}.name", table.get("name", objective)),
        objective=objective,
        road=road,
        overrides=_mapping(f"{where}.overrides", table.get("overrides", {})),
        problem=problem,
        scenario=_freeze(where, {k: table[k] for k in scenario_keys if k in table}),
    )
    try:
        prob = spec.make()  # validates scenario values and overrides now, not mid-sweep
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{where}: {exc}") from None
    if objective not in prob.objective_names:
        raise ValueError(f"{where}.objective {objective!r} is not an objective of problem {problem!r}; "
                         f"available: {list(prob.objective_names)}")
    if problem == "robust":  # explicit: the statistic is part of the objective's name (AW_seat -> AW_seat_mean)
        explicit = prob.canonical_objective(objective)
        spec = dataclasses.replace(spec, objective=explicit,
                                   name=_label(f"{where}.name", table.get("name", explicit)))
    return spec


def _check_robust_keys(where: str, table: dict) -> None:
    """Types of a robust table's own keys: ``base`` one of :data:`_ROBUST_BASES`, ``statistic`` a string,
    ``distribution`` a name or a table of :class:`qcar_gym.problems.robust.problem.MassDistribution` fields."""
    from qcar_gym.problems.robust.problem import MassDistribution

    base = table.get("base", "ride")
    if base not in _ROBUST_BASES:
        raise ValueError(f"{where}.base must be one of {list(_ROBUST_BASES)} (a problem with a driver-mass "
                         f"condition), got {base!r}")
    if "statistic" in table and not isinstance(table["statistic"], str):
        raise ValueError(f"{where}.statistic must be 'mean' or 'worst', got {table['statistic']!r}")
    fields = tuple(f.name for f in dataclasses.fields(MassDistribution))
    dist = table.get("distribution", "uniform")
    if isinstance(dist, dict):
        _check_keys(f"{where}.distribution", dist, fields)
        _check_field_types(f"{where}.distribution", dist, MassDistribution)
    elif not isinstance(dist, str):
        raise ValueError(f"{where}.distribution must be 'uniform', 'normal' or a table of the fields {list(fields)}, "
                         f"got {dist!r}")


def _optimizer(i: int, table: Any, available: tuple[str, ...] | None) -> OptimizerSpec:
    where = f"optimizers[{i}]"
    _check_keys(where, table, _OPTIMIZER_KEYS)
    if "name" not in table:
        raise ValueError(f"{where}.name is required (a label; method defaults to it)")
    name = _label(f"{where}.name", table["name"])
    method = table.get("method", name)
    if not isinstance(method, str):
        raise ValueError(f"{where}.method must be a string, got {method!r}")
    if available is not None and method not in available:
        _check_method(f"{where}.method", method)
    spec = OptimizerSpec(name=name, method=method, options=_mapping(f"{where}.options", table.get("options", {})))
    if available is not None:
        check_options(where, spec)
    return spec


def check_options(where: str, spec: OptimizerSpec) -> None:
    """Build the method's ``Options`` dataclass now, so that a typo or bad value fails when the config is
    loaded (naming the optimiser), not in every one of its runs."""
    from optimizers.registry import get_optimizer, make_options

    try:
        make_options(get_optimizer(spec.method), spec.kwargs)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{where}.options (optimiser {spec.name!r}, method {spec.method!r}): {exc}") from None


def _check_method(where: str, method: str) -> None:
    """A method that is not a built-in must resolve (peer, user code, entry point); else ``ValueError``.

    A peer whose library is missing raises here, naming the extra to install, not mid-sweep.
    """
    import optimizers

    try:
        optimizers.get_optimizer(method)
    except (ValueError, ImportError) as exc:
        raise ValueError(f"{where} {method!r}: {exc}") from None


def available_optimizers() -> tuple[str, ...]:
    """Names registered in the ``optimizers`` package."""
    import optimizers

    return tuple(optimizers.available())


def config_from_dict(data: dict, *, check_methods: bool = True) -> ExperimentConfig:
    """Validate plain data (a parsed TOML document or :meth:`ExperimentConfig.to_dict`) into a config.

    Parameters
    ----------
    data : dict
        Tables ``experiment``, ``problems`` (array of tables) and ``optimizers`` (array of tables).
    check_methods : bool
        Check each optimiser's method against :func:`optimizers.available` (off when only reporting).
    """
    _check_keys("the config", data, _TOP_KEYS)
    exp = data.get("experiment", {})
    _check_keys("[experiment]", exp, _EXPERIMENT_KEYS)
    problems = data.get("problems", [])
    opts = data.get("optimizers", [])
    if not isinstance(problems, list):
        raise ValueError(f"problems must be an array of tables ([[problems]]), got {problems!r}")
    if not isinstance(opts, list):
        raise ValueError(f"optimizers must be an array of tables ([[optimizers]]), got {opts!r}")
    amortised = data.get("amortised", [])
    if not isinstance(amortised, list):
        raise ValueError(f"amortised must be an array of tables ([[amortised]]), got {amortised!r}")
    available = available_optimizers() if check_methods else None
    name = exp.get("name", ExperimentConfig.name)
    if not isinstance(name, str):
        raise ValueError(f"experiment.name must be a string, got {name!r}")
    return ExperimentConfig(
        problems=tuple(_problem(i, t) for i, t in enumerate(problems)),
        optimizers=tuple(_optimizer(i, t, available) for i, t in enumerate(opts)),
        budget=exp.get("budget", ExperimentConfig.budget),
        seeds=exp.get("seeds", ExperimentConfig.seeds),
        master_seed=exp.get("master_seed", ExperimentConfig.master_seed),
        out=exp.get("out", ExperimentConfig.out),
        name=name,
        amortised=tuple(_amortised(i, t, available) for i, t in enumerate(amortised)),
    )


def default_config_text() -> str:
    """Text of the packaged default config (``experiments/configs/default.toml``)."""
    return resources.files("experiments").joinpath("configs", DEFAULT_CONFIG).read_text()


def read_toml(path: str | pathlib.Path) -> tuple[str, dict]:
    """A config file's text and parsed TOML; ``ValueError`` naming the file when it is missing, not a file, not
    UTF-8 text or not valid TOML (an unreadable file raises ``OSError`` naming the path)."""
    p = pathlib.Path(path)
    if not p.exists():
        raise ValueError(f"config file {str(path)!r} does not exist")
    if not p.is_file():
        raise ValueError(f"config file {str(path)!r} is not a file")
    try:
        text = p.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"config file {str(path)!r} is not UTF-8 text (a TOML file): {exc}") from None
    try:
        return text, tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"config {str(path)} is not valid TOML: {exc}") from None


def load_config(path: str | pathlib.Path | None = None) -> tuple[ExperimentConfig, str]:
    """Read and validate a TOML config; ``None`` reads the packaged default.

    Returns
    -------
    config : ExperimentConfig
    text : str
        The file's text (saved beside the results).
    """
    if path is None:
        text = default_config_text()
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"the default config {DEFAULT_CONFIG} is not valid TOML: {exc}") from None
    else:
        text, data = read_toml(path)
    return config_from_dict(data), text


def read_saved_config(out_dir: str | pathlib.Path) -> ExperimentConfig:
    """The resolved config a sweep saved in its output folder (``config.json``)."""
    p = pathlib.Path(out_dir) / "config.json"
    if not p.is_file():
        raise ValueError(f"{str(out_dir)!r} holds no config.json: not a qcar bench output folder")
    try:
        data = json.loads(p.read_bytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{p} cannot be read as JSON: {exc}") from None
    try:
        return config_from_dict(data, check_methods=False)
    except ValueError as exc:
        raise ValueError(f"{p}: {exc}") from None


def _problems_of_objective(config: ExperimentConfig, name: str) -> list[ProblemSpec]:
    """The config's problems of objective ``name``; with none, one default problem of it: the paper problem on
    the step road for a paper objective, the default ride scenario for a ride objective."""
    from qcar_gym.problems.ride.problem import RideProblem

    key = objective_key(name) if name in ("J_mixed", *OBJECTIVES) else name
    matching = [p for p in config.problems if p.objective == key]
    if matching:
        return matching
    if key in OBJECTIVES:
        return [ProblemSpec(name=key, objective=key)]
    if key in RideProblem.objective_names:
        return [ProblemSpec(name=key, objective=key, road="iso8608", problem="ride")]
    raise ValueError(f"--objectives: unknown objective {name!r}; available: paper problem {list(OBJECTIVES)}, "
                     f"ride problem {list(RideProblem.objective_names)}")


def with_overrides(config: ExperimentConfig, *, optimizers: list[str] | None = None,
                   objectives: list[str] | None = None, seeds: int | None = None, budget: int | None = None,
                   out: str | None = None) -> ExperimentConfig:
    """Narrow or change a config for a quick run (the CLI's ``--optimizers/--objectives/--seeds/--budget/--out``).

    ``optimizers`` keeps the config's optimisers with those labels in the given order; a name not in the config
    but a method (:func:`optimizers.get_optimizer` resolves it) is added with default options, labelled with the
    name's characters other than letters, digits and ``_.+-`` replaced by ``-`` (``nevergrad:NGOpt`` ->
    ``nevergrad-NGOpt``). ``objectives`` keeps the problems of those objectives; an objective with no problem in
    the config gets one (a paper objective on the step road, a ride objective such as ``AW_seat`` in the default
    ride scenario). Either one narrows the sweep to those problems and optimisers: the ``[[amortised]]`` tracks
    are left out (``seeds`` and ``budget`` apply to the problem runs only; an amortised track has its own).
    """
    changes: dict[str, Any] = {}
    if optimizers is not None or objectives is not None:
        changes["amortised"] = ()
    if optimizers is not None:
        by_name = {o.name: o for o in config.optimizers}
        available = None
        chosen = []
        for n in optimizers:
            if n in by_name:
                chosen.append(by_name[n])
                continue
            available = available if available is not None else available_optimizers()
            if n not in available:
                try:
                    _check_method("--optimizers", n)
                except ValueError as exc:
                    raise ValueError(f"--optimizers: {n!r} is neither in the config ({list(by_name)}) nor a "
                                     f"method ({exc})") from None
            # a label must be a file name: "nevergrad:NGOpt" -> "nevergrad-NGOpt"
            chosen.append(OptimizerSpec(name=re.sub(r"[^A-Za-z0-9_.+-]", "-", n), method=n))
        changes["optimizers"] = tuple(chosen)
    if objectives is not None:
        chosen_p: list[ProblemSpec] = []
        for n in objectives:
            chosen_p.extend(_problems_of_objective(config, n))
        changes["problems"] = tuple(dict.fromkeys(chosen_p))
    if seeds is not None:
        changes["seeds"] = _positive_int("--seeds", seeds)
    if budget is not None:
        changes["budget"] = _positive_int("--budget", budget)
    if out is not None:
        changes["out"] = out
    return config.replace(**changes)


# The dataset of optimal designs (``qcar dataset``) ---------------------------------------------------------------
_DATASET_KEYS = ("problem", "objective", "sampling", "n", "seed", "levels", "out", "problem_kwargs")


@dataclass(frozen=True)
class DatasetConfig:
    """The ``[dataset]`` table of a TOML file read by ``qcar dataset --config FILE``::

        [dataset]
        problem = "ride"          # a problem with conditions (qcar_gym.condition_space)
        # objective = "AW_seat"   # default: the problem's default ("mixed" / "AW_seat")
        sampling = "uniform"      # or "grid"
        n = 256                   # uniform: number of conditions
        seed = 0                  # uniform: numpy.random.default_rng(seed)
        # levels = { m = 5, speed = 6 }   grid: values per continuous condition (default 5)
        out = "results/dataset"
        # [dataset.problem_kwargs]        the problem's other keywords, e.g. s_max = 0.05

    Unknown keys and bad values raise ``ValueError`` naming them.
    """

    problem: str = "ride"
    objective: str | None = None
    sampling: str = "uniform"
    n: int = 256
    seed: int = 0
    levels: Table = _NO_ENTRIES
    out: str = "results/dataset"
    problem_kwargs: Table = _NO_ENTRIES

    def __post_init__(self) -> None:
        from qcar_gym.problems.conditions import condition_space

        if not isinstance(self.problem, str):
            raise ValueError(f"dataset.problem must be a problem name string, got {self.problem!r}")
        condition_space(self.problem)  # a problem with conditions
        if self.objective is not None and not isinstance(self.objective, str):
            raise ValueError(f"dataset.objective must be a string, got {self.objective!r}")
        if not isinstance(self.out, str) or not self.out:
            raise ValueError(f"dataset.out must be a non-empty path string, got {self.out!r}")
        self.sampling_spec()  # validates sampling, n, seed, levels

    def sampling_spec(self):
        """The :class:`qcar_gym.problems.datasets.Sampling` of this config."""
        from qcar_gym.problems.datasets import Sampling

        return Sampling(method=self.sampling, n=self.n, seed=self.seed, levels=tuple(_thaw(self.levels) and
                                                                                    sorted(_thaw(self.levels).items())))

    def replace(self, **changes) -> "DatasetConfig":
        """A validated copy with some fields replaced (``None`` values are ignored)."""
        return dataclasses.replace(self, **{k: v for k, v in changes.items() if v is not None})


def dataset_config_from_dict(data: dict) -> DatasetConfig:
    """Validate a parsed TOML document holding a ``[dataset]`` table."""
    _check_keys("the dataset config", data, ("dataset",))
    table = data.get("dataset", {})
    _check_keys("[dataset]", table, _DATASET_KEYS)
    kw = {k: v for k, v in table.items() if k not in ("levels", "problem_kwargs")}
    cfg = DatasetConfig(**kw, levels=_mapping("dataset.levels", table.get("levels", {})),
                        problem_kwargs=_mapping("dataset.problem_kwargs", table.get("problem_kwargs", {})))
    return cfg


def load_dataset_config(path: str | pathlib.Path) -> DatasetConfig:
    """Read and validate the ``[dataset]`` table of a TOML file."""
    p = pathlib.Path(path)
    if not p.is_file():
        raise ValueError(f"config file {str(path)!r} does not exist")
    try:
        data = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"config {path} is not valid TOML: {exc}") from None
    return dataset_config_from_dict(data)
