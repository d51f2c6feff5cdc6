"""The multi-objective benchmark config (``[experiment] track = "mo"``): fronts x methods x seeds at one budget.

::

    [experiment]
    track = "mo"
    budget = 2000
    seeds = 5
    master_seed = 2007
    out = "results/mo"

    [[fronts]]                # a registered problem and two of its objectives
    problem = "paper"
    pair = ["HA", "SD"]       # label "paper-HA-SD" unless name = "..."
    # [fronts.problem_kwargs] the problem's keywords

    [[methods]]
    name = "nsga2"            # a method of optimizers.mo (label; method defaults to it)
    [methods.options]
    pop_size = 40
"""

from __future__ import annotations

import dataclasses
from typing import Any

from experiments.config.common import check_keys, check_label, positive_int

_EXPERIMENT_KEYS = ("track", "budget", "seeds", "master_seed", "out", "name")
_FRONT_KEYS = ("name", "problem", "pair", "problem_kwargs")
_METHOD_KEYS = ("name", "method", "options")


@dataclasses.dataclass(frozen=True)
class FrontSpec:
    """A registered problem (with its keywords) and a pair of its objectives, under a label."""

    name: str
    problem: str
    pair: tuple[str, str]
    problem_kwargs: tuple = ()

    def make(self):
        from qcar_gym.problems.registry import make_problem

        return make_problem(self.problem, **dict(self.problem_kwargs))

    def to_dict(self) -> dict:
        return {"name": self.name, "problem": self.problem, "pair": list(self.pair),
                "problem_kwargs": dict(self.problem_kwargs)}


@dataclasses.dataclass(frozen=True)
class MethodSpec:
    """A method of :func:`optimizers.mo.minimize_mo` with its options, under a label."""

    name: str
    method: str
    options: tuple = ()

    def to_dict(self) -> dict:
        return {"name": self.name, "method": self.method, "options": dict(self.options)}


@dataclasses.dataclass(frozen=True)
class MOConfig:
    """A parsed MO config (see the module docstring)."""

    budget: int
    seeds: int
    master_seed: int
    out: str
    fronts: tuple[FrontSpec, ...]
    methods: tuple[MethodSpec, ...]
    name: str = "Multi-objective benchmark"

    def to_dict(self) -> dict:
        return {"experiment": {"track": "mo", "name": self.name, "budget": self.budget, "seeds": self.seeds,
                               "master_seed": self.master_seed, "out": self.out},
                "fronts": [f.to_dict() for f in self.fronts], "methods": [m.to_dict() for m in self.methods]}

    def replace(self, **changes) -> "MOConfig":
        return dataclasses.replace(self, **changes)


def is_mo_config(data: dict) -> bool:
    """Whether a parsed config selects this track (``[experiment] track = "mo"``)."""
    return isinstance(data.get("experiment"), dict) and data["experiment"].get("track") == "mo"


def _front(i: int, t: Any) -> FrontSpec:
    where = f"fronts[{i}]"
    check_keys(where, t, _FRONT_KEYS)
    pair = t.get("pair")
    if not (isinstance(pair, list) and len(pair) == 2 and all(isinstance(p, str) for p in pair)):
        raise ValueError(f"{where}.pair={pair!r}; allowed: two objective names, e.g. ['HA', 'SD']")
    problem = t.get("problem", "paper")
    if not isinstance(problem, str):
        raise ValueError(f"{where}.problem must be a registered problem name, got {problem!r}")
    kw = t.get("problem_kwargs", {})
    if not isinstance(kw, dict):
        raise ValueError(f"{where}.problem_kwargs must be a table of the problem's keywords, got {kw!r}")
    spec = FrontSpec(name="-", problem=problem, pair=(pair[0], pair[1]), problem_kwargs=tuple(sorted(kw.items())))
    try:
        prob = spec.make()
        canon = (prob.canonical(pair[0]), prob.canonical(pair[1]))
        prob.objectives(canon)
        if prob.constraint_names:  # a front needs feasible designs: refused now, not when the report needs it
            prob.reference(canon[0])
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{where}: {exc}") from None
    label = t.get("name", f"{problem}-{canon[0]}-{canon[1]}")
    return dataclasses.replace(spec, name=check_label(f"{where}.name", label), pair=canon)


def _method(i: int, t: Any) -> MethodSpec:
    from optimizers.mo import check_options

    where = f"methods[{i}]"
    check_keys(where, t, _METHOD_KEYS)
    if "name" not in t:
        raise ValueError(f"{where}.name is required (a label; method defaults to it)")
    name = check_label(f"{where}.name", t["name"])
    method = t.get("method", name)
    opts = t.get("options", {})
    if not isinstance(opts, dict):
        raise ValueError(f"{where}.options must be a table, got {opts!r}")
    try:
        check_options(method, opts)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{where} (method {method!r}): {exc}") from None
    return MethodSpec(name=name, method=method, options=tuple(sorted(opts.items())))


def mo_config_from_dict(data: dict) -> MOConfig:
    """Validate a parsed MO config: unknown keys, labels that are no file names, unknown methods, bad options and
    objective names, methods that cannot take a constrained front's constraints -- all raise ``ValueError``."""
    from optimizers.mo import constrained_mo

    check_keys("the config", data, ("experiment", "fronts", "methods"))
    exp = data.get("experiment", {})
    check_keys("[experiment]", exp, _EXPERIMENT_KEYS)
    if exp.get("track") != "mo":
        raise ValueError(f"[experiment] track={exp.get('track')!r}; allowed: 'mo' for this track")
    for key in ("fronts", "methods"):
        if not isinstance(data.get(key, []), list):
            raise ValueError(f"{key} must be an array of tables ([[{key}]]), got {data[key]!r}")
    fronts = [_front(i, t) for i, t in enumerate(data.get("fronts", []))]
    methods = [_method(i, t) for i, t in enumerate(data.get("methods", []))]
    constrained = [f.name for f in fronts if f.make().constraint_names]
    unable = [m.name for m in methods if m.method not in constrained_mo()]
    if constrained and unable:
        raise ValueError(f"[[fronts]] {constrained} have constraints, which methods {unable} do not handle; "
                         f"allowed with constrained fronts: {list(constrained_mo())}")
    for what, items in (("fronts", fronts), ("methods", methods)):
        if not items:
            raise ValueError(f"the config has no [[{what}]]; allowed: at least one")
        labels = [x.name for x in items]
        if len(set(labels)) != len(labels):
            raise ValueError(f"[[{what}]] labels repeat: {labels}")
    master = exp.get("master_seed", 2007)
    if isinstance(master, bool) or not isinstance(master, int) or master < 0:
        raise ValueError(f"experiment.master_seed must be a non-negative integer, got {master!r}")
    out = exp.get("out", "results/mo")
    if not isinstance(out, str) or not out:
        raise ValueError(f"experiment.out must be a non-empty path string, got {out!r}")
    name = exp.get("name", MOConfig.name)
    if not isinstance(name, str):
        raise ValueError(f"experiment.name must be a string, got {name!r}")
    return MOConfig(budget=positive_int("experiment.budget", exp.get("budget", 2000)),
                    seeds=positive_int("experiment.seeds", exp.get("seeds", 5)), master_seed=master, out=out,
                    fronts=tuple(fronts), methods=tuple(methods), name=name)


__all__ = ["FrontSpec", "MOConfig", "MethodSpec", "is_mo_config", "mo_config_from_dict"]
