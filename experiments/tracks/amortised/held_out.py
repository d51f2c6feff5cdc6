"""The held-out test set of an amortised track: seeded conditions with a feasible design, their optima and the
scoring function ``s(x, c) = f(x, c) + P v(x, c)``."""

from __future__ import annotations

from typing import Any

import numpy as np

from qcar_gym.problems.penalty import penalty_over_conditions, penalty_rule

from experiments.config.amortised import AmortisedSpec
from experiments.infra.seeds import run_seed

#: Test-set candidates drawn per needed condition before giving up on finding feasible ones.
MAX_DRAWS_FACTOR = 4
#: Checkpoints of the RL / per-condition curves: fractions of the budget (geometric, the last the whole budget).
CURVE_FRACTIONS: tuple[float, ...] = (1 / 16, 1 / 8, 1 / 4, 1 / 2, 1.0)


def track_key(spec: AmortisedSpec) -> str:
    """The track's seed key: ``"amortised:<name>"``."""
    return f"amortised:{spec.name}"


def solve_condition(problem: str, condition: dict[str, Any], objective: str) -> dict:
    """The reference optimum of ``problem`` at one condition as plain data ``{"fun", "x", "nfev"}``, or
    ``{"infeasible": True}`` where no design is feasible (other errors raise)."""
    from qcar_gym.problems.registry import make_problem
    from qcar_gym.problems.store import NoFeasibleDesign

    try:
        r = make_problem(problem).with_conditions(**condition).reference(objective)
    except NoFeasibleDesign:
        return {"infeasible": True}
    return {"fun": float(r.fun), "x": [float(v) for v in np.asarray(r.x, dtype=float)], "nfev": int(r.nfev)}


def held_out_rounds(spec: AmortisedSpec, master_seed: int):
    """The held-out conditions, drawn and solved in rounds: a generator that yields each round's candidates
    (conditions drawn one by one from the test-set seed stream, as many as are still needed), receives their
    :func:`solve_condition` results (``send``) and returns ``(conditions, optima)`` (``StopIteration.value``),
    those without a feasible design skipped. It takes exactly the conditions a one-by-one loop would: a round
    cannot accept more candidates than it draws."""
    space = spec.space()
    rng = np.random.default_rng(run_seed(master_seed, track_key(spec), "test-set", 0))
    conds: list[dict[str, Any]] = []
    optima: list[float] = []
    draws, limit = 0, MAX_DRAWS_FACTOR * spec.test_size
    while len(conds) < spec.test_size:
        need = min(spec.test_size - len(conds), limit - draws)
        if need <= 0:
            raise ValueError(f"amortised {spec.name!r}: only {len(conds)} of {draws} drawn conditions have a "
                             f"feasible design; narrow amortised.ranges (e.g. road_class = ['A', 'B', 'C'])")
        batch = [space.row(space.sample(rng, 1), 0) for _ in range(need)]
        draws += need
        results = yield batch
        for c, res in zip(batch, results):
            if not res.get("infeasible"):
                conds.append(c)
                optima.append(float(res["fun"]))
    return conds, optima


def draw_test_set(spec: AmortisedSpec, master_seed: int, objective: str) -> tuple[list[dict[str, Any]], list[float]]:
    """:func:`held_out_rounds` solved in this process."""
    rounds = held_out_rounds(spec, master_seed)
    try:
        batch = next(rounds)
        while True:
            batch = rounds.send([solve_condition(spec.problem, c, objective) for c in batch])
    except StopIteration as stop:
        return stop.value


def held_out_definition(spec: AmortisedSpec, master_seed: int) -> dict:
    """Everything the test set (conditions, optima, penalty) depends on: a saved one is reused when it matches."""
    from qcar_gym.references.solver import CONSTRAINED_SOLVER_VERSION, SOLVER_VERSION

    track = spec.to_dict()
    return {"track": {k: track[k] for k in ("name", "problem", "objective", "test_size", "ranges", "penalty")},
            "master_seed": master_seed, "penalty_rule": penalty_rule(),
            "solver": {"reference": SOLVER_VERSION, "constrained": CONSTRAINED_SOLVER_VERSION}}


def method_definition(spec: AmortisedSpec, method: str, index: int, master_seed: int) -> dict:
    d = {"track": spec.to_dict(), "method": method, "seed_index": index, "master_seed": master_seed,
         "seed": run_seed(master_seed, track_key(spec), method, index)}
    if spec.penalty is None:  # the default penalty's rule scores the records: another rule, another result
        d["penalty_rule"] = penalty_rule()
    return d


class HeldOutSet:
    """The held-out conditions of a track with their optima and the scoring function.

    ``HeldOutSet(spec, master_seed)`` draws and solves them in this process (:func:`draw_test_set`);
    ``conditions=`` and ``optima=`` give them solved (the penalty is then computed), ``saved=`` (a
    :meth:`to_dict`) rebuilds one without computing anything.
    """

    def __init__(self, spec: AmortisedSpec, master_seed: int | None = None, *, conditions: list | None = None,
                 optima: list | None = None, saved: dict | None = None):
        from qcar_gym.problems.registry import make_problem

        self.spec = spec
        self.space = spec.space()
        self.base = make_problem(spec.problem)
        self.objective = self.objective_of(spec)
        self.constrained = bool(self.base.constraint_names)
        if saved is not None:
            conds, optima = [dict(c) for c in saved["conditions"]], list(saved["optimum"])
            self.penalty = float(saved["penalty"])
        else:
            conds = conditions
            if conds is None:
                conds, optima = draw_test_set(spec, master_seed, self.objective)
            if not self.constrained:
                self.penalty = 0.0
            elif spec.penalty is not None:
                self.penalty = float(spec.penalty)
            else:
                self.penalty = penalty_over_conditions(self.base, self.objective, conds, optima)
        self.conditions: list[dict[str, Any]] = conds
        self.optimum = np.array(optima, dtype=float)
        self.columns = {k: np.array([c[k] for c in conds]) for k in self.space.names}

    @staticmethod
    def objective_of(spec: AmortisedSpec) -> str:
        """The track's canonical objective: the spec's, or its problem's default."""
        from qcar_gym.problems.registry import make_problem

        return make_problem(spec.problem).canonical(spec.objective)

    def __len__(self) -> int:
        return len(self.conditions)

    def score(self, X: np.ndarray, conditions: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """``(s (n,), feasible (n,))`` of designs ``X`` (n, 4), row ``i`` at condition ``conditions[.][i]``."""
        f = self.base.objective(self.objective)(X, conditions=conditions)
        if not self.constrained:
            return f, np.ones(f.size, bool)
        v = self.base.violation(X, conditions=conditions)
        return f + self.penalty * v, v == 0.0

    def regret(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(regret (m,), feasible (m,))`` of one design per test condition."""
        s, ok = self.score(np.asarray(X, dtype=float), self.columns)
        return s - self.optimum, ok

    def to_dict(self) -> dict:
        return {"conditions": self.conditions, "optimum": self.optimum.tolist(), "objective": self.objective,
                "penalty": self.penalty, "space": self.space.to_dict()}


def curve_point(test: HeldOutSet, evaluations: int, X: np.ndarray) -> dict:
    r, ok = test.regret(X)
    return {"evaluations": int(evaluations), "regret": r.tolist(), "feasible": ok.tolist()}


__all__ = ["CURVE_FRACTIONS", "HeldOutSet", "curve_point", "MAX_DRAWS_FACTOR", "draw_test_set", "held_out_definition", "held_out_rounds",
           "method_definition", "solve_condition", "track_key"]
