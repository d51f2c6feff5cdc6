"""Reference Pareto fronts of a problem's objective pairs: shipped with the package, memoised, or computed now.

Every problem lists the pairs whose fronts ship (``Problem.front_pairs``: the paper preset's HA-SD, HA-TD, CF-HA,
the default ride problem's AW_seat-SD_rms under its constraints); they live in ``qcar_gym/data/fronts.json``, keyed
by the problem's fingerprint and the front method's settings, so a shipped front only ever serves the problem it
was computed for. :func:`reference_front` returns it at once; any other front is computed by the ε-constraint
method of :mod:`qcar_gym.references.pareto` once per process. :func:`write_front_cache` regenerates the shipped
ones (a maintainer's job: ``experiments/scripts/make_samples.py --fronts``).
"""

from __future__ import annotations

import functools
import json
import pathlib
from typing import Callable, Sequence

from qcar_gym.references.pareto import FRONT_VERSION, Front, FrontOptions, epsilon_front
from qcar_gym.utils.fileio import atomic_write_text, package_data_path, read_package_json

#: The package file of shipped fronts.
FRONTS_FILE = "fronts.json"
_SOLVED: dict[tuple, Front] = {}


def pair_key(pair: Sequence[str]) -> str:
    """``"A,B"`` of a pair."""
    return ",".join(pair)


def cache_key(prob, options: FrontOptions) -> str:
    """The key of a problem's fronts in the shipped file: fingerprint, method version and settings."""
    return (f"{prob.fingerprint()}|v{FRONT_VERSION}|{options.n_eps},{options.grid},{options.starts},"
            f"{options.refine},{options.neighbours},{options.coverage:g},{options.max_points}")


@functools.lru_cache(maxsize=1)
def shipped_fronts() -> dict:
    """The shipped front file as read (``{}`` when absent)."""
    return read_package_json(FRONTS_FILE)


def check_pair(prob, pair) -> tuple[str, str]:
    """``pair`` (``"A,B"`` or two names) as two distinct canonical objective names of ``prob``; ``ValueError``
    otherwise."""
    pair = tuple(pair.split(",")) if isinstance(pair, str) else tuple(pair)
    if len(pair) != 2 or pair[0] == pair[1]:
        raise ValueError(f"pair={pair!r}; allowed: two distinct objective names, e.g. ('HA', 'SD')")
    prob.objectives(pair)  # validates the names
    return pair


def compute_front(prob, pair, *, options: FrontOptions = FrontOptions(), progress: Callable | None = None) -> Front:
    """Compute the reference front of ``prob`` for ``pair`` now (no cache), subject to the problem's own
    constraints when it has any (``g <= 0`` feasible). ``progress(event)`` is called after each step with a
    :class:`~qcar_gym.references.pareto.FrontProgress` (its ``str()`` is a line for people)."""
    pair = check_pair(prob, pair)
    return epsilon_front(prob.objectives(pair), prob.bounds, pair=pair, constraints=prob.constraint_function(),
                         options=options, progress=progress)


def shipped_front(prob, pair, options: FrontOptions = FrontOptions()) -> Front | None:
    """The shipped front of ``prob`` for ``pair`` (same fingerprint and settings), or ``None``."""
    entry = shipped_fronts().get(cache_key(prob, options), {}).get(pair_key(check_pair(prob, pair)))
    return None if entry is None else Front.from_json(entry)


def reference_front(prob, pair, *, options: FrontOptions = FrontOptions(), progress: Callable | None = None
                    ) -> Front:
    """The reference front of ``prob`` for ``pair``: shipped, memoised in this process, or computed now."""
    pair = check_pair(prob, pair)
    shipped = shipped_front(prob, pair, options)
    if shipped is not None:
        return shipped
    key = (cache_key(prob, options), pair)
    if key not in _SOLVED:
        _SOLVED[key] = compute_front(prob, pair, options=options, progress=progress)
    return _SOLVED[key]


def write_front_cache(path=None, problems: Sequence[str] | None = None, options: FrontOptions = FrontOptions(),
                      progress: Callable | None = print) -> str:
    """Recompute the shipped fronts of ``problems`` (registered names whose default problem declares
    ``front_pairs``; default: every such problem) and write them into the package's front file (or ``path``),
    keeping the entries of the problems not recomputed. A recomputed problem's older entries go: those of its
    fingerprint (other options or front version) and those of an earlier fingerprint of it (a changed solver
    version or preset), recognised by holding the same pairs."""
    from qcar_gym.problems.registry import make_problem, problem_names

    with_fronts = [n for n in problem_names() if make_problem(n).front_pairs]
    problems = with_fronts if problems is None else list(problems)
    unknown = sorted(set(problems) - set(with_fronts))
    if unknown:
        raise ValueError(f"problems {unknown} have no shipped fronts; allowed: {with_fronts}")
    path = pathlib.Path(path) if path is not None else package_data_path(FRONTS_FILE)
    data = json.loads(path.read_text()) if path.is_file() else {}
    for name in problems:
        prob = make_problem(name)
        entry = {}
        for pair in prob.front_pairs:
            front = compute_front(prob, pair, options=options)
            entry[pair_key(pair)] = front.to_json()
            if progress is not None:
                progress(f"{name} {pair_key(pair)}: {front.F.shape[0]} points, {front.nfev} evaluations")
        stale = [k for k, v in data.items() if k.split("|")[0] == prob.fingerprint() or set(v) == set(entry)]
        for k in stale:
            del data[k]
        data[cache_key(prob, options)] = entry
    atomic_write_text(path, json.dumps(data, indent=1) + "\n")
    shipped_fronts.cache_clear()
    return str(path)


__all__ = ["FRONTS_FILE", "cache_key", "check_pair", "compute_front", "pair_key", "reference_front", "shipped_front",
           "shipped_fronts", "write_front_cache"]
