"""The price of robustness: the robust designs (mean and worst case over the driver masses) and the nominal one,
each evaluated at every mass against that mass's own optimum (``qcar robust``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qcar_gym.problems.robust.problem import STATISTICS, MassDistribution, make_robust_problem


@dataclass(frozen=True)
class PriceOfRobustness:
    """The robust designs evaluated at each mass against that mass's own optimum.

    Attributes
    ----------
    objective : str
        The base metric.
    masses : ndarray (k,)
        Masses of the table [kg].
    optimum : ndarray (k,)
        Each mass's own best feasible value ``f*(m)``.
    designs : dict
        ``label -> x (4,)``: ``mean`` and ``worst`` (the robust optima) and ``nominal`` (the optimum at the base
        problem's own mass).
    values : dict
        ``label -> (k,)``: the design's metric at each mass.
    feasible : dict
        ``label -> (k,) bool``: whether the design meets the constraints at each mass.
    nominal_mass : float
        The base problem's own driver mass [kg].
    unit : str
        Unit of ``objective``, from the base problem's :attr:`~qcar_gym.problems.base.Problem.units` (``""``
        where it declares none).
    """

    objective: str
    masses: np.ndarray
    optimum: np.ndarray
    designs: dict
    values: dict
    feasible: dict
    nominal_mass: float
    unit: str = ""

    def excess(self, label: str) -> np.ndarray:
        """Relative excess ``f(x_label; m) / f*(m) - 1`` at each mass."""
        return self.values[label] / self.optimum - 1.0

    def to_rows(self) -> list[dict]:
        rows = []
        for i, m in enumerate(self.masses):
            row = {"m": float(m), "optimum": float(self.optimum[i])}
            for lab in self.designs:
                row[lab] = float(self.values[lab][i])
                row[f"{lab}_excess"] = float(self.excess(lab)[i])
                row[f"{lab}_feasible"] = bool(self.feasible[lab][i])
            rows.append(row)
        return rows


def price_of_robustness(objective: str = "AW_seat", masses=None, base: str = "ride",
                        distribution: "str | MassDistribution" = "uniform", *, progress: bool = False,
                        **base_kwargs) -> PriceOfRobustness:
    """Solve the mean- and worst-case robust designs and each mass's own optimum, and evaluate every design at
    every mass (``masses`` default: 7 equally spaced over the distribution's support). ``progress``: a tqdm bar
    over the reference solves (two robust ones, the nominal one, one per mass) on stderr."""
    from tqdm.auto import tqdm

    from qcar_gym.problems.registry import make_problem

    probs = {s: make_robust_problem(base, objective, s, distribution, **base_kwargs) for s in STATISTICS}
    dist = probs["mean"].distribution
    masses = np.linspace(*dist.support, 7) if masses is None else np.asarray(masses, dtype=float)
    nominal = make_problem(base, **base_kwargs)
    with tqdm(total=len(STATISTICS) + 1 + masses.size, desc="qcar robust: reference solves", unit="solve",
              disable=not progress, dynamic_ncols=True) as bar:
        designs = {}
        for s, p in probs.items():
            designs[s] = np.asarray(p.reference(objective).x, dtype=float)
            bar.update(1)
        designs["nominal"] = np.asarray(nominal.reference(objective).x, dtype=float)
        bar.update(1)
        optimum = []
        for m in masses:
            optimum.append(nominal.with_conditions(m=float(m)).reference(objective).fun)
            bar.update(1)
    values, feasible = {}, {}
    for lab, x in designs.items():
        pm = probs["mean"].per_mass(x[None, :], masses)
        values[lab] = pm[objective][0]
        g = [pm[k][0] for k in probs["mean"].constraint_names]
        feasible[lab] = np.all(np.array(g) <= 0.0, axis=0) if g else np.ones(masses.size, bool)
    unit = nominal.units.get(nominal.metric_of(nominal.canonical(objective)), "")
    return PriceOfRobustness(objective, masses, np.array(optimum), designs, values, feasible,
                             float(nominal.conditions["m"]), unit)


__all__ = ["PriceOfRobustness", "price_of_robustness"]
