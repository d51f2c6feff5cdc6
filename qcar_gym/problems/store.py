"""Reference optima kept by this process and shipped with the package, for every problem, by fingerprint.

A problem's :meth:`~qcar_gym.problems.base.Problem.reference` looks here before solving: first the references this
process holds (solved before, or imported with :func:`import_references`, as ``qcar bench`` shares them with its
workers), then the package's shipped references (``qcar_gym/data/references.json``) and shipped datasets of
optimal designs (``qcar_gym/data/datasets/*/``), all keyed by the problem's fingerprint, so an entry only ever
serves the problem it was solved for, whichever problem that is.
"""

from __future__ import annotations

import functools
import json
import math
from importlib import resources

import numpy as np

from qcar_gym.problems.dataset_io import Dataset, parse_dataset
from qcar_gym.references.constrained import InfeasibleBox
from qcar_gym.references.solver import ReferenceResult
from qcar_gym.utils.fileio import read_package_json

#: The package's shipped reference optima ``{fingerprint: {objective: {"x", "fun", "nfev"}}}``.
REFERENCES_FILE = "references.json"


class NoFeasibleDesign(InfeasibleBox):
    """A constrained problem (or one of its conditions) has no feasible design in its box: no reference."""


# References solved (or imported) in this process ---------------------------------------------------------------
_SOLVED: dict[str, dict[str, ReferenceResult]] = {}


def solve_reference_now(problem, objective: str) -> ReferenceResult:
    """``problem._solve_reference(objective)`` (the problem's own hook); where no design is feasible, a
    :class:`NoFeasibleDesign` that names the problem and its condition."""
    try:
        return problem._solve_reference(objective)
    except InfeasibleBox as err:
        raise NoFeasibleDesign(f"{err} (problem {problem.name!r} at condition {problem.conditions})") from None


def known_reference(fingerprint: str, objective: str) -> ReferenceResult | None:
    """The reference of ``objective`` of the problem with this fingerprint held by this process, or ``None``."""
    return _SOLVED.get(fingerprint, {}).get(objective)


def remember_reference(fingerprint: str, objective: str, result: ReferenceResult) -> ReferenceResult:
    """Keep a reference for this process (the first one kept wins); returns the kept one."""
    return _SOLVED.setdefault(fingerprint, {}).setdefault(objective, result)


def forget_references() -> None:
    """Drop every reference this process holds (shipped ones stay; for tests and timings)."""
    _SOLVED.clear()


def export_references(prob, names=None) -> dict:
    """``{fingerprint: {objective: {"x", "fun", "nfev"}}}`` of a problem's references (solving any missing),
    JSON-serialisable, for another process to :func:`import_references` instead of solving them again.

    ``names``: objectives to export (default every one of ``prob.objective_names``); each is stored under its
    canonical name. A constrained objective without a feasible design raises :class:`NoFeasibleDesign`.
    """
    names = prob.objective_names if names is None else ([names] if isinstance(names, str) else list(names))
    entry = {}
    for name in names:
        key = prob.canonical(name)
        res = prob.reference(key)
        entry[key] = {"x": np.asarray(res.x, dtype=float).tolist(), "fun": float(res.fun), "nfev": int(res.nfev)}
    return {prob.fingerprint(): entry}


def checked_entry(where: str, entry) -> ReferenceResult:
    """One exported reference entry as a :class:`ReferenceResult`; ``ValueError`` naming ``where`` if malformed."""
    if not isinstance(entry, dict) or not {"x", "fun", "nfev"} <= set(entry):
        raise ValueError(f"{where} must be an object with keys 'x', 'fun', 'nfev', got {entry!r}")
    try:
        x = np.array(entry["x"], dtype=float)
    except (TypeError, ValueError):
        x = None
    if x is None or x.ndim != 1 or x.size == 0 or not np.isfinite(x).all():
        raise ValueError(f"{where}.x must be a non-empty list of finite numbers, got {entry['x']!r}")
    fun, nfev = entry["fun"], entry["nfev"]
    if isinstance(fun, bool) or not isinstance(fun, (int, float)) or not math.isfinite(fun):
        raise ValueError(f"{where}.fun must be a finite number, got {fun!r}")
    if isinstance(nfev, bool) or not isinstance(nfev, int) or nfev < 0:
        raise ValueError(f"{where}.nfev must be a non-negative integer, got {nfev!r}")
    return ReferenceResult(x=x, fun=float(fun), nfev=nfev)


def import_references(data: dict) -> None:
    """Make references exported by :func:`export_references` known to this process. Everything is checked
    before anything is kept: a malformed entry raises ``ValueError`` naming it. Entries are kept under the
    objective names they carry (export writes canonical names)."""
    if not isinstance(data, dict):
        raise ValueError(f"references must be an object by problem fingerprint, got {type(data).__name__}")
    checked = []
    for fp, entries in data.items():
        if not isinstance(entries, dict):
            raise ValueError(f"references[{fp!r}] must be an object by objective name, got {entries!r}")
        for key, entry in entries.items():
            if not isinstance(key, str):
                raise ValueError(f"references[{fp!r}] has a non-string objective name {key!r}")
            checked.append((fp, key, checked_entry(f"references[{fp!r}][{key!r}]", entry)))
    for fp, key, res in checked:
        remember_reference(fp, key, res)


def write_references(prob, path, progress=None) -> str:
    """Solve every objective of ``prob`` afresh (:meth:`Problem.shipped_reference_entries`) and write them into the
    reference file ``path`` under the problem's fingerprint, keeping the other problems' entries; returns the
    path. ``progress(line)`` hears each objective's result."""
    import pathlib

    from qcar_gym.utils.fileio import atomic_write_text

    path = pathlib.Path(path)
    data = json.loads(path.read_text()) if path.is_file() else {}
    entry = {}
    for key, res in prob.shipped_reference_entries().items():
        entry[key] = {"x": np.asarray(res.x, dtype=float).tolist(), "fun": float(res.fun), "nfev": int(res.nfev)}
        if progress is not None:
            progress(f"{key}: J* = {res.fun:.12g} at {np.array2string(np.asarray(res.x), precision=6)}")
    data[prob.fingerprint()] = entry
    atomic_write_text(path, json.dumps(data, indent=1) + "\n")
    clear_shipped_cache()
    return str(path)


# Shipped with the package -----------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=1)
def shipped_references() -> dict:
    """The package's shipped reference file as read (``{}`` when absent)."""
    return read_package_json(REFERENCES_FILE)


def clear_shipped_cache() -> None:
    """Forget what was read of the shipped files (after a maintainer rewrote one)."""
    shipped_references.cache_clear()
    shipped_datasets.cache_clear()
    _SHIPPED_RESULTS.clear()


@functools.lru_cache(maxsize=1)
def shipped_datasets() -> tuple[Dataset, ...]:
    """Every dataset shipped in ``qcar_gym/data/datasets/<folder>/`` (``card.json`` + ``dataset.csv``), by folder
    name."""
    root = resources.files("qcar_gym").joinpath("data", "datasets")
    out = []
    try:
        folders = sorted((p for p in root.iterdir() if p.is_dir()), key=lambda p: p.name)
    except FileNotFoundError:
        return ()
    for folder in folders:
        try:
            card, text = folder.joinpath("card.json").read_text(), folder.joinpath("dataset.csv").read_text()
        except FileNotFoundError:
            continue
        out.append(parse_dataset(json.loads(card), text))
    return tuple(out)


def shipped_dataset(problem: str, objective: str | None = None) -> Dataset | None:
    """The first shipped dataset of problem ``problem`` (and ``objective``, if given), or ``None``."""
    for data in shipped_datasets():
        if data.card["problem"] == problem and (objective is None or data.card["objective"] == objective):
            return data
    return None


def shipped_row(fingerprint: str, objective: str | None = None) -> tuple[Dataset, int] | None:
    """``(dataset, row index)`` of a shipped dataset row solved for the problem with this fingerprint (and
    ``objective``, if given), or ``None``."""
    for data in shipped_datasets():
        if objective is not None and data.card["objective"] != objective:
            continue
        idx = np.flatnonzero(data.columns["fingerprint"] == fingerprint)
        if idx.size:
            return data, int(idx[0])
    return None


_SHIPPED_RESULTS: dict[tuple[str, str], ReferenceResult] = {}


def shipped_reference(fingerprint: str, objective: str, design_names) -> ReferenceResult | None:
    """The shipped reference of ``objective`` of the problem with this fingerprint, or ``None``: from the shipped
    reference file, else from a shipped dataset row of that objective (its design columns ``design_names``).
    A dataset row without a feasible design raises :class:`NoFeasibleDesign`."""
    key = (fingerprint, objective)
    if key in _SHIPPED_RESULTS:  # one object per entry, like the solver's memo
        return _SHIPPED_RESULTS[key]
    entry = shipped_references().get(fingerprint, {}).get(objective)
    if entry is not None:
        res = checked_entry(f"{REFERENCES_FILE}[{fingerprint!r}][{objective!r}]", entry)
    else:
        found = shipped_row(fingerprint, objective)
        if found is None:
            return None
        data, i = found
        if not data.columns["feasible"][i]:
            raise NoFeasibleDesign(f"no feasible design of problem {data.card['problem']!r} at this condition "
                                   f"(shipped dataset row {i}, fingerprint {fingerprint})")
        x = np.array([data.columns[k][i] for k in design_names])
        res = ReferenceResult(x=x, fun=float(data.columns["objective"][i]), nfev=int(data.columns["nfev"][i]))
    _SHIPPED_RESULTS[key] = res
    return res


__all__ = ["NoFeasibleDesign", "REFERENCES_FILE", "solve_reference_now", "checked_entry", "clear_shipped_cache", "export_references",
           "forget_references", "import_references", "known_reference", "remember_reference", "shipped_dataset",
           "shipped_datasets", "shipped_reference", "shipped_references", "shipped_row", "write_references"]
