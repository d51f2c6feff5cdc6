"""Registry of methods by name (``@register("name")``) and typed option parsing."""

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
    """Names of the registered methods, sorted."""
    return tuple(sorted(_REGISTRY))


def get_optimizer(name: str) -> type[Optimizer]:
    """The class registered as ``name``; unknown names raise ``ValueError`` listing the available ones."""
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown optimizer {name!r}; available: {list(available())}") from None


def make_options(cls: type[Optimizer], options: dict):
    """Build ``cls.Options`` from keyword options; unknown names raise ``ValueError`` listing the allowed ones."""
    allowed = [f.name for f in dataclasses.fields(cls.Options)]
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ValueError(f"unknown option(s) {unknown} for optimizer {cls.name!r}; allowed: {allowed}")
    return cls.Options(**options)
