"""The statistics of the benchmark report, as pure functions of gap arrays (COCO-style ECDFs, ERT, rank-sum tests
with Holm's correction, percentile-bootstrap intervals, mean ranks)."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

FIXED_BUDGETS: tuple[int, ...] = (50, 100, 200, 500, 1000, 2000)
ERT_TARGETS: tuple[float, ...] = tuple(10.0 ** -k for k in range(1, 9))
ECDF_TARGETS: np.ndarray = 10.0 ** np.linspace(-8, 2, 51)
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
    best_x : ndarray (runs, d)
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


def quartiles(v: np.ndarray) -> tuple[float, float, float]:
    q1, med, q3 = percentiles(np.asarray(v, dtype=float), [25, 50, 75])
    return float(med), float(q1), float(q3)


def budgets_for(budget: int) -> list[int]:
    """The fixed budgets reported for a sweep of ``budget`` evaluations."""
    out = [b for b in FIXED_BUDGETS if b <= budget]
    return out if out and out[-1] == budget else out + [budget]


# Markdown ---------------------------------------------------------------------------------------------------------
__all__ = ["BOOTSTRAP_B", "BOOTSTRAP_LEVEL", "BOOTSTRAP_SEED", "ECDF_TARGETS", "ERT_TARGETS", "FIXED_BUDGETS",
           "MethodRuns", "aggregated_ecdf", "bootstrap_median_ci", "budgets_for", "ecdf", "ert", "first_hits", "holm",
           "mean_ranks", "percentiles", "quartiles", "rank_sum"]
