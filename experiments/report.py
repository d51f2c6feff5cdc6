"""The benchmark report: ``report.md`` with PNG figures, built only from a sweep's output folder.

Everything is derived from the per-run files (:mod:`experiments.runner`) and the saved ``config.json``:

* convergence: best-so-far gap ``(f_best(n) - f_ref) / |f_ref|`` against evaluations ``n``, median and
  interquartile band per method (log-log);
* ECDF (COCO style): fraction of (run, target) pairs whose gap has reached the target by ``n`` evaluations, for
  :data:`ECDF_TARGETS` (51 log-spaced targets ``1e-8 .. 1e2``);
* fixed-budget table: median ``[Q1, Q3]`` gap at :data:`FIXED_BUDGETS` (those ``<=`` the budget, plus the budget);
* expected running time ``ERT = sum of evaluations of all runs until success (or their end) / successes`` and the
  success rate at :data:`ERT_TARGETS` (``1e-1 .. 1e-8``);
* pairwise two-sided Mann-Whitney U (rank-sum) tests on the final gaps, with Holm's (1979) step-down
  correction over all pairs of the problem (family-wise error rate);
* the median final gap with a percentile-bootstrap confidence interval (:data:`BOOTSTRAP_B` resamples,
  level :data:`BOOTSTRAP_LEVEL`, a Generator seeded with :data:`BOOTSTRAP_SEED`: the report is reproducible);
* an aggregate over problems: each method's mean rank (rank of its median final gap on each problem, ties
  averaged, 1 = best) and an aggregated ECDF (the per-problem ECDFs averaged, every problem weighted equally,
  as COCO aggregates over functions);
* wall time per method;
* constrained problems (the ride problem): per method the fraction of feasible evaluations and of runs that found
  a feasible design, and a ride table (classic designs, each method's best feasible design, the constrained
  reference: every stationary metric, both constraint values and the ISO 2631-1 comfort label);
* the paper's Table 1 (paper problems only): the classic designs, then per problem the GA's best design beside
  the reference optimum, every metric from ``prob.evaluate``.

On a constrained problem ``f`` is the best FEASIBLE value so far (``History.best``) and ``f_ref`` the constrained
reference (the best feasible design); before a run's first feasible evaluation its gap is ``inf``, and a run that
never found a feasible design has final gap ``inf``: it reaches no target and is never drawn.

A run that stops before the budget keeps its last best-so-far value up to the budget (its gap stops falling).
Gaps ``<= 0`` (the reference optimum reached, within its accuracy) are drawn at :data:`PLOT_FLOOR` on the log
axes; tables show the values as they are.
"""

from __future__ import annotations

import math
import pathlib
import warnings
from dataclasses import dataclass

import numpy as np

from qcar_gym.utils.fileio import atomic_savefig, atomic_write_text

from .config import ExperimentConfig, ProblemSpec, read_saved_config
from .runner import load_references, plan_runs, read_result, read_trace, run_paths

_DPI = 110  # figures are made at the resolution they are saved at: see qcar_gym.utils.fileio.atomic_savefig

FIXED_BUDGETS: tuple[int, ...] = (50, 100, 200, 500, 1000, 2000)
ERT_TARGETS: tuple[float, ...] = tuple(10.0 ** -k for k in range(1, 9))
ECDF_TARGETS: np.ndarray = 10.0 ** np.linspace(-8, 2, 51)
PLOT_FLOOR = 1e-12
GA_METHOD = "ga"
#: Bootstrap resamples, confidence level and seed of the median confidence intervals.
BOOTSTRAP_B = 2000
BOOTSTRAP_LEVEL = 0.95
BOOTSTRAP_SEED = 20070101


@dataclass(frozen=True)
class MethodRuns:
    """The successful runs of one optimiser on one problem.

    Attributes
    ----------
    name : str
        Optimiser label.
    gaps : ndarray (runs, budget)
        Best-so-far gap after each evaluation, held at its last value after a run's end.
    nfev : ndarray (runs,)
    final_gap : ndarray (runs,)
        ``(res.fun - f_ref) / |f_ref|`` of each run.
    best_f : ndarray (runs,)
    best_x : ndarray (runs, 4)
    wall_s : ndarray (runs,)
    feasible : ndarray (runs,) of bool, optional
        Whether the run's result is feasible (default: all True, as on unconstrained problems).
    feasible_frac : ndarray (runs,), optional
        Fraction of the run's evaluations that were feasible (total violation 0; default: all 1).
    """

    name: str
    gaps: np.ndarray
    nfev: np.ndarray
    final_gap: np.ndarray
    best_f: np.ndarray
    best_x: np.ndarray
    wall_s: np.ndarray
    feasible: np.ndarray | None = None
    feasible_frac: np.ndarray | None = None

    def __post_init__(self) -> None:
        # unconstrained by default: every run feasible, every evaluation feasible
        if self.feasible is None:
            object.__setattr__(self, "feasible", np.ones(self.nfev.shape, dtype=bool))
        if self.feasible_frac is None:
            object.__setattr__(self, "feasible_frac", np.ones(self.nfev.shape))

    @property
    def n(self) -> int:
        return int(self.nfev.size)


def load_runs(config: ExperimentConfig, out_dir: pathlib.Path) -> tuple[dict, list[dict]]:
    """``{problem: {optimizer: MethodRuns}}`` of the successful runs, and the rows of the failed ones.

    A damaged run file (not a run record, or a trace that does not load with ``nfev`` rows) raises
    ``ValueError`` naming it: rerun ``qcar bench`` on the folder, which runs such runs again.
    """
    by_key: dict[tuple[str, str], list] = {}
    failed = []
    for run in plan_runs(config):
        json_path, npz_path = run_paths(run, out_dir)
        rec = read_result(json_path)
        if rec is None or rec.get("fingerprint") != run.fingerprint:
            continue
        row = rec["row"]
        if row["error"] is not None:
            failed.append(row)
            continue
        tr = read_trace(npz_path, nfev=row["nfev"])  # a damaged trace: ValueError naming the file (exit 64)
        with np.errstate(invalid="ignore"):  # best is inf before the first feasible evaluation
            gap = (tr["best"] - row["f_ref"]) / abs(row["f_ref"])
        violation = tr.get("violation")
        frac = float(np.mean(violation == 0)) if violation is not None and violation.size else 1.0
        row = {**row, "feasible_frac": frac}
        full = np.empty(config.budget)
        full[: gap.size] = gap
        full[gap.size:] = gap[-1] if gap.size else np.inf
        by_key.setdefault((run.problem.name, run.optimizer.name), []).append((row, full))
    out: dict[str, dict[str, MethodRuns]] = {}
    for p in config.problems:
        out[p.name] = {}
        for o in config.optimizers:
            items = by_key.get((p.name, o.name), [])
            if not items:
                continue
            rows = [r for r, _ in items]
            out[p.name][o.name] = MethodRuns(
                name=o.name, gaps=np.array([g for _, g in items]),
                nfev=np.array([r["nfev"] for r in rows]),
                # a run that never found a feasible design has no gap (its row says feasible = False): inf
                final_gap=np.array([math.inf if r["gap"] is None else r["gap"] for r in rows], dtype=float),
                best_f=np.array([r["best_f"] for r in rows]),
                best_x=np.array([[r["k_c"], r["c_c"], r["k_s"], r["c_s"]] for r in rows]),
                wall_s=np.array([r["wall_s"] for r in rows]),
                feasible=np.array([bool(r.get("feasible", True)) for r in rows]),
                feasible_frac=np.array([r["feasible_frac"] for r in rows]))
    return out, failed


# Statistics -------------------------------------------------------------------------------------------------------
def first_hits(gaps: np.ndarray, target: float) -> np.ndarray:
    """Evaluations (1-based) at which each run's gap first is ``<= target``; 0 where it never is."""
    hit = gaps <= target
    return np.where(hit.any(axis=1), hit.argmax(axis=1) + 1, 0)


def ert(gaps: np.ndarray, nfev: np.ndarray, target: float) -> tuple[float, int]:
    """Expected running time to ``target`` and the number of successful runs.

    ``ERT = (sum over successful runs of evaluations to success + sum over the others of their nfev) /
    successes``; ``inf`` without a success.
    """
    hits = first_hits(gaps, target)
    succ = hits > 0
    total = float(hits[succ].sum() + nfev[~succ].sum())
    n = int(succ.sum())
    return (total / n if n else math.inf), n


def ecdf(gaps: np.ndarray, targets: np.ndarray = ECDF_TARGETS) -> np.ndarray:
    """Fraction of (run, target) pairs reached after each evaluation, shape ``(budget,)``."""
    return (gaps[:, :, None] <= targets[None, None, :]).mean(axis=(0, 2))


def rank_sum(a: np.ndarray, b: np.ndarray) -> float:
    """Two-sided Mann-Whitney U p-value of two samples of final gaps (``nan`` when undefined)."""
    from scipy.stats import mannwhitneyu

    if a.size == 0 or b.size == 0:
        return math.nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return float(mannwhitneyu(a, b, alternative="two-sided").pvalue)


_BIG = 1e300  # stands in for inf in percentiles (numpy interpolates inf - inf to nan)


def percentiles(v: np.ndarray, q, axis=None) -> np.ndarray:
    """``numpy.percentile`` (linear interpolation) that treats ``+inf`` (a gap before any feasible design) as
    a value: a percentile that falls on or between an ``inf`` is ``inf`` (the median of ``[1, inf]`` and of
    ``[1, inf, inf]`` is ``inf``; numpy itself gives ``nan`` from ``inf - inf``)."""
    v = np.asarray(v, dtype=float)
    inf = np.isposinf(v)
    out = np.percentile(np.where(inf, _BIG, v), q, axis=axis)
    # a result above the largest finite value was interpolated towards an inf
    top = np.max(np.where(inf, -np.inf, v), axis=axis)
    return np.where(out > top, math.inf, out)


def holm(pvalues) -> np.ndarray:
    """Holm's (1979) step-down adjusted p-values (family-wise error rate), same order as the input.

    With the ``m`` finite p-values sorted ascending, ``p_(1) <= ... <= p_(m)``, the adjusted value is
    ``max_{j <= i} min(1, (m - j + 1) p_(j))``; rejecting where it is ``<= alpha`` is Holm's procedure at level
    ``alpha``. ``nan`` entries stay ``nan`` and do not count in ``m``.
    """
    p = np.asarray(pvalues, dtype=float)
    out = np.full(p.shape, np.nan)
    ok = np.flatnonzero(np.isfinite(p))
    m = ok.size
    if m == 0:
        return out
    order = ok[np.argsort(p[ok], kind="stable")]
    adj = np.minimum(1.0, (m - np.arange(m)) * p[order])
    out[order] = np.maximum.accumulate(adj)
    return out


def bootstrap_median_ci(values, *, n_boot: int = BOOTSTRAP_B, level: float = BOOTSTRAP_LEVEL,
                        rng: np.random.Generator | None = None) -> tuple[float, float, float]:
    """Median and its percentile-bootstrap confidence interval ``(median, low, high)``.

    ``n_boot`` resamples of the values with replacement; the interval is the ``(1 - level) / 2`` and
    ``(1 + level) / 2`` quantiles of their medians. ``rng`` defaults to ``default_rng(BOOTSTRAP_SEED)``.
    """
    v = np.asarray(values, dtype=float)
    if v.ndim != 1 or v.size == 0:
        raise ValueError(f"values has shape {v.shape}; allowed: a non-empty 1-D sample")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level={level!r}; allowed: a float in (0, 1)")
    rng = np.random.default_rng(BOOTSTRAP_SEED) if rng is None else rng
    meds = np.median(v[rng.integers(0, v.size, size=(int(n_boot), v.size))], axis=1)
    # inf-aware (a run without a feasible design has final gap inf): numpy would give nan from inf - inf
    lo, hi = percentiles(meds, [50.0 * (1.0 - level), 50.0 * (1.0 + level)])
    return float(np.median(v)), float(lo), float(hi)


def mean_ranks(all_runs: dict[str, dict[str, MethodRuns]]) -> dict[str, tuple[float, dict[str, float]]]:
    """Per method: mean over problems of its rank by median final gap (1 = best, ties averaged), and the ranks.

    A method is ranked only on the problems where it has finished runs; its mean is over those.
    """
    from scipy.stats import rankdata

    ranks: dict[str, dict[str, float]] = {}
    for problem, runs in all_runs.items():
        names = list(runs)
        if not names:
            continue
        r = rankdata([float(np.median(runs[n].final_gap)) for n in names], method="average")
        for n, v in zip(names, r):
            ranks.setdefault(n, {})[problem] = float(v)
    return {n: (float(np.mean(list(rp.values()))), rp) for n, rp in ranks.items()}


def aggregated_ecdf(all_runs: dict[str, dict[str, MethodRuns]], method: str) -> np.ndarray | None:
    """Mean of a method's per-problem ECDFs (each problem weighted equally); ``None`` without runs."""
    curves = [ecdf(runs[method].gaps) for runs in all_runs.values() if method in runs]
    return np.mean(curves, axis=0) if curves else None


def _quartiles(v: np.ndarray) -> tuple[float, float, float]:
    q1, med, q3 = percentiles(np.asarray(v, dtype=float), [25, 50, 75])
    return float(med), float(q1), float(q3)


def budgets_for(budget: int) -> list[int]:
    """The fixed budgets reported for a sweep of ``budget`` evaluations."""
    out = [b for b in FIXED_BUDGETS if b <= budget]
    return out if out and out[-1] == budget else out + [budget]


# Markdown ---------------------------------------------------------------------------------------------------------
def _g(v: float) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    if math.isinf(v):
        return "∞"
    return f"{v:.3g}"


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def fixed_budget_table(runs: dict[str, MethodRuns], budget: int) -> str:
    """Median ``[Q1, Q3]`` gap per method at each reported budget."""
    bs = budgets_for(budget)
    rows = []
    for name, mr in runs.items():
        cells = []
        for b in bs:
            med, q1, q3 = _quartiles(mr.gaps[:, b - 1])
            cells.append(f"{_g(med)} [{_g(q1)}, {_g(q3)}]")
        rows.append([name, str(mr.n)] + cells)
    return _table(["method", "runs"] + [f"n={b}" for b in bs], rows)


def ert_table(runs: dict[str, MethodRuns]) -> str:
    """ERT (evaluations) and success count per method at each of :data:`ERT_TARGETS`."""
    rows = []
    for name, mr in runs.items():
        cells = []
        for t in ERT_TARGETS:
            e, n = ert(mr.gaps, mr.nfev, t)
            cells.append(f"{_g(e)} ({n}/{mr.n})")
        rows.append([name] + cells)
    return _table(["method"] + [f"{t:.0e}" for t in ERT_TARGETS], rows)


def rank_sum_table(runs: dict[str, MethodRuns]) -> str:
    """Pairwise two-sided Mann-Whitney U p-values on the final gaps, each with its Holm-adjusted value.

    Cells read ``p (Holm p)``; the Holm family is every pair of methods of the problem.
    """
    names = list(runs)
    pairs = [(a, b) for i, a in enumerate(names) for b in names[i + 1:]]
    raw = {pair: rank_sum(runs[pair[0]].final_gap, runs[pair[1]].final_gap) for pair in pairs}
    adj = dict(zip(pairs, holm([raw[pair] for pair in pairs]))) if pairs else {}
    rows = []
    for a in names:
        cells = [a, _g(_quartiles(runs[a].final_gap)[0])]
        for b in names:
            key = (a, b) if (a, b) in raw else (b, a)
            cells.append("—" if a == b else f"{raw[key]:.2g} ({adj[key]:.2g})")
        rows.append(cells)
    return _table(["method", "median final gap"] + names, rows)


def median_ci_table(runs: dict[str, MethodRuns]) -> str:
    """Median final gap per method with its percentile-bootstrap confidence interval."""
    rows = []
    for name, mr in runs.items():
        med, lo, hi = bootstrap_median_ci(mr.final_gap)
        rows.append([name, str(mr.n), _g(med), f"[{_g(lo)}, {_g(hi)}]"])
    return _table(["method", "runs", "median final gap", f"{BOOTSTRAP_LEVEL:.0%} bootstrap CI"], rows)


def mean_rank_table(all_runs: dict[str, dict[str, MethodRuns]]) -> str:
    """Mean rank over problems (by median final gap) per method, best first, with the per-problem ranks."""
    mr = mean_ranks(all_runs)
    problems = list(all_runs)
    rows = [[n, f"{m:.2f}", str(len(rp))] + [f"{rp[p]:g}" if p in rp else "n/a" for p in problems]
            for n, (m, rp) in sorted(mr.items(), key=lambda kv: kv[1][0])]
    return _table(["method", "mean rank", "problems"] + problems, rows)


def wall_table(all_runs: dict[str, dict[str, MethodRuns]], optimizer_names: list[str]) -> str:
    """Median wall time per run [s] of each method on each problem, and its total over the sweep."""
    problems = list(all_runs)
    rows = []
    for o in optimizer_names:
        cells, total = [o], 0.0
        for p in problems:
            mr = all_runs[p].get(o)
            cells.append(_g(float(np.median(mr.wall_s))) if mr else "n/a")
            total += float(mr.wall_s.sum()) if mr else 0.0
        rows.append(cells + [f"{total:.1f}"])
    return _table(["method"] + [f"{p} median [s]" for p in problems] + ["total [s]"], rows)


_T1_METRICS = ("HA", "CF", "SD", "TD", "SMA", "VDV", "J_mixed")
#: Units of the step-road metrics (definitions: the problem statement): HA = 1/2 int a_t^2 dt -> (m/s^2)^2 s = m^2/s^3;
#: SMA likewise with a_s; SD, TD = 1/2 int (displacement)^2 dt -> m^2 s; VDV = (int a_t^4 dt)^(1/4) -> (m^4/s^7)^(1/4)
#: = m/s^1.75; CF (a ratio of accelerations) and J_mixed (a sum of squared relative deviations) have none.
METRIC_UNITS: dict[str, str] = {"HA": "m²/s³", "CF": "-", "SD": "m²·s", "TD": "m²·s", "SMA": "m²/s³",
                                "VDV": "m/s^1.75", "J_mixed": "-"}


def _t1_row(label: str, source: str, prob, x: np.ndarray) -> list[str]:
    m = prob.evaluate(np.asarray(x, dtype=float))
    return [label, source] + [f"{v:.6g}" for v in x] + [f"{float(m[k][0]):.6g}" for k in _T1_METRICS]


def _best_run(mr: MethodRuns) -> int:
    """Index of a method's best run: the lowest final gap (a run without a feasible design never wins)."""
    return int(np.argmin(mr.final_gap))


def table1(config: ExperimentConfig, all_runs: dict[str, dict[str, MethodRuns]]) -> str:
    """The paper's Table 1: classic designs, then per PAPER problem the GA's best design and the reference optimum
    (ride problems have their own table, :func:`ride_table`)."""
    ga_names = [o.name for o in config.optimizers if o.method == GA_METHOD]
    papers = [p for p in config.problems if p.problem == "paper"]
    if not papers:
        raise ValueError("table1 needs a paper problem in the config; this one has none")
    first = next((p for p in papers if p.road == "step"), papers[0])
    base = first.make()
    rows = [_t1_row("Classic lower", "classic", base, base.classic["lower"]),
            _t1_row("Classic upper", "classic", base, base.classic["upper"])]
    for p in papers:
        prob = p.make()
        for g in ga_names:
            mr = all_runs[p.name].get(g)
            if mr is not None:
                rows.append(_t1_row(p.name, f"{g} best of {mr.n}", prob, mr.best_x[_best_run(mr)]))
        rows.append(_t1_row(p.name, "reference optimum", prob, prob.reference(p.objective).x))
    header = ["row", "design from", "k_c [N/m]", "c_c [N s/m]", "k_s [N/m]", "c_s [N s/m]",
              *(f"{k} [{METRIC_UNITS[k]}]" for k in _T1_METRICS)]
    note = "" if ga_names else "\n\n(No optimiser with method `ga` in this sweep: only the reference rows.)"
    return _table(header, rows) + note


def feasibility_table(runs: dict[str, MethodRuns]) -> str:
    """Per method: the fraction of feasible evaluations (pooled over runs, and median [Q1, Q3] of the runs'
    fractions) and how many runs ended with a feasible design."""
    rows = []
    for name, mr in runs.items():
        med, q1, q3 = _quartiles(mr.feasible_frac)
        pooled = float(np.sum(mr.feasible_frac * mr.nfev) / np.sum(mr.nfev)) if mr.nfev.sum() else math.nan
        rows.append([name, str(mr.n), f"{pooled:.3f}", f"{med:.3f} [{q1:.3f}, {q3:.3f}]",
                     f"{int(mr.feasible.sum())}/{mr.n}"])
    return _table(["method", "runs", "feasible evaluations (all runs)", "per run: median [Q1, Q3]",
                   "runs with a feasible result"], rows)


def _ride_row(label: str, source: str, prob, x: np.ndarray) -> list[str]:
    x = np.asarray(x, dtype=float)
    m, g = prob.evaluate(x), prob.constraints(x)
    labels = "; ".join(prob.comfort(x)[0])
    return ([label, source] + [f"{v:.6g}" for v in x] + [f"{float(m[k][0]):.4g}" for k in prob.metric_names]
            + [f"{float(g[k][0]):+.3g}" for k in prob.constraint_names] + [labels])


def ride_table(config: ExperimentConfig, all_runs: dict[str, dict[str, MethodRuns]]) -> str:
    """Constrained (ride) problems: the classic designs, each method's best feasible design and the constrained
    reference, with every stationary metric, the constraint values (``<= 0`` feasible) and the ISO 2631-1
    comfort label of ``AW_seat``."""
    rides = [p for p in config.problems if p.problem == "ride"]
    if not rides:
        raise ValueError("ride_table needs a constrained (ride) problem in the config; this one has none")
    rows, header = [], None
    for p in rides:
        prob = p.make()
        if header is None:
            header = (["problem", "design from", "k_c [N/m]", "c_c [N s/m]", "k_s [N/m]", "c_s [N s/m]"]
                      + [f"{k} [{prob.units[k]}]" for k in prob.metric_names]
                      + [f"{k} [{prob.units[k]}]" for k in prob.constraint_names] + ["comfort (ISO 2631-1)"])
        rows += [_ride_row(p.name, "classic lower", prob, prob.classic["lower"]),
                 _ride_row(p.name, "classic upper", prob, prob.classic["upper"])]
        for name, mr in all_runs[p.name].items():
            if mr.feasible.any():
                rows.append(_ride_row(p.name, f"{name} best of {mr.n}", prob, mr.best_x[_best_run(mr)]))
            else:
                rows.append([p.name, f"{name}: no feasible design in {mr.n} runs"] + [""] * (len(header) - 2))
        rows.append(_ride_row(p.name, "constrained reference", prob, prob.reference(p.objective).x))
    return _table(header, rows)


def _robust_row(label: str, source: str, prob, x: np.ndarray, base_metric: str) -> list[str]:
    x = np.asarray(x, dtype=float)
    m, g = prob.evaluate(x), prob.constraints(x)
    return ([label, source] + [f"{v:.6g}" for v in x]
            + [f"{float(m[f'{base_metric}_{s}'][0]):.4g}" for s in ("mean", "worst")]
            + [f"{float(g[k][0]):+.3g}" for k in prob.constraint_names])


def robust_table(config: ExperimentConfig, all_runs: dict[str, dict[str, MethodRuns]]) -> str:
    """Robust problems (one seat for a driver-mass distribution): per problem the classic designs, each method's
    best (feasible) design and the reference, with the mean and the worst case over the masses of the
    objective's base metric and each constraint's max over the masses (``<= 0``: feasible for every driver)."""
    robust = [p for p in config.problems if p.problem == "robust"]
    if not robust:
        raise ValueError("robust_table needs a robust problem in the config; this one has none")
    blocks = []
    for p in robust:
        prob = p.make()
        metric = p.objective.rsplit("_", 1)[0]  # the explicit objective: <metric>_mean or <metric>_worst
        unit = prob.units.get(p.objective, "")
        header = (["problem", "design from", "k_c [N/m]", "c_c [N s/m]", "k_s [N/m]", "c_s [N s/m]",
                   f"{metric} mean [{unit}]", f"{metric} worst [{unit}]"]
                  + [f"max {k} [{prob.units.get(k, '')}]" for k in prob.constraint_names])
        rows = [_robust_row(p.name, "classic lower", prob, prob.classic["lower"], metric),
                _robust_row(p.name, "classic upper", prob, prob.classic["upper"], metric)]
        for name, mr in all_runs[p.name].items():
            if mr.feasible.any():
                rows.append(_robust_row(p.name, f"{name} best of {mr.n}", prob, mr.best_x[_best_run(mr)], metric))
            else:
                rows.append([p.name, f"{name}: no feasible design in {mr.n} runs"] + [""] * (len(header) - 2))
        rows.append(_robust_row(p.name, "reference", prob, prob.reference(p.objective).x, metric))
        blocks.append(_table(header, rows))
    return "\n\n".join(blocks)


# Figures ----------------------------------------------------------------------------------------------------------
def _plot_problem(p: ProblemSpec, runs: dict[str, MethodRuns], budget: int, out_dir: pathlib.Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = np.arange(1, budget + 1)
    names = []
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=_DPI)
    ax.set_xscale("log")
    ax.set_yscale("log")
    drawn = False
    for name, mr in runs.items():
        # inf (no feasible design yet) stays inf and is not drawn
        q1, med, q3 = percentiles(np.maximum(mr.gaps, PLOT_FLOOR), [25, 50, 75], axis=0)
        q1, med, q3 = (np.where(np.isinf(v), np.nan, v) for v in (q1, med, q3))
        note = "" if np.isfinite(med).any() else ", median never feasible"
        (line,) = ax.plot(n, med, label=f"{name} ({mr.n} runs{note})")
        if np.isfinite(q3).any():
            ax.fill_between(n, q1, q3, color=line.get_color(), alpha=0.2, linewidth=0)
        drawn |= bool(np.isfinite(q3).any())
    if not drawn:  # nothing finite to scale the axes by
        ax.set_xlim(1, budget)
        ax.set_ylim(PLOT_FLOOR, 1e2)
        ax.text(0.5, 0.5, "no run found a feasible design", transform=ax.transAxes, ha="center")
    names.append(_finish(fig, ax, "best-so-far gap (f - f_ref) / |f_ref|", f"{p.name}: median and IQR over runs",
                         out_dir / f"{p.name}-convergence.png"))

    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=_DPI)
    for name, mr in runs.items():
        ax.semilogx(n, ecdf(mr.gaps), label=name)
    ax.set_ylim(-0.02, 1.02)
    names.append(_finish(fig, ax, "fraction of (run, target) pairs reached",
                         f"{p.name}: ECDF, {ECDF_TARGETS.size} targets 1e-8..1e2", out_dir / f"{p.name}-ecdf.png"))
    return names


def _plot_aggregate(all_runs: dict[str, dict[str, MethodRuns]], names: list[str], budget: int,
                    out_dir: pathlib.Path) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = np.arange(1, budget + 1)
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=_DPI)
    for name in names:
        curve = aggregated_ecdf(all_runs, name)
        if curve is not None:
            ax.semilogx(n, curve, label=name)
    ax.set_ylim(-0.02, 1.02)
    return _finish(fig, ax, "fraction of (problem, run, target) reached",
                   f"all {len(all_runs)} problems: aggregated ECDF, {ECDF_TARGETS.size} targets 1e-8..1e2",
                   out_dir / "aggregate-ecdf.png")


def _finish(fig, ax, ylabel: str, title: str, path: pathlib.Path) -> str:
    """Label (x: evaluations), grid, legend and save a figure; returns the file name."""
    import matplotlib.pyplot as plt

    ax.set_xlabel("evaluations")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=_DPI)
    plt.close(fig)
    return path.name


def write_report(out_dir: str | pathlib.Path, *, figures: bool = True) -> pathlib.Path:
    """Write ``report.md`` and its PNGs into a sweep's output folder; returns the report's path.

    ``figures=False`` writes the tables only (no PNG is drawn or linked: drawing is most of a small report's
    time); ``qcar bench/report --no-figures``."""
    out_dir = pathlib.Path(out_dir)
    config = read_saved_config(out_dir)
    load_references(out_dir)
    all_runs, failed = load_runs(config, out_dir)
    n_ok = sum(mr.n for d in all_runs.values() for mr in d.values())
    n_missing = len(config.problems) * len(config.optimizers) * config.seeds - n_ok - len(failed)
    methods = ", ".join(f"{o.name} (`{o.method}`{', ' + str(o.kwargs) if o.kwargs else ''})"
                        for o in config.optimizers)
    lines = [f"# {config.name}", ""]
    lines += [] if not config.problems else [
        (f"Budget {config.budget} evaluations per run, {config.seeds} seeds per (problem, optimiser), master seed "
         f"{config.master_seed}. Problems: {', '.join(p.name for p in config.problems)}. Optimisers: {methods}. "
         f"Runs: {n_ok} finished, {len(failed)} failed, {n_missing} missing."), "",
        ("Gap = (f - f_ref) / |f_ref| with f_ref = `prob.reference(objective).fun` (the deterministic reference "
         "optimum); a run that stops before the budget keeps its last best value. Figures draw gaps <= "
         f"{PLOT_FLOOR:g} (the reference reached within its accuracy) at {PLOT_FLOOR:g}; tables show them as they "
         "are (slightly negative values: an optimiser beat the reference solver in the last digits)."), "",
    ]
    if any(p.constrained for p in config.problems):
        lines += [("Constrained (ride) problems: f is the best FEASIBLE value found so far and f_ref the constrained "
                   "reference (the best feasible design, `prob.reference(objective)`); until a run's first feasible "
                   "evaluation its gap is ∞ (not drawn), and a run that never found a feasible design has final "
                   "gap ∞: it reaches no target. Each such problem also gets the fraction of feasible "
                   "evaluations per method."), ""]
    if any(p.problem == "paper" for p in config.problems):
        lines += ["## Table 1 (paper): classic designs, GA best designs and reference optima", "",
                  table1(config, all_runs), ""]
    if any(p.problem == "robust" for p in config.problems):
        lines += ["## Robust problems: classic designs, best designs and references over the driver population", "",
                  ("Each design's objective metric as its mean and its worst case over the mass distribution; each "
                   "constraint as its max over the masses (<= 0: feasible for every driver)."), "",
                  robust_table(config, all_runs), ""]
    if any(p.problem == "ride" for p in config.problems):
        lines += ["## Ride problems: classic designs, best feasible designs and constrained references", "",
                  ("Stationary response on the ISO 8608 road of each problem's scenario; constraint values <= 0 are "
                   "feasible; comfort: every ISO 2631-1 Annex C label of AW_seat that applies."), "",
                  ride_table(config, all_runs), ""]
    for p in config.problems:
        runs = all_runs[p.name]
        lines += [f"## Problem `{p.name}` ({p.describe()})", ""]
        if not runs:
            lines += ["No finished runs.", ""]
            continue
        figs = _plot_problem(p, runs, config.budget, out_dir) if figures else []
        n_failed = sum(1 for r in failed if r["problem"] == p.name)
        if n_failed:
            lines += [f"**{n_failed} failed run(s) of this problem are not in the statistics below** (each method's "
                      "`runs` column counts its finished runs; see Failed runs).", ""]
        lines += [*([" ".join(f"![{f}]({f})" for f in figs), ""] if figs else []),
                  "### Fixed-budget gap: median [Q1, Q3]", "", fixed_budget_table(runs, config.budget), "",
                  "### ERT [evaluations] (successes/runs) to reach gap <= target", "", ert_table(runs), "",
                  *(["### Feasibility (fraction of evaluations with total violation 0)", "", feasibility_table(runs),
                     ""] if p.constrained else []),
                  (f"### Median final gap with its {BOOTSTRAP_LEVEL:.0%} percentile-bootstrap confidence interval "
                   f"({BOOTSTRAP_B} resamples, seed {BOOTSTRAP_SEED})"), "", median_ci_table(runs), "",
                  ("### Rank-sum test: two-sided Mann-Whitney U p-values on the final gaps, Holm-adjusted over "
                   "all pairs in parentheses"), "", rank_sum_table(runs), ""]
    if any(all_runs.values()):
        agg = _plot_aggregate(all_runs, [o.name for o in config.optimizers], config.budget, out_dir) if figures \
            else None
        lines += ["## Aggregate over problems", "",
                  ("Mean rank: on each problem the methods are ranked by their median final gap (1 = best, ties "
                   "averaged); the mean is over the problems where a method has finished runs. The aggregated "
                   "ECDF averages the per-problem ECDFs, each problem weighted equally."), "",
                  mean_rank_table(all_runs), "", *([f"![{agg}]({agg})", ""] if agg else [])]
    if config.problems:
        lines += ["## Wall time per method", "", wall_table(all_runs, [o.name for o in config.optimizers]), ""]
    if config.amortised:
        from .amortised_report import amortised_section

        lines += amortised_section(config, out_dir, figures=figures)
    if failed:
        lines += ["## Failed runs", "",
                  _table(["problem", "optimizer", "seed", "error"],
                         [[r["problem"], r["optimizer"], str(r["seed_index"]), _cell(r["error"])] for r in failed]),
                  "", "Tracebacks: the `traceback` field of each run's `runs/<problem>/<optimizer>/seed-<k>.json`.",
                  ""]
    path = out_dir / "report.md"
    atomic_write_text(path, "\n".join(lines))  # a read-only folder: PermissionError naming report.md (exit 74)
    return path


__all__ = ["BOOTSTRAP_B", "BOOTSTRAP_LEVEL", "BOOTSTRAP_SEED", "ECDF_TARGETS", "ERT_TARGETS", "FIXED_BUDGETS",
           "MethodRuns", "aggregated_ecdf", "bootstrap_median_ci", "budgets_for", "ecdf", "ert", "feasibility_table",
           "first_hits", "fixed_budget_table", "holm", "load_runs", "mean_ranks", "percentiles", "rank_sum",
           "ride_table", "robust_table", "table1", "write_report"]
