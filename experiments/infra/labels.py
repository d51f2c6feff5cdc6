"""Labels: the names of problems, optimisers, methods and fronts in a config, used as file and folder names."""

from __future__ import annotations

import re
from typing import Any

#: A label: a letter or digit, then letters, digits and ``_.+-`` (no path separators, no ``..`` start, no
#: whitespace or newline); checked with ``re.fullmatch`` (``$`` would accept a trailing newline).
LABEL = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*")
#: Longest label (a file name component).
MAX_LABEL = 100


def check_label(where: str, value: Any) -> str:
    """``value`` when it is a valid label, else ``ValueError`` naming ``where``, the value and what is allowed."""
    if not isinstance(value, str) or not LABEL.fullmatch(value) or len(value) > MAX_LABEL:
        raise ValueError(f"{where} must be a non-empty string of at most {MAX_LABEL} letters, digits and _.+- "
                         f"starting with a letter or digit (it names files under the output folder), got {value!r}")
    return value


def as_label(text: str) -> str:
    """``text`` with every character that a label may not hold replaced by ``-`` (``nevergrad:NGOpt`` ->
    ``nevergrad-NGOpt``); ``ValueError`` if nothing usable is left."""
    out = re.sub(r"[^A-Za-z0-9_.+-]", "-", text).lstrip("_.+-")[:MAX_LABEL]
    return check_label(f"the label made of {text!r}", out)


__all__ = ["LABEL", "MAX_LABEL", "as_label", "check_label"]
