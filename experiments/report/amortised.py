"""Report of the amortised track: median and worst test-set regret against total evaluations, per method.

For each ``[[amortised]]`` track :func:`amortised_section` returns Markdown (a table at each method's final point
and a figure ``amortised-<name>.png``: median regret solid, worst dashed, against total evaluations, log-log).
Regrets at or below :data:`PLOT_FLOOR` are drawn at the floor (the reference reached within its accuracy).
"""

from __future__ import annotations

import pathlib

import numpy as np

from qcar_gym.utils.fileio import atomic_savefig

from experiments.config.amortised import AmortisedSpec
from experiments.config.single import ExperimentConfig
from experiments.tracks.amortised.track import read_method

_DPI = 110  # figures are made at the resolution they are saved at: see qcar_gym.utils.fileio.atomic_savefig

#: Regrets are drawn no lower than this (log axis).
PLOT_FLOOR = 1e-7


def _records(config: ExperimentConfig, spec: AmortisedSpec) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for m in spec.methods:
        for k in range(spec.seeds):
            rec = read_method(config.out, spec, m, k, config.master_seed)
            if rec is not None:
                out.setdefault(m, []).append(rec)
    return out


def _curve(recs: list[dict]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Evaluations, median and worst regret (over test conditions, then the median over seeds) and the feasible
    fraction at each curve point of the method's successful records."""
    ok = [r for r in recs if not r["error"]]
    n = min(len(r["curve"]) for r in ok)
    ev = np.array([np.median([r["curve"][j]["evaluations"] for r in ok]) for j in range(n)])
    med = np.array([np.median([np.median(r["curve"][j]["regret"]) for r in ok]) for j in range(n)])
    worst = np.array([np.median([np.max(r["curve"][j]["regret"]) for r in ok]) for j in range(n)])
    feas = np.array([np.mean([np.mean(r["curve"][j]["feasible"]) for r in ok]) for j in range(n)])
    return ev, med, worst, feas


def regret_label(spec: AmortisedSpec) -> str:
    """The regret axis label: ``s(x, c) - f*(c)`` is a difference of objective values (an absolute regret, not a
    relative one), so its unit is the track objective's unit in the problem's
    :attr:`~qcar_gym.problems.base.Problem.units`."""
    from qcar_gym.problems.registry import make_problem

    prob = make_problem(spec.problem)
    metric = prob.metric_of(prob.canonical(spec.objective))
    unit = prob.units.get(metric, "")
    return f"regret s(x, c) - f*(c) of {metric} [{unit or 'unit not declared'}]"


def regret_figure(spec: AmortisedSpec, curves: dict):
    """The ``amortised-<name>.png`` figure (not saved): median (solid) and worst (dashed) regret per method against
    total evaluations, log-log."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.2), dpi=_DPI)
    for i, (m, (ev, med, worst, _)) in enumerate(curves.items()):
        c = f"C{i}"
        ax.plot(ev, np.maximum(med, PLOT_FLOOR), "-o", color=c, label=f"{m} median")
        ax.plot(ev, np.maximum(worst, PLOT_FLOOR), "--", color=c, marker="v", label=f"{m} worst")
    ax.set(xscale="log", yscale="log", xlabel="total evaluations", ylabel=regret_label(spec),
           title=f"amortised track {spec.name}: {spec.test_size} held-out conditions")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    return fig


def _figure(spec: AmortisedSpec, curves: dict, path: pathlib.Path) -> None:
    import matplotlib.pyplot as plt

    fig = regret_figure(spec, curves)
    atomic_savefig(fig, path, dpi=_DPI)
    plt.close(fig)


def amortised_section(config: ExperimentConfig, out_dir: str | pathlib.Path, *, figures: bool = True) -> list[str]:
    """Markdown lines of every amortised track (figures written into ``out_dir`` unless ``figures=False``)."""
    out_dir = pathlib.Path(out_dir)
    lines: list[str] = []
    for spec in config.amortised:
        recs = _records(config, spec)
        lines += [f"## Amortised track `{spec.name}` (problem {spec.problem}, objective "
                  f"{spec.objective or 'default'})", "",
                  (f"{spec.test_size} held-out test conditions, total budget {spec.budget} evaluations per method "
                   f"(per-condition optimisers: {spec.budget // spec.test_size} each), {spec.seeds} seed(s); "
                   f"dataset baselines with K = {', '.join(map(str, spec.dataset_sizes))} solved conditions, charged "
                   "the reference solver's evaluations. Regret = s(x, c) - f*(c), s the contextual env's penalised "
                   "objective, f* the reference optimum of the condition; median and worst over the test set "
                   "(median over seeds)."), ""]
        curves = {}
        failed = []
        for m, rs in recs.items():
            if any(not r["error"] for r in rs):
                curves[m] = _curve(rs)
            failed += [(m, r["definition"]["seed_index"], r["error"]) for r in rs if r["error"]]
        missing = [m for m in spec.methods if m not in recs]
        if curves:
            if figures:
                fig = f"amortised-{spec.name}.png"
                _figure(spec, curves, out_dir / fig)
                lines += [f"![{fig}]({fig})", ""]
            lines += ["| method | total evaluations | median regret | worst regret | feasible designs |",
                      "|---|---|---|---|---|"]
            for m, (ev, med, worst, feas) in curves.items():
                for j in range(len(ev)):
                    lines.append(f"| {m} | {ev[j]:.0f} | {med[j]:.3g} | {worst[j]:.3g} | {100 * feas[j]:.0f} % |")
            lines.append("")
        if failed:
            lines += ["Failed: " + "; ".join(f"{m} seed {k}: {e}" for m, k, e in failed), ""]
        if missing:
            lines += [f"Not run yet: {', '.join(missing)}.", ""]
    return lines


__all__ = ["PLOT_FLOOR", "amortised_section", "regret_figure", "regret_label"]
