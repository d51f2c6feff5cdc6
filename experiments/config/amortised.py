"""The ``[[amortised]]`` table of a benchmark config: amortised vs per-condition design on a held-out test set."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from experiments.config.common import NO_ENTRIES, Table, check_keys, check_label, mapping, plain, positive_int, thaw

_AMORTISED_KEYS = ("name", "problem", "objective", "test_size", "budget", "methods", "dataset_sizes", "ranges",
                   "penalty", "seeds", "options")
#: Methods of the amortised track besides the registered optimisers (run per test condition).
AMORTISED_SPECIAL = ("rl", "dataset", "dataset-idw")
#: Options of the amortised ``rl`` method (PPO on the contextual env; :func:`experiments.tracks.amortised.rl.run_rl`)
#: and what each must be.
AMORTISED_RL_OPTIONS = ("n_envs", "rollouts", "learning_rate", "net_arch", "n_epochs", "log_std_init")


def check_rl_options(options: dict) -> None:
    """``ValueError`` naming the option, its value and what is allowed, for an unknown or bad ``rl`` option."""
    bad = sorted(set(options) - set(AMORTISED_RL_OPTIONS))
    if bad:
        raise ValueError(f"unknown amortised.options.rl key(s) {bad}; allowed: {list(AMORTISED_RL_OPTIONS)}")
    for key in ("n_envs", "rollouts", "n_epochs"):
        if key in options:
            positive_int(f"amortised.options.rl.{key}", options[key])
    lr = options.get("learning_rate", 1.0)
    if isinstance(lr, bool) or not isinstance(lr, (int, float)) or not (math.isfinite(lr) and lr > 0):
        raise ValueError(f"amortised.options.rl.learning_rate must be a finite number > 0, got {lr!r}")
    ls = options.get("log_std_init", 0.0)
    if isinstance(ls, bool) or not isinstance(ls, (int, float)) or not math.isfinite(ls):
        raise ValueError(f"amortised.options.rl.log_std_init must be a finite number, got {ls!r}")
    arch = options.get("net_arch", (1,))
    if not isinstance(arch, (list, tuple)) or not arch or any(
            isinstance(w, bool) or not isinstance(w, int) or w < 1 for w in arch):
        raise ValueError(f"amortised.options.rl.net_arch must be a non-empty list of positive integers (layer "
                         f"widths), got {arch!r}")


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
        # penalty = 10.0              # weight of the total violation in the score (default: the problem's exact penalty)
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
    ranges: Table = NO_ENTRIES
    penalty: float | None = None
    seeds: int = 1
    options: Table = NO_ENTRIES

    def __post_init__(self) -> None:
        from qcar_gym.problems.registry import condition_space, make_problem

        check_label("amortised.name", self.name)
        if not isinstance(self.problem, str):
            raise ValueError(f"amortised.problem must be a problem name string, got {self.problem!r}")
        condition_space(self.problem)
        if self.objective is not None:
            if not isinstance(self.objective, str):
                raise ValueError(f"amortised.objective must be a string, got {self.objective!r}")
            try:
                make_problem(self.problem).canonical(self.objective)
            except ValueError as exc:
                raise ValueError(f"amortised.objective: {exc}") from None
        positive_int("amortised.test_size", self.test_size)
        positive_int("amortised.seeds", self.seeds)
        positive_int("amortised.budget", self.budget)
        if self.budget < self.test_size:
            raise ValueError(f"amortised.budget ({self.budget}) must be at least test_size ({self.test_size}): "
                             "per-condition methods get budget // test_size evaluations each")
        if not isinstance(self.methods, tuple) or not self.methods or len(set(self.methods)) != len(self.methods):
            raise ValueError(f"amortised.methods must be a non-empty list of distinct names, got {self.methods!r}")
        for m in self.methods:
            check_label("amortised.methods[]", m)
        if not isinstance(self.dataset_sizes, tuple) or not self.dataset_sizes or sorted(set(self.dataset_sizes)) != \
                list(self.dataset_sizes):
            raise ValueError(f"amortised.dataset_sizes must be increasing distinct positive integers, got "
                             f"{self.dataset_sizes!r}")
        for k in self.dataset_sizes:
            positive_int("amortised.dataset_sizes[]", k)
        if self.penalty is not None and (isinstance(self.penalty, bool) or not isinstance(self.penalty, (int, float))
                                         or not self.penalty >= 0 or self.penalty == float("inf")):
            raise ValueError(f"amortised.penalty must be a finite number >= 0, got {self.penalty!r}")
        self.space()  # ranges inside the problem's
        unknown = sorted(set(dict(self.options)) - set(self.methods))
        if unknown:
            raise ValueError(f"amortised.options names methods {unknown} that are not in methods {list(self.methods)}")
        check_rl_options(self.method_options("rl"))
        for m in ("dataset", "dataset-idw"):
            if self.method_options(m):
                raise ValueError(f"amortised.options.{m}: the dataset baselines take no options, got "
                                 f"{self.method_options(m)!r}")

    def space(self):
        """The condition space train and test conditions are drawn from (the problem's, restricted)."""
        from qcar_gym.problems.registry import condition_space

        try:
            return condition_space(self.problem).restrict(**(thaw(self.ranges) or {}))
        except ValueError as exc:
            raise ValueError(f"amortised.ranges: {exc}") from None

    def method_options(self, method: str) -> dict:
        """Options of one method (``{}`` when none)."""
        return (thaw(self.options) or {}).get(method, {})

    def to_dict(self) -> dict:
        return {"name": self.name, "problem": self.problem, "objective": self.objective, "test_size": self.test_size,
                "budget": self.budget, "methods": list(self.methods), "dataset_sizes": list(self.dataset_sizes),
                "ranges": {k: list(v) for k, v in (thaw(self.ranges) or {}).items()}, "penalty": self.penalty,
                "seeds": self.seeds, "options": plain(thaw(self.options) or {})}


def parse_amortised(i: int, table: Any, check_methods: bool = True) -> AmortisedSpec:
    """An ``[[amortised]]`` table; with ``check_methods`` every optimiser method is resolved and its options
    checked now."""
    where = f"amortised[{i}]"
    check_keys(where, table, _AMORTISED_KEYS)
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
        spec = AmortisedSpec(**kw, ranges=mapping(f"{where}.ranges", table.get("ranges", {})),
                             options=mapping(f"{where}.options", options))
    except TypeError as exc:
        raise ValueError(f"{where}: {exc}") from None
    if check_methods:
        from experiments.config.optimizer import OptimizerSpec, check_optimizer

        for m in spec.methods:
            if m in AMORTISED_SPECIAL:
                continue
            try:
                check_optimizer(f"{where}.methods", OptimizerSpec(m, m, mapping("options", spec.method_options(m))))
            except ValueError as exc:
                raise ValueError(f"{where}.methods {m!r} is neither one of {list(AMORTISED_SPECIAL)} nor a usable "
                                 f"optimiser: {exc}") from None
    return spec




__all__ = ["AMORTISED_RL_OPTIONS", "AMORTISED_SPECIAL", "AmortisedSpec", "check_rl_options", "parse_amortised"]
