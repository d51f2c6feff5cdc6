"""The Problem contract: what every design problem of qcar-gym is and does, in one class.

A problem is a box of designs, batched metric functions over it, optional constraints and conditions, and a
certified reference optimum per objective. Every layer above -- the envs, the optimisers, ``qcar bench``, the
report, the dataset builder, the Pareto fronts, ``qcar evaluate`` -- talks to a problem through this class only, so
a new problem (the built-in ``paper``, ``ride``, ``robust``, or one of yours registered with
:func:`qcar_gym.register_problem`) reaches all of them without a change anywhere else.

Declared by a problem (class or instance attributes)
-----------------------------------------------------
``name``
    The registry id (:func:`qcar_gym.make_problem`).
``design_names``, ``design_units``, ``bounds``
    Names and units of the ``d`` design variables, and the box ``(d, 2)`` [lo, hi] in those units.
``metric_names``
    Keys of :meth:`Problem.evaluate` (every metric the problem computes).
``objective_names``
    Names :meth:`Problem.objective` takes; the first is the default. :meth:`Problem.canonical` resolves aliases.
``constraint_names``
    Keys of :meth:`Problem.constraints`, each feasible where ``<= 0``; ``()`` for a box-bounded problem.
``units``
    Unit of every metric and constraint value (``"1"`` for a dimensionless one).
``condition_space``
    The :class:`~qcar_gym.problems.conditions.ConditionSpace` of the problem's operating conditions (driver mass,
    road, ...), or ``None``; :attr:`Problem.conditions` are this instance's values.

Written by a problem (hooks)
-----------------------------
``_evaluate(X, conditions, names)``
    Metrics AND constraint values of validated designs ``X`` ``(n, d)`` (per-row ``conditions`` already checked
    and completed, or ``None``), as ``(n,)`` arrays: the one hook every problem must write.
``_solve_reference(objective)``
    The deterministic reference optimum of one canonical objective (best FEASIBLE design when constrained).
``_fingerprint_payload()``, ``to_config()``, ``_with_conditions(conditions)``
    What identifies the problem, the keywords that rebuild it, the problem at another condition.

Everything else (validation, the one-pass cache of a batch, objectives, violation, the reference memo, the
default penalty, the fingerprint hash) is written once, here. Optional hooks with defaults serve the layers
above: :meth:`Problem.observation` (the design envs), :meth:`Problem.named_designs` and
:meth:`Problem.report_section` (the benchmark report), :meth:`Problem.design_facts` (``qcar evaluate``),
:meth:`Problem.dataset_columns` (datasets), :attr:`Problem.front_pairs` (shipped Pareto fronts),
:meth:`Problem.draw_instance` (problems that draw a random instance per episode).

:func:`qcar_gym.problems.checker.check_problem` checks an instance against this contract.
"""

from __future__ import annotations

import abc
import hashlib
import json
from typing import Any, Callable, ClassVar, Mapping, Sequence

import numpy as np

from qcar_gym.problems import store
from qcar_gym.problems.objectives import ProblemColumns, ProblemObjective, ReportEntry, same_batch
from qcar_gym.problems.store import NoFeasibleDesign
from qcar_gym.problems.conditions import ConditionSpace
from qcar_gym.references import solver
from qcar_gym.references.solver import ReferenceResult


class Problem(abc.ABC):
    """A seat-and-suspension design problem (or any other one written to this contract): see the module docstring."""

    name: ClassVar[str] = ""
    design_names: tuple[str, ...] = ()
    design_units: tuple[str, ...] = ()
    metric_names: tuple[str, ...] = ()
    objective_names: tuple[str, ...] = ()
    constraint_names: tuple[str, ...] = ()
    units: Mapping[str, str] = {}
    condition_space: ConditionSpace | None = None
    #: What a metric, constraint or design fact means, where its name does not say (``qcar evaluate``).
    descriptions: ClassVar[Mapping[str, str]] = {}
    #: Alternative names of objectives (``{"J_mixed": "mixed"}``); :meth:`canonical` resolves them.
    aliases: ClassVar[Mapping[str, str]] = {}
    #: The objectives of the multi-objective env's vector reward by default (``()``: every objective).
    default_mo_objectives: ClassVar[tuple[str, ...]] = ()
    #: Objective pairs whose reference Pareto fronts ship with the package (:mod:`qcar_gym.problems.fronts`).
    front_pairs: ClassVar[tuple[tuple[str, str], ...]] = ()
    #: Metrics that may cost a reference solve on first use at a new condition or instance (the paper problem's
    #: ``J_mixed`` needs the ideal point): the envs report them only when asked for or when they are the objective.
    costly_metrics: tuple[str, ...] = ()
    #: Whether :meth:`draw_instance` draws a new random instance per episode (a random road, say).
    draws_instances: bool = False

    # -- the hooks a problem writes ---------------------------------------------------------------------------
    @property
    @abc.abstractmethod
    def bounds(self) -> np.ndarray:
        """The design box ``(d, 2)``: ``[lo, hi]`` per design variable, in :attr:`design_units`."""

    @abc.abstractmethod
    def _evaluate(self, X: np.ndarray, conditions: dict[str, np.ndarray] | None,
                  names: frozenset[str] | None) -> dict[str, np.ndarray]:
        """Metrics and constraint values of validated designs ``X`` ``(n, d)``, each ``(n,)``. ``names``: the keys
        the caller needs (``None``: all); a problem may skip costly metrics outside it and return more."""

    @abc.abstractmethod
    def _solve_reference(self, objective: str) -> ReferenceResult:
        """Solve the reference optimum of the canonical ``objective`` now (deterministic, ignoring memos);
        raises :class:`NoFeasibleDesign` where a constrained problem has no feasible design."""

    @abc.abstractmethod
    def _fingerprint_payload(self) -> dict:
        """JSON-serialisable data that identifies the problem's values (parameters, scenario, solver version)."""

    @abc.abstractmethod
    def to_config(self) -> dict:
        """Keywords that rebuild this problem: ``make_problem(self.name, **self.to_config())`` (JSON-serialisable)."""

    def _with_conditions(self, conditions: dict[str, Any]) -> "Problem":
        """This problem at the (checked, complete) ``conditions`` ``{name: float or str}``."""
        raise NotImplementedError(f"problem {self.name!r} has no conditions")

    @property
    def conditions(self) -> dict[str, Any]:
        """This instance's condition values ``{name: float or str}`` (``{}`` without a condition space)."""
        return {}

    # -- validation -----------------------------------------------------------------------------------------
    def validate(self, X) -> np.ndarray:
        """Designs as a float ``(n, d)`` array (one ``(d,)`` design becomes ``(1, d)``); ``ValueError`` naming the
        row and variable for a wrong shape, a non-numeric or non-finite value, or a design outside the box."""
        raw = np.asarray(X)
        d = len(self.design_names)
        if raw.dtype.kind not in "iuf":
            raise ValueError(f"designs must be numeric of shape (n, {d}) or ({d},) ordered {self.design_names}, "
                             f"got dtype {raw.dtype}")
        arr = raw.astype(float)
        if arr.ndim == 1:
            arr = arr[None, :]
        if arr.ndim != 2 or arr.shape[1] != d or arr.shape[0] == 0:
            raise ValueError(f"designs must have shape (n, {d}) or ({d},) ordered {self.design_names}, "
                             f"got shape {raw.shape}")
        bad = ~np.isfinite(arr)
        if bad.any():
            r, c = np.argwhere(bad)[0]
            raise ValueError(f"design {r}: {self.design_names[c]} must be finite, got {float(arr[r, c])!r}")
        b = self.bounds
        out = (arr < b[:, 0]) | (arr > b[:, 1])
        if out.any():
            r, c = np.argwhere(out)[0]
            raise ValueError(f"design {r}: {self.design_names[c]}={float(arr[r, c])!r} is outside the design box "
                             f"[{float(b[c, 0])!r}, {float(b[c, 1])!r}] {self.design_units[c]}")
        return arr

    def _rows(self, conditions: dict | None, n: int) -> dict[str, np.ndarray] | None:
        """Per-row conditions checked against :attr:`condition_space`, the ones not given taken from
        :attr:`conditions`, each ``(n,)``; ``None`` stays ``None``."""
        if conditions is None:
            return None
        if self.condition_space is None:
            raise ValueError(f"problem {self.name!r} has no conditions, got conditions={conditions!r}")
        c = self.condition_space.check(conditions, n)
        for key, value in self.conditions.items():
            if key not in c:
                c[key] = np.full(n, value, dtype=str if isinstance(value, str) else float)
        return c

    # -- evaluation (written once) ----------------------------------------------------------------------------
    def values(self, X, conditions: dict | None = None, names: Sequence[str] | None = None
               ) -> dict[str, np.ndarray]:
        """Metrics and constraint values of ``X`` in one pass, read-only ``(n,)`` arrays. The last batch is
        kept, so ``f(X)`` then ``g(X)`` on the same designs and conditions cost one evaluation."""
        X = self.validate(X)
        rows = self._rows(conditions, X.shape[0])
        want = None if names is None else frozenset(names)
        last = self.__dict__.get("_last_batch")
        if last is not None and same_batch(last, X, rows) and (
                last[3] is None or (want is not None and want <= last[2].keys())):
            return last[2]
        out = self._evaluate(X, rows, want)
        for key, v in out.items():
            v = np.asarray(v)
            if v.shape != (X.shape[0],):
                raise ValueError(f"problem {self.name!r}: metric {key!r} has shape {v.shape}, expected "
                                 f"({X.shape[0]},)")
            if np.iscomplexobj(v):
                raise ValueError(f"problem {self.name!r}: metric {key!r} is complex ({v[:1]!r}...): objectives and "
                                 "constraints must be real numbers")
            if not np.isfinite(v).all():
                i = int(np.flatnonzero(~np.isfinite(v))[0])
                raise ValueError(f"metric {key} of design {i} {dict(zip(self.design_names, X[i].tolist()))} is not "
                                 f"finite ({v[i]!r}): the problem is degenerate for this design")
        frozen = {}
        for key, v in out.items():
            v = np.asarray(v, dtype=float)
            v.setflags(write=False)
            frozen[key] = v
        self.__dict__["_last_batch"] = (X.copy(), rows, frozen, want)
        return frozen

    def evaluate(self, X, conditions: dict | None = None, names: Sequence[str] | None = None
                 ) -> dict[str, np.ndarray]:
        """Every metric of :attr:`metric_names` (or those of ``names``) of designs ``X`` ``(n, d)`` or ``(d,)``,
        each an ``(n,)`` float array in :attr:`units`. ``conditions``: optional per-row conditions
        ``{name: (n,) or scalar}`` (any subset of :attr:`condition_space`'s names; the others are this problem's),
        row ``i`` evaluated at condition ``i`` in one batched call. Raises ``ValueError`` on a wrong shape, a
        non-finite value, a design outside the box, a condition outside its range or an unknown name."""
        keys = self.metric_names if names is None else self.known_metrics(names)
        v = self.values(X, conditions, keys)
        return {k: v[k].copy() for k in keys}

    def constraints(self, X, conditions: dict | None = None) -> dict[str, np.ndarray]:
        """Constraint values ``{name: (n,)}`` (``<= 0`` feasible; ``{}`` for a box-bounded problem, ``X`` still
        validated)."""
        v = self.values(X, conditions, self.constraint_names)
        return {k: v[k].copy() for k in self.constraint_names}

    def violation(self, X, conditions: dict | None = None) -> np.ndarray:
        """Total violation ``sum_j max(g_j, 0)`` ``(n,)`` (zeros for a box-bounded problem)."""
        if not self.constraint_names:
            X = self.validate(X)
            self._rows(conditions, X.shape[0])
            return np.zeros(X.shape[0])
        v = self.values(X, conditions, self.constraint_names)
        return np.maximum(np.column_stack([v[k] for k in self.constraint_names]), 0.0).sum(axis=1)

    def constraint_function(self) -> Callable | None:
        """Batched ``g(X, conditions=None) -> (n, k)`` (columns :attr:`constraint_names`), or ``None`` when
        box-bounded (what the optimisers take as ``constraints=``). Picklable."""
        return ProblemColumns(self, self.constraint_names) if self.constraint_names else None

    def canonical(self, objective: str | None = None) -> str:
        """The canonical name of an objective (``None``: the default, ``objective_names[0]``; aliases resolved);
        ``ValueError`` naming the allowed ones for an unknown name."""
        if objective is None:
            return self.objective_names[0]
        key = self.aliases.get(objective, objective) if isinstance(objective, str) else objective
        if key not in self.objective_names:
            raise ValueError(f"unknown objective {objective!r} for problem {self.name!r}; available: "
                             f"{list(self.objective_names)}")
        return key

    @property
    def mo_objectives(self) -> tuple[str, ...]:
        """The metrics of the MO env's default vector reward (``default_mo_objectives``, else every objective's)."""
        return self.default_mo_objectives or tuple(self.metric_of(k) for k in self.objective_names)

    def metric_of(self, objective: str) -> str:
        """The key of :meth:`evaluate` that holds the canonical ``objective``'s values (the same name unless a
        problem says otherwise)."""
        return objective

    @property
    def default_objective(self) -> str:
        """``objective_names[0]``."""
        return self.objective_names[0]

    def objective(self, name: str | None = None) -> "ProblemObjective":
        """Batched, picklable ``f(X, conditions=None) -> (n,)`` of one objective (default: the default one)."""
        return ProblemObjective(self, self.metric_of(self.canonical(name)))

    def objectives(self, names) -> "ProblemColumns":
        """Batched, picklable ``F(X, conditions=None) -> (n, k)``: the named objectives as columns, one pass.
        An empty, repeated or unknown name raises ``ValueError``."""
        names = [names] if isinstance(names, str) else list(names)
        if not names:
            raise ValueError(f"names must name at least one objective of {list(self.objective_names)}, got none")
        keys = [self.metric_of(self.canonical(n)) for n in names]
        if len(set(keys)) != len(keys):
            raise ValueError(f"names={names!r} repeats an objective; allowed: distinct names of "
                             f"{list(self.objective_names)}")
        return ProblemColumns(self, tuple(keys))

    def known_metrics(self, names) -> tuple[str, ...]:
        """``names`` (one or several) as a tuple, each a metric or constraint name of this problem; ``ValueError``
        naming the allowed ones otherwise."""
        names = tuple([names] if isinstance(names, str) else names)
        allowed = (*self.metric_names, *self.constraint_names)
        bad = [n for n in names if n not in allowed]
        if bad:
            raise ValueError(f"unknown metric name(s) {bad} for problem {self.name!r}; allowed: {list(allowed)}")
        return names

    # -- conditions -------------------------------------------------------------------------------------------
    def with_conditions(self, **conditions) -> "Problem":
        """The same problem at another condition (e.g. ``with_conditions(m=80.0)``), checked against
        :attr:`condition_space`; names not given keep this problem's values."""
        if self.condition_space is None:
            raise ValueError(f"problem {self.name!r} has no conditions, got {sorted(conditions)}")
        c = self.condition_space.row(self.condition_space.check(conditions, 1), 0)
        return self._with_conditions({**self.conditions, **c})

    # -- references, penalty, identity ------------------------------------------------------------------------
    def reference(self, objective: str | None = None) -> ReferenceResult:
        """The reference optimum (``.x``, ``.fun``, ``.nfev``) of one objective: the global minimum over the box
        by the project's deterministic solver, the best FEASIBLE design on a constrained problem. Taken from what
        this process holds (solved before, or imported with :func:`qcar_gym.problems.store.import_references`),
        else from the package's shipped references and datasets (same fingerprint), else solved now and kept.
        Raises :class:`NoFeasibleDesign` where no design is feasible."""
        key = self.canonical(objective)
        fp = self.fingerprint()
        res = store.known_reference(fp, key)
        if res is None:
            res = store.shipped_reference(fp, key, self.design_names)
        if res is None:
            res = store.solve_reference_now(self, key)
        return store.remember_reference(fp, key, res)

    def shipped_reference_entries(self) -> dict[str, ReferenceResult]:
        """Every objective's reference solved afresh, as ``qcar reference`` writes them into a reference file
        (by default each objective's :meth:`_solve_reference`)."""
        return {k: store.solve_reference_now(self, k) for k in self.objective_names}

    def optimum(self, objective: str | None = None) -> float:
        """The reference optimum's value ``f*`` of one objective (``nan`` where no design is feasible)."""
        try:
            return float(self.reference(objective).fun)
        except NoFeasibleDesign:
            return float("nan")

    def default_penalty(self, objective: str | None = None) -> float:
        """Default weight ``P`` of the total violation in ``f + P v`` for an objective: the project's one
        exact-penalty rule (:func:`qcar_gym.problems.penalty.exact_penalty`); ``0.0`` for a box-bounded problem."""
        from qcar_gym.problems.penalty import exact_penalty

        return exact_penalty(self, self.canonical(objective))

    def fingerprint(self) -> str:
        """16 hex digits hashing :meth:`_fingerprint_payload`: equal problems hash equal; the key of every
        reference memo, shipped reference and dataset row."""
        fp = self.__dict__.get("_fingerprint")
        if fp is None:
            payload = json.dumps(self._fingerprint_payload(), sort_keys=True)
            fp = self.__dict__["_fingerprint"] = hashlib.sha256(payload.encode()).hexdigest()[:16]
        return fp

    def solver_card(self) -> dict:
        """Which solver makes the references and its version (dataset cards): the constrained reference solver
        for a problem with constraints, else the unconstrained one."""
        if self.constraint_names:
            return {"name": "qcar_gym.references.solver.constrained_reference_minimum",
                    "version": solver.CONSTRAINED_SOLVER_VERSION}
        return {"name": "qcar_gym.references.solver.reference_minimum", "version": solver.SOLVER_VERSION}

    def describe(self) -> str:
        """A one-line description (report headings): the problem and its configuration."""
        config = ", ".join(f"{k}={v!r}" for k, v in self.to_config().items())
        return f"problem {self.name}" + (f" ({config})" if config else "")

    # -- optional hooks for the layers above -----------------------------------------------------------------
    def observation(self) -> np.ndarray:
        """What a design env observes (float32 ``(k,)``, ``k >= 1``): by default the normalised condition
        (:meth:`ConditionSpace.normalise`), or ``[1.0]`` without conditions."""
        if self.condition_space is None:
            return np.ones(1, dtype=np.float32)
        c = {k: np.array([v]) for k, v in self.conditions.items()}
        return self.condition_space.normalise(c)[0]

    @property
    def observation_names(self) -> tuple[str, ...]:
        """Names of the :meth:`observation` entries."""
        return tuple(self.condition_space.names) if self.condition_space is not None else ("bias",)

    def observation_high(self) -> np.ndarray:
        """Upper bound of each :meth:`observation` entry (float32; the lower bound is 0)."""
        return np.ones(len(self.observation_names), dtype=np.float32)

    def draw_instance(self, rng: np.random.Generator) -> tuple["Problem", dict]:
        """The problem of one episode and what to report of it (``info``): ``(self, {})`` unless
        :attr:`draws_instances` (then a fresh random instance drawn from ``rng``)."""
        return self, {}

    def shared_references(self, objective: str) -> tuple[str, ...]:
        """Objectives besides ``objective`` whose references a benchmark solves once and shares with its workers and
        its report (the paper problem's ideal-point terms: its Table 1 shows ``J_mixed``); none by default."""
        return ()

    def named_designs(self) -> dict[str, np.ndarray]:
        """Designs worth showing beside an optimiser's (e.g. ``{"classic lower": x, ...}``); ``{}`` by default."""
        return {}

    def design_facts(self, x) -> dict[str, Any]:
        """JSON-serialisable facts about one design beyond its metrics and constraints, which ``qcar evaluate``
        prints (e.g. the ride problem's ``{"comfort": [labels]}``); none by default."""
        return {}

    def dataset_columns(self, objective: str) -> dict[str, float]:
        """Extra columns of a dataset row solved for ``objective`` at this problem's condition; none by default."""
        return {}

    def response_problem(self) -> "Problem":
        """The problem whose ``response(X)`` a design env renders (``self`` by default)."""
        return self

    @classmethod
    def report_section(cls, entries: list["ReportEntry"]) -> tuple[str, str, str] | None:
        """``(heading, intro, markdown table)`` of the benchmark report for the problems of this class in a sweep
        (``entries``: one per problem). The default table lists each problem's named designs, each optimiser's
        best design and the reference, with every metric and constraint."""
        from qcar_gym.problems.report_table import design_table

        return design_table(entries)


__all__ = ["NoFeasibleDesign", "Problem", "ProblemColumns", "ProblemObjective", "ReportEntry"]
