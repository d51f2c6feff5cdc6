"""Peer optimisers from the field's libraries and user code, behind the one protocol.

Method names (resolved by :func:`optimizers.registry.get_optimizer`, built-ins first):

``nevergrad:<Name>``
    any optimiser of ``nevergrad.optimizers.registry`` (``NGOpt``, ``TwoPointsDE``, ``RealSpacePSO``, ...),
    :mod:`optimizers.peers.nevergrad_adapter`;
``optuna:<Sampler>``
    ``TPE``, ``CmaEs``, ``GP``, ``Random``, ``QMC``: :mod:`optimizers.peers.optuna_adapter`;
``pymoo:<Algorithm>``
    single-objective pymoo algorithms (``GA``, ``DE``, ``PSO``, ...): :mod:`optimizers.peers.pymoo_adapter`;
``package.module:callable``
    user code: an :class:`~optimizers.base.Optimizer` subclass or a function
    ``fn(objective, bounds, budget, rng, **options)``: :mod:`optimizers.peers.user`;
``<entry point name>``
    an entry point of the group :data:`ENTRY_POINT_GROUP` (``qcar_gym.optimizers``) whose object is one of
    the two user-code forms, so a third-party package registers its own method.

The libraries are imported only when a peer is used; a missing one raises :class:`MissingExtraError`
naming the extra (``pip install "qcar-gym[peers]"``). Every peer goes through the shared
:class:`~optimizers.budget.BudgetedObjective` (exact budget, box, full history) and is seeded from the
run's Generator.
"""

from __future__ import annotations

import importlib
import importlib.metadata

from qcar_gym.utils import extras
from qcar_gym.utils.extras import MissingExtraError

from ..base import Optimizer

#: Entry-point group under which third-party packages register methods.
ENTRY_POINT_GROUP = "qcar_gym.optimizers"
#: Peer libraries by prefix: adapter module (relative) and the pip distribution(s) it needs.
PEER_PREFIXES: dict[str, str] = {"nevergrad": "nevergrad_adapter", "optuna": "optuna_adapter",
                                 "pymoo": "pymoo_adapter"}

_CACHE: dict[str, type[Optimizer]] = {}


def require(module: str, what: str | None = None):
    """Import ``module`` or raise :class:`qcar_gym.utils.extras.MissingExtraError` (the package's one error for a
    missing extra) naming the extra that installs it (:func:`qcar_gym.utils.extras.extra_of`)."""
    return extras.require(module, what or f"the {module.split('.')[0]} peer optimisers")


def entry_point_names() -> tuple[str, ...]:
    """Names of the installed entry points of :data:`ENTRY_POINT_GROUP`."""
    return tuple(sorted(ep.name for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)))


def resolve(name: str) -> type[Optimizer] | None:
    """The Optimizer class of a peer, user-code or entry-point name; ``None`` if ``name`` is none of them.

    Classes are cached per name (the same name gives the same class, so options and results are stable).
    """
    if name in _CACHE:
        return _CACHE[name]
    prefix, sep, rest = name.partition(":")
    cls: type[Optimizer] | None
    if sep and prefix in PEER_PREFIXES:
        if not rest:
            raise ValueError(f"optimizer {name!r} names no {prefix} method; allowed: '{prefix}:<Name>'")
        adapter = importlib.import_module(f".{PEER_PREFIXES[prefix]}", __name__)
        cls = adapter.make_class(rest)
    elif sep:
        from .user import from_import_path

        cls = from_import_path(name)
    else:
        eps = [ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP) if ep.name == name]
        if not eps:
            return None
        if len({ep.value for ep in eps}) > 1:
            raise ValueError(f"entry point {name!r} of group {ENTRY_POINT_GROUP!r} is registered more than once "
                             f"with different targets: {sorted({ep.value for ep in eps})}")
        from .user import from_object

        cls = from_object(name, eps[0].load(), f"entry point {eps[0].value!r}")
    _CACHE[name] = cls
    return cls


__all__ = ["ENTRY_POINT_GROUP", "MissingExtraError", "entry_point_names", "require", "resolve"]
