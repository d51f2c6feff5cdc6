"""What every config family shares: key and type checks, labels, frozen TOML tables, reading TOML files."""

from __future__ import annotations

import pathlib
import tomllib
import types
import typing
from typing import Any

from experiments.infra.labels import check_label

Scalar = bool | int | float | str


def check_keys(where: str, table: Any, allowed: tuple[str, ...]) -> None:
    if not isinstance(table, dict):
        raise ValueError(f"{where} must be a table, got {type(table).__name__} {table!r}")
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise ValueError(f"unknown key(s) {unknown} in {where}; allowed: {list(allowed)}")


def positive_int(where: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{where} must be a positive integer, got {value!r}")
    return value


def matches(value: Any, hint: Any) -> bool | None:
    """Whether a TOML value has the type ``hint`` names (``None``: a type this check does not know).

    ``float`` accepts ints and floats (not bools), ``int`` only ints (not ``400.0``, ``inf`` or bools),
    ``tuple[X, ...]`` / ``tuple[X, Y]`` arrays of such values, ``X | None`` either.
    """
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint is str:
        return isinstance(value, str)
    if origin in (typing.Union, types.UnionType):
        known = [matches(value, a) for a in args]
        return True if any(known) else (None if None in known else False)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            return False
        if len(args) == 2 and args[1] is Ellipsis:
            parts = [matches(v, args[0]) for v in value]
        elif args:
            if len(value) != len(args):
                return False
            parts = [matches(v, a) for v, a in zip(value, args)]
        else:
            return None
        return False if False in parts else (None if None in parts else True)
    return None


def check_field_types(where: str, table: dict, cls: type) -> None:
    """Refuse values of the wrong type for the fields of dataclass ``cls`` (e.g. ``n_waves = 400.0``,
    ``bounds = {a = 1}``, a bound given as a string or a bool), naming the field. Unknown names and value
    ranges are the dataclass's own checks."""
    hints = typing.get_type_hints(cls)
    for key, value in table.items():
        if key in hints and matches(value, hints[key]) is False:
            hint = hints[key]
            want = hint.__name__ if isinstance(hint, type) else str(hint).replace("typing.", "")
            raise ValueError(f"{where}.{key} must be of type {want}, got {type(value).__name__} {value!r}")


class Table(tuple):
    """A frozen TOML table: a sorted tuple of ``(key, value)`` pairs (hashable, picklable)."""


NO_ENTRIES = Table()


def freeze(where: str, value: Any):
    """TOML value -> hashable (tables become :class:`Table`, arrays tuples)."""
    if isinstance(value, dict):
        return Table(sorted((str(k), freeze(f"{where}.{k}", v)) for k, v in value.items()))
    if isinstance(value, list):
        return tuple(freeze(f"{where}[{i}]", v) for i, v in enumerate(value))
    if isinstance(value, (bool, int, float, str)):
        return value
    raise ValueError(f"{where} must be a number, string, boolean, array or table, got {value!r}")


def thaw(value: Any):
    """Inverse of :func:`_freeze` for keyword arguments (tables -> dict; arrays stay tuples)."""
    if isinstance(value, Table):
        return {k: thaw(v) for k, v in value}
    if isinstance(value, tuple):
        return tuple(thaw(v) for v in value)
    return value


def mapping(where: str, value: Any) -> tuple:
    if not isinstance(value, dict):
        raise ValueError(f"{where} must be a table, got {value!r}")
    return freeze(where, value)


def plain(value):
    """Tuples back to lists (TOML arrays), recursively, so :func:`config_from_dict` reads ``to_dict`` back."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, tuple):
        return [plain(v) for v in value]
    return value


def read_toml(path: str | pathlib.Path) -> tuple[str, dict]:
    """A config file's text and parsed TOML; ``ValueError`` naming the file when it is missing, not a file, not
    UTF-8 text or not valid TOML (an unreadable file raises ``OSError`` naming the path)."""
    p = pathlib.Path(path)
    if not p.exists():
        raise ValueError(f"config file {str(path)!r} does not exist")
    if not p.is_file():
        raise ValueError(f"config file {str(path)!r} is not a file")
    try:
        text = p.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"config file {str(path)!r} is not UTF-8 text (a TOML file): {exc}") from None
    try:
        return text, tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"config {str(path)} is not valid TOML: {exc}") from None




def positive_number(where: str, value: Any, *, allow_zero: bool = False) -> float:
    """``value`` as a float when it is a finite number > 0 (>= 0 with ``allow_zero``), else ``ValueError``."""
    import math

    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and (
        value >= 0 if allow_zero else value > 0)
    if not ok:
        raise ValueError(f"{where} must be a finite number {'>=' if allow_zero else '>'} 0, got {value!r}")
    return float(value)


__all__ = ["NO_ENTRIES", "Scalar", "Table", "check_field_types", "check_keys", "check_label", "freeze", "mapping",
           "matches", "plain", "positive_int", "positive_number", "read_toml", "thaw"]
