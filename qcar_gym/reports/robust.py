"""``qcar robust --out DIR``: the price of robustness as a table (CSV, Markdown), a figure and JSON.

For each statistic (mean over the driver-mass distribution, worst case over its mass grid) the robust optimum is
solved once; it, and the nominal design (the optimum at the base problem's own driver mass), are evaluated at
each mass of the table and set against that mass's own optimum ``f*(m)`` (:func:`qcar_gym.problems.robust.price.
price_of_robustness`).
"""

from __future__ import annotations

import csv
import io
import json
import pathlib

import numpy as np

from qcar_gym.utils.fileio import atomic_savefig, atomic_write_text
from qcar_gym.problems.robust.price import PriceOfRobustness, price_of_robustness
from qcar_gym.problems.robust.problem import MassDistribution

_DPI = 110  # figures are made at the resolution they are saved at: see qcar_gym.utils.fileio.atomic_savefig

_LABELS = {"mean": "robust (mean)", "worst": "robust (worst case)", "nominal": "nominal"}


def markdown_table(p: PriceOfRobustness) -> str:
    """The table: per mass, ``f*(m)`` and each design's value with its excess over ``f*(m)`` in percent."""
    labs = list(p.designs)
    head = "| m [kg] | f*(m) | " + " | ".join(
        f"{_LABELS[lab]}{' @ %g kg' % p.nominal_mass if lab == 'nominal' else ''}" for lab in labs) + " |"
    lines = [head, "|" + "---|" * (2 + len(labs))]
    for r in p.to_rows():
        cells = [f"{r['m']:.0f}", f"{r['optimum']:.4f}"]
        for lab in labs:
            mark = "" if r[f"{lab}_feasible"] else " (infeasible)"
            cells.append(f"{r[lab]:.4f} ({100 * r[f'{lab}_excess']:+.2f} %){mark}")
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    lines.append("Designs (k_c [N/m], c_c [Ns/m], k_s [N/m], c_s [Ns/m]): " + "; ".join(
        f"{_LABELS[lab]} ({', '.join(f'{v:.1f}' for v in x)})" for lab, x in p.designs.items()))
    return "\n".join(lines) + "\n"


def objective_label(p: PriceOfRobustness) -> str:
    """``"<objective> [<unit>]"``: the objective's name and its unit from the problem's metadata (``p.unit``)."""
    return f"{p.objective} [{p.unit}]" if p.unit else f"{p.objective} (unit not declared by the problem)"


def price_figure(p: PriceOfRobustness):
    """The ``price.png`` figure (not saved): ``objective`` against driver mass, each mass's optimum and the robust
    and nominal designs (left), their excess over that optimum (right); a design infeasible at a mass is crossed
    out there, and the crosses have a legend entry."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 4), dpi=_DPI)
    ax.plot(p.masses, p.optimum, "k-o", label="own optimum f*(m)")
    bad_label = "infeasible at this mass (violates a constraint)"
    for lab, style in zip(p.designs, ("C0-s", "C3-^", "C2--d")):
        ax.plot(p.masses, p.values[lab], style, label=_LABELS[lab])
        bx.plot(p.masses, 100 * p.excess(lab), style, label=_LABELS[lab])
        bad = ~np.asarray(p.feasible[lab], dtype=bool)
        if bad.any():
            ax.plot(p.masses[bad], p.values[lab][bad], "rx", ms=10, mew=2, ls="none", label=bad_label, zorder=4)
            bx.plot(p.masses[bad], 100 * p.excess(lab)[bad], "rx", ms=10, mew=2, ls="none", label=bad_label,
                    zorder=4)
            bad_label = "_" + bad_label  # one legend entry for all the crosses of a panel
    ax.set(xlabel="driver mass m [kg]", ylabel=objective_label(p), title="objective at each mass")
    bx.set(xlabel="driver mass m [kg]", ylabel="excess over f*(m) [%]", title="price of robustness")
    ax.legend(fontsize=8)
    bx.legend(fontsize=8)
    fig.tight_layout()
    return fig


def figure(p: PriceOfRobustness, path: pathlib.Path) -> None:
    """Write :func:`price_figure` to ``path``."""
    import matplotlib.pyplot as plt

    fig = price_figure(p)
    atomic_savefig(fig, path, dpi=_DPI)
    plt.close(fig)


def write_price_of_robustness(out: str | pathlib.Path, objective: str = "AW_seat", base: str = "ride",
                              distribution: str | MassDistribution = "uniform", masses=None, *,
                              progress: bool = False, **base_kwargs) -> dict[str, pathlib.Path]:
    """Solve and write ``price.csv``, ``price.md``, ``price.png`` and ``price.json`` in ``out`` (``progress``: a
    bar over the reference solves on stderr)."""
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    p = price_of_robustness(objective, masses, base, distribution, progress=progress, **base_kwargs)
    rows = p.to_rows()
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    paths = {k: out / f"price.{k}" for k in ("csv", "md", "png", "json")}
    atomic_write_text(paths["csv"], buf.getvalue())
    atomic_write_text(paths["md"], markdown_table(p))
    figure(p, paths["png"])
    dist = distribution if isinstance(distribution, MassDistribution) else MassDistribution(kind=distribution)
    atomic_write_text(paths["json"], json.dumps({
        "objective": objective, "unit": p.unit, "base": base, "base_kwargs": base_kwargs,
        "distribution": dist.to_dict(), "nominal_mass": p.nominal_mass,
        "designs": {k: np.asarray(v).tolist() for k, v in p.designs.items()}, "rows": rows}, indent=1))
    return paths


def cmd_robust(args) -> int:
    kw = {k: v for k, v in (("road_class", args.road_class), ("speed", args.speed), ("s_max", args.s_max))
          if v is not None}
    paths = write_price_of_robustness(args.out, args.objective, "ride", args.distribution, None,
                                      progress=not args.no_progress, **kw)
    print(paths["md"].read_text(), end="")
    print(f"wrote {', '.join(str(p) for p in paths.values())}")
    return 0


CLI_DESCRIPTION = ("The price of robustness on the ride problem: the seat designs that minimise the mean and the "
                   "worst case of a ride metric over a driver-mass distribution, and the nominal design (optimal at "
                   "the base mass), each evaluated at 7 masses against that mass's own constrained optimum. Writes "
                   "price.csv, price.md, price.png and price.json into --out (about 10 reference solves: seconds).")


def register(sub) -> None:
    """Add ``qcar robust`` to the subparsers."""
    p = sub.add_parser("robust", help="price of robustness: robust seat designs over driver masses vs each "
                                      "mass's own optimum (table, figure)", description=CLI_DESCRIPTION)
    p.add_argument("--out", default="robust_out", help="output folder (default robust_out)")
    p.add_argument("--objective", default="AW_seat", help="ride metric (default AW_seat)")
    p.add_argument("--distribution", default="uniform", choices=("uniform", "normal"),
                   help="driver masses: uniform on [50, 110] kg or normal (80, 10) kg (default uniform)")
    p.add_argument("--road-class", default=None, help="ISO 8608 road class (default C)")
    p.add_argument("--speed", type=float, default=None, help="driving speed [m/s] (default 25)")
    p.add_argument("--s-max", type=float, default=None, help="suspension working space [m] (default 0.035)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_robust)


__all__ = ["cmd_robust", "figure", "markdown_table", "objective_label", "price_figure", "register",
           "write_price_of_robustness"]
