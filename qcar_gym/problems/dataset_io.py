"""Reading a dataset of optimal designs (``card.json`` + ``dataset.csv``; written by :mod:`qcar_gym.problems.datasets`)."""

from __future__ import annotations

import csv
import io
import json
import math
import pathlib
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Dataset:
    """A dataset read back: ``card`` (dict) and ``columns`` ``{name: (rows,) array}`` (float, bool or str)."""

    card: dict
    columns: dict

    def __len__(self) -> int:
        return len(next(iter(self.columns.values())))

    def lookup(self, condition: dict[str, Any]) -> int | None:
        """Index of the row at exactly ``condition`` (every condition of the problem, compared as read from
        the CSV: float ``repr`` round-trips exactly), or ``None``."""
        names = [c["name"] for c in self.card["conditions"]]
        match = np.ones(len(self), dtype=bool)
        for k in names:
            if k not in condition:
                return None
            col = self.columns[k]
            match &= (col == str(condition[k])) if col.dtype.kind in "UO" else (col == float(condition[k]))
        idx = np.flatnonzero(match)
        return int(idx[0]) if idx.size else None


def read_dataset(path) -> Dataset:
    """Read ``dataset.csv`` and ``card.json`` of a dataset folder; ``ValueError`` naming the folder when either is
    missing or unreadable."""
    path = pathlib.Path(path)
    try:
        card = json.loads((path / "card.json").read_text())
        text = (path / "dataset.csv").read_text()
    except FileNotFoundError as exc:
        raise ValueError(f"{path} is not a dataset folder: {exc.filename} is missing") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: card.json cannot be read as JSON ({exc})") from None
    return parse_dataset(card, text)


def parse_dataset(card: dict, text: str) -> Dataset:
    """A :class:`Dataset` from its card and the CSV text (conditions with choices and ``fingerprint`` as str,
    ``feasible`` as bool, every other column as float with empty cells NaN)."""
    reader = csv.reader(io.StringIO(text))
    header = next(reader)
    raw = list(reader)
    cats = {c["name"] for c in card["conditions"] if "choices" in c} | {"fingerprint"}
    cols = {}
    for j, name in enumerate(header):
        vals = [r[j] for r in raw]
        if name in cats:
            cols[name] = np.array(vals, dtype=str)
        elif name == "feasible":
            cols[name] = np.array([v == "true" for v in vals])
        else:
            cols[name] = np.array([float(v) if v != "" else math.nan for v in vals])
    return Dataset(card=card, columns=cols)


__all__ = ["Dataset", "parse_dataset", "read_dataset"]
