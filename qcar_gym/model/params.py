"""Model parameters of the quarter car with seated driver (paper preset and overrides).

All values are SI. The paper preset follows the project's problem statement ``docs/model.md`` (the paper's
text lost every ``0`` digit; that page is the project's reading of it).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

#: Names of the design variables, in the order used everywhere.
DESIGN_NAMES: tuple[str, str, str, str] = ("k_c", "c_c", "k_s", "c_s")
#: Units of the design variables.
DESIGN_UNITS: tuple[str, str, str, str] = ("N/m", "N s/m", "N/m", "N s/m")

# Cushion ranges from Wan & Schimmels (1997) as read in docs/model.md.
_K_C_RANGE = (2_500.0, 20_000.0)
_C_C_RANGE = (131.59, 1_649.3)


def positive_finite(name: str, value: float) -> float:
    """``value`` as a float, or ``ValueError`` naming ``name`` unless it is a finite number > 0 (not a bool or
    a string: nothing is coerced)."""
    if isinstance(value, (bool, np.bool_, str, bytes)):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}") from None
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return v


@dataclass(frozen=True)
class Params:
    """Immutable physical parameters, road step and time grid of the paper scenario.

    Parameters
    ----------
    m : float
        Driver mass [kg]; the thorax/head gets ``m_t = 2 m / 7``, the pelvis with seat ``m_p = 5 m / 7``.
    m_s, m_u : float
        Sprung and unsprung mass [kg].
    k_y : float
        Tyre stiffness [N/m] (spring only, the tyre never leaves the road).
    c_t, k_t : float
        Thorax-pelvis damping [N s/m] and stiffness [N/m].
    k_s_classic, c_s_classic : float
        The "classic" suspension [N/m], [N s/m]; the default suspension bounds are +-50 % of it.
    h : float
        Road step height [m] (the model is linear: CF and the normalised objective do not depend on it).
    T, dt : float
        Horizon and sampling step [s]; ``T / dt`` must be an integer. Samples are ``t_k = k dt``, ``k = 0..T/dt``.
    bounds : array-like (4, 2) or None
        Design box ``[[lo, hi], ...]`` in the order ``(k_c, c_c, k_s, c_s)``. ``None`` means the paper's box:
        the cushion ranges and +-50 % of the classic suspension.
    """

    m: float = 65.0
    m_s: float = 240.0
    m_u: float = 36.0
    k_y: float = 160_000.0
    c_t: float = 1_360.0
    k_t: float = 45_005.3
    k_s_classic: float = 16_000.0
    c_s_classic: float = 980.0
    h: float = 0.02
    T: float = 5.0
    dt: float = 1e-3
    bounds: tuple[tuple[float, float], ...] | None = field(default=None)

    def __post_init__(self) -> None:
        for f in ("m", "m_s", "m_u", "k_y", "c_t", "k_t", "k_s_classic", "c_s_classic", "h", "T", "dt"):
            object.__setattr__(self, f, positive_finite(f, getattr(self, f)))
        ratio = self.T / self.dt
        if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio):
            raise ValueError(f"dt must divide T into an integer number of steps, got T={self.T!r}, dt={self.dt!r}")
        if round(ratio) < 2:
            raise ValueError(f"T/dt must be at least 2 steps, got T={self.T!r}, dt={self.dt!r}")
        b = self.bounds
        if b is None:
            ks, cs = self.k_s_classic, self.c_s_classic
            b = (_K_C_RANGE, _C_C_RANGE, (0.5 * ks, 1.5 * ks), (0.5 * cs, 1.5 * cs))
        flat = np.asarray(b, dtype=object).ravel() if not isinstance(b, np.ndarray) else b.ravel()
        wrong = [v for v in flat if isinstance(v, (bool, np.bool_, str, bytes, complex, np.complexfloating))
                 or not isinstance(v, (int, float, np.integer, np.floating))]
        if wrong:  # nothing is coerced: a string, a bool or a complex number is no bound
            raise ValueError(f"bounds must be a (4, 2) array of real numbers [[lo, hi], ...] for {DESIGN_NAMES}, "
                             f"got the entry {wrong[0]!r}")
        arr = np.asarray(b, dtype=float) if not isinstance(b, np.ndarray) else b.astype(float)
        if arr.shape != (4, 2):
            raise ValueError(f"bounds must have shape (4, 2) for {DESIGN_NAMES}, got shape {arr.shape}")
        for i, name in enumerate(DESIGN_NAMES):
            lo, hi = arr[i]
            if not (np.isfinite(lo) and np.isfinite(hi) and 0.0 < lo < hi):
                raise ValueError(
                    f"bounds for {name} must be finite with 0 < lo < hi, got [{float(lo)!r}, {float(hi)!r}]"
                )
        object.__setattr__(self, "bounds", tuple((float(lo), float(hi)) for lo, hi in arr))
        # The classic designs (Table 1) use the classic suspension: it must be a design of the box.
        for i, f in ((2, "k_s_classic"), (3, "c_s_classic")):
            lo, hi = self.bounds[i]
            if not lo <= getattr(self, f) <= hi:
                raise ValueError(
                    f"{f}={getattr(self, f)!r} is outside the bounds of {DESIGN_NAMES[i]} [{lo!r}, {hi!r}]; "
                    f"the classic designs need it inside the box: pass {f} inside the bounds too"
                )

    # Derived quantities -------------------------------------------------------------------------
    @property
    def m_t(self) -> float:
        """Thorax/head apparent mass [kg] (2m/7)."""
        return 2.0 * self.m / 7.0

    @property
    def m_p(self) -> float:
        """Pelvis/lower body with seat apparent mass [kg] (5m/7)."""
        return 5.0 * self.m / 7.0

    @property
    def n_steps(self) -> int:
        """Number of sampling steps ``T / dt`` (there are ``n_steps + 1`` samples)."""
        return int(round(self.T / self.dt))

    @property
    def t(self) -> np.ndarray:
        """Sample times ``t_k = k dt`` [s], shape ``(n_steps + 1,)``."""
        return np.arange(self.n_steps + 1) * self.dt

    @property
    def bounds_array(self) -> np.ndarray:
        """Design box as a fresh ``(4, 2)`` array."""
        return np.array(self.bounds, dtype=float)

    @property
    def classic(self) -> dict[str, np.ndarray]:
        """Table 1's two classic designs: cushion at its lower / upper bounds with the classic suspension."""
        b = self.bounds_array
        susp = [self.k_s_classic, self.c_s_classic]
        return {
            "lower": np.array([b[0, 0], b[1, 0], *susp]),
            "upper": np.array([b[0, 1], b[1, 1], *susp]),
        }

    def replace(self, **overrides) -> "Params":
        """A copy with some fields replaced; unknown names raise ``ValueError`` listing the allowed ones."""
        return dataclasses.replace(self, **check_overrides(overrides))

    def to_dict(self) -> dict:
        """Plain-data view (JSON serialisable)."""
        d = dataclasses.asdict(self)
        d["bounds"] = [list(b) for b in self.bounds]
        return d


PARAM_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(Params))

PRESETS: dict[str, Params] = {"paper": Params()}


class ParamsDesignBox:
    """Mixin of the problems defined over ``self.params``: their design box and classic designs are the
    parameters' (:attr:`Params.bounds_array`, :attr:`Params.classic`)."""

    params: Params

    @property
    def bounds(self) -> np.ndarray:
        return self.params.bounds_array

    @property
    def classic(self) -> dict[str, np.ndarray]:
        return self.params.classic


def check_overrides(overrides: dict) -> dict:
    """Validate override names against :class:`Params` fields."""
    unknown = sorted(set(overrides) - set(PARAM_FIELDS))
    if unknown:
        raise ValueError(f"unknown parameter(s) {unknown}; allowed: {list(PARAM_FIELDS)}")
    return overrides


def make_params(preset: str = "paper", **overrides) -> Params:
    """The named preset with keyword overrides (``m, m_s, m_u, k_y, c_t, k_t, h, T, dt, bounds, ...``)."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; available: {sorted(PRESETS)}")
    return PRESETS[preset].replace(**overrides)
