"""Seeded design samples shared by the tests that check an optimum or a front against sampling."""

from __future__ import annotations

import numpy as np


def face_or_inside(bounds, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` designs ``(n, d)`` in the box ``bounds`` ``(d, 2)``: each coordinate on its lower face, on its upper face
    or uniform inside, with probability 1/3 each (the optima and fronts of box problems mostly sit on faces, which a
    uniform sample never reaches). Draws ``rng.random((n, d))`` then ``rng.integers(0, 3, (n, d))``."""
    bounds = np.asarray(bounds, dtype=float)
    U, pick = rng.random((n, bounds.shape[0])), rng.integers(0, 3, (n, bounds.shape[0]))
    U = np.where(pick == 0, 0.0, np.where(pick == 1, 1.0, U))
    return bounds[:, 0] + U * (bounds[:, 1] - bounds[:, 0])
