"""``qcar reproduce``: the paper's Table 1 and Figs. 2-6 from the project's own reference optima."""

from __future__ import annotations

import csv
import errno
import io
import pathlib

import numpy as np

from qcar_gym.utils.fileio import atomic_savefig, atomic_write_text
from qcar_gym.metrics.definitions import METRIC_UNITS, METRICS, force_frequency_response, to_db
from qcar_gym.model.params import DESIGN_NAMES, DESIGN_UNITS
from qcar_gym.problems.paper.problem import PaperProblem as Problem, make_paper_problem as make_problem

_DPI = 120  # figures are made at the resolution they are saved at: see qcar_gym.utils.fileio.atomic_savefig

#: Table 1's rows: label -> objective whose reference optimum fills it (None: a classic design).
TABLE1_ROWS: tuple[tuple[str, str | None], ...] = (
    ("Classic (lower)", None),
    ("Classic (upper)", None),
    ("SMA", "SMA"),
    ("HA", "HA"),
    ("CF", "CF"),
    ("SD", "SD"),
    ("TD", "TD"),
    ("Mixed", "mixed"),
)
TABLE1_COLUMNS: tuple[str, ...] = ("k_c", "c_c", "k_s", "c_s", "CF", "VDV", "HA", "SD", "TD", "SMA", "J_mixed")
_UNITS = {**dict(zip(DESIGN_NAMES, DESIGN_UNITS)), **METRIC_UNITS}
#: Column headers of ``table1.md`` / ``table1.csv``: the row's objective, then each column with its unit.
TABLE1_HEADERS: tuple[str, ...] = ("objective", *(f"{c} [{_UNITS[c]}]" for c in TABLE1_COLUMNS))


def table1(prob: Problem) -> list[dict]:
    """Table 1 as a list of rows (``objective`` plus :data:`TABLE1_COLUMNS`); the classic rows' objective is
    the classic design's name."""
    designs = []
    for label, obj in TABLE1_ROWS:
        if obj is None:
            designs.append(prob.classic["lower" if "lower" in label else "upper"])
        else:
            designs.append(prob.reference(obj).x)
    X = np.array(designs)
    m = prob.evaluate(X)
    rows = []
    for i, (label, _) in enumerate(TABLE1_ROWS):
        row = {"objective": label, **dict(zip(prob.design_names, X[i].tolist()))}
        row.update({k: float(m[k][i]) for k in (*METRICS, "J_mixed")})
        rows.append({k: row[k] for k in ("objective", *TABLE1_COLUMNS)})
    return rows


def _fmt(v: float) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def table_markdown(rows: list[dict]) -> str:
    """Table 1 rows as a markdown table with :data:`TABLE1_HEADERS`."""
    cols = list(rows[0])
    lines = ["| " + " | ".join(TABLE1_HEADERS) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(_fmt(r[c]) for c in cols) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def _figures(prob: Problem, out: pathlib.Path) -> list[pathlib.Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lower, upper = prob.classic["lower"], prob.classic["upper"]
    opt = prob.reference("mixed").x
    X = np.array([lower, upper, opt])
    labels = ["classic, cushion lower bound", "classic, cushion upper bound", "mixed optimum"]
    styles = [dict(color="C0"), dict(color="C3"), dict(color="k", lw=1.8)]
    resp = prob.response(X)
    t = resp.t
    paths = []

    def save(fig, name):
        p = out / name
        fig.tight_layout()
        atomic_savefig(fig, p, dpi=_DPI)
        plt.close(fig)
        paths.append(p)

    fig, ax = plt.subplots(figsize=(7, 4), dpi=_DPI)
    for i in (0, 1):
        ax.plot(t, resp.z_t[i], label=labels[i], **styles[i])
    ax.plot(t, resp.z_r[0], "k--", lw=1, label="step input $z_r$")
    ax.set(xlabel="time [s]", ylabel="thorax position $z_t$ [m]",
           title=f"Fig. 2 - step response, classic designs (step h = {prob.params.h:g} m)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    save(fig, "fig2_step_response_classic.png")

    for name, series, ylabel, title in (
        ("fig3_step_response_optimum.png", resp.z_t, "thorax position $z_t$ [m]", "Fig. 3 - step response"),
        ("fig4_head_acceleration.png", resp.a_t, "head acceleration $a_t$ [m/s$^2$]", "Fig. 4 - head acceleration"),
        ("fig5_transmitted_force.png", resp.force, "transmitted force $F$ [N]",
         "Fig. 5 - force pelvis to thorax"),
    ):
        fig, ax = plt.subplots(figsize=(7, 4), dpi=_DPI)
        for i in range(3):
            ax.plot(t, series[i], label=labels[i], **styles[i])
        if name.startswith("fig3"):
            ax.plot(t, resp.z_r[0], "k--", lw=1, label="step input $z_r$")
        ax.set(xlabel="time [s]", ylabel=ylabel, title=title + f" (step h = {prob.params.h:g} m)")
        ax.grid(True, alpha=0.3)
        ax.legend()
        save(fig, name)

    freq = np.logspace(np.log10(0.1), np.log10(20.0), 400)
    H = to_db(force_frequency_response(prob.params, X, freq))
    fig, ax = plt.subplots(figsize=(7, 4), dpi=_DPI)
    for i in range(3):
        ax.semilogx(freq, H[i], label=labels[i], **styles[i])
    ax.set(xlabel="frequency [Hz]", ylabel="$|F / Z_r|$ [dB re 1 N/m]",
           title="Fig. 6 - frequency response of the transmitted force")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    save(fig, "fig6_force_frequency_response.png")
    return paths


def reproduce(out: str | pathlib.Path = "paper_out", prob: Problem | None = None) -> list[pathlib.Path]:
    """Write Table 1 (``table1.md``, ``table1.csv``) and Figs. 2-6 (PNG) into ``out``; return the paths."""
    prob = prob or make_problem("paper")
    out = pathlib.Path(out)
    if out.exists() and not out.is_dir():  # mkdir's FileExistsError would not say that it is a file
        raise NotADirectoryError(errno.ENOTDIR, "--out must be a folder, this is an existing file", str(out))
    out.mkdir(parents=True, exist_ok=True)
    rows = table1(prob)
    md = out / "table1.md"
    atomic_write_text(md,
        "# Table 1 - spring and damping coefficients with CF and VDV for each objective\n\n"
        f"Paper preset, road step h = {prob.params.h:g} m, T = {prob.params.T:g} s, dt = {prob.params.dt:g} s. "
        "Each optimum is the project's deterministic reference solver's global minimum over the design box. "
        "Units: designs in N/m and N s/m; HA, SMA = 1/2 int a^2 dt in m^2/s^3; SD, TD = 1/2 int d^2 dt in m^2 s; "
        "VDV in m/s^1.75; CF and J_mixed are dimensionless (definitions: docs/model.md).\n\n"
        + table_markdown(rows)
    )
    csv_path = out / "table1.csv"
    buf = io.StringIO(newline="")
    w = csv.writer(buf)
    w.writerow(TABLE1_HEADERS)
    w.writerows([list(r.values()) for r in rows])
    atomic_write_text(csv_path, buf.getvalue())
    return [md, csv_path, *_figures(prob, out)]
