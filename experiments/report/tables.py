"""The markdown tables of the benchmark report (statistics per method and problem)."""

from __future__ import annotations

import math

import numpy as np

from qcar_gym.problems.report_table import markdown_table

from experiments.report.stats import (BOOTSTRAP_LEVEL, ERT_TARGETS, MethodRuns, bootstrap_median_ci, budgets_for, ert,
                                      holm, mean_ranks, quartiles, rank_sum)


def fmt(v: float) -> str:
    """A statistic in 3 significant digits (``n/a`` for NaN, ``∞`` for inf)."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    if math.isinf(v):
        return "∞"
    return f"{v:.3g}"


def fixed_budget_table(runs: dict[str, MethodRuns], budget: int) -> str:
    """Median ``[Q1, Q3]`` gap per method at each reported budget."""
    bs = budgets_for(budget)
    rows = []
    for name, mr in runs.items():
        cells = []
        for b in bs:
            med, q1, q3 = quartiles(mr.gaps[:, b - 1])
            cells.append(f"{fmt(med)} [{fmt(q1)}, {fmt(q3)}]")
        rows.append([name, str(mr.n)] + cells)
    return markdown_table(["method", "runs"] + [f"n={b}" for b in bs], rows)


def ert_table(runs: dict[str, MethodRuns]) -> str:
    """ERT (evaluations) and success count per method at each of :data:`ERT_TARGETS`."""
    rows = []
    for name, mr in runs.items():
        cells = []
        for t in ERT_TARGETS:
            e, n = ert(mr.gaps, mr.nfev, t)
            cells.append(f"{fmt(e)} ({n}/{mr.n})")
        rows.append([name] + cells)
    return markdown_table(["method"] + [f"{t:.0e}" for t in ERT_TARGETS], rows)


def rank_sum_table(runs: dict[str, MethodRuns]) -> str:
    """Pairwise two-sided Mann-Whitney U p-values on the final gaps, each with its Holm-adjusted value.

    Cells read ``p (Holm p)``; the Holm family is every pair of methods of the problem.
    """
    names = list(runs)
    pairs = [(a, b) for i, a in enumerate(names) for b in names[i + 1:]]
    raw = {pair: rank_sum(runs[pair[0]].final_gap, runs[pair[1]].final_gap) for pair in pairs}
    adj = dict(zip(pairs, holm([raw[pair] for pair in pairs]))) if pairs else {}
    rows = []
    for a in names:
        cells = [a, fmt(quartiles(runs[a].final_gap)[0])]
        for b in names:
            key = (a, b) if (a, b) in raw else (b, a)
            cells.append("—" if a == b else f"{raw[key]:.2g} ({adj[key]:.2g})")
        rows.append(cells)
    return markdown_table(["method", "median final gap"] + names, rows)


def median_ci_table(runs: dict[str, MethodRuns]) -> str:
    """Median final gap per method with its percentile-bootstrap confidence interval."""
    rows = []
    for name, mr in runs.items():
        med, lo, hi = bootstrap_median_ci(mr.final_gap)
        rows.append([name, str(mr.n), fmt(med), f"[{fmt(lo)}, {fmt(hi)}]"])
    return markdown_table(["method", "runs", "median final gap", f"{BOOTSTRAP_LEVEL:.0%} bootstrap CI"], rows)


def mean_rank_table(all_runs: dict[str, dict[str, MethodRuns]]) -> str:
    """Mean rank over problems (by median final gap) per method, best first, with the per-problem ranks."""
    mr = mean_ranks(all_runs)
    problems = list(all_runs)
    rows = [[n, f"{m:.2f}", str(len(rp))] + [f"{rp[p]:g}" if p in rp else "n/a" for p in problems]
            for n, (m, rp) in sorted(mr.items(), key=lambda kv: kv[1][0])]
    return markdown_table(["method", "mean rank", "problems"] + problems, rows)


def wall_table(all_runs: dict[str, dict[str, MethodRuns]], optimizer_names: list[str]) -> str:
    """Median wall time per run [s] of each method on each problem, and its total over the sweep."""
    problems = list(all_runs)
    rows = []
    for o in optimizer_names:
        cells, total = [o], 0.0
        for p in problems:
            mr = all_runs[p].get(o)
            cells.append(fmt(float(np.median(mr.wall_s))) if mr else "n/a")
            total += float(mr.wall_s.sum()) if mr else 0.0
        rows.append(cells + [f"{total:.1f}"])
    return markdown_table(["method"] + [f"{p} median [s]" for p in problems] + ["total [s]"], rows)


def feasibility_table(runs: dict[str, MethodRuns]) -> str:
    """Per method: the fraction of feasible evaluations (pooled over runs, and median [Q1, Q3] of the runs'
    fractions) and how many runs ended with a feasible design."""
    rows = []
    for name, mr in runs.items():
        med, q1, q3 = quartiles(mr.feasible_frac)
        pooled = float(np.sum(mr.feasible_frac * mr.nfev) / np.sum(mr.nfev)) if mr.nfev.sum() else math.nan
        rows.append([name, str(mr.n), f"{pooled:.3f}", f"{med:.3f} [{q1:.3f}, {q3:.3f}]",
                     f"{int(mr.feasible.sum())}/{mr.n}"])
    return markdown_table(["method", "runs", "feasible evaluations (all runs)", "per run: median [Q1, Q3]",
                   "runs with a feasible result"], rows)


__all__ = ["ert_table", "feasibility_table", "fixed_budget_table", "fmt", "mean_rank_table", "median_ci_table",
           "rank_sum_table", "wall_table"]
