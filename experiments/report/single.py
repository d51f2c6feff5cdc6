"""The benchmark report: ``report.md`` with PNG figures, built only from a sweep's output folder.

Everything is derived from the per-run files (:mod:`experiments.tracks.single`) and the saved ``config.json``:

* convergence: best-so-far gap ``(f_best(n) - f_ref) / |f_ref|`` against evaluations ``n``, median and
  interquartile band per method (log-log);
* ECDF (COCO style): fraction of (run, target) pairs whose gap has reached the target by ``n`` evaluations, for
  :data:`ECDF_TARGETS` (51 log-spaced targets ``1e-8 .. 1e2``);
* fixed-budget table: median ``[Q1, Q3]`` gap at :data:`FIXED_BUDGETS` (those ``<=`` the budget, plus the budget);
* expected running time ``ERT = sum of evaluations of all runs until success (or their end) / successes`` and the
  success rate at :data:`ERT_TARGETS` (``1e-1 .. 1e-8``);
* pairwise two-sided Mann-Whitney U (rank-sum) tests on the final gaps, with Holm's (1979) step-down
  correction over all pairs of the problem (family-wise error rate);
* the median final gap with a percentile-bootstrap confidence interval (:data:`BOOTSTRAP_B` resamples,
  level :data:`BOOTSTRAP_LEVEL`, a Generator seeded with :data:`BOOTSTRAP_SEED`: the report is reproducible);
* an aggregate over problems: each method's mean rank (rank of its median final gap on each problem, ties
  averaged, 1 = best) and an aggregated ECDF (the per-problem ECDFs averaged, every problem weighted equally,
  as COCO aggregates over functions);
* wall time per method;
* constrained problems: per method the fraction of feasible evaluations and of runs that found a feasible design;
* per problem class, the design table its problems write (``Problem.report_section``: the paper's Table 1 -- the
  classic designs, the GA's best designs and the reference optima --, the ride problem's comfort table, the robust
  problem's mean and worst case over the drivers, a generic table for any other problem).

On a constrained problem ``f`` is the best FEASIBLE value so far (``History.best``) and ``f_ref`` the constrained
reference (the best feasible design); before a run's first feasible evaluation its gap is ``inf``, and a run that
never found a feasible design has final gap ``inf``: it reaches no target and is never drawn.

A run that stops before the budget keeps its last best-so-far value up to the budget (its gap stops falling).
Gaps ``<= 0`` (the reference optimum reached, within its accuracy) are drawn at :data:`PLOT_FLOOR` on the log
axes; tables show the values as they are.
"""

from __future__ import annotations

import math
import pathlib

import numpy as np

from qcar_gym.problems.base import ReportEntry
from qcar_gym.problems.report_table import cell, markdown_table
from qcar_gym.utils.fileio import atomic_write_text

from experiments.config.single import ExperimentConfig, read_saved_config
from experiments.infra.records import read_record, read_trace
from experiments.report.figures import PLOT_FLOOR, plot_aggregate, plot_problem
from experiments.report.stats import BOOTSTRAP_B, BOOTSTRAP_LEVEL, BOOTSTRAP_SEED, MethodRuns
from experiments.report.tables import (ert_table, feasibility_table, fixed_budget_table, mean_rank_table,
                                       median_ci_table, rank_sum_table, wall_table)
from experiments.tracks.single import SUMMARY_COLUMNS, TRACE_KEYS, SingleTrack, gap_scale, load_references, plan_runs


def load_runs(config: ExperimentConfig, out_dir: pathlib.Path) -> tuple[dict, list[dict]]:
    """``{problem: {optimizer: MethodRuns}}`` of the successful runs, and the rows of the failed ones.

    A damaged run file (not a run record, or a trace that does not load with ``nfev`` rows) raises
    ``ValueError`` naming it: rerun ``qcar bench`` on the folder, which runs such runs again.
    """
    by_key: dict[tuple[str, str], list] = {}
    failed = []
    for run in plan_runs(config):
        json_path, npz_path = SingleTrack.paths(run, out_dir)
        rec = read_record(json_path, SUMMARY_COLUMNS)
        if rec is None or rec.get("fingerprint") != run.fingerprint:
            continue
        row = rec["row"]
        if row["error"] is not None:
            failed.append(row)
            continue
        # a damaged trace: ValueError naming the file (exit 64)
        tr = read_trace(npz_path, TRACE_KEYS, nfev=row["nfev"], optional=("violation",))
        with np.errstate(invalid="ignore"):  # best is inf before the first feasible evaluation
            gap = (tr["best"] - row["f_ref"]) / gap_scale(row["f_ref"])
        violation = tr.get("violation")
        frac = float(np.mean(violation == 0)) if violation is not None and violation.size else 1.0
        row = {**row, "feasible_frac": frac}
        full = np.empty(config.budget)
        full[: gap.size] = gap
        full[gap.size:] = gap[-1] if gap.size else np.inf
        by_key.setdefault((run.problem.name, run.optimizer.name), []).append((row, full))
    out: dict[str, dict[str, MethodRuns]] = {}
    for p in config.problems:
        out[p.name] = {}
        for o in config.optimizers:
            items = by_key.get((p.name, o.name), [])
            if not items:
                continue
            rows = [r for r, _ in items]
            out[p.name][o.name] = MethodRuns(
                name=o.name, gaps=np.array([g for _, g in items]),
                nfev=np.array([r["nfev"] for r in rows]),
                # a run that never found a feasible design has no gap (its row says feasible = False): inf
                final_gap=np.array([math.inf if r["gap"] is None else r["gap"] for r in rows], dtype=float),
                best_f=np.array([r["best_f"] for r in rows]),
                best_x=np.array([r["x"] for r in rows], dtype=float),
                wall_s=np.array([r["wall_s"] for r in rows]),
                feasible=np.array([bool(r.get("feasible", True)) for r in rows]),
                feasible_frac=np.array([r["feasible_frac"] for r in rows]))
    return out, failed


def _best_run(mr: MethodRuns) -> int:
    """Index of a method's best run: the lowest final gap (a run without a feasible design never wins)."""
    return int(np.argmin(mr.final_gap))


def design_sections(config: ExperimentConfig, all_runs: dict[str, dict[str, MethodRuns]]) -> list[str]:
    """The design tables, one section per problem class in order of first appearance, each written by the class
    (``Problem.report_section``) from every problem of that class in the sweep: its label, problem, objective and
    each optimiser's best design (``None`` where none of its runs found a feasible design)."""
    methods = {o.name: o.method for o in config.optimizers}
    groups: dict[type, list[ReportEntry]] = {}
    for p in config.problems:
        prob = p.make()
        best = {name: (methods[name], mr.n, mr.best_x[_best_run(mr)] if mr.feasible.any() else None)
                for name, mr in all_runs[p.name].items()}
        groups.setdefault(type(prob), []).append(ReportEntry(p.name, prob, p.objective, best))
    lines = []
    for cls, entries in groups.items():
        title, intro, table = cls.report_section(entries)
        lines += [f"## {title}", ""] + ([intro, ""] if intro else []) + [table, ""]
    return lines


def write_report(out_dir: str | pathlib.Path, *, figures: bool = True) -> pathlib.Path:
    """Write ``report.md`` and its PNGs into a sweep's output folder; returns the report's path.

    ``figures=False`` writes the tables only (no PNG is drawn or linked: drawing is most of a small report's
    time); ``qcar bench/report --no-figures``."""
    out_dir = pathlib.Path(out_dir)
    config = read_saved_config(out_dir)
    load_references(out_dir)
    all_runs, failed = load_runs(config, out_dir)
    n_ok = sum(mr.n for d in all_runs.values() for mr in d.values())
    n_missing = len(config.problems) * len(config.optimizers) * config.seeds - n_ok - len(failed)
    methods = ", ".join(f"{o.name} (`{o.method}`{', ' + str(o.kwargs) if o.kwargs else ''})"
                        for o in config.optimizers)
    lines = [f"# {config.name}", ""]
    lines += [] if not config.problems else [
        (f"Budget {config.budget} evaluations per run, {config.seeds} seeds per (problem, optimiser), master seed "
         f"{config.master_seed}. Problems: {', '.join(p.name for p in config.problems)}. Optimisers: {methods}. "
         f"Runs: {n_ok} finished, {len(failed)} failed, {n_missing} missing."), "",
        ("Gap = (f - f_ref) / |f_ref| with f_ref = `prob.reference(objective).fun` (the deterministic reference "
         "optimum; f - f_ref where f_ref = 0); a run that stops before the budget keeps its last best value. Figures draw gaps <= "
         f"{PLOT_FLOOR:g} (the reference reached within its accuracy) at {PLOT_FLOOR:g}; tables show them as they "
         "are (slightly negative values: an optimiser beat the reference solver in the last digits)."), "",
    ]
    if any(p.constrained for p in config.problems):
        lines += [("Constrained problems: f is the best FEASIBLE value found so far and f_ref the constrained "
                   "reference (the best feasible design, `prob.reference(objective)`); until a run's first feasible "
                   "evaluation its gap is ∞ (not drawn), and a run that never found a feasible design has final "
                   "gap ∞: it reaches no target. Each such problem also gets the fraction of feasible "
                   "evaluations per method."), ""]
    lines += design_sections(config, all_runs)
    for p in config.problems:
        runs = all_runs[p.name]
        lines += [f"## Problem `{p.name}` ({p.describe()})", ""]
        if not runs:
            lines += ["No finished runs.", ""]
            continue
        figs = plot_problem(p, runs, config.budget, out_dir) if figures else []
        n_failed = sum(1 for r in failed if r["problem"] == p.name)
        if n_failed:
            lines += [f"**{n_failed} failed run(s) of this problem are not in the statistics below** (each method's "
                      "`runs` column counts its finished runs; see Failed runs).", ""]
        lines += [*([" ".join(f"![{f}]({f})" for f in figs), ""] if figs else []),
                  "### Fixed-budget gap: median [Q1, Q3]", "", fixed_budget_table(runs, config.budget), "",
                  "### ERT [evaluations] (successes/runs) to reach gap <= target", "", ert_table(runs), "",
                  *(["### Feasibility (fraction of evaluations with total violation 0)", "", feasibility_table(runs),
                     ""] if p.constrained else []),
                  (f"### Median final gap with its {BOOTSTRAP_LEVEL:.0%} percentile-bootstrap confidence interval "
                   f"({BOOTSTRAP_B} resamples, seed {BOOTSTRAP_SEED})"), "", median_ci_table(runs), "",
                  ("### Rank-sum test: two-sided Mann-Whitney U p-values on the final gaps, Holm-adjusted over "
                   "all pairs in parentheses"), "", rank_sum_table(runs), ""]
    if any(all_runs.values()):
        agg = plot_aggregate(all_runs, [o.name for o in config.optimizers], config.budget, out_dir) if figures \
            else None
        lines += ["## Aggregate over problems", "",
                  ("Mean rank: on each problem the methods are ranked by their median final gap (1 = best, ties "
                   "averaged); the mean is over the problems where a method has finished runs. The aggregated "
                   "ECDF averages the per-problem ECDFs, each problem weighted equally."), "",
                  mean_rank_table(all_runs), "", *([f"![{agg}]({agg})", ""] if agg else [])]
    if config.problems:
        lines += ["## Wall time per method", "", wall_table(all_runs, [o.name for o in config.optimizers]), ""]
    if config.amortised:
        from experiments.report.amortised import amortised_section

        lines += amortised_section(config, out_dir, figures=figures)
    if config.control is not None:
        tasks = ", ".join(t.name for t in config.control.tasks)
        agents = ", ".join(a.name for a in config.control.agents)
        lines += ["## RL control", "",
                  f"The config's `[control]` run (tasks {tasks}; agents {agents}; {config.control.seeds} seeds, "
                  f"{config.control.steps} training env-steps): [control/report.md](control/report.md).", ""]
    if failed:
        lines += ["## Failed runs", "",
                  markdown_table(["problem", "optimizer", "seed", "error"],
                         [[r["problem"], r["optimizer"], str(r["seed_index"]), cell(r["error"])] for r in failed]),
                  "", "Tracebacks: the `traceback` field of each run's `runs/<problem>/<optimizer>/seed-<k>.json`.",
                  ""]
    path = out_dir / "report.md"
    atomic_write_text(path, "\n".join(lines))  # a read-only folder: PermissionError naming report.md (exit 74)
    return path


__all__ = ["design_sections", "load_runs", "write_report"]
