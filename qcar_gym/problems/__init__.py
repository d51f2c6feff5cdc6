"""Design problems: the contract (:mod:`~qcar_gym.problems.base`), the registry, conditions, the shared reference
store, penalty rule, datasets and fronts, and one folder per built-in problem (``paper/``, ``ride/``, ``robust/``)."""

from qcar_gym.problems.base import NoFeasibleDesign, Problem
from qcar_gym.problems.conditions import ConditionSpace
from qcar_gym.problems.registry import (condition_space, make_problem, problem_names, problem_spec, reference_for,
                                        register_problem)

__all__ = ["ConditionSpace", "NoFeasibleDesign", "Problem", "condition_space", "make_problem", "problem_names",
           "problem_spec", "reference_for", "register_problem"]
