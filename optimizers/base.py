"""The optimiser protocol: ask/tell over batch-first arrays ``(population, dims)``."""

from __future__ import annotations

import abc
import dataclasses
from typing import ClassVar

import numpy as np

from .budget import BudgetedObjective


@dataclasses.dataclass(frozen=True)
class NoOptions:
    """Options of a method that has none."""


class Optimizer(abc.ABC):
    """Base class of every registered method.

    A method is constructed with the validated box, the budget, its own Generator and its typed options
    (a frozen dataclass, ``Options``). The default :meth:`run` is the ask/tell loop: ``ask()`` proposes a batch
    ``(n, d)`` in the box, the shared :class:`~optimizers.budget.BudgetedObjective` evaluates it (cutting it
    at the budget), ``tell(X, f)`` updates the method. Methods whose loop belongs to a library (scipy's DE,
    SB3's PPO/SAC) override :meth:`run` and hand the same wrapper to that library as its objective.

    Constraints: ``objective.constrained`` says whether the run has them; ``objective.evaluate(X)`` returns
    ``f``, the constraint values ``g (n, k)`` and the total violations of a batch in one evaluation. A method
    that only uses ``objective(X)`` (the default loop) still gets the wrapper's Deb-rule ``res.x`` (best
    feasible, else least violating), but its search ignores the constraints; such a method leaves
    :attr:`constraint_handling` ``None`` and is refused constraints. The built-ins all use them.

    Parameters
    ----------
    bounds : ndarray (d, 2)
        Validated box.
    budget : int
        Evaluations allowed (the method may plan with it; the wrapper enforces it).
    rng : numpy.random.Generator
        The run's only source of randomness.
    options : Options
        The method's options dataclass instance.
    """

    #: Frozen dataclass of the method's options (field names are the accepted keyword options).
    Options: ClassVar[type] = NoOptions
    #: Registered name (set by :func:`optimizers.register`).
    name: ClassVar[str] = ""
    #: Optional top-level packages the method imports when it runs (an extra of the package): a config that uses
    #: the method is refused at load, naming the extra, when one is missing.
    requires: ClassVar[tuple[str, ...]] = ()
    #: How the method uses constraints ``g(X) <= 0`` (one line, listed by :func:`optimizers.constraint_handling`),
    #: or ``None``: it searches as if there were none, so :func:`optimizers.minimize` refuses constraints for it.
    constraint_handling: ClassVar[str | None] = None

    def __init__(self, bounds: np.ndarray, budget: int, rng: np.random.Generator, options):
        self.bounds = bounds
        self.dim = bounds.shape[0]
        self.budget = budget
        self.rng = rng
        self.options = options

    @classmethod
    def uses_constraints(cls, options) -> bool:
        """Whether a run with these options uses constraints (default: :attr:`constraint_handling` is set)."""
        return cls.constraint_handling is not None

    def ask(self) -> np.ndarray:
        """Next batch of designs to evaluate, shape ``(n, d)``, inside the box."""
        raise NotImplementedError(f"{type(self).__name__} drives its own loop in run()")

    def tell(self, X: np.ndarray, f: np.ndarray) -> None:
        """Report the values ``f (n,)`` of the batch ``X (n, d)`` last asked for."""
        raise NotImplementedError(f"{type(self).__name__} drives its own loop in run()")

    def run(self, objective: BudgetedObjective) -> str | None:
        """Optimise until the wrapper raises :class:`~optimizers.budget.BudgetExhausted`.

        Returns a message only if the method stops by itself before the budget is spent.
        """
        while True:
            X = self.ask()
            fX = objective(X)  # raises BudgetExhausted when the budget is spent
            self.tell(X, fX)
