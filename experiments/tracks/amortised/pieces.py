"""The pieces of an amortised track: independent, deterministic units of work (a reference solve, one optimiser
run at one test condition, a whole PPO run) that the pool runs, and how a method's curve is built from them."""

from __future__ import annotations

import time
import traceback
from dataclasses import dataclass

import numpy as np

from experiments.config.amortised import AmortisedSpec
from experiments.tracks.amortised.held_out import (CURVE_FRACTIONS, HeldOutSet, curve_point, method_definition,
                                                   solve_condition)

@dataclass(frozen=True)
class Piece:
    """One independent piece of an amortised track, run by :func:`execute_piece` (in a worker of the sweep's
    pool or in this process): its result depends only on its fields, so any number of jobs gives the same.

    Attributes
    ----------
    kind : str
        ``"solve"`` (a reference optimum: a test-set candidate or a dataset baseline's training condition),
        ``"optimise"`` (one optimiser run from scratch at one test condition) or ``"rl"`` (a whole PPO run).
    spec : AmortisedSpec
    method : str
        The method the piece belongs to (``""`` for the test set).
    index : int
        The method's seed index (-1 for the test set).
    part : int
        Position of the piece in its method: the test condition (``optimise``), the training or candidate
        condition (``solve``); 0 for ``rl``.
    seed : int
        The piece's own seed (the optimiser's, or the PPO run's).
    objective : str
    condition : dict, optional
        The condition a ``solve`` piece solves.
    test : dict, optional
        The test set (:meth:`HeldOutSet.to_dict`) an ``optimise`` / ``rl`` piece scores against.
    """

    kind: str
    spec: AmortisedSpec
    method: str
    index: int
    part: int
    seed: int
    objective: str
    condition: dict | None = None
    test: dict | None = None


#: Order of the pieces in the pool's queue (longest first, so the pool ends together; results do not depend on it).
PIECE_ORDER = {"rl": 0, "solve": 1, "optimise": 2}


def execute_piece(piece: Piece, out_dir=None) -> dict:
    """Run one piece; never raises on its failure: the result then holds ``"error"`` and ``"traceback"``.

    Results: ``solve`` -- :func:`solve_condition`'s dict; ``optimise`` -- ``{"X" (nfev, 4), "f" (nfev,), "x"
    (4,)}`` (the optimiser's history and best design); ``rl`` -- ``{"curve", "designs"}``. Each has ``"cpu_s"``
    (CPU seconds of the piece in its process) and ``"error"`` (``None`` on success).
    """
    t0 = time.process_time()
    try:
        if piece.kind == "solve":
            out = solve_condition(piece.spec.problem, piece.condition, piece.objective)
        else:
            test = HeldOutSet(piece.spec, saved=piece.test)
            opts = piece.spec.method_options(piece.method)
            if piece.kind == "optimise":
                out = _optimise_one(test, piece.method, piece.spec.budget // len(test), piece.part, piece.seed, opts)
            elif piece.kind == "rl":
                from experiments.tracks.amortised.rl import run_rl

                curve, X = run_rl(test, piece.spec, piece.seed, opts)
                out = {"curve": curve, "designs": np.asarray(X).tolist()}
            else:
                raise ValueError(f"unknown piece kind {piece.kind!r}")
        out["error"] = None
    except Exception as exc:  # noqa: BLE001 - recorded in the method's file, the track goes on
        out = {"error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}
    out["cpu_s"] = time.process_time() - t0
    return out


def piece_failure(piece: Piece, out_dir, exc: BaseException, tb: str | None) -> dict:
    """The result of a piece whose worker died (or could not send its result back)."""
    return {"error": f"{type(exc).__name__}: {exc}",
            "traceback": tb if tb is not None else "".join(traceback.format_exception(exc)), "cpu_s": 0.0}


# Methods -----------------------------------------------------------------------------------------------------
def _optimise_one(test: HeldOutSet, method: str, each: int, i: int, seed: int, options: dict) -> dict:
    """A registered optimiser from scratch on test condition ``i`` with ``each`` evaluations of ``s(., c_i)``."""
    import optimizers

    cond = {k: np.array([v]) for k, v in test.conditions[i].items()}

    def f(X):
        n = np.asarray(X).shape[0]
        return test.score(X, {k: np.repeat(v, n) for k, v in cond.items()})[0]

    res = optimizers.minimize(method, f, test.base.bounds, budget=each, seed=seed, **options)
    return {"X": np.asarray(res.history.X, dtype=float), "f": np.asarray(res.history.f, dtype=float),
            "x": np.asarray(res.x, dtype=float)}


def method_pieces(test: HeldOutSet, spec: AmortisedSpec, method: str, index: int, master_seed: int) -> list[Piece]:
    """The pieces of one method run: ``rl`` one; a registered optimiser one per test condition (each its own
    seed stream, ``SeedSequence(seed).spawn``); ``dataset`` / ``dataset-idw`` one reference solve per training
    condition (``K = max(dataset_sizes)`` drawn from ``default_rng(seed)``)."""
    seed = method_definition(spec, method, index, master_seed)["seed"]
    saved = test.to_dict()
    if method == "rl":
        return [Piece("rl", spec, method, index, 0, seed, test.objective, test=saved)]
    if method in ("dataset", "dataset-idw"):
        rng = np.random.default_rng(seed)
        train = [test.space.row(test.space.sample(rng, 1), 0) for _ in range(max(spec.dataset_sizes))]
        return [Piece("solve", spec, method, index, j, seed, test.objective, condition=c) for j, c in enumerate(train)]
    seqs = np.random.SeedSequence(seed).spawn(len(test))  # one independent stream per test condition
    return [Piece("optimise", spec, method, index, i, int(seqs[i].generate_state(1, np.uint64)[0] >> np.uint64(1)),
                  test.objective, test=saved) for i in range(len(test))]


def per_condition_curve(test: HeldOutSet, each: int, traces: list[dict]) -> tuple[list, np.ndarray]:
    """The curve of per-condition runs (their histories in test-condition order): every condition's best so far
    at equal per-condition budgets :data:`CURVE_FRACTIONS` of ``each``; and the final designs."""
    curve = []
    for frac in CURVE_FRACTIONS:
        e = max(1, int(round(frac * each)))
        Xe = np.array([t["X"][: min(e, len(t["f"]))][np.argmin(t["f"][: min(e, len(t["f"]))])] for t in traces])
        curve.append(curve_point(test, e * len(test), Xe))
    return curve, np.array([t["x"] for t in traces])


def dataset_curve(test: HeldOutSet, spec: AmortisedSpec, train: list[dict], solved: list[dict], idw: bool
                  ) -> tuple[list, np.ndarray, dict]:
    """Nearest (or inverse-distance weighted) reference designs of the ``K`` solved training conditions, for
    each nested size of ``dataset_sizes``, each charged the solver's evaluations (an infeasible condition:
    solved, and charged, for nothing)."""
    d_ = test.base.bounds.shape[0]
    designs = [np.full(d_, np.nan) if r.get("infeasible") else np.asarray(r["x"], dtype=float) for r in solved]
    nfev = [_infeasible_cost(test.base) if r.get("infeasible") else int(r["nfev"]) for r in solved]
    usable = [not r.get("infeasible") for r in solved]
    U_train = test.space.normalise({k: np.array([c[k] for c in train]) for k in test.space.names}).astype(float)
    U_test = test.space.normalise(test.columns).astype(float)
    lo, span = test.base.bounds[:, 0], np.ptp(test.base.bounds, axis=1)
    curve, X = [], None
    for k in spec.dataset_sizes:
        ok = np.flatnonzero(np.array(usable[:k]))
        if ok.size == 0:
            continue
        d = np.linalg.norm(U_test[:, None, :] - U_train[None, ok, :], axis=2)  # (test, k)
        D = np.array(designs)[ok]
        if not idw:
            X = D[np.argmin(d, axis=1)]
        else:
            near = np.argsort(d, axis=1)[:, :3]
            w = 1.0 / np.maximum(np.take_along_axis(d, near, axis=1), 1e-12)
            Un = (D[near] - lo) / span  # (test, 3, 4) normalised designs
            X = lo + span * (w[:, :, None] * Un).sum(axis=1) / w.sum(axis=1, keepdims=True)
            X = np.clip(X, test.base.bounds[:, 0], test.base.bounds[:, 1])
        curve.append(curve_point(test, sum(nfev[:k]), X))
    if X is None:
        raise ValueError(f"none of the {len(train)} training conditions drawn has a feasible design "
                         f"(dataset_sizes = {list(spec.dataset_sizes)}): a larger dataset size draws more")
    return curve, X, {"train_conditions": train, "solver_nfev": nfev}


def _infeasible_cost(base) -> int:
    """Evaluations the constrained solver spends before finding no feasible grid point: its ``11^d`` grid."""
    return 11 ** base.bounds.shape[0]


__all__ = ["PIECE_ORDER", "Piece", "dataset_curve", "execute_piece",
           "method_pieces", "per_condition_curve", "piece_failure"]
