"""Is a problem resolved by its time grid? Refuse degenerate problems when they are built.

The evaluators are exact at the samples, but the metrics are only meaningful when the grid resolves the dynamics
and the road, and when the horizon covers the transient:

* **Fastest mode.** CF takes its peak over the samples. A sinusoid sampled ``N`` times per period has a sampled
  maximum at most ``1 - cos(pi / N)`` below its true peak: 4.9 % for ``N = 10``. So every mode must get at least
  :data:`SAMPLES_PER_PERIOD` samples per period ``2 pi / |lam|`` (for a real mode, per ``2 pi`` time constants):
  ``|lam| dt <= 2 pi / 10``. The paper box has ``max |lam| = 74.6 1/s``, ``|lam| dt = 0.075`` at 1 ms.
* **Slowest mode.** The metrics integrate the response over ``[0, T]``; a horizon shorter than the slowest mode's
  time constant ``1 / min |Re lam|`` cuts the transient before it has decayed by ``1/e``, and every metric then
  measures where the horizon falls. The paper box's slowest time constant is 1.82 s, against ``T = 5 s``.
* **Road.** The first-order hold represents the road by its samples: the bump's half-sine (period
  ``2 length / speed``) and the shortest wave of an ISO 8608 road (period ``1 / (n_max speed)``) must get the same
  :data:`SAMPLES_PER_PERIOD` samples per period. A bump shorter than ``speed * dt`` is not seen at all.

The modal extremes are taken over the 16 corners of the design box (stiffness and damping are monotone along
each edge; over random designs the corners bound ``|lam|`` and ``|Re lam|`` of the paper box).
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from qcar_gym.model.state_space import first_order_matrix, mass_stiffness_damping
from qcar_gym.model.params import Params

#: Fewest samples per period of the fastest mode and of the road's shortest feature.
SAMPLES_PER_PERIOD: int = 10


def modal_extremes(params: Params) -> tuple[float, float]:
    """``(max |lam|, min |Re lam|)`` [1/s] over the eigenvalues of the design box's corners.

    Raises ``ValueError`` when the model is not finite there (e.g. ``m=1e-300`` or ``k_y=1e300`` overflow).
    """
    corners = np.array(list(itertools.product(*params.bounds)))
    with np.errstate(all="ignore"):
        M, K, C = mass_stiffness_damping(params, corners)
        A = first_order_matrix(M, K, C)
    if not np.isfinite(A).all():
        raise ValueError(
            "the model is not finite for these parameters (the state matrix overflows: "
            f"m={params.m!r}, m_s={params.m_s!r}, m_u={params.m_u!r}, k_y={params.k_y!r}, c_t={params.c_t!r}, "
            f"k_t={params.k_t!r}); use physical values"
        )
    lam = np.linalg.eigvals(A)
    return float(np.abs(lam).max()), float(np.abs(lam.real).min())


def check_resolved(params: Params, road) -> None:
    """Raise ``ValueError`` (naming the parameter, its value and the bound) unless the grid ``dt`` and horizon
    ``T`` resolve the model over the design box and the road (module docstring)."""
    dt, T = params.dt, params.T
    fastest, slowest = modal_extremes(params)
    limit = 2.0 * math.pi / SAMPLES_PER_PERIOD
    if fastest * dt > limit:
        raise ValueError(
            f"dt={dt!r} s does not resolve the fastest mode over the design box: |lambda| = {fastest:.4g} 1/s "
            f"(period {2 * math.pi / fastest:.3g} s) needs dt <= {limit / fastest:.3g} s "
            f"({SAMPLES_PER_PERIOD} samples per period); check dt and the masses/stiffnesses (m, m_u, k_y, k_t, ...)"
        )
    if slowest <= 0.0 or T < 1.0 / slowest:
        tau = math.inf if slowest <= 0.0 else 1.0 / slowest
        raise ValueError(
            f"T={T!r} s is shorter than the slowest mode's time constant over the design box "
            f"({tau:.4g} s = 1/min|Re lambda|): the metrics would measure where the horizon cuts the transient; "
            f"use T >= {tau:.3g} s"
        )
    name = getattr(road, "name", "")
    if name == "bump":
        period = 2.0 * road.length / road.speed
        if period < SAMPLES_PER_PERIOD * dt:
            raise ValueError(
                f"the bump (length={road.length!r} m at speed={road.speed!r} m/s, crossed in "
                f"{road.length / road.speed:.3g} s) is not resolved by dt={dt!r} s: its half-sine needs "
                f"length/speed >= {SAMPLES_PER_PERIOD // 2} dt = {SAMPLES_PER_PERIOD // 2 * dt:.3g} s "
                f"({SAMPLES_PER_PERIOD} samples per period)"
            )
    elif name == "iso8608":
        if road.n_max * road.speed * dt * SAMPLES_PER_PERIOD > 1.0:
            raise ValueError(
                f"the ISO 8608 road's shortest wave (n_max={road.n_max!r} cycles/m at speed={road.speed!r} m/s, "
                f"{road.n_max * road.speed:.4g} Hz) is not resolved by dt={dt!r} s: needs "
                f"n_max * speed * dt <= 1/{SAMPLES_PER_PERIOD} ({SAMPLES_PER_PERIOD} samples per period)"
            )


__all__ = ["SAMPLES_PER_PERIOD", "check_resolved", "modal_extremes"]
