"""The paper problem's section of the benchmark report: its Table 1 (classic designs, the GA's best designs and the
reference optima, every metric with units)."""

from __future__ import annotations

import numpy as np

from qcar_gym.model.roads import StepRoad
from qcar_gym.problems.report_table import design_cells, markdown_table

#: Columns of Table 1 after the design.
T1_METRICS = ("HA", "CF", "SD", "TD", "SMA", "VDV", "J_mixed")
#: The optimiser method whose best designs Table 1 shows (the paper's GA).
GA_METHOD = "ga"


def _row(label: str, source: str, prob, x) -> list[str]:
    m = prob.evaluate(np.asarray(x, dtype=float))
    return [label, source, *design_cells(x)] + [f"{float(m[k][0]):.6g}" for k in T1_METRICS]


def table1_section(entries) -> tuple[str, str, str]:
    """``(heading, intro, table)``: the classic designs once (of the first step-road problem), then per problem
    each ``ga`` optimiser's best design and the reference optimum."""
    first = next((e for e in entries if isinstance(e.problem.road, StepRoad)), entries[0]).problem
    classic = first.classic
    rows = [_row("Classic lower", "classic", first, classic["lower"]),
            _row("Classic upper", "classic", first, classic["upper"])]
    any_ga = False
    for e in entries:
        for name, (method, n, x) in e.best.items():
            if method == GA_METHOD and x is not None:
                any_ga = True
                rows.append(_row(e.label, f"{name} best of {n}", e.problem, x))
        rows.append(_row(e.label, "reference optimum", e.problem, e.problem.reference(e.objective).x))
    header = ["row", "design from", "k_c [N/m]", "c_c [N s/m]", "k_s [N/m]", "c_s [N s/m]",
              *(f"{k} [{first.units[k]}]" for k in T1_METRICS)]
    note = "" if any_ga else "\n\n(No optimiser with method `ga` in this sweep: only the reference rows.)"
    return ("Table 1 (paper): classic designs, GA best designs and reference optima", "",
            markdown_table(header, rows) + note)


__all__ = ["GA_METHOD", "T1_METRICS", "table1_section"]
