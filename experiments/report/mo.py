"""Report of the multi-objective track: hypervolume and IGD+ against evaluations, per method, and a figure per front.

Indicators (maintained implementations from ``moocore``, extra ``mo``; none is hand-written here):

* objectives are normalised with the reference front's ideal and nadir points, ``z = (f - ideal) / (nadir - ideal)``,
  so the reference front spans ``[0, 1]^2``;
* **HV**: ``moocore.hypervolume`` of the normalised non-dominated set with the reference point ``(1.1, 1.1)``
  (points that do not dominate it add nothing), reported as the ratio to the reference front's own HV
  (1 = as good as the reference front; it can slightly exceed 1 where the reference front's discretisation
  leaves gaps);
* **IGD+**: ``moocore.igd_plus`` of the normalised set against the normalised reference front (0 = on it).

Both are computed on the non-dominated set of the first ``t`` evaluations, at log-spaced ``t`` up to the budget;
the tables give the median and the interquartile range over seeds at the budget.
"""

from __future__ import annotations

import pathlib

import numpy as np

from qcar_gym.utils.fileio import atomic_savefig, atomic_write_text
from qcar_gym.problems.fronts import reference_front
from qcar_gym.references.pareto import nondominated_mask
from qcar_gym.utils.extras import require

from experiments.config import MOConfig, read_saved
from experiments.tracks.mo import MOTrack, plan_mo_runs, read_mo_trace

_DPI = 110  # figures are made at the resolution they are saved at: see qcar_gym.utils.fileio.atomic_savefig

#: Reference point of the hypervolume in normalised objective space.
HV_REFERENCE = (1.1, 1.1)


def _moocore():
    return require("moocore", "the MO report (hypervolume, IGD+)")


def normalise(F: np.ndarray, ideal: np.ndarray, nadir: np.ndarray) -> np.ndarray:
    """``(F - ideal) / (nadir - ideal)`` column by column."""
    return (np.asarray(F, dtype=float) - ideal) / (nadir - ideal)


def hypervolume(Z: np.ndarray, ref=HV_REFERENCE) -> float:
    """Hypervolume (``moocore``) of normalised points ``Z`` ``(n, 2)`` w.r.t. ``ref``; 0 if none dominates it."""
    ref = np.asarray(ref, dtype=float)
    Z = np.asarray(Z, dtype=float)
    Z = Z[np.all(Z < ref, axis=1)]
    return float(_moocore().hypervolume(Z, ref=ref)) if Z.size else 0.0


def igd_plus(Z: np.ndarray, reference: np.ndarray) -> float:
    """IGD+ (``moocore``) of points ``Z`` against the reference set (both normalised)."""
    return float(_moocore().igd_plus(np.asarray(Z, dtype=float), ref=np.asarray(reference, dtype=float)))


def checkpoints(budget: int, n: int = 12) -> np.ndarray:
    """Log-spaced evaluation counts from 10 (or 1) up to ``budget``."""
    return np.unique(np.geomspace(min(10, budget), budget, n).round().astype(int))


def indicator_curves(F: np.ndarray, front_Z: np.ndarray, ideal, nadir, ts: np.ndarray,
                     feasible: np.ndarray | None = None):
    """HV ratio and IGD+ of the non-dominated set of the first ``t`` rows of ``F``, for each ``t`` of ``ts``.

    With ``feasible`` (a mask over the rows, for a constrained front) only feasible evaluations count; before the
    first one the HV ratio is 0 and IGD+ is ``inf``."""
    hv_ref = hypervolume(front_Z)
    ok = np.ones(F.shape[0], dtype=bool) if feasible is None else np.asarray(feasible, dtype=bool)
    hv, igd = [], []
    for t in ts:
        Z = normalise(F[:t][ok[:t]], ideal, nadir)
        if Z.shape[0] == 0:
            hv.append(0.0)
            igd.append(np.inf)
            continue
        Z = Z[nondominated_mask(Z)]
        hv.append(hypervolume(Z) / hv_ref)
        igd.append(igd_plus(Z, front_Z))
    return np.array(hv), np.array(igd)


def landmark_points(prob, pair) -> dict[str, np.ndarray]:
    """Values of ``pair`` at the designs worth marking beside a front: the problem's named designs (the classic
    ones), the reference optima of the pair's two objectives and of the problem's default objective (the paper
    problem's ``J_mixed`` compromise)."""
    designs = dict(prob.named_designs())
    for k in dict.fromkeys((*pair, prob.default_objective)):
        designs[f"{prob.metric_of(k)} optimum"] = prob.reference(k).x
    F = prob.objectives(pair)
    return {label: F(np.asarray(x)[None])[0] for label, x in designs.items()}


def _q(a):
    return np.percentile(a, [25, 50, 75])


def front_figure(title: str, front_F: np.ndarray, finals: dict[str, np.ndarray], ts: np.ndarray,
                 hv: dict[str, np.ndarray], landmarks: dict[str, np.ndarray], labels: tuple[str, str],
                 colors: dict[str, str] | None = None):
    """The ``<front>.png`` figure (not saved): the reference front ``front_F`` ``(k, 2)``, each method's final
    non-dominated set ``finals[method]`` ``(n, 2)`` and the ``landmarks`` on log-log axes (left, axis ``labels``),
    and each method's HV ratio ``hv[method]`` ``(runs, len(ts))`` against evaluations ``ts`` (right), in
    ``colors[method]`` (default: ``C0``, ``C1``, ... in the order of ``finals``).

    Both legends sit below their panels, outside the axes (the constrained layout makes room for them), so that
    neither covers a point or a curve."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(13.5, 5), dpi=_DPI, layout="constrained")
    ax.plot(front_F[:, 0], front_F[:, 1], "k-", lw=2, alpha=0.5, label="reference front", zorder=1)
    for j, (name, nd) in enumerate(finals.items()):
        color = (colors or {}).get(name, f"C{j}")
        ax.plot(nd[:, 0], nd[:, 1], "o", ms=4, color=color, label=f"{name} (median run)", zorder=2)
        H = hv[name]
        ax2.plot(ts, np.median(H, axis=0), "-", color=color, label=name)
        ax2.fill_between(ts, np.percentile(H, 25, axis=0), np.percentile(H, 75, axis=0), color=color, alpha=0.2)
    for (label, v), mk in zip(landmarks.items(), "sDv^<>*P"):
        ax.plot(v[0], v[1], mk, ms=9, mfc="none", mec="k", mew=1.5, label=label, zorder=3)
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_title(title)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, borderaxespad=0.0)
    ax2.set_xscale("log")
    ax2.set_xlabel("evaluations")
    ax2.set_ylabel("HV ratio (median, IQR band)")
    ax2.set_title("hypervolume against evaluations")
    ax2.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=3, borderaxespad=0.0)
    return fig


def write_mo_report(out_dir, *, figures: bool = True) -> pathlib.Path:
    """Write ``report.md`` and one ``<front>.png`` per front for an MO output folder; return the report path
    (``figures=False``: tables only, no PNG drawn or linked)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = pathlib.Path(out_dir)
    config = read_saved(out)
    if not isinstance(config, MOConfig):
        raise ValueError(f"{out} is not an MO output folder (its config.json has no [experiment] track = 'mo')")
    runs = plan_mo_runs(config)
    track = MOTrack(config)
    ts = checkpoints(config.budget)
    lines = [f"# {config.name}", "",
             f"{len(config.fronts)} fronts x {len(config.methods)} methods x {config.seeds} seeds, budget "
             f"{config.budget} evaluations, master seed {config.master_seed}.", "",
             "Objectives normalised by the reference front's ideal and nadir points; HV (moocore) with reference "
             f"point {HV_REFERENCE}, as a ratio to the reference front's HV; IGD+ (moocore) against the reference "
             "front. Median [IQR] over seeds at the budget.", ""]
    for fs in config.fronts:
        prob = fs.make()
        front = reference_front(prob, fs.pair)
        ideal, nadir = front.ideal, front.nadir
        fZ = normalise(front.F, ideal, nadir)
        lines += [f"## {fs.name}: {fs.pair[0]} vs {fs.pair[1]}", "",
                  f"Reference front: {front.F.shape[0]} points; ideal {ideal.tolist()}, nadir {nadir.tolist()}.",
                  "", "| method | runs | HV ratio | IGD+ | front size |", "|---|---|---|---|---|"]
        finals_median, hv_runs, colors = {}, {}, {}
        for j, ms in enumerate(config.methods):
            curves, finals, sizes = [], [], []
            for run in (r for r in runs if r.front == fs and r.method == ms):
                if not track.is_finished(run, out):  # missing, failed or damaged: not in the statistics
                    continue
                trace = read_mo_trace(track.paths(run, out)[1])
                ok = trace["violation"] <= 0.0  # a constrained front: only feasible evaluations count
                F = trace["F"]
                hv, igd = indicator_curves(F, fZ, ideal, nadir, ts, ok)
                curves.append((hv, igd))
                F = F[ok]
                nd = F[nondominated_mask(F)] if F.shape[0] else F
                finals.append(nd)
                sizes.append(nd.shape[0])
            if not curves:
                lines.append(f"| {ms.name} | 0 | - | - | - |")
                continue
            HV = np.array([c[0] for c in curves])
            IGD = np.array([c[1] for c in curves])
            h, i = _q(HV[:, -1]), _q(IGD[:, -1])
            lines.append(f"| {ms.name} | {len(curves)} | {h[1]:.4f} [{h[0]:.4f}, {h[2]:.4f}] | "
                         f"{i[1]:.3g} [{i[0]:.3g}, {i[2]:.3g}] | {int(np.median(sizes))} |")
            k = int(np.argsort(HV[:, -1])[len(curves) // 2])  # the median run by final HV
            finals_median[ms.name] = finals[k][np.argsort(finals[k][:, 0])]
            hv_runs[ms.name] = HV
            colors[ms.name] = f"C{j}"  # a method keeps its colour on every front
        labels = tuple(f"{k} [{prob.units.get(prob.metric_of(k), '')}]" for k in fs.pair)
        fig = front_figure(f"{fs.name}: final non-dominated sets at {config.budget} evaluations", front.F,
                           finals_median, ts, hv_runs, landmark_points(prob, fs.pair), labels, colors)
        if figures:  # drawing (layout, savefig) is the cost; the plot calls above are cheap
            atomic_savefig(fig, out / f"{fs.name}.png", dpi=_DPI)
            lines += ["", f"![{fs.name}]({fs.name}.png)", ""]
        plt.close(fig)
    path = out / "report.md"
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path


__all__ = ["HV_REFERENCE", "checkpoints", "front_figure", "hypervolume", "igd_plus", "indicator_curves",
           "landmark_points", "normalise", "write_mo_report"]
