"""Markdown design tables of the benchmark report, written once for every problem (:meth:`Problem.report_section`).

A problem class that wants another table (the paper's Table 1, the ride problem's comfort labels) overrides
``report_section`` and builds it with :func:`markdown_table` and :func:`design_cells`.
"""

from __future__ import annotations

import numpy as np


def cell(text: str) -> str:
    """Text safe inside a markdown table cell (``|`` escaped, no line breaks)."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def markdown_table(header: list[str], rows: list[list[str]]) -> str:
    """A markdown table of string cells."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def design_header(prob) -> list[str]:
    """``name [unit]`` of each design variable."""
    return [f"{n} [{u}]" for n, u in zip(prob.design_names, prob.design_units)]


def design_cells(x) -> list[str]:
    """A design's values, 6 significant digits."""
    return [f"{v:.6g}" for v in np.asarray(x, dtype=float)]


def best_rows(entry, label: str, row) -> list[list[str]]:
    """One row per optimiser of ``entry``: ``row(source, x)`` of its best design, or a row saying it found no
    feasible design (as many cells as a row has)."""
    out = []
    for name, (_, n, x) in entry.best.items():
        if x is not None:
            out.append(row(f"{name} best of {n}", x))
        else:
            out.append([label, f"{name}: no feasible design in {n} runs"] + [""] * (len(row("", None)) - 2))
    return out


def design_table(entries) -> tuple[str, str, str]:
    """The default section: per problem its named designs, each optimiser's best and the reference, with every
    metric (4 significant digits) and constraint value (``<= 0`` feasible)."""
    first = entries[0].problem
    header = (["problem", "design from", *design_header(first)]
              + [f"{k} [{first.units.get(k, '')}]" for k in (*first.metric_names, *first.constraint_names)])
    rows = []
    for e in entries:
        prob = e.problem

        def row(source, x, e=e, prob=prob):
            if x is None:
                return [""] * len(header)
            v = prob.evaluate(x)
            g = prob.constraints(x)
            return ([e.label, source, *design_cells(x)] + [f"{float(v[k][0]):.4g}" for k in prob.metric_names]
                    + [f"{float(g[k][0]):+.3g}" for k in prob.constraint_names])

        rows += [row(name, x) for name, x in prob.named_designs().items()]
        rows += best_rows(e, e.label, row)
        rows.append(row("reference", prob.reference(e.objective).x))
    title = f"Problem {first.name}: named designs, best designs and references"
    intro = "Every metric of each design; constraint values <= 0 are feasible." if first.constraint_names else ""
    return title, intro, markdown_table(header, rows)


__all__ = ["best_rows", "cell", "design_cells", "design_header", "design_table", "markdown_table"]
