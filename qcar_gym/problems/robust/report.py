"""The robust problem's section of the benchmark report: per problem the classic designs, each optimiser's best
(feasible) design and the reference, with the mean and the worst case over the masses of the objective's base
metric and each constraint's max over the masses (``<= 0``: feasible for every driver)."""

from __future__ import annotations

import numpy as np

from qcar_gym.problems.report_table import best_rows, design_cells, markdown_table


def _row(label: str, source: str, prob, x, base_metric: str) -> list[str]:
    x = np.asarray(x, dtype=float)
    m, g = prob.evaluate(x), prob.constraints(x)
    return ([label, source, *design_cells(x)] + [f"{float(m[f'{base_metric}_{s}'][0]):.4g}" for s in ("mean", "worst")]
            + [f"{float(g[k][0]):+.3g}" for k in prob.constraint_names])


def robust_section(entries) -> tuple[str, str, str]:
    """``(heading, intro, tables)``: one table per robust problem of a sweep."""
    blocks = []
    for e in entries:
        prob = e.problem
        metric = e.objective.rsplit("_", 1)[0]  # the explicit objective: <metric>_mean or <metric>_worst
        unit = prob.units.get(e.objective, "")
        header = (["problem", "design from", "k_c [N/m]", "c_c [N s/m]", "k_s [N/m]", "c_s [N s/m]",
                   f"{metric} mean [{unit}]", f"{metric} worst [{unit}]"]
                  + [f"max {k} [{prob.units.get(k, '')}]" for k in prob.constraint_names])
        rows = [_row(e.label, "classic lower", prob, prob.classic["lower"], metric),
                _row(e.label, "classic upper", prob, prob.classic["upper"], metric)]
        rows += best_rows(e, e.label, lambda source, x, e=e, prob=prob, metric=metric: (
            [""] * len(header) if x is None else _row(e.label, source, prob, x, metric)))
        rows.append(_row(e.label, "reference", prob, prob.reference(e.objective).x, metric))
        blocks.append(markdown_table(header, rows))
    intro = ("Each design's objective metric as its mean and its worst case over the mass distribution; each "
             "constraint as its max over the masses (<= 0: feasible for every driver).")
    return ("Robust problems: classic designs, best designs and references over the driver population", intro,
            "\n\n".join(blocks))


__all__ = ["robust_section"]
