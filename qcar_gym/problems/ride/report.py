"""The ride problem's section of the benchmark report: classic designs, each optimiser's best feasible design and the
constrained reference, with every stationary metric, the constraint values and the ISO 2631-1 comfort label."""

from __future__ import annotations

import numpy as np

from qcar_gym.problems.report_table import best_rows, design_cells, markdown_table


def _row(label: str, source: str, prob, x) -> list[str]:
    x = np.asarray(x, dtype=float)
    m, g = prob.evaluate(x), prob.constraints(x)
    return ([label, source, *design_cells(x)] + [f"{float(m[k][0]):.4g}" for k in prob.metric_names]
            + [f"{float(g[k][0]):+.3g}" for k in prob.constraint_names] + ["; ".join(prob.comfort(x)[0])])


def ride_section(entries) -> tuple[str, str, str]:
    """``(heading, intro, table)`` over every ride problem of a sweep."""
    prob = entries[0].problem
    header = (["problem", "design from", "k_c [N/m]", "c_c [N s/m]", "k_s [N/m]", "c_s [N s/m]"]
              + [f"{k} [{prob.units[k]}]" for k in prob.metric_names]
              + [f"{k} [{prob.units[k]}]" for k in prob.constraint_names] + ["comfort (ISO 2631-1)"])
    rows = []
    for e in entries:
        p = e.problem
        rows += [_row(e.label, "classic lower", p, p.classic["lower"]),
                 _row(e.label, "classic upper", p, p.classic["upper"])]
        rows += best_rows(e, e.label, lambda source, x, e=e, p=p: (
            [""] * len(header) if x is None else _row(e.label, source, p, x)))
        rows.append(_row(e.label, "constrained reference", p, p.reference(e.objective).x))
    intro = ("Stationary response on the ISO 8608 road of each problem's scenario; constraint values <= 0 are "
             "feasible; comfort: every ISO 2631-1 Annex C label of AW_seat that applies.")
    return ("Ride problems: classic designs, best feasible designs and constrained references", intro,
            markdown_table(header, rows))


__all__ = ["ride_section"]
