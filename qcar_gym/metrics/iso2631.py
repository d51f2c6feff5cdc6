"""ISO 2631-1:1997 whole-body vibration: the Wk frequency weighting, its exact sampled response, comfort labels.

The Wk weighting (vertical, seated; the standard's Table 3 parameters) is the analog filter
``H = H_h H_l H_t H_s`` with

* ``H_h = s^2 / (s^2 + w1 s / Q1 + w1^2)``  (high-pass band limit, f1 = 0.4 Hz, Q1 = 1/sqrt 2)
* ``H_l = w2^2 / (s^2 + w2 s / Q2 + w2^2)``  (low-pass band limit, f2 = 100 Hz, Q2 = 1/sqrt 2)
* ``H_t = (1 + s/w3) / (1 + s/(Q4 w4) + s^2/w4^2)``  (acceleration-velocity transition, f3 = f4 = 12.5 Hz,
  Q4 = 0.63)
* ``H_s = (w5/w6)^2 (1 + s/(Q5 w5) + s^2/w5^2) / (1 + s/(Q6 w6) + s^2/w6^2)``  (upward step, f5 = 2.37 Hz,
  f6 = 3.35 Hz, Q5 = Q6 = 0.91)

An 8th-order filter is badly conditioned as one polynomial, so it is realised here as the four second-order
sections in series (:func:`wk_state_space`), each with states scaled by its own corner frequency.

* :func:`wk_gain` -- ``|Wk(j 2 pi f)|`` from the section formulas.
* :func:`wk_filter_sampled` -- the exact response of the analog filter to a sampled signal taken as
  piecewise linear between its samples (first-order hold), by an exact discretisation of the filter states;
  not an IIR approximation of the filter.
* :func:`vibration_metrics` -- weighted RMS ``AW``, ``VDV`` and ``MTVV`` (1 s running RMS maximum) of a
  weighted signal.
* :func:`comfort_labels` -- Annex C's (overlapping) comfort reactions of a weighted RMS acceleration.

The exact weighting of the *model's* accelerations (filter states appended to the quarter-car model, road input
first-order hold) is :func:`qcar_gym.metrics.weighted.weighted_response`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qcar_gym.model.params import positive_finite
from qcar_gym.model.simulate import foh_recurrence

# ISO 2631-1:1997 Table 3, weighting Wk: corner frequencies [Hz] and quality factors.
F1, F2, F3, F4, F5, F6 = 0.4, 100.0, 12.5, 12.5, 2.37, 3.35
Q1 = Q2 = 1.0 / math.sqrt(2.0)
Q4 = 0.63
Q5 = Q6 = 0.91
W1, W2, W3, W4, W5, W6 = (2.0 * math.pi * f for f in (F1, F2, F3, F4, F5, F6))

#: ISO 2631-1 Annex C: comfort reactions by weighted RMS acceleration [m/s^2]; the ranges overlap.
COMFORT_RANGES: tuple[tuple[float, float, str], ...] = (
    (0.0, 0.315, "not uncomfortable"),
    (0.315, 0.63, "a little uncomfortable"),
    (0.5, 1.0, "fairly uncomfortable"),
    (0.8, 1.6, "uncomfortable"),
    (1.25, 2.5, "very uncomfortable"),
    (2.0, math.inf, "extremely uncomfortable"),
)

#: Window of the running RMS behind MTVV [s] (ISO 2631-1 6.3.1: 1 s recommended).
MTVV_WINDOW = 1.0


def _sections(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The four section values ``H_h, H_l, H_t, H_s`` at complex ``s`` [rad/s], straight from the formulas."""
    h_h = s * s / (s * s + W1 * s / Q1 + W1 * W1)
    h_l = W2 * W2 / (s * s + W2 * s / Q2 + W2 * W2)
    h_t = (1.0 + s / W3) / (1.0 + s / (Q4 * W4) + s * s / (W4 * W4))
    h_s = (W5 / W6) ** 2 * (1.0 + s / (Q5 * W5) + s * s / (W5 * W5)) / (1.0 + s / (Q6 * W6) + s * s / (W6 * W6))
    return h_h, h_l, h_t, h_s


def wk_response(f) -> np.ndarray:
    """Complex ``Wk(j 2 pi f)`` for frequencies ``f`` [Hz] (any shape; ``f >= 0`` finite)."""
    f = _frequencies(f)
    h_h, h_l, h_t, h_s = _sections(2j * np.pi * f)
    return h_h * h_l * h_t * h_s


def wk_gain(f) -> np.ndarray:
    """``|Wk(j 2 pi f)|`` for frequencies ``f`` [Hz] (any shape), dimensionless (acceleration in, out)."""
    return np.abs(wk_response(f))


def _frequencies(f) -> np.ndarray:
    arr = np.asarray(f)
    if arr.dtype.kind not in "iuf":
        raise ValueError(f"f must be numeric frequencies [Hz], got dtype {arr.dtype}")
    arr = arr.astype(float)
    bad = ~np.isfinite(arr) | (arr < 0)
    if bad.any():
        raise ValueError(f"f must be finite and >= 0 [Hz], got {float(arr[bad].ravel()[0])!r}")
    return arr


@dataclass(frozen=True)
class StateSpace:
    """Single-input single-output ``x' = A x + b u``, ``y = c x + d u`` (``A`` (k, k), ``b``, ``c`` (k,))."""

    A: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: float

    def transfer(self, s) -> np.ndarray:
        """``c (sI - A)^-1 b + d`` at complex frequencies ``s`` [rad/s] (1-D)."""
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        k = self.A.shape[0]
        x = np.linalg.solve(s[:, None, None] * np.eye(k) - self.A, np.broadcast_to(self.b, (s.size, k))[..., None])
        return x[..., 0] @ self.c + self.d


def _section(w: float, q: float, n2: float, n1: float, n0: float) -> StateSpace:
    """``(n2 s^2 + n1 s + n0) / (s^2 + w s / q + w^2)`` with states scaled by ``w``:
    ``x1' = w x2``, ``x2' = -w x1 - (w/q) x2 + w u`` gives ``X1 = w^2 U / D`` and ``X2 = w s U / D``."""
    A = np.array([[0.0, w], [-w, -w / q]])
    b = np.array([0.0, w])
    c = np.array([(n0 - n2 * w * w) / (w * w), (n1 - n2 * w / q) / w])
    return StateSpace(A, b, c, n2)


def _series(first: StateSpace, second: StateSpace) -> StateSpace:
    """``second`` driven by the output of ``first``."""
    k1, k2 = first.A.shape[0], second.A.shape[0]
    A = np.zeros((k1 + k2, k1 + k2))
    A[:k1, :k1] = first.A
    A[k1:, :k1] = np.outer(second.b, first.c)
    A[k1:, k1:] = second.A
    b = np.concatenate([first.b, second.b * first.d])
    c = np.concatenate([second.d * first.c, second.c])
    return StateSpace(A, b, c, second.d * first.d)


def wk_sections() -> tuple[StateSpace, StateSpace, StateSpace, StateSpace]:
    """The sections ``H_h, H_l, H_t, H_s`` as second-order state spaces (same formulas as :func:`wk_gain`)."""
    h_h = _section(W1, Q1, 1.0, 0.0, 0.0)
    h_l = _section(W2, Q2, 0.0, 0.0, W2 * W2)
    # H_t = w4^2 (1 + s/w3) / (s^2 + w4 s/Q4 + w4^2)
    h_t = _section(W4, Q4, 0.0, W4 * W4 / W3, W4 * W4)
    # H_s = (w5/w6)^2 (w6/w5)^2 (s^2 + w5 s/Q5 + w5^2) / (s^2 + w6 s/Q6 + w6^2)
    h_s = _section(W6, Q6, 1.0, W5 / Q5, W5 * W5)
    return h_h, h_l, h_t, h_s


def wk_state_space() -> StateSpace:
    """The whole Wk filter, 8 states: the four sections in series (``d = 0``: relative degree 3)."""
    out = None
    for sec in wk_sections():
        out = sec if out is None else _series(out, sec)
    return out


@dataclass(frozen=True)
class ModalFilter:
    """Wk in its own modal coordinates: ``xi' = p xi + beta u``, ``y = gamma . xi`` (all (8,) complex)."""

    p: np.ndarray
    beta: np.ndarray
    gamma: np.ndarray
    cond: float


def _modal_filter() -> ModalFilter:
    ss = wk_state_space()
    p, U = np.linalg.eig(ss.A)  # distinct poles (four damped pairs): diagonalisable
    return ModalFilter(p=p, beta=np.linalg.solve(U, ss.b), gamma=ss.c @ U, cond=float(np.linalg.cond(U)))


#: The Wk filter's modal form, computed once (the filter is fixed).
WK_MODAL: ModalFilter = _modal_filter()


def foh_matrices(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact first-order-hold discretisation of ``x' = A x + B u`` (batched ``A`` (..., k, k), ``B`` (..., k)):
    ``x_{k+1} = Phi x_k + G0 u_k + G1 u_{k+1}`` for input linear between samples (one matrix exponential of the
    system augmented with ``u`` and ``u'``)."""
    k = A.shape[-1]
    M = np.zeros(A.shape[:-2] + (k + 2, k + 2))
    M[..., :k, :k] = A
    M[..., :k, k] = B
    M[..., k, k + 1] = 1.0
    from scipy.linalg import expm  # here, not at import: `import qcar_gym` stays light

    E = expm(M * dt)
    F1 = E[..., :k, k]
    F2 = E[..., :k, k + 1]
    return E[..., :k, :k], F1 - F2 / dt, F2 / dt


def wk_filter_sampled(a, dt: float) -> np.ndarray:
    """Wk-weighted signal of samples ``a`` (..., n_samples) taken every ``dt`` [s], filter initially at rest.

    Exact for the input that is linear between samples: the filter states are discretised with one matrix
    exponential (:func:`foh_matrices`), so the result is the analog filter's output at the samples, not a
    bilinear/IIR approximation. For the model's own accelerations use
    :func:`qcar_gym.metrics.weighted.weighted_response` (filter appended to the model: exact for the road's
    first-order hold instead of the acceleration's).
    """
    dt = positive_finite("dt [s]", dt)
    a = np.asarray(a)
    if a.dtype.kind not in "iuf" or a.ndim < 1 or a.shape[-1] < 2:
        raise ValueError(f"a must be numeric samples (..., n_samples >= 2), got dtype {a.dtype}, shape {a.shape}")
    a = a.astype(float)
    if not np.isfinite(a).all():
        raise ValueError("a must be finite")
    ss = wk_state_space()
    Phi, G0, G1 = foh_matrices(ss.A, ss.b, dt)
    flat = a.reshape(-1, a.shape[-1])
    xs = foh_recurrence(Phi, G0, G1, flat.T)  # (samples, rows, N) filter states, from rest
    return (np.moveaxis(xs, 0, 1) @ ss.c + ss.d * flat).reshape(a.shape)


def vibration_metrics(aw: np.ndarray, dt: float, *, window: float = MTVV_WINDOW) -> dict[str, np.ndarray]:
    """ISO 2631-1 values of a weighted acceleration ``aw`` (..., n_samples) sampled every ``dt`` [s].

    Returns ``AW`` (RMS over the record, trapezoid rule) [m/s^2], ``VDV = (int aw^4 dt)^(1/4)`` [m/s^1.75] and
    ``MTVV`` = the maximum of the running RMS ``sqrt(1/tau int_{t - tau}^t aw^2 dt)`` over ``t >= tau``
    (``tau = window``, 1 s by default, a whole number of samples) [m/s^2]; each of shape ``aw.shape[:-1]``.
    """
    dt = positive_finite("dt [s]", dt)
    aw = np.asarray(aw, dtype=float)
    n = aw.shape[-1]
    duration = (n - 1) * dt
    steps = window / dt
    if abs(steps - round(steps)) > 1e-9 * max(1.0, steps) or round(steps) < 1:
        raise ValueError(f"window must be a positive whole number of samples dt={dt!r}, got {window!r}")
    steps = int(round(steps))
    if steps > n - 1:
        raise ValueError(f"window={window!r} s is longer than the record ({duration!r} s)")
    a2 = aw * aw
    seg = 0.5 * dt * (a2[..., 1:] + a2[..., :-1])  # trapezoid pieces of int aw^2
    cum = np.concatenate([np.zeros(aw.shape[:-1] + (1,)), np.cumsum(seg, axis=-1)], axis=-1)
    running = (cum[..., steps:] - cum[..., :-steps]) / window
    a4 = a2 * a2
    return {
        "AW": np.sqrt(cum[..., -1] / duration),
        "VDV": (0.5 * dt * (a4[..., 1:] + a4[..., :-1]).sum(axis=-1)) ** 0.25,
        "MTVV": np.sqrt(running.max(axis=-1)),
    }


def comfort_labels(aw: float) -> tuple[str, ...]:
    """Every ISO 2631-1 Annex C comfort reaction whose range holds ``aw`` [m/s^2] (the ranges overlap)."""
    if isinstance(aw, (bool, np.bool_, str, bytes)):
        raise ValueError(f"aw must be a finite number >= 0 [m/s^2], got {aw!r}")
    try:
        v = float(aw)
    except (TypeError, ValueError):
        raise ValueError(f"aw must be a finite number >= 0 [m/s^2], got {aw!r}") from None
    if not math.isfinite(v) or v < 0:
        raise ValueError(f"aw must be a finite number >= 0 [m/s^2], got {aw!r}")
    # "less than 0.315" and "greater than 2": open ends; the inner ranges include both ends.
    out = []
    for lo, hi, label in COMFORT_RANGES:
        if (lo == 0.0 and v < hi) or (math.isinf(hi) and v > lo) or (lo <= v <= hi and lo > 0 and not math.isinf(hi)):
            out.append(label)
    return tuple(out)


__all__ = ["COMFORT_RANGES", "MTVV_WINDOW", "StateSpace", "WK_MODAL", "comfort_labels", "foh_matrices",
           "vibration_metrics", "wk_filter_sampled", "wk_gain", "wk_response", "wk_sections", "wk_state_space"]
