"""``qcar ride``: figures of the random-road ride problem for engineers.

* ``ride_seat_psd.png`` -- one-sided PSD of the seat-surface acceleration of the two classic designs and of the
  constrained ``AW_seat`` optimum on the scenario's ISO 8608 road, with the ISO 2631-1 Wk gain on a second axis.
* ``ride_comfort_vs_rattle.png`` -- comfort (``AW_seat``) against the 3-sigma suspension travel ``3 SD_rms`` of
  seeded random designs of the box, the rattle-feasible region shaded, road-holding violations marked, the
  classic designs and the constrained optimum marked, Annex C comfort thresholds drawn.
* ``ride_head_time.png`` -- head acceleration and its exact Wk-weighted version on a sampled ISO 8608 road
  (seeded) for a classic design and the optimum, with AW, VDV and MTVV of the weighted signal.
"""

from __future__ import annotations

import pathlib

import numpy as np

from qcar_gym.utils.fileio import atomic_savefig
from qcar_gym.metrics.iso2631 import COMFORT_RANGES, wk_gain
from qcar_gym.problems.ride.problem import RideProblem, make_ride_problem
from qcar_gym.metrics.stationary import output_psd

_DPI = 120  # figures are made at the resolution they are saved at: see qcar_gym.utils.fileio.atomic_savefig

_COLOURS = {"lower": "tab:blue", "upper": "tab:orange", "optimum": "tab:green"}


def _designs(prob: RideProblem) -> dict[str, np.ndarray]:
    return {"lower": prob.classic["lower"], "upper": prob.classic["upper"],
            "optimum": np.asarray(prob.reference("AW_seat").x)}


def _label(prob: RideProblem, key: str, x: np.ndarray) -> str:
    name = {"lower": "classic (soft seat)", "upper": "classic (stiff seat)", "optimum": "AW_seat optimum"}[key]
    m, g = prob.evaluate(x), prob.constraint_function()(x)
    ok = "feasible" if (g <= 0).all() else "infeasible"
    return f"{name}: AW_seat {m['AW_seat'][0]:.3f} m/s², 3 SD_rms {3e3 * m['SD_rms'][0]:.1f} mm ({ok})"


def _scenario_text(prob: RideProblem) -> str:
    sc = prob.scenario
    return f"ISO 8608 class {sc.road_class}, {sc.speed:g} m/s"


def comfort_vs_rattle_figure(prob: RideProblem, designs: dict[str, np.ndarray] | None = None, *, seed: int = 0,
                             n_random: int = 4000):
    """The ``ride_comfort_vs_rattle.png`` figure (not saved): ``AW_seat`` against ``3 SD_rms`` of ``n_random``
    seeded random designs and of ``designs`` (default: the classic ones and the ``AW_seat`` optimum).

    The Annex C comfort thresholds are dotted lines whose labels sit just right of the axes, beside the right
    spine, outside the x range of every plotted point, so that no data point hides under a label."""
    import matplotlib.pyplot as plt

    designs = _designs(prob) if designs is None else designs
    rng = np.random.default_rng(seed)
    lo, span = prob.bounds[:, 0], np.ptp(prob.bounds, axis=1)
    X = lo + rng.random((n_random, 4)) * span
    m, g = prob.evaluate(X), prob.constraints(X)
    travel = 3e3 * m["SD_rms"]  # mm
    s_max_mm = 1e3 * prob.scenario.s_max
    holds = g["road_holding"] <= 0
    feas = holds & (g["rattle"] <= 0)
    fig, ax = plt.subplots(figsize=(9, 7), dpi=_DPI)
    ax.axvspan(0, s_max_mm, color="tab:green", alpha=0.08, label=f"rattle-feasible: 3 SD_rms ≤ s_max = {s_max_mm:g} mm")
    ax.axvline(s_max_mm, color="tab:green", lw=1.0)
    ax.scatter(travel[holds & ~feas], m["AW_seat"][holds & ~feas], s=4, color="tab:grey", alpha=0.5,
               label=f"{int((holds & ~feas).sum())} random designs violating the rattle constraint only")
    ax.scatter(travel[feas], m["AW_seat"][feas], s=6, color="tab:green", alpha=0.8,
               label=f"{int(feas.sum())} random designs feasible (both constraints)")
    if (~holds).any():
        ax.scatter(travel[~holds], m["AW_seat"][~holds], s=6, color="tab:red", marker="x", alpha=0.6,
                   label=f"{int((~holds).sum())} random designs violating road holding (DTL > 1/3)")
    else:
        ax.plot([], [], ls="none", label="(no random design violates road holding, DTL ≤ 1/3 for all)")
    xs = [travel]
    for key, x in designs.items():
        mx = prob.evaluate(x)
        marker = "*" if key == "optimum" else "o"
        ax.scatter(3e3 * mx["SD_rms"], mx["AW_seat"], s=220 if key == "optimum" else 70, marker=marker,
                   color=_COLOURS[key], edgecolor="black", zorder=5, label=_label(prob, key, x))
        xs.append(3e3 * mx["SD_rms"])
    xs = np.concatenate(xs)
    ymax = float(np.percentile(m["AW_seat"], 99.5)) * 1.05
    for lo_aw, _, name in COMFORT_RANGES[1:]:
        if lo_aw < ymax:
            ax.axhline(lo_aw, color="black", lw=0.6, ls=":", alpha=0.6)
            # x in axes fraction (right of the right spine, where no point is drawn), y in data
            ax.text(1.01, lo_aw, f"{name}\nfrom {lo_aw:g} m/s²", transform=ax.get_yaxis_transform(), fontsize=7,
                    va="center", ha="left", zorder=6, clip_on=False,
                    bbox={"boxstyle": "round,pad=0.2", "facecolor": "white", "edgecolor": "none", "alpha": 0.9})
    ax.set_xlabel("3-sigma suspension travel 3 SD_rms [mm]")
    ax.set_ylabel("AW_seat: Wk-weighted RMS seat acceleration [m/s²]")
    ax.set_ylim(0, ymax)
    ax.set_xlim(min(xs.min(), s_max_mm) * 0.9, xs.max() * 1.02)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.11), ncol=1, fontsize=8, framealpha=0.9)
    ax.set_title(f"Comfort vs rattle space, {n_random} seeded random designs (seed {seed}; {_scenario_text(prob)})")
    fig.tight_layout()
    return fig


def ride_figures(out, prob: RideProblem | None = None, *, seed: int = 0, n_random: int = 4000) -> list[pathlib.Path]:
    """Write the three figures into folder ``out``; returns their paths. Random choices flow from ``seed``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    prob = prob or make_ride_problem()
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    designs = _designs(prob)
    paths = []

    # 1. Seat acceleration PSD with the Wk curve ------------------------------------------------------------
    f = np.geomspace(0.1, 100.0, 1200)
    fig, ax = plt.subplots(figsize=(9, 5.5), dpi=_DPI)
    for key, x in designs.items():
        S = output_psd(prob.params, x, prob.scenario.road_class, prob.scenario.speed, f)
        ax.loglog(f, S["a_seat"][0], color=_COLOURS[key], lw=1.8, label=_label(prob, key, x))
        ax.loglog(f, S["aw_seat"][0], color=_COLOURS[key], lw=1.0, ls="--")
    ax.plot([], [], color="grey", ls="--", lw=1.0, label="same, Wk-weighted")
    ax.set_xlabel("frequency f [Hz]")
    ax.set_ylabel("seat-surface acceleration PSD [(m/s²)²/Hz]")
    ax.grid(True, which="both", alpha=0.3)
    ax.set_xlim(f[0], f[-1])
    ax.set_ylim(1e-7, 10.0)
    ax2 = ax.twinx()
    ax2.loglog(f, wk_gain(f), color="black", lw=1.2, ls=":", label="ISO 2631-1 Wk gain (right axis)")
    ax2.set_ylabel("Wk gain |Wk(j2πf)| [-]")
    ax2.set_ylim(1e-2, 2.0)
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, loc="lower left", fontsize=8, framealpha=0.9)
    ax.set_title(f"Seat-surface acceleration PSD, stationary response ({_scenario_text(prob)})")
    fig.tight_layout()
    p = out / "ride_seat_psd.png"
    atomic_savefig(fig, p, dpi=_DPI)
    plt.close(fig)
    paths.append(p)

    # 2. Comfort vs rattle space ----------------------------------------------------------------------------
    fig = comfort_vs_rattle_figure(prob, designs, seed=seed, n_random=n_random)
    p = out / "ride_comfort_vs_rattle.png"
    atomic_savefig(fig, p, dpi=_DPI)
    plt.close(fig)
    paths.append(p)

    # 3. Weighted head acceleration on a sampled road ---------------------------------------------------------
    keys = ("lower", "optimum")
    wr = prob.response(np.array([designs[k] for k in keys]), seed=seed)
    vm = wr.metrics()
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), dpi=_DPI, sharex=True)
    for i, (key, ax) in enumerate(zip(keys, axes)):
        ax.plot(wr.t, wr.response.a_t[i], color="tab:grey", lw=0.7, label="head acceleration z_t'' (unweighted)")
        ax.plot(wr.t, wr.aw_head[i], color=_COLOURS[key], lw=1.0,
                label=f"Wk-weighted: AW {vm['AW_head'][i]:.3f} m/s², VDV {vm['VDV_head'][i]:.3f} m/s^1.75, "
                      f"MTVV {vm['MTVV_head'][i]:.3f} m/s²")
        ax.set_ylabel("acceleration [m/s²]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=8, framealpha=0.9)
        ax.set_title(_label(prob, key, designs[key]).split(":")[0], fontsize=10)
    axes[-1].set_xlabel("time t [s]")
    fig.suptitle(f"Head acceleration on a sampled road ({_scenario_text(prob)}, seed {seed}, "
                 f"{prob.params.T:g} s at {1e3 * prob.params.dt:g} ms, exact Wk weighting)", fontsize=11)
    fig.tight_layout()
    p = out / "ride_head_time.png"
    atomic_savefig(fig, p, dpi=_DPI)
    plt.close(fig)
    paths.append(p)
    return paths


__all__ = ["comfort_vs_rattle_figure", "ride_figures"]
