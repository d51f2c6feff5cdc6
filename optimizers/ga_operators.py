"""Operators of Goldberg's simple genetic algorithm (Goldberg 1989, ch. 3) on binary strings.

Chromosomes are ``uint8`` arrays of shape ``(n, d * bits)``: ``d`` genes of ``bits`` bits each, most
significant bit first (plain binary coding, as in Goldberg's SGA).
"""

from __future__ import annotations

import numpy as np

from .box import unit_to_box

#: Largest bits per parameter: the integer ``2**bits - 1`` must be exact in a float64.
MAX_BITS = 52


def decode(chromosomes: np.ndarray, bounds: np.ndarray, bits: int) -> np.ndarray:
    """Decode binary chromosomes ``(n, d * bits)`` into designs ``(n, d)`` in the box.

    Gene value ``v`` in ``0 .. 2**bits - 1`` maps to ``low + v / (2**bits - 1) * (high - low)``: ``2**bits``
    equally spaced levels including both bounds, so the rounding error of the grid is at most
    ``(high - low) / (2 * (2**bits - 1))`` and the level spacing ``(high - low) / (2**bits - 1)``.
    """
    n = chromosomes.shape[0]
    d = bounds.shape[0]
    genes = chromosomes.reshape(n, d, bits).astype(np.int64)
    weights = np.left_shift(np.int64(1), np.arange(bits - 1, -1, -1, dtype=np.int64))
    values = genes @ weights
    return unit_to_box(values / float(2**bits - 1), bounds)


def encode(values: np.ndarray, bits: int) -> np.ndarray:
    """Inverse of the integer part of :func:`decode`: gene integers ``(n, d)`` -> chromosomes ``(n, d*bits)``."""
    values = np.asarray(values, dtype=np.int64)
    shifts = np.arange(bits - 1, -1, -1, dtype=np.int64)
    bits_arr = (values[..., None] >> shifts) & 1
    return bits_arr.reshape(values.shape[0], -1).astype(np.uint8)


def minimisation_fitness(f: np.ndarray, offset: float) -> np.ndarray:
    """Goldberg's fitness for minimisation (1989, ch. 3, "Mapping objective functions to fitness form"): ``g = f_max - f + offset * spread``.

    ``f_max`` is the population's worst value and ``spread = f_max - f_min``, so the best gets
    ``(1 + offset) * spread`` and the worst ``offset * spread``; the transform is invariant to shifting
    and scaling ``f``. An all-equal population (``spread == 0``) gets equal fitness 1 (uniform selection).
    """
    f = np.asarray(f, dtype=float)
    spread = float(f.max() - f.min())
    if spread == 0.0:
        return np.ones_like(f)
    return (f.max() - f) + offset * spread


def roulette_select(fitness: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Roulette-wheel selection: ``n`` independent spins, index ``i`` with probability ``g_i / sum(g)``."""
    cum = np.cumsum(fitness)
    spins = rng.random(n) * cum[-1]
    return np.minimum(np.searchsorted(cum, spins, side="right"), fitness.size - 1)


def single_point_crossover(parents: np.ndarray, p_crossover: float, rng: np.random.Generator) -> np.ndarray:
    """Mate consecutive pairs ``(0, 1), (2, 3), ...``; each pair crosses with probability ``p_crossover``.

    A crossing pair swaps its tails after a cut point uniform in ``1 .. L - 1`` (``L`` the string length);
    a non-crossing pair, and an odd last parent, is copied unchanged.
    """
    children = parents.copy()
    n_pairs, length = parents.shape[0] // 2, parents.shape[1]
    cross = rng.random(n_pairs) < p_crossover
    cuts = rng.integers(1, length, size=n_pairs) if length > 1 else np.ones(n_pairs, dtype=int)
    tail = np.arange(length)[None, :] >= cuts[:, None]
    swap = tail & cross[:, None]
    a, b = children[0:2 * n_pairs:2], children[1:2 * n_pairs:2]
    a_new = np.where(swap, b, a)
    b_new = np.where(swap, a, b)
    children[0:2 * n_pairs:2], children[1:2 * n_pairs:2] = a_new, b_new
    return children


def bit_flip_mutation(chromosomes: np.ndarray, p_mutation: float, rng: np.random.Generator) -> np.ndarray:
    """Flip every bit independently with probability ``p_mutation``."""
    flips = rng.random(chromosomes.shape) < p_mutation
    return chromosomes ^ flips.astype(np.uint8)
