"""A dataset of optimal designs: the reference optimum of a problem at many conditions.

:func:`build_dataset` solves the reference optimum (the project's deterministic reference solver, constrained on
the ride problem) at each condition of a seeded uniform sample or a full-factorial grid of the problem's condition
space (:mod:`qcar_gym.problems.conditions`), and writes in ``DIR``:

* ``dataset.csv`` (always) and ``dataset.parquet`` (with pyarrow, the ``data`` extra): one row per condition --
  the conditions, ``feasible`` (whether the condition has a feasible design), the reference design
  ``k_c, c_c, k_s, c_s``, ``objective`` (its value), every metric and constraint value at it, on a constrained
  problem the condition's share of the exact-penalty rule (:mod:`qcar_gym.problems.penalty`: ``penalty_bound`` = ``r``,
  NaN where infeasible, and ``penalty_f_min, penalty_f_max, penalty_v_max`` over the rule's 7^4 grid), the
  solver's ``nfev`` and the problem ``fingerprint``; on the paper problem with ``J_mixed`` also the ideal point
  ``ideal_HA, ideal_CF, ideal_SD, ideal_TD`` it was normalised by. Infeasible conditions have empty (NaN) design,
  objective and metric cells.
* ``card.json``: problem and its keywords, objective, package version, sampling (method, n/seed or levels),
  solver (name, version, accuracy), columns with units, counts and times; on a constrained problem
  ``penalty`` (the rule pooled over every row: the contextual env's default weight, :func:`dataset_penalty`),
  ``penalty_rule`` and ``penalty_bound_max`` (the largest ``r``).

Rows are appended to ``rows.jsonl`` as they finish, so an interrupted build keeps them: the same call resumes
(a folder holding another dataset's rows is refused).

A small grid dataset per problem ships in the package (``qcar_gym/data/datasets/<problem>-<objective>/``), loaded
by :func:`shipped_dataset`; the contextual env takes its regret from it when the condition is on its grid.
"""

from __future__ import annotations

import csv
import io
import json
import math
import pathlib
import platform
import time
from dataclasses import dataclass
from importlib import resources
from typing import Any, Callable

import numpy as np

from qcar_gym.problems.conditions import ConditionSpace, condition_space
from qcar_gym.utils.fileio import atomic_write_bytes, atomic_write_text
from qcar_gym.metrics.definitions import MIXED_TERMS
from qcar_gym.problems.penalty import PENALTY_GRID, PenaltyTerms, penalty_over_conditions, penalty_rule, penalty_terms, pool

#: Accuracy the reference solver guarantees (and its tests check) for each row's optimum.
SOLVER_ACCURACY = "global over the box, deterministic, objective within 1e-6 relative of the true minimum"
#: Shipped datasets: problem -> the folder name under ``qcar_gym/data/datasets``.
SHIPPED: dict[str, str] = {"paper": "paper-mixed", "ride": "ride-AW_seat"}


@dataclass(frozen=True)
class Sampling:
    """How the conditions of a dataset are chosen: ``method="uniform"`` (``n`` conditions drawn from
    ``numpy.random.default_rng(seed)``, :meth:`ConditionSpace.sample`) or ``method="grid"`` (full factorial,
    ``levels`` values per continuous condition, :meth:`ConditionSpace.grid`)."""

    method: str = "uniform"
    n: int = 256
    seed: int = 0
    levels: tuple[tuple[str, int], ...] = ()

    def __post_init__(self) -> None:
        if self.method not in ("uniform", "grid"):
            raise ValueError(f"sampling method must be 'uniform' or 'grid', got {self.method!r}")
        for name in ("n", "seed"):
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or v < (1 if name == "n" else 0):
                raise ValueError(f"sampling {name} must be an integer >= {1 if name == 'n' else 0}, got {v!r}")
        if isinstance(self.levels, dict):
            object.__setattr__(self, "levels", tuple(sorted(self.levels.items())))

    def conditions(self, space: ConditionSpace) -> dict[str, np.ndarray]:
        """The conditions this sampling picks from ``space``."""
        if self.method == "uniform":
            return space.sample(np.random.default_rng(self.seed), self.n)
        return space.grid(dict(self.levels) if self.levels else 5)

    def to_dict(self) -> dict:
        if self.method == "uniform":
            return {"method": "uniform", "n": self.n, "seed": self.seed, "generator": "numpy.random.default_rng"}
        return {"method": "grid", "levels": dict(self.levels) or 5}


def default_objective(problem: str) -> str:
    """The problem's default objective: ``"mixed"`` (paper), ``"AW_seat"`` (ride)."""
    from qcar_gym.problems.registry import make_problem

    return make_problem(problem).objective_names[0]


def _canonical_objective(prob, objective: str) -> str:
    if prob.problem_name == "paper":
        from qcar_gym.problems.paper.problem import objective_key

        return objective_key(objective)
    prob._key(objective)  # raises for an unknown ride objective
    return objective


def solve_row(problem: str, objective: str, condition: dict[str, Any], problem_kwargs: dict | None = None) -> dict:
    """One dataset row: the reference optimum of ``problem`` at ``condition`` with its metrics and constraints."""
    from qcar_gym.problems.registry import make_problem

    prob = make_problem(problem, **(problem_kwargs or {}), **condition)
    key = _canonical_objective(prob, objective)
    row: dict[str, Any] = dict(condition)
    nan = float("nan")
    try:
        ref = prob.reference(key)
    except ValueError as err:
        if "no feasible design" not in str(err):
            raise
        ref = None
    row["feasible"] = ref is not None
    metric = "J_mixed" if key == "mixed" else key
    for j, name in enumerate(prob.names):
        row[name] = nan if ref is None else float(ref.x[j])
    row["objective"] = nan if ref is None else float(ref.fun)
    values = {} if ref is None else {k: float(v[0]) for k, v in prob.evaluate(ref.x).items()}
    for k in prob.metric_names:
        row[k] = values.get(k, nan)
    cons = {} if ref is None else {k: float(v[0]) for k, v in prob.constraints(ref.x).items()}
    for k in prob.constraint_names:
        row[k] = cons.get(k, nan)
    if key == "mixed":
        for k in MIXED_TERMS:
            row[f"ideal_{k}"] = float(prob.ideal[k])
    if prob.constraint_names:  # this condition's share of the exact-penalty rule (qcar_gym.problems.penalty)
        terms = penalty_terms(prob, key, None if ref is None else ref.fun)
        row["penalty_bound"] = nan if ref is None else terms.r
        row["penalty_f_min"], row["penalty_f_max"], row["penalty_v_max"] = terms.f_min, terms.f_max, terms.v_max
    row["nfev"] = 0 if ref is None else int(ref.nfev)
    row["fingerprint"] = prob.fingerprint()
    if ref is not None and metric in values and not math.isclose(values[metric], ref.fun, rel_tol=1e-9):
        raise RuntimeError(f"reference value {ref.fun!r} differs from the evaluation {values[metric]!r}")
    return row


def _version() -> str:
    from qcar_gym import __version__

    return __version__


def build_dataset(problem: str, out, *, objective: str | None = None, sampling: Sampling = Sampling(),
                  problem_kwargs: dict | None = None, progress: bool = True,
                  on_row: Callable[[int, dict], None] | None = None) -> pathlib.Path:
    """Solve the reference optimum at every condition of ``sampling`` and write the dataset into ``out``.

    Parameters
    ----------
    problem : str
        A registered problem with conditions (``"paper"``, ``"ride"``).
    out : path
        Output folder (created). Holding the unfinished rows of the SAME dataset, the build resumes; holding
        another dataset, ``ValueError``.
    objective : str, optional
        Objective whose optimum is solved (default: the problem's default, ``"mixed"`` / ``"AW_seat"``).
    sampling : Sampling
        Seeded uniform sample or grid of the condition space.
    problem_kwargs : dict, optional
        The problem's other keywords (e.g. ``{"s_max": 0.05}``); may not name a condition.
    progress : bool
        Show a tqdm progress bar.

    Returns
    -------
    pathlib.Path
        The folder.
    """
    from tqdm.auto import tqdm

    space = condition_space(problem)
    problem_kwargs = dict(problem_kwargs or {})
    both = sorted(set(problem_kwargs) & set(space.names))
    if both:
        raise ValueError(f"problem_kwargs may not set conditions {both}: they come from the sampling")
    objective = objective if objective is not None else default_objective(problem)
    from qcar_gym.problems.registry import make_problem

    base = make_problem(problem, **problem_kwargs)
    objective = _canonical_objective(base, objective)
    conds = sampling.conditions(space)
    n = len(next(iter(conds.values())))
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    spec = {"problem": problem, "objective": objective, "problem_kwargs": problem_kwargs,
            "sampling": sampling.to_dict(), "rows": n}
    spec_path, rows_path = out / "spec.json", out / "rows.jsonl"
    if spec_path.exists():
        old = json.loads(spec_path.read_text())
        if old != json.loads(json.dumps(spec)):
            raise ValueError(f"{out} holds another dataset ({old}); pick another --out or empty it")
    else:
        atomic_write_text(spec_path, json.dumps(spec, indent=1) + "\n")
    done: dict[int, dict] = {}
    if rows_path.exists():
        for line in rows_path.read_text().splitlines():
            try:
                entry = json.loads(line)
            except json.JSONDecodeError:  # a line cut by an interruption: solved again
                continue
            done[int(entry["index"])] = entry["row"]
    t0, c0 = time.perf_counter(), time.process_time()
    todo = [i for i in range(n) if i not in done]
    with open(rows_path, "a") as fh, tqdm(total=n, initial=n - len(todo), disable=not progress,
                                           desc=f"dataset {problem}/{objective}", unit="cond") as bar:
        for i in todo:
            row = solve_row(problem, objective, space.row(conds, i), problem_kwargs)
            fh.write(json.dumps({"index": i, "row": row}) + "\n")
            fh.flush()
            done[i] = row
            if on_row is not None:
                on_row(i, row)
            bar.update(1)
    rows = [done[i] for i in range(n)]
    if base.constraint_names:  # rows resumed from a build before the penalty rule was shared lack its terms
        for i, row in enumerate(rows):
            if "penalty_f_min" not in row:
                prob = make_problem(problem, **problem_kwargs, **space.row(conds, i))
                t = penalty_terms(prob, objective, float(row["objective"]) if row["feasible"] else None)
                row.update(penalty_f_min=t.f_min, penalty_f_max=t.f_max, penalty_v_max=t.v_max)
    for i, row in enumerate(rows):  # a resumed row must be of this sampling's condition
        want = space.row(conds, i)
        if any(row[k] != want[k] for k in space.names):
            raise ValueError(f"{rows_path} row {i} is at condition {[row[k] for k in space.names]}, "
                             f"expected {list(want.values())}: the folder holds another dataset")
    columns = list(rows[0])
    _write_tables(out, columns, rows)
    units = {**{k: u for k, u in zip(space.names, space.units)}, **dict(zip(base.names, ("N/m", "N s/m", "N/m",
                                                                                         "N s/m"))),
             **getattr(base, "units", {})}
    card = {
        **spec,
        "package": "qcar-gym", "package_version": _version(), "python": platform.python_version(),
        "conditions": space.to_dict()["conditions"],
        "solver": _solver_card(base),
        "columns": {c: units.get(c, "") for c in columns},
        "feasible_rows": int(sum(bool(r["feasible"]) for r in rows)),
        "nfev_total": int(sum(int(r["nfev"]) for r in rows)),
        **({"penalty_bound_max": max((float(r["penalty_bound"]) for r in rows if r["feasible"]), default=0.0),
            "penalty_grid": PENALTY_GRID, "penalty_rule": penalty_rule(),
            "penalty": pool(_row_terms(r) for r in rows).weight} if base.constraint_names else {}),
        "time_this_call_s": {"wall": round(time.perf_counter() - t0, 3), "cpu": round(time.process_time() - c0, 3)},
        "rows_solved_this_call": len(todo),
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "files": ["dataset.csv"] + (["dataset.parquet"] if (out / "dataset.parquet").exists() else []),
    }
    atomic_write_text(out / "card.json", json.dumps(card, indent=1) + "\n")
    return out


def _solver_card(prob) -> dict:
    from qcar_gym.references import solver as reference

    if prob.constraint_names:
        return {"name": "qcar_gym.references.solver.constrained_reference_minimum", "version": reference.CONSTRAINED_SOLVER_VERSION,
                "accuracy": SOLVER_ACCURACY + "; the best FEASIBLE design (ValueError where none is: feasible=false)"}
    return {"name": "qcar_gym.references.solver.reference_minimum", "version": reference.SOLVER_VERSION,
            "accuracy": SOLVER_ACCURACY}


def _write_tables(out: pathlib.Path, columns: list[str], rows: list[dict]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_cell(r[c]) for c in columns])
    atomic_write_text(out / "dataset.csv", buf.getvalue())
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        (out / "dataset.parquet").unlink(missing_ok=True)  # never leave a stale one beside a new CSV
        return
    table = pa.table({c: [r[c] for r in rows] for c in columns})
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    atomic_write_bytes(out / "dataset.parquet", sink.getvalue().to_pybytes())


def _cell(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "" if math.isnan(v) else repr(v)
    return str(v)


# Reading ------------------------------------------------------------------------------------------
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
    """Read ``dataset.csv`` and ``card.json`` of a dataset folder."""
    path = pathlib.Path(path)
    return _parse(json.loads((path / "card.json").read_text()), (path / "dataset.csv").read_text())


def _parse(card: dict, text: str) -> Dataset:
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


def _row_terms(row) -> PenaltyTerms:
    """A row's share of the exact-penalty rule (``r`` is 0 at an infeasible condition)."""
    r = float(row["penalty_bound"])
    return PenaltyTerms(r=0.0 if math.isnan(r) else r, f_min=float(row["penalty_f_min"]),
                        f_max=float(row["penalty_f_max"]), v_max=float(row["penalty_v_max"]))


_PENALTY_MEMO: dict[tuple, float] = {}


def dataset_penalty(data: Dataset) -> float:
    """The exact-penalty rule (:mod:`qcar_gym.problems.penalty`) pooled over EVERY condition of a constrained problem's
    dataset, for the dataset's objective: the default weight of a contextual env drawing from those conditions.

    A card written under the current rule holds it (``card["penalty"]``, ``card["penalty_rule"]``). An older card
    (before the rule was shared: it lacks them, or names another rule) is not wrong, only incomplete: the rule is
    computed now from its rows (their ``objective`` column as ``f*``, the grid evaluated at each condition;
    about 8 s CPU for the shipped 150-condition ride grid) and memoised in this process."""
    card = data.card
    if card.get("penalty_rule") == penalty_rule() and "penalty" in card:
        return float(card["penalty"])
    from qcar_gym.problems.registry import make_problem

    names = [c["name"] for c in card["conditions"]]
    key = (card["problem"], card["objective"], json.dumps(card.get("problem_kwargs", {}), sort_keys=True),
           tuple(data.columns["fingerprint"]))
    if key not in _PENALTY_MEMO:
        base = make_problem(card["problem"], **card.get("problem_kwargs", {}))
        conditions = [{k: data.columns[k][i].item() for k in names} for i in range(len(data))]
        optima = [float(data.columns["objective"][i]) if data.columns["feasible"][i] else None
                  for i in range(len(data))]
        _PENALTY_MEMO[key] = penalty_over_conditions(base, card["objective"], conditions, optima)
    return _PENALTY_MEMO[key]


_SHIPPED_CACHE: dict[str, Dataset] = {}


def shipped_dataset(problem: str) -> Dataset | None:
    """The dataset shipped in the package for ``problem`` (see :data:`SHIPPED`), or ``None`` if absent."""
    if problem not in SHIPPED:
        return None
    if problem not in _SHIPPED_CACHE:
        base = resources.files("qcar_gym").joinpath("data", "datasets", SHIPPED[problem])
        try:
            card = json.loads(base.joinpath("card.json").read_text())
            text = base.joinpath("dataset.csv").read_text()
        except FileNotFoundError:
            return None
        _SHIPPED_CACHE[problem] = _parse(card, text)
    return _SHIPPED_CACHE[problem]


__all__ = ["Dataset", "SHIPPED", "SOLVER_ACCURACY", "Sampling", "build_dataset", "dataset_penalty", "default_objective",
           "read_dataset", "shipped_dataset", "solve_row"]
