"""Ride-comfort and road-holding metrics of docs/model.md, as pure batched functions.

On a sampled response (``(n, n_samples)`` arrays, step ``dt``), integrals use the trapezoid rule:

* ``HA  = 1/2 int a_t^2 dt``  (head acceleration)
* ``CF  = max_k |a_t(t_k)| / sqrt(mean_k a_t(t_k)^2)``  (crest factor over all samples)
* ``SD  = 1/2 int (z_s - z_u)^2 dt``,  ``TD = 1/2 int (z_u - z_r)^2 dt``
* ``SMA = 1/2 int a_s^2 dt``
* ``VDV = (int a_t^4 dt)^(1/4)``
"""

from __future__ import annotations

import numpy as np

from qcar_gym.model.state_space import IT, state_space
from qcar_gym.model.params import Params
from qcar_gym.model.simulate import Response

#: Metric names every evaluation returns (besides ``J_mixed``).
METRICS: tuple[str, ...] = ("HA", "CF", "SD", "TD", "SMA", "VDV")
#: Units of the step-road metrics (SI; ``HA = 1/2 int a^2 dt`` is in (m/s^2)^2 s, and so on).
METRIC_UNITS: dict[str, str] = {"HA": "m^2/s^3", "CF": "1", "SD": "m^2 s", "TD": "m^2 s", "SMA": "m^2/s^3",
                                "VDV": "m/s^1.75", "J_mixed": "1"}
#: The objectives combined in the mixed objective (global criterion method, paper eq. 5).
MIXED_TERMS: tuple[str, ...] = ("HA", "CF", "SD", "TD")
#: Units of the step-road metrics (docs/model.md): HA, SMA = 1/2 int a^2 dt -> m^2/s^3; SD, TD = 1/2 int
#: (displacement)^2 dt -> m^2 s; VDV = (int a_t^4 dt)^(1/4) -> m/s^1.75; CF and J_mixed are dimensionless.
METRIC_UNITS: dict[str, str] = {"HA": "m²/s³", "CF": "-", "SD": "m²·s", "TD": "m²·s", "SMA": "m²/s³",
                                "VDV": "m/s^1.75", "J_mixed": "-"}


def trapezoid(y: np.ndarray, dt: float) -> np.ndarray:
    """Trapezoid rule over the last axis with constant step ``dt``."""
    return dt * (y.sum(axis=-1) - 0.5 * (y[..., 0] + y[..., -1]))


def crest_factor(a: np.ndarray, a2: np.ndarray | None = None) -> np.ndarray:
    """Peak over RMS along the last axis (``a2``: ``a * a`` if already computed)."""
    return np.abs(a).max(axis=-1) / np.sqrt(np.mean(a * a if a2 is None else a2, axis=-1))


def response_metrics(resp: Response, dt: float) -> dict[str, np.ndarray]:
    """All metrics of :data:`METRICS` for a sampled response, each an ``(n,)`` array."""
    return output_metrics(resp.a_t, resp.a_s, resp.suspension_deflection, resp.tyre_deflection, dt)


def output_metrics(a_t: np.ndarray, a_s: np.ndarray, sd: np.ndarray, td: np.ndarray, dt: float
                   ) -> dict[str, np.ndarray]:
    """Metrics from sampled head and sprung accelerations, suspension and tyre deflections ``(n, samples)``."""
    # Sums of squares as row dot products (one pass each, no temporaries); the same trapezoid rule.
    def half_trapezoid_of_square(y: np.ndarray) -> np.ndarray:
        return 0.5 * dt * (np.einsum("...k,...k->...", y, y) - 0.5 * (y[..., 0] ** 2 + y[..., -1] ** 2))

    a2 = a_t * a_t
    sum_a2 = a2.sum(axis=-1)
    peak = np.maximum(a_t.max(axis=-1), -a_t.min(axis=-1))
    return {
        "HA": 0.5 * dt * (sum_a2 - 0.5 * (a2[..., 0] + a2[..., -1])),
        "CF": peak / np.sqrt(sum_a2 / a_t.shape[-1]),
        "SD": half_trapezoid_of_square(sd),
        "TD": half_trapezoid_of_square(td),
        "SMA": half_trapezoid_of_square(a_s),
        "VDV": (dt * (np.einsum("...k,...k->...", a2, a2) - 0.5 * (a2[..., 0] ** 2 + a2[..., -1] ** 2))) ** 0.25,
    }


def mixed_objective(metrics: dict[str, np.ndarray], ideal: dict[str, float]) -> np.ndarray:
    """``J_mixed = sum_i ((J_i - J_i*) / J_i*)^2`` over ``HA, CF, SD, TD`` (paper eq. 5)."""
    return sum(((metrics[k] - ideal[k]) / ideal[k]) ** 2 for k in MIXED_TERMS)


def force_frequency_response(params: Params, X: np.ndarray, freq_hz: np.ndarray) -> np.ndarray:
    """Complex ``F(jw) / Z_r(jw)`` [N/m] of the pelvis->thorax force, shape ``(n, n_freq)`` (paper Fig. 6).

    ``F = -m_t a_t`` and ``a_t = A[4, :] x``, so ``F / Z_r = -m_t A[4, :] (jw I - A)^-1 B``.
    """
    A, B = state_space(params, np.atleast_2d(X))
    w = 2.0 * np.pi * np.asarray(freq_hz, dtype=float)
    eye = np.eye(A.shape[1])
    M = 1j * w[None, :, None, None] * eye - A[:, None]  # (n, f, 8, 8)
    rhs = np.broadcast_to(B[:, None, :, None], M.shape[:3] + (1,)).astype(complex)
    x = np.linalg.solve(M, rhs)[..., 0]  # (n, f, 8)
    return -params.m_t * np.einsum("nj,nfj->nf", A[:, 4 + IT, :], x)


def to_db(H: np.ndarray) -> np.ndarray:
    """Magnitude in dB re 1 (N/m for the force response)."""
    return 20.0 * np.log10(np.abs(H))
