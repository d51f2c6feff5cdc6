"""qcar-gym: quarter car with seated driver, its ride-comfort metrics and seat/suspension design problem.

Importing the package registers the Gymnasium environments (``qcar_gym/SeatSuspension-v0``).
"""

from .metrics import METRICS, MIXED_TERMS, force_frequency_response
from .params import DESIGN_NAMES, Params, make_params
from .problem import OBJECTIVES, Problem, make_problem
from .roads import BumpRoad, ISO8608Road, StepRoad, make_road
from . import envs as envs  # registers the Gymnasium ids

__version__ = "0.1.0"

__all__ = [
    "DESIGN_NAMES", "METRICS", "MIXED_TERMS", "OBJECTIVES", "Params", "Problem", "BumpRoad", "ISO8608Road",
    "StepRoad", "force_frequency_response", "make_params", "make_problem", "make_road",
]
