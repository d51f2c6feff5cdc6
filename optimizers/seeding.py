"""Seed handling: every random choice of an optimiser flows from one explicit seed."""

from __future__ import annotations


import numpy as np

from .checks import is_int


def as_generator(seed) -> np.random.Generator:
    """Convert ``seed`` (int or :class:`numpy.random.Generator`) into a Generator, once.

    An int ``s >= 0`` gives ``numpy.random.default_rng(s)``; a Generator is used as is (scipy style, it is
    advanced by the run). Anything else raises ``ValueError``: there is no implicit "fresh entropy" seed.
    """
    if isinstance(seed, np.random.Generator):
        return seed
    if is_int(seed):
        if int(seed) < 0:
            raise ValueError(f"seed={seed!r} is negative; allowed: an int >= 0 or a numpy.random.Generator")
        return np.random.default_rng(int(seed))
    raise ValueError(f"seed={seed!r} (type {type(seed).__name__}); allowed: an int >= 0 or a numpy.random.Generator")


def child_seed(rng: np.random.Generator) -> int:
    """An int seed in ``[1, 2**31 - 1)`` drawn from ``rng`` for libraries that take ints (SB3, scipy)."""
    return int(rng.integers(1, 2**31 - 1))
