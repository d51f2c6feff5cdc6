"""The figures of the benchmark report: convergence and ECDF per problem, the aggregated ECDF."""

from __future__ import annotations

import pathlib

import numpy as np

from qcar_gym.utils.fileio import atomic_savefig

from experiments.report.stats import ECDF_TARGETS, MethodRuns, aggregated_ecdf, ecdf, percentiles

_DPI = 110  # figures are made at the resolution they are saved at: see qcar_gym.utils.fileio.atomic_savefig
#: Gaps at or below this (the reference reached within its accuracy) are drawn at it on the log axes.
PLOT_FLOOR = 1e-12


def plot_problem(p, runs: dict[str, MethodRuns], budget: int, out_dir: pathlib.Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = np.arange(1, budget + 1)
    names = []
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=_DPI)
    ax.set_xscale("log")
    ax.set_yscale("log")
    drawn = False
    for name, mr in runs.items():
        # inf (no feasible design yet) stays inf and is not drawn
        q1, med, q3 = percentiles(np.maximum(mr.gaps, PLOT_FLOOR), [25, 50, 75], axis=0)
        q1, med, q3 = (np.where(np.isinf(v), np.nan, v) for v in (q1, med, q3))
        note = "" if np.isfinite(med).any() else ", median never feasible"
        (line,) = ax.plot(n, med, label=f"{name} ({mr.n} runs{note})")
        if np.isfinite(q3).any():
            ax.fill_between(n, q1, q3, color=line.get_color(), alpha=0.2, linewidth=0)
        drawn |= bool(np.isfinite(q3).any())
    if not drawn:  # nothing finite to scale the axes by
        ax.set_xlim(1, budget)
        ax.set_ylim(PLOT_FLOOR, 1e2)
        ax.text(0.5, 0.5, "no run found a feasible design", transform=ax.transAxes, ha="center")
    names.append(_finish(fig, ax, "best-so-far gap (f - f_ref) / |f_ref|", f"{p.name}: median and IQR over runs",
                         out_dir / f"{p.name}-convergence.png"))

    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=_DPI)
    for name, mr in runs.items():
        ax.semilogx(n, ecdf(mr.gaps), label=name)
    ax.set_ylim(-0.02, 1.02)
    names.append(_finish(fig, ax, "fraction of (run, target) pairs reached",
                         f"{p.name}: ECDF, {ECDF_TARGETS.size} targets 1e-8..1e2", out_dir / f"{p.name}-ecdf.png"))
    return names


def plot_aggregate(all_runs: dict[str, dict[str, MethodRuns]], names: list[str], budget: int,
                    out_dir: pathlib.Path) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = np.arange(1, budget + 1)
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=_DPI)
    for name in names:
        curve = aggregated_ecdf(all_runs, name)
        if curve is not None:
            ax.semilogx(n, curve, label=name)
    ax.set_ylim(-0.02, 1.02)
    return _finish(fig, ax, "fraction of (problem, run, target) reached",
                   f"all {len(all_runs)} problems: aggregated ECDF, {ECDF_TARGETS.size} targets 1e-8..1e2",
                   out_dir / "aggregate-ecdf.png")


def _finish(fig, ax, ylabel: str, title: str, path: pathlib.Path) -> str:
    """Label (x: evaluations), grid, legend and save a figure; returns the file name."""
    import matplotlib.pyplot as plt

    ax.set_xlabel("evaluations")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=_DPI)
    plt.close(fig)
    return path.name


__all__ = ["PLOT_FLOOR", "plot_aggregate", "plot_problem"]
