"""The single-objective benchmark config: a TOML file parsed into frozen, validated dataclasses.

A config names the problems (a registered problem, its objective and keywords), the optimisers (a label, the
registered method and its options), the budget in evaluations, the number of seeds, the master seed and the
output folder::

    [experiment]
    budget = 2000        # evaluations per run
    seeds = 15           # runs per (problem, optimiser)
    master_seed = 2007   # every per-run seed derives from it
    out = "results/bench"

    [[problems]]
    objective = "mixed"  # one of the problem's objectives (its aliases too: "J_mixed")
    # problem = "paper"  # a registered problem (default "paper"); every other key is one of its keywords:
    # road = "bump"      #   paper: road, road_kwargs = {...}, preset, and any Params field (m, k_y, ...)
    # name = "mixed"     # label (default: the objective)

    [[problems]]
    problem = "ride"     # ride: road_class, speed, s_max and Params fields
    objective = "AW_seat"
    road_class = "C"

    [[problems]]
    problem = "robust"   # robust: base, statistic, distribution (a name or a table) and the base's keywords
    objective = "AW_seat"

    [[optimizers]]
    name = "cmaes"       # label (file names, tables); method defaults to it
    # method = "cmaes"
    # [optimizers.options]     passed to optimizers.minimize(**options)

A ``[control]`` table (``steps``, ``seeds``, ``eval_episodes``, ``checkpoints``, ``[[control.tasks]]``,
``[[control.agents]]``, as in :mod:`experiments.config.control`) adds a run of the RL control track after the
sweep, into its output folder's ``control/``.

A ``[problems.overrides]`` table is merged into the problem's keywords (the Params fields of the quarter-car
problems, as earlier configs wrote them). Unknown keys, bad types and values raise ``ValueError`` naming them, when
the config is loaded (each problem is built, each optimiser's options checked, every needed extra looked for).
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import tomllib
from dataclasses import dataclass
from importlib import resources
from typing import Any

from experiments.config.amortised import AmortisedSpec, parse_amortised
from experiments.config.control import embedded_control, embedded_to_dict

#: The table of a single-objective config that adds an RL control run (:mod:`experiments.config.control`).
CONTROL_TABLE = "control"
from experiments.config.common import NO_ENTRIES, Table, check_keys, check_label, freeze, positive_int, read_toml, thaw
from experiments.config.optimizer import OptimizerSpec, check_optimizer, parse_optimizer
from experiments.infra.labels import as_label

#: Path of the default config (the paper's comparison) inside the package.
DEFAULT_CONFIG = "default.toml"
_EXPERIMENT_KEYS = ("budget", "seeds", "master_seed", "out", "name", "track")
_SPEC_KEYS = ("name", "problem", "objective", "overrides")
_TOP_KEYS = ("experiment", "problems", "optimizers", "amortised", "control")
#: The problem a ``[[problems]]`` table without ``problem =`` names.
DEFAULT_PROBLEM = "paper"


@dataclass(frozen=True)
class ProblemSpec:
    """One design problem of a sweep: a label, a registered problem, its canonical objective and its keywords.

    Attributes
    ----------
    name : str
        Label used in file names and tables (unique in a config).
    problem : str
        A registered problem (:func:`qcar_gym.problem_names`).
    objective : str
        A canonical objective of that problem (``Problem.canonical``).
    kwargs : Table
        The problem's keywords (frozen): ``make_problem(problem, **kwargs)``.
    """

    name: str
    objective: str
    problem: str = DEFAULT_PROBLEM
    kwargs: Table = NO_ENTRIES

    def make(self):
        """The problem object this spec describes (raises ``ValueError`` on bad keywords)."""
        from qcar_gym.problems.registry import make_problem

        return make_problem(self.problem, **(thaw(self.kwargs) or {}))

    @property
    def constrained(self) -> bool:
        """Whether the problem has constraints besides the box."""
        return bool(self.make().constraint_names)

    def describe(self) -> str:
        """A short human description (report headings): the objective and the problem's own description."""
        return f"objective {self.objective}; {self.make().describe()}"

    def to_dict(self) -> dict:
        """Plain data that :func:`config_from_dict` reads back."""
        return {"name": self.name, "problem": self.problem, "objective": self.objective, **(thaw(self.kwargs) or {})}


@dataclass(frozen=True)
class ExperimentConfig:
    """A whole sweep: every problem x optimiser x seed index, each run with ``budget`` evaluations, the
    ``[[amortised]]`` tracks and an optional ``[control]`` run of the RL control track (its ``out`` is the sweep's
    ``control/``)."""

    problems: tuple[ProblemSpec, ...]
    optimizers: tuple[OptimizerSpec, ...]
    budget: int = 2000
    seeds: int = 15
    master_seed: int = 2007
    out: str = "results/bench"
    name: str = "qcar-gym benchmark"
    amortised: tuple[AmortisedSpec, ...] = ()
    control: Any = None  # experiments.config.control.ControlConfig or None

    def __post_init__(self) -> None:
        positive_int("experiment.budget", self.budget)
        positive_int("experiment.seeds", self.seeds)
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
                raise ValueError(f"{kind} names must be unique, got duplicates {dup} (give each a name = \"...\")")

    def to_dict(self) -> dict:
        """Plain data (JSON serialisable); :func:`config_from_dict` reads it back."""
        return {"experiment": {"name": self.name, "budget": self.budget, "seeds": self.seeds,
                               "master_seed": self.master_seed, "out": self.out},
                "problems": [p.to_dict() for p in self.problems],
                "optimizers": [o.to_dict() for o in self.optimizers],
                **({"amortised": [a.to_dict() for a in self.amortised]} if self.amortised else {}),
                **({"control": embedded_to_dict(self.control)} if self.control is not None else {})}

    def replace(self, **changes) -> "ExperimentConfig":
        """A validated copy with some fields replaced."""
        return dataclasses.replace(self, **changes)


def parse_problem(i: int, table: Any) -> ProblemSpec:
    """A ``[[problems]]`` table: the problem built now (so a bad keyword fails at load, naming the table)."""
    from qcar_gym.problems.registry import problem_names

    where = f"problems[{i}]"
    if not isinstance(table, dict):
        raise ValueError(f"{where} must be a table, got {type(table).__name__} {table!r}")
    problem = table.get("problem", DEFAULT_PROBLEM)
    if not isinstance(problem, str) or problem not in problem_names():
        raise ValueError(f"{where}.problem must be a registered problem name, one of {list(problem_names())}, "
                         f"got {problem!r}")
    if "objective" not in table:
        raise ValueError(f"{where}.objective is required (an objective of problem {problem!r})")
    objective = table["objective"]
    if not isinstance(objective, str):
        raise ValueError(f"{where}.objective must be an objective name string, got "
                         f"{type(objective).__name__} {objective!r}")
    kwargs = {k: v for k, v in table.items() if k not in _SPEC_KEYS}
    overrides = table.get("overrides", {})
    if not isinstance(overrides, dict):
        raise ValueError(f"{where}.overrides must be a table of the problem's keywords, got {overrides!r}")
    both = sorted(set(kwargs) & set(overrides))
    if both:
        raise ValueError(f"{where}: {both} given both as keys and in [problems.overrides]")
    kwargs.update(overrides)
    spec = ProblemSpec(name="-", objective=objective, problem=problem, kwargs=freeze(where, kwargs))
    try:
        prob = spec.make()
        objective = prob.canonical(objective)
    except (ValueError, TypeError) as exc:  # TypeError: e.g. a value numpy cannot take as a number
        raise ValueError(f"{where}: {exc}") from None
    return dataclasses.replace(spec, objective=objective,
                               name=check_label(f"{where}.name", table.get("name", objective)))


def config_from_dict(data: dict, *, check_methods: bool = True) -> ExperimentConfig:
    """Validate plain data (a parsed TOML document or :meth:`ExperimentConfig.to_dict`) into a config;
    ``check_methods=False`` skips resolving the optimisers (when only reporting)."""
    check_keys("the config", data, _TOP_KEYS)
    exp = data.get("experiment", {})
    check_keys("[experiment]", exp, _EXPERIMENT_KEYS)
    if exp.get("track", "single") != "single":
        raise ValueError(f"[experiment] track={exp.get('track')!r} is not the single-objective track")
    lists = {}
    for key in ("problems", "optimizers", "amortised"):
        lists[key] = data.get(key, [])
        if not isinstance(lists[key], list):
            raise ValueError(f"{key} must be an array of tables ([[{key}]]), got {lists[key]!r}")
    name = exp.get("name", ExperimentConfig.name)
    if not isinstance(name, str):
        raise ValueError(f"experiment.name must be a string, got {name!r}")
    problems = tuple(parse_problem(i, t) for i, t in enumerate(lists["problems"]))
    out = exp.get("out", ExperimentConfig.out)
    control = data.get(CONTROL_TABLE)
    if control is not None:  # the [control] table: an RL control run after the sweep
        master = exp.get("master_seed", ExperimentConfig.master_seed)
        control = embedded_control(control, name=name, master_seed=master,
                                   out=str(pathlib.PurePath(out if isinstance(out, str) and out else ".") / "control"),
                                   check_agents=check_methods)
    optimizer_specs = tuple(parse_optimizer(i, t, check_methods) for i, t in enumerate(lists["optimizers"]))
    if check_methods:
        check_constraint_use(problems, optimizer_specs)
    return ExperimentConfig(
        problems=problems,
        optimizers=optimizer_specs,
        budget=exp.get("budget", ExperimentConfig.budget), seeds=exp.get("seeds", ExperimentConfig.seeds),
        master_seed=exp.get("master_seed", ExperimentConfig.master_seed), out=out,
        name=name, control=control,
        amortised=tuple(parse_amortised(i, t, check_methods) for i, t in enumerate(lists["amortised"])))


def check_constraint_use(problems, optimizer_specs) -> None:
    """Refuse an optimiser that cannot use constraints on a problem that has them (it would search as if there
    were none), naming both."""
    from optimizers.registry import constrained_methods, get_optimizer, make_options

    constrained = [p.name for p in problems if p.constrained]
    for i, o in enumerate(optimizer_specs):
        cls = get_optimizer(o.method)
        if constrained and not cls.uses_constraints(make_options(cls, o.kwargs)):
            raise ValueError(f"optimizers[{i}] (optimiser {o.name!r}, method {o.method!r}) cannot use constraints "
                             f"with these options, and problems {constrained} have them; methods that use them: "
                             f"{list(constrained_methods())}")


def default_config_text() -> str:
    """Text of the packaged default config (``experiments/configs/default.toml``)."""
    return resources.files("experiments").joinpath("configs", DEFAULT_CONFIG).read_text()


def load_config(path: str | pathlib.Path | None = None) -> tuple[ExperimentConfig, str]:
    """Read and validate a TOML config (``None``: the packaged default); returns it and the file's text."""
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


def problems_of_objective(config: ExperimentConfig, name: str) -> list[ProblemSpec]:
    """The config's problems of objective ``name``; with none, one default problem of the first registered
    problem that has such an objective (``mixed``: the paper's step road, ``AW_seat``: the default ride scenario)."""
    from qcar_gym.problems.registry import make_problem, problem_names

    matching = [p for p in config.problems if _knows(p.make(), name) and p.make().canonical(name) == p.objective]
    if matching:
        return matching
    for problem in problem_names():
        try:
            prob = make_problem(problem)
            key = prob.canonical(name)
        except ValueError:
            continue
        return [ProblemSpec(name=key, objective=key, problem=problem)]
    raise ValueError(f"--objectives: no registered problem has an objective {name!r}; problems: "
                     f"{list(problem_names())}")


def _knows(prob, name: str) -> bool:
    try:
        prob.canonical(name)
    except ValueError:
        return False
    return True


def with_overrides(config: ExperimentConfig, *, optimizers: list[str] | None = None,
                   objectives: list[str] | None = None, seeds: int | None = None, budget: int | None = None,
                   out: str | None = None) -> ExperimentConfig:
    """Narrow or change a config for a quick run (the CLI's ``--optimizers/--objectives/--seeds/--budget/--out``).

    ``optimizers`` keeps the config's optimisers with those labels in the given order; a name not in the config
    but a method (:func:`optimizers.get_optimizer` resolves it) is added with default options, labelled with its
    label characters (``nevergrad:NGOpt`` -> ``nevergrad-NGOpt``). ``objectives`` keeps the problems of those
    objectives (an objective with no problem in the config gets a default one). Either one narrows the sweep to
    those problems and optimisers: the ``[[amortised]]`` tracks and the ``[control]`` run are left out.
    """
    changes: dict[str, Any] = {}
    narrowed = optimizers is not None or objectives is not None
    if narrowed:
        changes["amortised"] = ()
        changes["control"] = None
    if optimizers is not None:
        by_name = {o.name: o for o in config.optimizers}
        chosen = []
        for n in optimizers:
            if n in by_name:
                chosen.append(by_name[n])
                continue
            spec = OptimizerSpec(name=as_label(n), method=n)
            try:
                check_optimizer("--optimizers", spec)
            except ValueError as exc:
                raise ValueError(f"--optimizers: {n!r} is neither in the config ({list(by_name)}) nor a method "
                                 f"({exc})") from None
            chosen.append(spec)
        changes["optimizers"] = tuple(chosen)
    if objectives is not None:
        chosen_p: list[ProblemSpec] = []
        for n in objectives:
            chosen_p.extend(problems_of_objective(config, n))
        changes["problems"] = tuple(dict.fromkeys(chosen_p))
    if seeds is not None:
        changes["seeds"] = positive_int("--seeds", seeds)
    if budget is not None:
        changes["budget"] = positive_int("--budget", budget)
    if out is not None:
        changes["out"] = out
        if config.control is not None and not narrowed:
            changes["control"] = config.control.replace(out=str(pathlib.PurePath(out) / "control"))
    return config.replace(**changes)


__all__ = ["DEFAULT_CONFIG", "DEFAULT_PROBLEM", "ExperimentConfig", "OptimizerSpec", "ProblemSpec",
           "check_optimizer", "config_from_dict", "default_config_text", "load_config", "parse_optimizer",
           "parse_problem", "problems_of_objective", "read_saved_config", "with_overrides"]
