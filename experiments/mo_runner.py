"""The multi-objective track of ``qcar bench``: every (front, method, seed index) of an MO config, one run each.

Layout of an output folder (as the single-objective runner's; files written atomically, the ``.json`` last)::

    config.toml, config.json           the config as given and as resolved
    runs/<front>/<method>/seed-<k>.npz  every evaluation: X (nfev, d), F (nfev, 2)
    runs/<front>/<method>/seed-<k>.json the run's definition, fingerprint, result row (+ traceback if it failed)
    summary.csv                         one row per run; report.md and <front>.png by :mod:`experiments.mo_report`

Seeds come from :func:`experiments.runner.run_seed` (front label, method label, index), so adding fronts,
methods or seeds changes no other run. Rerunning skips finished runs with the same definition.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import pathlib
import time
import traceback

import numpy as np

from qcar_gym.utils.fileio import atomic_write_bytes, atomic_write_text

from .config import _positive_int

from .runner import run_seed

_EXPERIMENT_KEYS = ("track", "budget", "seeds", "master_seed", "out")
_FRONT_KEYS = ("name", "problem", "pair", "problem_kwargs")
_METHOD_KEYS = ("name", "method", "options")
SUMMARY_COLUMNS = ("front", "problem", "pair", "method", "seed_index", "seed", "budget", "nfev", "n_front",
                   "wall_s", "message", "error")


def _check_keys(where: str, table, allowed) -> None:
    if not isinstance(table, dict):
        raise ValueError(f"{where} must be a table, got {table!r}")
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise ValueError(f"unknown key(s) {unknown} in {where}; allowed: {list(allowed)}")


@dataclasses.dataclass(frozen=True)
class FrontSpec:
    """A problem of :func:`qcar_gym.make_problem` and a pair of its objectives."""

    name: str
    problem: str
    pair: tuple[str, str]
    problem_kwargs: tuple = ()

    def make(self):
        import qcar_gym

        return qcar_gym.make_problem(self.problem, **dict(self.problem_kwargs))

    def to_dict(self) -> dict:
        return {"name": self.name, "problem": self.problem, "pair": list(self.pair),
                "problem_kwargs": dict(self.problem_kwargs)}


@dataclasses.dataclass(frozen=True)
class MethodSpec:
    """A method of :func:`optimizers.mo.minimize_mo` with its options, under a label."""

    name: str
    method: str
    options: tuple = ()

    def to_dict(self) -> dict:
        return {"name": self.name, "method": self.method, "options": dict(self.options)}


@dataclasses.dataclass(frozen=True)
class MOConfig:
    """A parsed MO config (see ``experiments/configs/mo.toml``)."""

    budget: int
    seeds: int
    master_seed: int
    out: str
    fronts: tuple[FrontSpec, ...]
    methods: tuple[MethodSpec, ...]

    def to_dict(self) -> dict:
        return {"experiment": {"track": "mo", "budget": self.budget, "seeds": self.seeds,
                               "master_seed": self.master_seed, "out": self.out},
                "fronts": [f.to_dict() for f in self.fronts], "methods": [m.to_dict() for m in self.methods]}


def is_mo_config(data: dict) -> bool:
    """Whether a parsed TOML config selects this track (``[experiment] track = "mo"``)."""
    return isinstance(data.get("experiment"), dict) and data["experiment"].get("track") == "mo"


def mo_config_from_dict(data: dict) -> MOConfig:
    """Validate a parsed MO config; unknown keys, methods or objective names raise ``ValueError``."""
    from optimizers.mo import available_mo, constrained_mo

    _check_keys("the config", data, ("experiment", "fronts", "methods"))
    exp = data.get("experiment", {})
    _check_keys("[experiment]", exp, _EXPERIMENT_KEYS)
    if exp.get("track") != "mo":
        raise ValueError(f"[experiment] track={exp.get('track')!r}; allowed: 'mo' for this runner")
    fronts = []
    for i, t in enumerate(data.get("fronts", [])):
        _check_keys(f"[[fronts]] #{i}", t, _FRONT_KEYS)
        pair = t.get("pair")
        if not (isinstance(pair, list) and len(pair) == 2 and all(isinstance(p, str) for p in pair)):
            raise ValueError(f"[[fronts]] #{i} pair={pair!r}; allowed: two objective names, e.g. ['HA', 'SD']")
        problem = t.get("problem", "paper")
        kw = t.get("problem_kwargs", {})
        _check_keys(f"[[fronts]] #{i} problem_kwargs", kw, tuple(kw))
        spec = FrontSpec(name=t.get("name", f"{problem}-{pair[0]}-{pair[1]}"), problem=problem,
                         pair=(pair[0], pair[1]), problem_kwargs=tuple(sorted(kw.items())))
        spec.make().objectives(spec.pair)  # validates problem and names now, not in a worker
        fronts.append(spec)
    methods = []
    for i, t in enumerate(data.get("methods", [])):
        _check_keys(f"[[methods]] #{i}", t, _METHOD_KEYS)
        name = t.get("name")
        method = t.get("method", name)
        if method not in available_mo():
            raise ValueError(f"[[methods]] #{i} method={method!r}; allowed: {list(available_mo())}")
        opts = t.get("options", {})
        _check_keys(f"[[methods]] #{i} options", opts, tuple(opts))
        methods.append(MethodSpec(name=str(name), method=method, options=tuple(sorted(opts.items()))))
    constrained = [f.name for f in fronts if getattr(f.make(), "constraint_names", ())]
    unable = [m.name for m in methods if m.method not in constrained_mo()]
    if constrained and unable:
        # a constrained front needs methods that respect its constraints; the others would only fail every run
        raise ValueError(f"[[fronts]] {constrained} have constraints, which methods {unable} do not handle; "
                         f"allowed with constrained fronts: {list(constrained_mo())}")
    for what, items in (("fronts", fronts), ("methods", methods)):
        if not items:
            raise ValueError(f"the config has no [[{what}]]; allowed: at least one")
        labels = [x.name for x in items]
        if len(set(labels)) != len(labels):
            raise ValueError(f"[[{what}]] labels repeat: {labels}")
    return MOConfig(budget=_positive_int("experiment.budget", exp.get("budget", 2000)),
                    seeds=_positive_int("experiment.seeds", exp.get("seeds", 5)),
                    master_seed=int(exp.get("master_seed", 2007)), out=str(exp.get("out", "results/mo")),
                    fronts=tuple(fronts), methods=tuple(methods))


@dataclasses.dataclass(frozen=True)
class MORun:
    """One run: a front, a method, a seed index with its derived seed, and the budget."""

    front: FrontSpec
    method: MethodSpec
    seed_index: int
    seed: int
    budget: int

    @property
    def stem(self) -> pathlib.PurePosixPath:
        return pathlib.PurePosixPath(self.front.name, self.method.name, f"seed-{self.seed_index:03d}")

    @property
    def definition(self) -> dict:
        return {"front": self.front.to_dict(), "method": self.method.to_dict(), "seed_index": self.seed_index,
                "seed": self.seed, "budget": self.budget}

    @property
    def fingerprint(self) -> str:
        return hashlib.sha256(json.dumps(self.definition, sort_keys=True).encode()).hexdigest()[:16]


def plan_mo_runs(config: MOConfig) -> list[MORun]:
    """Every run, front-major, then method, then seed index."""
    return [MORun(f, m, k, run_seed(config.master_seed, f.name, m.name, k), config.budget)
            for f in config.fronts for m in config.methods for k in range(config.seeds)]


def mo_run_paths(run: MORun, out_dir: pathlib.Path) -> tuple[pathlib.Path, pathlib.Path]:
    base = pathlib.Path(out_dir) / "runs" / run.stem
    return base.with_suffix(".json"), base.with_suffix(".npz")


def read_mo_trace(path) -> dict[str, np.ndarray]:
    """A run's evaluations: ``X`` ``(nfev, d)``, ``F`` ``(nfev, 2)`` and the total constraint ``violation``
    ``(nfev,)`` (zeros for an unconstrained problem or a trace written before it was recorded), in order."""
    with np.load(path) as z:
        v = z["violation"] if "violation" in z.files else np.zeros(z["F"].shape[0])
        return {"X": z["X"], "F": z["F"], "violation": v}


def execute_mo_run(run: MORun, out_dir) -> dict:
    """Run one MO run, write its files (``.npz`` then ``.json``); a failure is recorded, not raised."""
    from optimizers.mo import minimize_mo

    json_path, npz_path = mo_run_paths(run, pathlib.Path(out_dir))
    row = {"front": run.front.name, "problem": run.front.problem, "pair": ",".join(run.front.pair),
           "method": run.method.name, "seed_index": run.seed_index, "seed": run.seed, "budget": run.budget,
           "nfev": None, "n_front": None, "wall_s": None, "message": None, "error": None}
    tb = None
    try:
        prob = run.front.make()
        t0 = time.perf_counter()
        g = prob.constraint_function() if getattr(prob, "constraint_names", ()) else None
        res = minimize_mo(run.method.method, prob.objectives(run.front.pair), prob.bounds, budget=run.budget,
                          seed=run.seed, constraints=g, **dict(run.method.options))
        row.update(wall_s=time.perf_counter() - t0, nfev=res.nfev, n_front=int(res.F.shape[0]),
                   message=res.message)
        buf = io.BytesIO()
        np.savez_compressed(buf, X=res.history.X, F=res.history.F, violation=res.history.violation)
        atomic_write_bytes(npz_path, buf.getvalue())
    except Exception as exc:  # noqa: BLE001 - a failed run is recorded and the sweep goes on
        row["error"] = f"{type(exc).__name__}: {exc}"
        tb = traceback.format_exc()
    record = {"fingerprint": run.fingerprint, "definition": run.definition, "row": row, "traceback": tb}
    atomic_write_text(json_path, json.dumps(record, indent=1) + "\n")
    return row


def _finished(run: MORun, out_dir) -> dict | None:
    json_path, npz_path = mo_run_paths(run, pathlib.Path(out_dir))
    try:
        rec = json.loads(json_path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None
    if rec.get("fingerprint") != run.fingerprint or rec["row"].get("error") or not npz_path.exists():
        return None
    return rec["row"]


def run_mo_sweep(config: MOConfig, *, jobs: int = 1, config_text: str | None = None,
                 progress: bool = True) -> tuple[pathlib.Path, list[dict], int]:
    """Run (or resume) every run of ``config``; returns ``(out_dir, rows, runs run now)``."""
    out = pathlib.Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    if config_text is not None:
        atomic_write_text(out / "config.toml", config_text)
    atomic_write_text(out / "config.json", json.dumps(config.to_dict(), indent=1) + "\n")
    runs = plan_mo_runs(config)
    pending = [r for r in runs if _finished(r, out) is None]
    if jobs > 1 and len(pending) > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        # spawn: workers start clean (no inherited torch/OpenMP state) and import the packages themselves
        with ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
            for i, _ in enumerate(pool.map(execute_mo_run, pending, [out] * len(pending))):
                if progress:
                    print(f"\r{i + 1}/{len(pending)} runs", end="", flush=True)
    else:
        for i, run in enumerate(pending):
            execute_mo_run(run, out)
            if progress:
                print(f"\r{i + 1}/{len(pending)} runs", end="", flush=True)
    if progress and pending:
        print()
    rows = [_finished(r, out) or json.loads(mo_run_paths(r, out)[0].read_text())["row"] for r in runs]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=SUMMARY_COLUMNS)
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(out / "summary.csv", buf.getvalue())
    return out, rows, len(pending)


def cmd_bench_mo(args, text: str, data: dict) -> int:
    """``qcar bench --config mo.toml``: run the MO sweep, write the report; exit status = failed runs (<= 63)."""
    import os

    from .mo_report import write_mo_report

    config = mo_config_from_dict(data)
    changes = {k: v for k, v in (("seeds", args.seeds), ("budget", args.budget), ("out", args.out)) if v is not None}
    if args.optimizers:
        keep = [m for m in config.methods if m.name in args.optimizers]
        if len(keep) != len(args.optimizers):
            raise ValueError(f"--optimizers {args.optimizers}; allowed: {[m.name for m in config.methods]}")
        changes["methods"] = tuple(keep)
    if args.objectives:
        raise ValueError("--objectives does not apply to the MO track; edit the config's [[fronts]]")
    config = dataclasses.replace(config, **changes)
    jobs = args.jobs if args.jobs is not None else (os.cpu_count() or 1)
    t0 = time.perf_counter()
    out, rows, ran = run_mo_sweep(config, jobs=jobs, config_text=text, progress=not args.no_progress)
    failed = sum(1 for r in rows if r.get("error"))
    report = write_mo_report(out, figures=not args.no_figures)
    print(f"{len(rows)} runs ({len(rows) - ran} already finished, {ran} run now) in {time.perf_counter() - t0:.1f} s; "
          f"{failed} failed")
    print(f"report:  {report}")
    return min(failed, 63)


def load_toml(path) -> tuple[str, dict]:
    """The config file's text and TOML (:func:`experiments.config.read_toml`: bad files name themselves)."""
    from .config import read_toml

    return read_toml(path)


__all__ = ["FrontSpec", "MOConfig", "MORun", "MethodSpec", "cmd_bench_mo", "execute_mo_run", "is_mo_config",
           "mo_config_from_dict", "plan_mo_runs", "read_mo_trace", "run_mo_sweep"]
