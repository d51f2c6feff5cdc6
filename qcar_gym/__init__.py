"""qcar-gym: quarter car with seated driver, its ride-comfort metrics and seat/suspension design problem.

Importing the package registers the Gymnasium environments (``qcar_gym/SeatSuspension-v0``).
"""

from qcar_gym.metrics.definitions import METRICS, MIXED_TERMS, force_frequency_response
from qcar_gym.model.params import DESIGN_NAMES, Params, make_params
from qcar_gym.problems.paper.problem import OBJECTIVES, Problem
from qcar_gym.problems.registry import make_problem, problem_names, register_problem
from qcar_gym.problems.conditions import ConditionSpace, condition_space, reference_for
from qcar_gym.problems.ride.problem import RideProblem, RideScenario
from qcar_gym.metrics import iso2631 as iso2631
from qcar_gym.model.roads import BumpRoad, ISO8608Road, StepRoad, make_road
from qcar_gym import envs as envs  # registers the Gymnasium ids

__version__ = "0.1.0"

__all__ = [
    "DESIGN_NAMES", "METRICS", "MIXED_TERMS", "OBJECTIVES", "Params", "Problem", "BumpRoad", "ISO8608Road",
    "StepRoad", "force_frequency_response", "make_params", "make_problem", "make_road",
    "problem_names", "register_problem", "ConditionSpace", "condition_space", "reference_for", "RideProblem", "RideScenario", "iso2631",
]
