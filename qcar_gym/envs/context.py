"""The observation of the design environments: the episode's context (driver, vehicle, road), normalised.

The design problem has no state, so what an agent observes is the fixed context it designs for. Each entry is
divided by the paper preset's value (or the road class's default), so the paper scenario reads mostly ones:

==== ================ ==============================================================================
 i   name             value
==== ================ ==============================================================================
 0   ``m``            driver mass / paper ``m`` (65 kg)
 1   ``m_s``          sprung mass / 240 kg
 2   ``m_u``          unsprung mass / 36 kg
 3   ``k_y``          tyre stiffness / 160 000 N/m
 4   ``c_t``          thorax damping / 1 360 N s/m
 5   ``k_t``          thorax stiffness / 45 005.3 N/m
 6   ``road_step``    1 for a step road, else 0
 7   ``road_bump``    1 for a half-sine bump, else 0
 8   ``road_iso8608`` 1 for an ISO 8608 random road, else 0
 9   ``road_level``   step height / paper ``h``; bump height / default bump height;
                      ISO: ``sqrt(G_d(n0) / G_d,C(n0))`` (amplitude relative to class C)
 10  ``road_speed``   0 (step); bump or ISO speed / that road's default speed
 11  ``road_length``  bump length / default bump length; else 0
==== ================ ==============================================================================

The random phases of an ISO road (its seed) are not observed: every road of one class and speed looks alike.
The ride problem (``problem="ride"``) reads as an ISO 8608 road of its scenario's class and speed; its working
space ``s_max`` is not observed. The robust problem (``problem="robust"``) reads as its base problem with the
driver mass of ``m`` the mass distribution's mean (80 kg for the default uniform 50-110 kg: ``m/65`` = 1.23).
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from qcar_gym.model.params import make_params
from qcar_gym.problems.paper.problem import Problem
from qcar_gym.model.roads import ISO8608_GD0, BumpRoad, ISO8608Road, StepRoad

#: Names of the observation entries, in order.
CONTEXT_FIELDS: tuple[str, ...] = (
    "m", "m_s", "m_u", "k_y", "c_t", "k_t",
    "road_step", "road_bump", "road_iso8608", "road_level", "road_speed", "road_length",
)
_PARAM_FIELDS = CONTEXT_FIELDS[:6]


def context_space() -> spaces.Box:
    """Observation space: a float32 ``Box`` of shape ``(12,)``, low 0; high 1 for the road-type flags and the
    largest float32 for the ratios (an override may scale any of them arbitrarily)."""
    high = np.full(len(CONTEXT_FIELDS), np.finfo(np.float32).max, dtype=np.float32)
    high[[CONTEXT_FIELDS.index(f) for f in ("road_step", "road_bump", "road_iso8608")]] = 1.0
    return spaces.Box(low=np.zeros_like(high), high=high, dtype=np.float32)


def _road_descriptor(road, h_default: float) -> list[float]:
    paper_h = make_params("paper").h
    if isinstance(road, StepRoad):
        h = road.h if road.h is not None else h_default
        return [1.0, 0.0, 0.0, h / paper_h, 0.0, 0.0]
    if isinstance(road, BumpRoad):
        d = BumpRoad()
        return [0.0, 1.0, 0.0, road.height / d.height, road.speed / d.speed, road.length / d.length]
    if isinstance(road, ISO8608Road):
        d = ISO8608Road()
        level = math.sqrt(ISO8608_GD0[road.road_class] / ISO8608_GD0[d.road_class])
        return [0.0, 0.0, 1.0, level, road.speed / d.speed, 0.0]
    raise ValueError(f"road must be a StepRoad, BumpRoad or ISO8608Road, got {road!r}")


def context_observation(problem: Problem) -> np.ndarray:
    """The normalised context of ``problem`` as a float32 ``(12,)`` array (see the module table)."""
    paper = make_params("paper")
    dist = getattr(problem, "distribution", None)
    if dist is not None:  # the robust problem: its base problem's context at the population's mean driver mass
        problem = problem.base.with_conditions(m=dist.expected_mass)
    p = problem.params
    ratios = [getattr(p, f) / getattr(paper, f) for f in _PARAM_FIELDS]
    road = getattr(problem, "road", None)
    if road is None:  # the ride problem: a stationary ISO 8608 road of its scenario's class and speed
        road = ISO8608Road(road_class=problem.scenario.road_class, speed=problem.scenario.speed)
    return np.array(ratios + _road_descriptor(road, p.h), dtype=np.float32)


__all__ = ["CONTEXT_FIELDS", "context_observation", "context_space"]
