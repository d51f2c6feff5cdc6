"""Report of the RL control track: per task, every agent's expected return and the fraction of the passive ->
LQR (LQG) gap it closes, beside the exact references and the library's baselines on the same held-out roads, and
the learning curves.

What each number is:

* an agent's **E[return]** is the mean over its seeds of each run's Monte Carlo mean return of the deterministic
  policy on the ``eval_episodes`` held-out roads at the last checkpoint; **± 95 % CI** is Student's t over the
  seeds (the training's spread; the roads are the same for every seed), or with one seed the normal interval of
  that run's Monte Carlo standard error (marked ``*``);
* **gap closed** = ``(R_agent - R_passive) / (R_ref - R_passive)``: the numerator paired on the same roads (the
  passive car's returns on them), the denominator from the exact returns; its CI as the return's;
* the **exact** references (:func:`experiments.tracks.control.references`, :mod:`qcar_gym.control.riccati`) are
  expected returns over the ``T``-step episode from the passive stationary start: the passive car, the stationary
  LQR (LQG) law unclipped, and the episode's optimum (finite-horizon LQR; with the sensors finite-horizon LQG).
  ``-T`` x the DARE's stationary cost per step is shown for contrast only: it is the long-run rate, not the
  episode's expectation, and not the optimum;
* the **baselines** (:func:`qcar_gym.control.policies.baselines`) are run on the same roads (Monte Carlo, ± SE)
  and, where their law is linear, have an exact return (:func:`qcar_gym.control.evaluate.exact_return`: the
  unclipped law's, valid while they do not saturate); the semi-active damper also gets the best constant damping
  setting's exact return (:func:`best_constant_damper`), what a policy that ignores the state can reach.
"""

from __future__ import annotations

import math
import pathlib

import numpy as np

from qcar_gym.utils.fileio import atomic_savefig, atomic_write_text

from experiments.config import ControlConfig, read_saved
from experiments.infra.records import read_record
from experiments.tracks.control import (SUMMARY_COLUMNS, ControlTrack, Evaluation, evaluate, evaluation_seed,
                                        gap_closed, read_control_trace, references)

_DPI = 110  # figures are made at the resolution they are saved at: see qcar_gym.utils.fileio.atomic_savefig
#: Confidence level of the intervals over seeds.
LEVEL = 0.95
#: The figures' axes reach this many passive -> controller gaps below the passive car.
FLOOR_GAPS = 3.0


def interval(values, ses) -> tuple[float, float, bool]:
    """Mean of per-seed ``values``, the half-width of its :data:`LEVEL` interval and whether it is the one-seed
    normal interval of that run's standard error ``ses[0]`` (Student's t over the seeds otherwise)."""
    from scipy.stats import norm, t

    v = np.asarray(values, dtype=float)
    if v.size == 1:
        return float(v[0]), float(norm.ppf(0.5 + LEVEL / 2) * ses[0]), True
    return float(v.mean()), float(t.ppf(0.5 + LEVEL / 2, v.size - 1) * v.std(ddof=1) / math.sqrt(v.size)), False


def _pm(mean: float, half: float, spec: str, mark: bool = False) -> str:
    return f"{mean:{spec}} ± {half:{spec}}{' *' if mark else ''}"


def _margins(r) -> str:
    """Rattle [mm], road holding, stop and lift-off fractions of an evaluation or a mean row."""
    return (f"{1e3 * r['rattle']:+.2f} | {r['road_holding']:+.3f} | {r['stop_fraction']:.2%} | "
            f"{r['lift_fraction']:.2%}")


def _ev_row(ev: Evaluation) -> dict:
    return {"rattle": ev.rattle, "road_holding": ev.road_holding, "stop_fraction": ev.stop_fraction,
            "lift_fraction": ev.lift_fraction}


def _results(track: ControlTrack, out: pathlib.Path, task, agent):
    """Rows and traces of an agent's finished runs on a task, and the errors of its failed ones."""
    rows, traces, errors = [], [], []
    for run in (r for r in track.plan() if r.task == task and r.agent == agent):
        json_path, npz_path = track.paths(run, out)
        if track.is_finished(run, out):  # missing, damaged: left out (the sweep reruns them)
            rows.append(read_record(json_path, SUMMARY_COLUMNS)["row"])
            traces.append(read_control_trace(npz_path))
            continue
        try:
            rec = read_record(json_path, SUMMARY_COLUMNS)
        except ValueError:
            continue
        if rec is not None and rec["fingerprint"] == run.fingerprint and rec["row"].get("error"):
            errors.append(f"{run.stem}: {rec['row']['error']}")
    return rows, traces, errors


def _agent_table(config: ControlConfig, track, out, task) -> tuple[list[str], dict, list[str]]:
    lines = ["| agent | runs | E[return] ± 95 % CI | gap closed ± 95 % CI | saturation | rattle [mm] | "
             "road holding | stops | lift-offs | wall s / run |", "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    curves, failures = {}, []
    for agent in config.agents:
        rows, traces, errors = _results(track, out, task, agent)
        failures += errors
        n_runs = f"{len(rows)}" + (f" ({len(errors)} failed)" if errors else "")
        if not rows:
            lines.append(f"| {agent.name} | {n_runs} | - | - | - | - | - | - | - | - |")
            continue
        R, half, one = interval([r["return_mean"] for r in rows], [r["return_se"] for r in rows])
        G, ghalf, _ = interval([r["gap_closed"] for r in rows], [r["gap_se"] for r in rows])
        mean = {k: float(np.mean([r[k] for r in rows])) for k in ("saturation", "rattle", "road_holding",
                                                                   "stop_fraction", "lift_fraction", "wall_s")}
        lines.append(f"| {agent.name} | {n_runs} | {_pm(R, half, '.2f', one)} | {_pm(G, ghalf, '.3f', one)} | "
                     f"{mean['saturation']:.2%} | {_margins(mean)} | {mean['wall_s']:.0f} |")
        steps = traces[0]["steps"]
        same = [tr for tr in traces if np.array_equal(tr["steps"], steps)]
        curves[agent.name] = (steps, np.array([tr["return_mean"] for tr in same]),
                              np.array([tr["gap_closed"] for tr in same]))
    return lines, curves, failures


def best_constant_damper(setup) -> tuple[float, float]:
    """Semi-active: the constant damping ``c`` [N s/m] in ``[c_min, c_max]`` of the highest exact expected return,
    and that return (a constant ``c`` is the linear law ``u = -(c - c_s)(z_s' - z_u')``; bounded scalar search to
    0.1 N s/m)."""
    from scipy.optimize import minimize_scalar

    from qcar_gym.control.plant import V_REL_ROW
    from qcar_gym.control.riccati import linear_feedback_cost, lq_model

    lq = lq_model(setup.nominal_plant, setup.sensor_noise)
    res = minimize_scalar(lambda c: linear_feedback_cost(lq, (c - setup.design[3]) * V_REL_ROW, setup.T),
                          bounds=(setup.c_min, setup.c_max), method="bounded", options={"xatol": 0.1})
    return float(res.x), -float(res.fun)


def _reference_table(setup, ref, envs, seed: int, constant) -> tuple[list[str], dict[str, Evaluation]]:
    """The references' rows and each baseline's evaluation on the held-out roads (by name); ``constant``: the best
    constant damper's ``(c, exact return)`` (semi-active) or ``None``."""
    from qcar_gym.control.evaluate import exact_return
    from qcar_gym.control.policies import PassivePolicy, baselines

    passive = evaluate(PassivePolicy(setup), envs, seed)
    same_roads = {}
    scale = ref.controlled - ref.passive
    what = "bound: unconstrained active force, " if ref.bound else ""
    lines = ["| reference | exact E[return] | on the same roads ± SE | gap closed | saturation | rattle [mm] | "
             "road holding | stops | lift-offs |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for p in baselines(setup):
        ev = same_roads[p.name] = passive if p.name == "passive" else evaluate(p, envs, seed)
        exact = exact_return(p)
        g, gse = gap_closed(ev, passive, ref)
        lines.append(f"| {p.name} (baseline) | {'' if exact is None else f'{exact:.2f}'} | {_pm(ev.mean, ev.se, '.2f')}"
                     f" | {_pm(g, gse, '.3f')} | {ev.saturation:.2%} | {_margins(_ev_row(ev))} |")
    blank = " | | | | |"  # the five evaluation columns, empty
    if constant is not None:
        c, value = constant
        lines.append(f"| best constant damper, c = {c:.0f} N s/m (exact) | {value:.2f} | | "
                     f"{(value - ref.passive) / scale:.4f} |{blank}")
    lines += [f"| {ref.controller} law, unclipped ({what}exact) | {ref.controlled:.2f} | | 1 |{blank}",
              f"| episode optimum ({what}finite-horizon {ref.controller}, exact) | {ref.optimum:.2f} | | "
              f"{(ref.optimum - ref.passive) / scale:.4f} |{blank}",
              f"| not an episode's return: -T x stationary {ref.controller} cost per step | {ref.stationary_T:.2f} | | "
              f"|{blank}"]
    return lines, same_roads


def _figure(task, ref, curves: dict, same_roads: dict[str, Evaluation], constant, T: int,
            path: pathlib.Path) -> None:
    """Return (left: with the passive car and the LQR / LQG (semi-active: clipped-optimal) baseline on the same
    roads) and gap closed (right: with the exact references' 0, 1 and optimum) against training env-steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(13.5, 4.6), dpi=_DPI, layout="constrained")
    for j, (name, (steps, R, G)) in enumerate(curves.items()):
        c = f"C{j}"
        for a, v in ((ax, R), (ax2, G)):
            a.plot(steps, v.mean(axis=0), "-o", ms=4, color=c, label=f"{name} ({v.shape[0]} seeds)")
            if v.shape[0] > 1:
                a.fill_between(steps, v.min(axis=0), v.max(axis=0), color=c, alpha=0.15, linewidth=0)
    styles = {"passive": ":", ref.controller: "--", "clipped-optimal": "--"}
    for name, ev in same_roads.items():
        if name in styles:
            ax.axhline(ev.mean, color="0.3", ls=styles[name], lw=1.2, label=f"{name} (baseline, same roads)")
    optimum = (ref.optimum - ref.passive) / (ref.controlled - ref.passive)
    lines = [(0.0, ":", "k", "passive (exact)"), (1.0, "--", "k", f"{ref.controller} law (exact)"),
             (optimum, "-.", "k", "episode optimum (exact)")]
    if constant is not None:
        lines.append(((constant[1] - ref.passive) / (ref.controlled - ref.passive), "-", "0.5",
                      f"best constant damper, {constant[0]:.0f} N s/m (exact)"))
    for gap, style, color, label in lines:
        ax2.axhline(gap, color=color, ls=style, lw=1.2, label=label)
    # the axes show the references' range (down to FLOOR_GAPS gaps below the passive car): a diverged agent's
    # returns, orders of magnitude lower, would flatten everything else; what lies below is named in the panel
    spread = ref.controlled - ref.passive
    passive_roads = same_roads["passive"].mean
    ax2.set_ylim(-FLOOR_GAPS - 0.1, max([G.max() for _, _, G in curves.values()] + [optimum]) + 0.1)
    ax.set_ylim(passive_roads - (FLOOR_GAPS + 0.1) * spread,
                max([R.max() for _, R, _ in curves.values()] + [passive_roads + optimum * spread]) + 0.1 * spread)
    below = [f"{name} (down to {G.min():.3g})" for name, (_, _, G) in curves.items() if G.min() < -FLOOR_GAPS]
    if below:
        ax2.text(0.02, 0.02, "below the axes: " + ", ".join(below), transform=ax2.transAxes, fontsize=8)
    ax.set(xlabel="training env-steps", ylabel=f"episode return, -sum of stage costs over T={T} [(m/s²)²]",
           title=f"{task.name}: return, mean over seeds (band: min-max)")
    ax2.set(xlabel="training env-steps", ylabel=f"fraction of the passive -> {ref.controller} gap closed",
            title=f"{task.name}: gap closed (paired on the same roads)")
    for a in (ax, ax2):
        a.grid(True, alpha=0.3)
    handles = {}
    for a in (ax, ax2):  # one legend, beside the panels: agents once, then the references
        for h, label in zip(*a.get_legend_handles_labels()):
            handles.setdefault(label, h)
    fig.legend(handles.values(), handles.keys(), fontsize=8, loc="outside right upper")
    atomic_savefig(fig, path, dpi=_DPI)
    plt.close(fig)


def write_control_report(out_dir, *, figures: bool = True) -> pathlib.Path:
    """Write ``report.md`` and one ``<task>.png`` per task (learning curves) for a control output folder; return
    the report path (``figures=False``: tables only, no PNG drawn or linked). ``ValueError`` for a folder of
    another track."""
    from qcar_gym.envs.control import SeatSuspensionControlVectorEnv

    out = pathlib.Path(out_dir)
    config = read_saved(out)
    if not isinstance(config, ControlConfig):
        raise ValueError(f"{out} is not a control output folder (its config.json has no [experiment] track = "
                         "'control')")
    track = ControlTrack(config)
    seed = evaluation_seed(config.master_seed)
    lines = [f"# {config.name}", "",
             f"{len(config.tasks)} tasks x {len(config.agents)} agents x {config.seeds} seeds; {config.steps} "
             f"training env-steps per run, evaluated at {config.checkpoints} checkpoints on the same "
             f"{config.eval_episodes} held-out seeded roads (seed {seed}; every training env has a seed below "
             f"2**32); master seed {config.master_seed}.", "",
             "E[return]: expected episode return (minus the sum of the T stage costs, in (m/s²)²) of the "
             "deterministic policy at the last checkpoint, mean over seeds of each run's Monte Carlo mean on the "
             "held-out roads; ± 95 % CI: Student's t over seeds (* one seed: the run's Monte Carlo standard error, "
             "normal). Gap closed: (R_agent - R_passive) / (R_ref - R_passive), the numerator paired on the same "
             "roads, the denominator exact. Saturation: decisions at an actuator limit. Constraint margins over "
             "every evaluated step (the ride problem's, <= 0 inside): rattle = 3 SD_rms - s_max, road holding = "
             "DTL_rms - 1/3; stops: steps with |SD| > s_max; lift-offs: steps with DTL < -1.", "",
             "References: 'exact' are expected returns over the episode from the passive stationary start "
             "(qcar_gym.control.riccati); 'on the same roads' are Monte Carlo on the agents' roads. The last row "
             "(-T x the stationary DARE cost) is the long-run rate, not an episode's expectation nor its optimum.",
             ""]
    all_failures = []
    for task in config.tasks:
        setup = task.make_setup()
        ref = references(setup)
        envs = SeatSuspensionControlVectorEnv(config.eval_episodes, **task.kwargs())
        kw = ", ".join(f"{k}={v!r}" for k, v in task.kwargs().items())
        lines += [f"## {task.name}", "", f"Env keywords: {kw or '(defaults)'}; T = {setup.T} steps of "
                  f"{setup.dt} s; gap closed towards the {ref.controller} law"
                  f"{' (a bound: an unconstrained active force)' if ref.bound else ''}.", ""]
        table, curves, failures = _agent_table(config, track, out, task)
        constant = best_constant_damper(setup) if setup.semi_active else None
        ref_table, same_roads = _reference_table(setup, ref, envs, seed, constant)
        lines += table + [""] + ref_table + [""]
        all_failures += failures
        if figures and curves:
            _figure(task, ref, curves, same_roads, constant, setup.T, out / f"{task.name}.png")
            lines += [f"![{task.name}]({task.name}.png)", ""]
    if all_failures:
        lines += ["## Failed runs", ""] + [f"* {e}" for e in all_failures] + [""]
    path = out / "report.md"
    atomic_write_text(path, "\n".join(lines))
    return path


__all__ = ["FLOOR_GAPS", "LEVEL", "best_constant_damper", "interval", "write_control_report"]
