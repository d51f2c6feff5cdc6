"""What the quarter-car problems share: the design ``(k_c, c_c, k_s, c_s)`` over a box of parameters, the classic
designs, and the normalised context a design env observes.

The observation of a quarter-car problem is its context (driver, vehicle, road), each entry divided by the paper
preset's value (or the road's default), so the paper scenario reads mostly ones:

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
"""

from __future__ import annotations

import math

import numpy as np

from qcar_gym.model.params import DESIGN_NAMES, DESIGN_UNITS, Params, make_params
from qcar_gym.model.roads import ISO8608_GD0, BumpRoad, ISO8608Road, StepRoad
from qcar_gym.model.state_space import as_designs
from qcar_gym.problems.base import Problem

#: Names of the observation entries, in order.
CONTEXT_FIELDS: tuple[str, ...] = (
    "m", "m_s", "m_u", "k_y", "c_t", "k_t",
    "road_step", "road_bump", "road_iso8608", "road_level", "road_speed", "road_length",
)
_PARAM_FIELDS = CONTEXT_FIELDS[:6]
_FLAGS = ("road_step", "road_bump", "road_iso8608")


def road_descriptor(road, h_default: float) -> list[float]:
    """The six road entries of the context (see the module table) of a step, bump or ISO 8608 road."""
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


def context_vector(params: Params, road) -> np.ndarray:
    """The normalised context ``(12,)`` float32 of parameters ``params`` on ``road`` (the module table)."""
    paper = make_params("paper")
    ratios = [getattr(params, f) / getattr(paper, f) for f in _PARAM_FIELDS]
    return np.array(ratios + road_descriptor(road, params.h), dtype=np.float32)


def params_overrides(params: Params, preset: str = "paper") -> dict:
    """The fields of ``params`` that differ from the preset's, as plain data (``make_params(preset, **them)``
    rebuilds ``params``)."""
    base, mine = make_params(preset).to_dict(), params.to_dict()
    return {k: v for k, v in mine.items() if v != base[k]}


class QuarterCarProblem(Problem):
    """A design problem of the quarter car with seated driver: designs ``(k_c, c_c, k_s, c_s)`` [N/m, N s/m, N/m,
    N s/m] in the box of :attr:`params`, the classic designs of the paper's Table 1, and the normalised context
    (driver, vehicle, road; the module table) as the design env's observation. Subclasses say which road the
    context shows (:meth:`observed_road`)."""

    design_names = DESIGN_NAMES
    design_units = DESIGN_UNITS
    params: Params

    @property
    def bounds(self) -> np.ndarray:
        """The design box ``(4, 2)`` of :attr:`params`."""
        return self.params.bounds_array

    @property
    def classic(self) -> dict[str, np.ndarray]:
        """``{"lower": x, "upper": x}``: Table 1's classic designs (cushion at its bounds, classic suspension)."""
        return self.params.classic

    def validate(self, X) -> np.ndarray:
        """Designs ``(n, 4)`` checked by :func:`qcar_gym.model.state_space.as_designs` (shape, finite, > 0, box)."""
        return as_designs(X, self.params)

    def named_designs(self) -> dict[str, np.ndarray]:
        """The classic designs, as ``"classic lower"`` and ``"classic upper"``."""
        c = self.classic
        return {"classic lower": c["lower"], "classic upper": c["upper"]}

    def observed_road(self):
        """The road the context describes (a :class:`~qcar_gym.model.roads.StepRoad`, ``BumpRoad`` or
        ``ISO8608Road``)."""
        raise NotImplementedError

    def observation(self) -> np.ndarray:
        """The normalised context ``(12,)`` float32 (the module table)."""
        return context_vector(self.params, self.observed_road())

    @property
    def observation_names(self) -> tuple[str, ...]:
        return CONTEXT_FIELDS

    def observation_high(self) -> np.ndarray:
        """1 for the road-type flags, the largest float32 for the ratios (an override may scale any of them)."""
        high = np.full(len(CONTEXT_FIELDS), np.finfo(np.float32).max, dtype=np.float32)
        high[[CONTEXT_FIELDS.index(f) for f in _FLAGS]] = 1.0
        return high


__all__ = ["CONTEXT_FIELDS", "QuarterCarProblem", "context_vector", "params_overrides", "road_descriptor"]
