"""An ``[[optimizers]]`` table: a label, the method and its options, checked when the config loads."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from experiments.config.common import NO_ENTRIES, Table, check_keys, check_label, freeze, thaw

_OPTIMIZER_KEYS = ("name", "method", "options")


@dataclass(frozen=True)
class OptimizerSpec:
    """One optimiser: a label, a method (:func:`optimizers.get_optimizer` resolves it: a built-in, a peer such as
    ``"nevergrad:NGOpt"``, user code ``"package.module:callable"`` or an entry point) and its options (frozen,
    checked against the method's ``Options`` when the config is loaded)."""

    name: str
    method: str
    options: Table = NO_ENTRIES

    @property
    def kwargs(self) -> dict:
        """The options as keyword arguments."""
        return thaw(self.options) or {}

    def to_dict(self) -> dict:
        return {"name": self.name, "method": self.method, "options": self.kwargs}


def parse_optimizer(i: int, table: Any, check_methods: bool) -> OptimizerSpec:
    """An ``[[optimizers]]`` table, its method resolved and its options checked (``check_methods``)."""
    where = f"optimizers[{i}]"
    check_keys(where, table, _OPTIMIZER_KEYS)
    if "name" not in table:
        raise ValueError(f"{where}.name is required (a label; method defaults to it)")
    name = check_label(f"{where}.name", table["name"])
    method = table.get("method", name)
    if not isinstance(method, str):
        raise ValueError(f"{where}.method must be a string, got {method!r}")
    options = table.get("options", {})
    if not isinstance(options, dict):
        raise ValueError(f"{where}.options must be a table, got {options!r}")
    spec = OptimizerSpec(name=name, method=method, options=freeze(f"{where}.options", options))
    if check_methods:
        check_optimizer(where, spec)
    return spec


def check_optimizer(where: str, spec: OptimizerSpec) -> None:
    """Resolve the method and build its ``Options`` now, so that a typo, a bad value or a missing extra fails
    when the config is loaded (naming the optimiser), not in every one of its runs."""
    from optimizers.registry import get_optimizer, make_options

    try:
        make_options(get_optimizer(spec.method), spec.kwargs)
    except ImportError:
        raise
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{where} (optimiser {spec.name!r}, method {spec.method!r}): {exc}") from None


__all__ = ["OptimizerSpec", "check_optimizer", "parse_optimizer"]
