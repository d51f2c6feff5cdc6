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


def missing_extra_message(module: str, needed_for: str) -> str:
    extra = EXTRA_OF.get(module.split(".")[0], "all")
    return (f"{needed_for} needs the optional package {module.split('.')[0]!r}, which is not installed: "
            f'pip install "qcar-gym[{extra}]" (or "qcar-gym[all]")')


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


__all__ = ["EXTRA_OF", "MissingExtraError", "missing_extra_message", "require"]
