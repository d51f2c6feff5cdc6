"""``random``: uniform sampling in the box, the floor every method must beat."""

from __future__ import annotations

import dataclasses

import numpy as np

from .base import Optimizer
from .box import unit_to_box
from .checks import is_int
from .registry import register


@dataclasses.dataclass(frozen=True)
class RandomOptions:
    """Options of ``random``.

    Attributes
    ----------
    batch : int
        Designs per batch (default 100). Does not change the sampled sequence, only how it is batched.
    """

    batch: int = 100

    def __post_init__(self):
        if not is_int(self.batch) or self.batch < 1:
            raise ValueError(f"batch={self.batch!r}; allowed: an int >= 1")


@register("random")
class RandomSearch(Optimizer):
    """Pure random search: i.i.d. designs uniform in the box, drawn from the run's Generator.

    Each design is ``low + u * (high - low)`` with ``u ~ U[0, 1)^d`` (``Generator.random``), so the sequence
    of designs depends only on the seed. Option ``batch`` (default 100) sets how many are evaluated per call.
    With constraints the sampling is unchanged; the shared wrapper keeps the best design by Deb's rule
    (:mod:`optimizers.feasibility`): the best feasible one, or the least violating while none is feasible.
    """

    constraint_handling = "Deb's feasibility rule picks the best design"

    Options = RandomOptions

    def ask(self) -> np.ndarray:
        return unit_to_box(self.rng.random((self.options.batch, self.dim)), self.bounds)

    def tell(self, X: np.ndarray, f: np.ndarray) -> None:
        pass  # memoryless: the best-so-far is kept by the shared evaluation wrapper
