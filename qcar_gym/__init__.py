"""qcar-gym: quarter car with seated driver, its ride-comfort metrics and seat/suspension design problems.

Importing the package registers the Gymnasium environments (``qcar_gym/SeatSuspension-v0`` and the others of
:mod:`qcar_gym.envs`; at once when Gymnasium is already imported, else as soon as it is,
:mod:`qcar_gym.utils.post_import`) and the design problems (:func:`make_problem`); everything else, numpy
included, is imported on first use, so ``import qcar_gym`` stays cheap.

Layers, lowest first (a module imports only from its own layer or below): ``utils`` -> ``model`` (parameters,
state space, roads, simulation) -> ``metrics`` (step, sampled-road and stationary metrics, ISO 2631) ->
``references`` (deterministic solvers, Pareto fronts) -> ``problems`` (the contract, registry, built-in problems,
datasets) -> ``envs`` (Gymnasium envs, SB3 adapters) -> ``reports`` (paper reproduction, figures) -> ``cli``.
"""

from __future__ import annotations

import importlib

from qcar_gym.utils.post_import import when_imported


def _register_envs() -> None:
    """Register the Gymnasium ids (lazy entry points: imports no env module)."""
    importlib.import_module("qcar_gym.envs")


when_imported("gymnasium", _register_envs)

__version__ = "0.1.0"

#: Public names, each imported from its module on first access.
_EXPORTS: dict[str, str] = {
    "METRICS": "qcar_gym.metrics.definitions", "MIXED_TERMS": "qcar_gym.metrics.definitions",
    "force_frequency_response": "qcar_gym.metrics.definitions",
    "DESIGN_NAMES": "qcar_gym.model.params", "Params": "qcar_gym.model.params", "make_params": "qcar_gym.model.params",
    "BumpRoad": "qcar_gym.model.roads", "ISO8608Road": "qcar_gym.model.roads", "StepRoad": "qcar_gym.model.roads",
    "make_road": "qcar_gym.model.roads",
    "Problem": "qcar_gym.problems.base", "NoFeasibleDesign": "qcar_gym.problems.base",
    "ConditionSpace": "qcar_gym.problems.conditions",
    "make_problem": "qcar_gym.problems.registry", "problem_names": "qcar_gym.problems.registry",
    "register_problem": "qcar_gym.problems.registry", "condition_space": "qcar_gym.problems.registry",
    "reference_for": "qcar_gym.problems.registry",
    "check_problem": "qcar_gym.problems.checker",
    "OBJECTIVES": "qcar_gym.problems.paper.problem", "PaperProblem": "qcar_gym.problems.paper.problem",
    "RideProblem": "qcar_gym.problems.ride.problem", "RideScenario": "qcar_gym.problems.ride.problem",
    "RobustProblem": "qcar_gym.problems.robust.problem", "MassDistribution": "qcar_gym.problems.robust.problem",
}
_SUBMODULES = ("iso2631", "envs")


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
    elif name == "iso2631":
        value = importlib.import_module("qcar_gym.metrics.iso2631")
    elif name == "envs":
        value = importlib.import_module("qcar_gym.envs")
    else:
        raise AttributeError(f"module 'qcar_gym' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS, *_SUBMODULES])


__all__ = sorted([*_EXPORTS, *_SUBMODULES])
