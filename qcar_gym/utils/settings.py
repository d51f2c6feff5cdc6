"""``KEY=VALUE`` settings of the command line (``qcar evaluate --set m=80``): the keywords of a problem."""

from __future__ import annotations

import json


def parse_value(text: str):
    """A setting's value: JSON when it parses (numbers, true/false, null, lists, objects), else the string."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_settings(items: list[str] | None) -> dict:
    """``["m=80", "road=bump"]`` -> ``{"m": 80, "road": "bump"}``; ``ValueError`` for an item without ``=`` or
    a key given twice."""
    out: dict = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"--set {item!r}: expected KEY=VALUE (a keyword of the problem, e.g. m=80)")
        if key in out:
            raise ValueError(f"--set {key} is given twice ({out[key]!r} and {value!r}); give each keyword once")
        out[key] = parse_value(value)
    return out


def problem_keywords(args) -> dict:
    """A problem's keywords from parsed arguments: ``--road-class/--speed/--s-max`` (when given) and every
    ``--set KEY=VALUE``; ``ValueError`` for a keyword given both ways."""
    kw = {k: getattr(args, k, None) for k in ("road_class", "speed", "s_max")}
    kw = {k: v for k, v in kw.items() if v is not None}
    settings = parse_settings(getattr(args, "set", None))
    both = sorted(set(kw) & set(settings))
    if both:
        raise ValueError(f"{both} given both as an option and with --set")
    return {**kw, **settings}


__all__ = ["parse_settings", "parse_value", "problem_keywords"]
