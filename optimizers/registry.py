"""Registry of methods by name (``@register("name")``), peer and user-code name resolution, typed options.

A method name is one of:

* a built-in registered with :func:`register` (listed by :func:`available`);
* ``"nevergrad:<Name>"``, ``"optuna:<Sampler>"``, ``"pymoo:<Algorithm>"``: a peer library's optimiser through
  :mod:`optimizers.peers` (extra ``qcar-gym[peers]``);
* ``"package.module:callable"``: user code, an :class:`~optimizers.base.Optimizer` subclass or a function
  ``fn(objective, bounds, budget, rng, **options)`` (see :mod:`optimizers.peers.user`);
* the name of an entry point of the group ``qcar_gym.optimizers`` (a third-party package registering its method).
"""

from __future__ import annotations

import dataclasses

from .base import Optimizer

_REGISTRY: dict[str, type[Optimizer]] = {}


def register(name: str):
    """Class decorator registering an :class:`~optimizers.base.Optimizer` subclass under ``name``."""
    def deco(cls: type[Optimizer]) -> type[Optimizer]:
        if not (isinstance(cls, type) and issubclass(cls, Optimizer)):
            raise TypeError(f"@register({name!r}) needs an Optimizer subclass, got {cls!r}")
        if name in _REGISTRY and _REGISTRY[name] is not cls:
            raise ValueError(f"optimizer name {name!r} already registered by {_REGISTRY[name].__name__}")
        cls.name = name
        _REGISTRY[name] = cls
        return cls
    return deco


def available() -> tuple[str, ...]:
    """Names of the registered (built-in) methods, sorted.

    Peer optimisers (``"nevergrad:NGOpt"``, ``"optuna:TPE"``, ``"pymoo:DE"``, ...), user code
    (``"package.module:callable"``) and entry points of the group ``qcar_gym.optimizers`` are resolved by
    :func:`get_optimizer` and not listed here.
    """
    return tuple(sorted(_REGISTRY))


def constraint_handling() -> dict[str, str | None]:
    """``{name: how it uses constraints}`` of the built-in methods (``None``: it cannot, and is refused them)."""
    return {name: _REGISTRY[name].constraint_handling for name in available()}


def constrained_methods() -> tuple[str, ...]:
    """The built-in methods that use constraints."""
    return tuple(name for name, how in constraint_handling().items() if how is not None)


def get_optimizer(name: str) -> type[Optimizer]:
    """The class for a method name (see the module docstring for the accepted forms).

    Unknown names raise ``ValueError`` listing the built-ins and the other forms; a peer whose library is not
    installed raises ``ImportError`` naming the ``peers`` extra.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"optimizer name {name!r}; allowed: a non-empty string, one of {list(available())} or "
                         "'nevergrad:<Name>', 'optuna:<Sampler>', 'pymoo:<Algorithm>', 'package.module:callable'")
    if name in _REGISTRY:
        return _REGISTRY[name]
    from . import peers  # lazy: the peer adapters import their libraries only when used

    cls = peers.resolve(name)
    if cls is None:
        raise ValueError(
            f"unknown optimizer {name!r}; available: {list(available())}, or a peer 'nevergrad:<Name>', "
            f"'optuna:<Sampler>', 'pymoo:<Algorithm>', user code 'package.module:callable', or an entry point "
            f"of group {peers.ENTRY_POINT_GROUP!r} (installed: {list(peers.entry_point_names())})")
    return cls


def make_options(cls: type[Optimizer], options: dict):
    """Build ``cls.Options`` from keyword options; unknown names raise ``ValueError`` listing the allowed ones."""
    allowed = [f.name for f in dataclasses.fields(cls.Options)]
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ValueError(f"unknown option(s) {unknown} for optimizer {cls.name!r}; allowed: {allowed}")
    return cls.Options(**options)
