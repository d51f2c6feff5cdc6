"""Optional dependencies ("extras") and the error a missing one raises.

The core install (numpy, scipy, gymnasium, cma, matplotlib, tqdm) evaluates designs, reproduces the paper and
runs the local benchmark without RL. The rest comes with extras of ``pyproject.toml``: ``rl`` (torch,
stable-baselines3), ``dask`` (dask.distributed), ``peers``, ``mo``, ``data``; ``all`` is every one of them.
"""

from __future__ import annotations

import importlib
from types import ModuleType

#: Extra that provides each optional top-level module.
EXTRA_OF: dict[str, str] = {
    "torch": "rl",
    "stable_baselines3": "rl",
    "distributed": "dask",
    "dask": "dask",
    "nevergrad": "peers",
    "optuna": "peers",
    "cmaes": "peers",
    "pymoo": "peers",
    "comocma": "mo",
    "moocore": "mo",
    "mo_gymnasium": "mo",
    "pyarrow": "data",
}


class MissingExtraError(ImportError):
    """An optional dependency is not installed; the message names the extra that installs it."""


def extra_of(module: str) -> str:
    """The extra that installs the top-level package of ``module`` (``"all"`` when none names it)."""
    return EXTRA_OF.get(module.split(".")[0], "all")


def missing_extra_message(module: str, needed_for: str) -> str:
    """``the optional package 'X', needed for <needed_for>, is not installed: pip install "qcar-gym[extra]"``."""
    return (f"the optional package {module.split('.')[0]!r}, needed for {needed_for}, is not installed: "
            f'pip install "qcar-gym[{extra_of(module)}]" (or "qcar-gym[all]")')


def available(module: str) -> bool:
    """Whether ``module`` can be imported (found on the path; nothing is imported)."""
    import importlib.util

    try:
        return importlib.util.find_spec(module.split(".")[0]) is not None
    except (ImportError, ValueError):
        return False


def require(module: str, needed_for: str) -> ModuleType:
    """Import ``module`` or raise :class:`MissingExtraError` naming the extra that provides it.

    >>> require("numpy", "this example").__name__
    'numpy'
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        # only a missing module is the user's install; a broken one is re-raised as it is
        if isinstance(exc, ModuleNotFoundError) or module.split(".")[0] in str(exc):
            raise MissingExtraError(missing_extra_message(module, needed_for)) from exc
        raise


__all__ = ["EXTRA_OF", "MissingExtraError", "available", "extra_of", "missing_extra_message", "require"]
