"""Road profiles ``z_r(t)`` seen by the tyre, sampled at the model's time grid.

The response is exact at the samples for the input's piecewise-linear interpolant between samples
(first-order hold). For the step this *is* the road (constant ``h`` from ``t = 0``); for the bump and the
random road it is the profile sampled every ``dt`` (a 1 ms grid at road speeds resolves both well).

* :class:`StepRoad` — the paper's scenario: a step of height ``h`` at ``t = 0``, system at rest.
* :class:`BumpRoad` — a half-sine bump of height ``height`` and length ``length`` crossed at ``speed``.
* :class:`ISO8608Road` — a random road of ISO 8608 class A-H (displacement PSD
  ``G_d(n) = G_d(n0) (n / n0)^-2``, ``n0 = 0.1`` cycles/m), as a sum of cosines with seeded random phases.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qcar_gym.model.params import positive_finite as _positive

# ISO 8608:2016 Table: geometric mean of G_d(n0) for each class [m^3], n0 = 0.1 cycles/m.
ISO8608_GD0: dict[str, float] = {
    c: 16e-6 * 4.0**i for i, c in enumerate("ABCDEFGH")
}


@dataclass(frozen=True)
class StepRoad:
    """Step of height ``h`` [m] at ``t = 0``; ``h=None`` takes the parameters' ``h``."""

    h: float | None = None
    name = "step"

    def __post_init__(self) -> None:
        if self.h is not None:
            object.__setattr__(self, "h", _positive("h", self.h))

    def profile(self, t: np.ndarray, h_default: float) -> np.ndarray:
        return np.full(np.shape(t), self.h if self.h is not None else h_default)


@dataclass(frozen=True)
class BumpRoad:
    """Half-sine bump: ``z_r = height sin(pi v t / length)`` while ``0 <= v t <= length``, else 0."""

    height: float = 0.05
    length: float = 0.5
    speed: float = 5.0
    name = "bump"

    def __post_init__(self) -> None:
        for f in ("height", "length", "speed"):
            object.__setattr__(self, f, _positive(f, getattr(self, f)))

    def profile(self, t: np.ndarray, h_default: float) -> np.ndarray:
        x = self.speed * np.asarray(t, dtype=float)
        return np.where((x >= 0) & (x <= self.length), self.height * np.sin(np.pi * x / self.length), 0.0)


@dataclass(frozen=True)
class ISO8608Road:
    """ISO 8608 random road of class ``road_class`` driven at ``speed`` [m/s].

    The profile is ``sum_i sqrt(2 G_d(n_i) dn) cos(2 pi n_i x + phi_i)`` over ``n_waves`` spatial frequencies
    spaced evenly in ``[n_min, n_max]`` cycles/m, phases uniform from ``seed``; it is shifted so that
    ``z_r(0) = 0`` (the car starts at rest in static equilibrium on the road).
    """

    road_class: str = "C"
    speed: float = 20.0
    seed: int = 0
    n_min: float = 0.011
    n_max: float = 2.83
    n_waves: int = 400
    name = "iso8608"

    def __post_init__(self) -> None:
        if self.road_class not in ISO8608_GD0:
            raise ValueError(f"road_class must be one of {sorted(ISO8608_GD0)}, got {self.road_class!r}")
        for f in ("speed", "n_min", "n_max"):
            object.__setattr__(self, f, _positive(f, getattr(self, f)))
        if not self.n_min < self.n_max:
            raise ValueError(f"n_min must be < n_max, got n_min={self.n_min!r}, n_max={self.n_max!r}")
        if isinstance(self.n_waves, (bool, np.bool_)) or not isinstance(self.n_waves, (int, np.integer)) \
                or self.n_waves < 1:
            raise ValueError(f"n_waves must be a positive integer, got {self.n_waves!r}")
        if isinstance(self.seed, (bool, np.bool_)) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")

    def profile(self, t: np.ndarray, h_default: float) -> np.ndarray:
        rng = np.random.default_rng(int(self.seed))
        dn = (self.n_max - self.n_min) / self.n_waves
        n = self.n_min + dn * (np.arange(self.n_waves) + 0.5)
        amp = np.sqrt(2.0 * ISO8608_GD0[self.road_class] * (n / 0.1) ** -2 * dn)
        phi = rng.uniform(0.0, 2.0 * np.pi, self.n_waves)
        x = self.speed * np.asarray(t, dtype=float).ravel()
        z = np.empty_like(x)
        for i in range(0, x.size, 2048):  # chunks keep the (samples, waves) temporary small
            z[i : i + 2048] = np.cos(2.0 * np.pi * np.multiply.outer(x[i : i + 2048], n) + phi) @ amp
        return (z - np.cos(phi) @ amp).reshape(np.shape(t))


Road = StepRoad | BumpRoad | ISO8608Road
ROADS: dict[str, type] = {"step": StepRoad, "bump": BumpRoad, "iso8608": ISO8608Road}


def make_road(road: "str | Road | None" = "step", **kwargs) -> Road:
    """A road from its name (``"step"``, ``"bump"``, ``"iso8608"``) and keyword arguments, or pass one through."""
    if road is None:
        road = "step"
    if isinstance(road, (StepRoad, BumpRoad, ISO8608Road)):
        if kwargs:
            raise ValueError(f"road keyword arguments {sorted(kwargs)} given with a road object")
        return road
    if road not in ROADS:
        raise ValueError(f"unknown road {road!r}; available: {sorted(ROADS)}")
    cls = ROADS[road]
    try:
        return cls(**kwargs)
    except TypeError:
        import dataclasses

        allowed = [f.name for f in dataclasses.fields(cls)]
        raise ValueError(f"bad arguments {sorted(kwargs)} for road {road!r}; allowed: {allowed}") from None
