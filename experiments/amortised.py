"""The amortised-design track of ``qcar bench``: one policy for every condition vs optimising each from scratch.

For an :class:`~experiments.config.AmortisedSpec` the track

1. draws a fixed, seeded **test set** of ``test_size`` conditions from the spec's condition space (seed
   :func:`experiments.runner.run_seed` ``(master_seed, "amortised:<name>", "test-set", 0)``; conditions with no
   feasible design are skipped, deterministically), held out from training: the RL policy and the dataset
   baselines draw their training conditions from other seed streams, continuously, and never see the test set;
2. solves each test condition's reference optimum ``f*(c)`` (:func:`qcar_gym.reference_for`: global,
   deterministic, best FEASIBLE value);
3. scores a design ``x`` at condition ``c`` by the contextual env's penalised objective ``s(x, c) = f(x, c) +
   P v(x, c)`` (``v`` the total constraint violation; ``P`` the spec's ``penalty``, default the project's one
   exact-penalty rule pooled over the test conditions, :func:`qcar_gym.problems.penalty.penalty_over_conditions`: exact on
   its grid at every test condition), so that ``regret = s(x, c) - f*(c) >= 0`` up to the solver's accuracy;
4. runs each method for each seed index and records the test-set regrets against the TOTAL evaluations the method
   used to produce its designs (a curve):

   * ``rl``: PPO (stable-baselines3) trained on the contextual env (:class:`qcar_gym.envs.context_task.
     ContextTask`: observation = normalised condition, reward = ``-s / scale``), ``budget`` env steps in all, then
     the policy's deterministic design for each test condition (predictions; not charged); checkpoints during
     training give the curve;
   * any registered optimiser (``cmaes``, ``de``, ``random``, ...): run from scratch on each test condition with
     ``budget // test_size`` evaluations of ``s(., c)``; the curve takes every condition's best-so-far at equal
     per-condition budgets;
   * ``dataset`` / ``dataset-idw``: the reference designs of ``K`` solved training conditions (``K`` in
     ``dataset_sizes``, nested), each CHARGED the solver's evaluations (``nfev``); the design proposed for a test
     condition is the nearest solved one in normalised condition coordinates (``dataset``) or the inverse-distance
     weighted mean of the 3 nearest (``dataset-idw``, in normalised design coordinates).

Files (below ``<out>/amortised/<name>/``, each written atomically, the method's ``.json`` last): ``test_set.json``
(conditions, ``f*``, penalty, and the definition they depend on) and ``<method>/seed-<k>.json`` (the curve:
evaluations, per-test-condition regrets and feasibility at each point, the final designs). A finished method file
with the same definition is reused on rerun, and so is a test set with the same definition.

``qcar bench --jobs N`` runs the track's independent pieces (:class:`Piece`) on the main sweep's pool of ``N``
spawned worker processes: the test set's reference solves (each round of candidates at once), then every
per-condition optimiser run, every dataset baseline's training-condition solve and every ``rl`` run of the pending
methods. Each piece is deterministic with its own seed and the method files are assembled in a fixed order, so
the results are the same for any ``N``.
"""

from __future__ import annotations

import hashlib
import json
import pathlib
import sys
import time
import traceback
from dataclasses import dataclass
from typing import Any

import numpy as np

from qcar_gym.utils.fileio import atomic_write_text
from qcar_gym.problems.penalty import penalty_over_conditions, penalty_rule

from .config import AmortisedSpec, ExperimentConfig
from .runner import run_seed

#: Checkpoints of the RL / per-condition curves: fractions of the budget (geometric, the last the whole budget).
CURVE_FRACTIONS: tuple[float, ...] = (1 / 16, 1 / 8, 1 / 4, 1 / 2, 1.0)
#: Test-set candidates drawn per needed condition before giving up on finding feasible ones.
MAX_DRAWS_FACTOR = 4


def _key(spec: AmortisedSpec) -> str:
    return f"amortised:{spec.name}"


def track_dir(out: str | pathlib.Path, spec: AmortisedSpec) -> pathlib.Path:
    return pathlib.Path(out) / "amortised" / spec.name


# The test set ------------------------------------------------------------------------------------------------
def solve_condition(problem: str, condition: dict[str, Any], objective: str) -> dict:
    """The reference optimum of ``problem`` at one condition as plain data ``{"fun", "x", "nfev"}``, or
    ``{"infeasible": True}`` where no design is feasible (:func:`qcar_gym.reference_for`; other errors raise)."""
    import qcar_gym

    try:
        r = qcar_gym.reference_for(problem, condition, objective)
    except ValueError as err:
        if "no feasible design" in str(err):
            return {"infeasible": True}
        raise
    return {"fun": float(r.fun), "x": [float(v) for v in np.asarray(r.x, dtype=float)], "nfev": int(r.nfev)}


def held_out_rounds(spec: AmortisedSpec, master_seed: int):
    """The held-out conditions, drawn and solved in rounds: a generator that yields each round's candidates
    (conditions drawn one by one from the test-set seed stream, as many as are still needed), receives their
    :func:`solve_condition` results (``send``) and returns ``(conditions, optima)`` (``StopIteration.value``),
    those without a feasible design skipped. It takes exactly the conditions a one-by-one loop would: a round
    cannot accept more candidates than it draws."""
    space = spec.space()
    rng = np.random.default_rng(run_seed(master_seed, _key(spec), "test-set", 0))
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


class HeldOutSet:
    """The held-out conditions of a track with their optima and the scoring function.

    ``HeldOutSet(spec, master_seed)`` draws and solves them in this process (:func:`draw_test_set`);
    ``conditions=`` and ``optima=`` give them solved (the penalty is then computed), ``saved=`` (a
    :meth:`to_dict`) rebuilds one without computing anything.
    """

    def __init__(self, spec: AmortisedSpec, master_seed: int | None = None, *, conditions: list | None = None,
                 optima: list | None = None, saved: dict | None = None):
        import qcar_gym

        self.spec = spec
        self.space = spec.space()
        self.base = qcar_gym.make_problem(spec.problem)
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
        """The track's objective: the spec's, or its problem's default."""
        import qcar_gym

        return spec.objective if spec.objective is not None else qcar_gym.make_problem(spec.problem).objective_names[0]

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


# Pieces: the independent, deterministic units of work the pool runs ---------------------------------------------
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
_PIECE_ORDER = {"rl": 0, "solve": 1, "optimise": 2}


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
                curve, X = run_rl(test, piece.spec, piece.seed, opts)
                out = {"curve": curve, "designs": np.asarray(X).tolist()}
            else:
                raise ValueError(f"unknown piece kind {piece.kind!r}")
        out["error"] = None
    except Exception as exc:  # noqa: BLE001 - recorded in the method's file, the track goes on
        out = {"error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}
    out["cpu_s"] = time.process_time() - t0
    return out


def _piece_failure(piece: Piece, out_dir, exc: BaseException, tb: str | None) -> dict:
    """The result of a piece whose worker died (or could not send its result back)."""
    return {"error": f"{type(exc).__name__}: {exc}",
            "traceback": tb if tb is not None else "".join(traceback.format_exception(exc)), "cpu_s": 0.0}


# Methods -----------------------------------------------------------------------------------------------------
def _point(test: HeldOutSet, evaluations: int, X: np.ndarray) -> dict:
    r, ok = test.regret(X)
    return {"evaluations": int(evaluations), "regret": r.tolist(), "feasible": ok.tolist()}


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
        curve.append(_point(test, e * len(test), Xe))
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
        curve.append(_point(test, sum(nfev[:k]), X))
    if X is None:
        raise ValueError(f"none of the {len(train)} dataset conditions has a feasible design")
    return curve, X, {"train_conditions": train, "solver_nfev": nfev}


def _infeasible_cost(base) -> int:
    """Evaluations the constrained solver spends before finding no feasible grid point: its ``11^d`` grid."""
    return 11 ** base.bounds.shape[0]


def run_rl(test: HeldOutSet, spec: AmortisedSpec, seed: int, options: dict) -> tuple[list, np.ndarray]:
    """PPO on the contextual env for ``budget`` env steps; the deterministic policy's designs at checkpoints."""
    try:
        import stable_baselines3  # noqa: F401
        import torch  # noqa: F401
    except ImportError as exc:
        raise ImportError(f"the amortised 'rl' method needs the rl extra: pip install \"qcar-gym[rl]\" ({exc})") from None
    from optimizers.rl import _torch_sandbox

    with _torch_sandbox():
        return _run_rl(test, spec, seed, options)


def _run_rl(test: HeldOutSet, spec: AmortisedSpec, seed: int, options: dict) -> tuple[list, np.ndarray]:
    from stable_baselines3 import PPO

    from qcar_gym.envs.context_task import ContextTask
    from qcar_gym.envs.spaces import action_to_design

    n_envs = int(options.get("n_envs", 16))
    rollouts = int(options.get("rollouts", 32))
    n_steps = max(1, spec.budget // (n_envs * rollouts))
    per_update = n_envs * n_steps
    updates = spec.budget // per_update
    task = ContextTask(spec.problem, test.objective, condition_distribution=test.space, penalty=test.penalty)
    sb3_seed = seed % 2**32  # SB3 / torch take 32-bit seeds
    env = _ContextVecEnv(task, n_envs, seed)
    model = PPO("MlpPolicy", env, n_steps=n_steps, batch_size=max(2, per_update // 4), seed=sb3_seed, verbose=0,
                learning_rate=float(options.get("learning_rate", 3e-3)), n_epochs=int(options.get("n_epochs", 10)),
                gamma=0.0, gae_lambda=1.0, device="cpu",
                policy_kwargs={"net_arch": list(options.get("net_arch", (64, 64))),
                               "log_std_init": float(options.get("log_std_init", -0.5))})
    obs_test = test.space.normalise(test.columns)
    marks = sorted({max(1, int(round(fr * updates))) for fr in CURVE_FRACTIONS})
    curve, done, X = [], 0, None
    for mark in marks:
        model.learn(total_timesteps=(mark - done) * per_update, reset_num_timesteps=done == 0)
        done = mark
        A, _ = model.predict(obs_test, deterministic=True)
        X = action_to_design(np.clip(np.asarray(A, dtype=float), -1, 1), test.base.bounds, batched=True)
        curve.append(_point(test, done * per_update, X))
    return curve, X


def _context_vecenv_class():
    from stable_baselines3.common.vec_env import VecEnv

    class ContextVecEnv(VecEnv):
        """SB3 ``VecEnv`` over :class:`~qcar_gym.envs.context_task.ContextTask`: one-step episodes, each env
        drawing its condition from a seeded generator; one batched per-row evaluation per step."""

        render_mode = None

        def __init__(self, task, num_envs: int, seed: int):
            self.task = task
            self.rng = np.random.default_rng(seed)
            from qcar_gym.envs.spaces import action_space

            super().__init__(num_envs, task.observation_space, action_space(task.bounds.shape[0]))
            self.action_space.seed(seed % 2**32)
            self._conds = [task.draw(self.rng) for _ in range(num_envs)]
            self._actions = None

        def reset(self):
            self._conds = [self.task.draw(self.rng) for _ in range(self.num_envs)]
            return self.task.observe(self._conds)

        def step_async(self, actions):
            self._actions = np.clip(np.asarray(actions, dtype=float), -1.0, 1.0)

        def step_wait(self):
            out = self.task.outcome(self._actions, self._conds)
            scale = self._scale(out.rewards)
            rewards = (out.rewards / scale).astype(np.float32)
            terminal = self.task.observe(self._conds)
            self._conds = [self.task.draw(self.rng) for _ in range(self.num_envs)]
            obs = self.task.observe(self._conds)
            infos = [{"terminal_observation": terminal[i], "TimeLimit.truncated": False} for i in range(self.num_envs)]
            return obs, rewards, np.ones(self.num_envs, bool), infos

        def _scale(self, rewards):
            if not hasattr(self, "scale"):
                med = float(np.median(np.abs(rewards)))
                self.scale = med if med > 0 else 1.0
            return self.scale

        def close(self):
            pass

        def get_attr(self, attr_name, indices=None):
            return [getattr(self, attr_name)] * len(self._idx(indices))

        def set_attr(self, attr_name, value, indices=None):
            setattr(self, attr_name, value)

        def env_method(self, method_name, *args, indices=None, **kwargs):
            return [getattr(self, method_name)(*args, **kwargs) for _ in self._idx(indices)]

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * len(self._idx(indices))

        def _idx(self, indices):
            if indices is None:
                return range(self.num_envs)
            return [indices] if isinstance(indices, int) else list(indices)

    return ContextVecEnv


def _ContextVecEnv(task, num_envs: int, seed: int):
    """The SB3 ``VecEnv`` over the contextual task (its class is built on first use: SB3 is the ``rl`` extra)."""
    return _context_vecenv_class()(task, num_envs, seed)


# The track -------------------------------------------------------------------------------------------------------
def method_definition(spec: AmortisedSpec, method: str, index: int, master_seed: int) -> dict:
    d = {"track": spec.to_dict(), "method": method, "seed_index": index, "master_seed": master_seed,
         "seed": run_seed(master_seed, _key(spec), method, index)}
    if spec.penalty is None:  # the default penalty's rule scores the records: another rule, another result
        d["penalty_rule"] = penalty_rule()
    return d


def _fingerprint(definition: dict) -> str:
    return hashlib.sha256(json.dumps(definition, sort_keys=True).encode()).hexdigest()[:16]


def method_path(out: str | pathlib.Path, spec: AmortisedSpec, method: str, index: int) -> pathlib.Path:
    return track_dir(out, spec) / method / f"seed-{index:03d}.json"


def finish_method(test: HeldOutSet, spec: AmortisedSpec, method: str, index: int, master_seed: int,
                  out: str | pathlib.Path, pieces: list[Piece], results: dict[int, dict]) -> dict:
    """Assemble one method run from its pieces' results (by ``part``) and write its file (atomically); a failed
    piece fails the method (its error and traceback are recorded)."""
    definition = method_definition(spec, method, index, master_seed)
    rec: dict = {"fingerprint": _fingerprint(definition), "definition": definition, "error": None}
    t0 = time.process_time()
    ordered = [results[p.part] for p in sorted(pieces, key=lambda p: p.part)]
    bad = next((r for r in ordered if r["error"] is not None), None)
    try:
        if bad is not None:
            rec["error"], rec["traceback"] = bad["error"], bad.get("traceback")
        elif method == "rl":
            rec.update(curve=ordered[0]["curve"], designs=ordered[0]["designs"])
        elif method in ("dataset", "dataset-idw"):
            train = [p.condition for p in sorted(pieces, key=lambda p: p.part)]
            curve, X, extra = dataset_curve(test, spec, train, ordered, idw=method == "dataset-idw")
            rec.update(curve=curve, designs=np.asarray(X).tolist(), **extra)
        else:
            curve, X = per_condition_curve(test, spec.budget // len(test), ordered)
            rec.update(curve=curve, designs=np.asarray(X).tolist())
    except Exception as exc:  # noqa: BLE001 - recorded, the sweep goes on
        rec["error"] = f"{type(exc).__name__}: {exc}"
        rec["traceback"] = traceback.format_exc()
    # CPU time of the method: its pieces (in whichever process ran them) and the assembly here
    rec["cpu_s"] = sum(r["cpu_s"] for r in ordered) + time.process_time() - t0
    atomic_write_text(method_path(out, spec, method, index), json.dumps(rec, indent=1))
    return rec


def run_method(test: HeldOutSet, spec: AmortisedSpec, method: str, index: int, master_seed: int,
               out: str | pathlib.Path) -> dict:
    """Run one method for one seed index in this process and write its file; a failure is recorded, not raised."""
    pieces = method_pieces(test, spec, method, index, master_seed)
    return finish_method(test, spec, method, index, master_seed, out, pieces,
                         {p.part: execute_piece(p) for p in pieces})


def read_method(out, spec: AmortisedSpec, method: str, index: int, master_seed: int) -> dict | None:
    """The method's record when it exists and matches its definition, else ``None``."""
    p = method_path(out, spec, method, index)
    try:
        rec = json.loads(p.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None
    return rec if rec.get("fingerprint") == _fingerprint(method_definition(spec, method, index, master_seed)) else None


def _saved_test_set(spec: AmortisedSpec, master_seed: int, out) -> HeldOutSet | None:
    """The track's saved test set when its definition matches (so a resumed track does not solve it again)."""
    try:
        data = json.loads((track_dir(out, spec) / "test_set.json").read_text())
        if data.get("fingerprint") != _fingerprint(held_out_definition(spec, master_seed)):
            return None
        return HeldOutSet(spec, saved=data)
    except (FileNotFoundError, json.JSONDecodeError, KeyError, TypeError, ValueError):
        return None


class _Track:
    """One track's pending work fed to the pool in stages: the test set's rounds of candidate solves (unless a
    saved test set is reused), then every piece of the pending methods; each method's file is written as soon
    as its last piece is back."""

    def __init__(self, spec: AmortisedSpec, master_seed: int, out: pathlib.Path, pending: list, progress: bool):
        self.spec, self.master_seed, self.out, self.pending, self.progress = spec, master_seed, out, pending, progress
        self.test = _saved_test_set(spec, master_seed, out)
        self.rounds = None if self.test is not None else held_out_rounds(spec, master_seed)
        self.batch: list[dict] | None = None  # the round being solved
        self.solved: dict[int, dict] = {}
        self.plan: dict[tuple[str, int], list[Piece]] | None = None
        self.results: dict[tuple[str, int], dict[int, dict]] = {}
        self._objective = HeldOutSet.objective_of(spec)

    def feed(self) -> list[Piece]:
        """The next stage's pieces once the current one is complete (``[]`` while results are outstanding)."""
        if self.test is None:
            if self.batch is None:  # the first round
                self.batch = next(self.rounds)
            elif len(self.solved) < len(self.batch):
                return []
            else:  # a round is complete: its results decide the next round, or the test set is done
                try:
                    self.batch = self.rounds.send([self.solved[j] for j in range(len(self.batch))])
                except StopIteration as stop:
                    self._held_out(*stop.value)
                    return self.feed()
            self.solved = {}
            return [Piece("solve", self.spec, "", -1, j, 0, self._objective, condition=c)
                    for j, c in enumerate(self.batch)]
        if self.plan is None:
            self.plan = {(m, k): method_pieces(self.test, self.spec, m, k, self.master_seed) for m, k in self.pending}
            self.results = {key: {} for key in self.plan}
            return sorted((p for ps in self.plan.values() for p in ps), key=lambda p: _PIECE_ORDER.get(p.kind, 9))
        return []

    def _held_out(self, conditions: list, optima: list) -> None:
        self.test = HeldOutSet(self.spec, conditions=conditions, optima=optima)
        saved = {**self.test.to_dict(), "definition": held_out_definition(self.spec, self.master_seed)}
        saved["fingerprint"] = _fingerprint(saved["definition"])
        atomic_write_text(track_dir(self.out, self.spec) / "test_set.json", json.dumps(saved, indent=1))

    def take(self, piece: Piece, res: dict) -> None:
        """One piece's result."""
        if piece.index < 0:  # a test-set candidate
            if res["error"] is not None:  # the track cannot go on without its test set
                raise RuntimeError(f"amortised {self.spec.name!r}: the reference optimum of test-set candidate "
                                   f"{piece.condition} failed: {res['error']}\n{res.get('traceback', '')}")
            self.solved[piece.part] = res
            return
        key = (piece.method, piece.index)
        self.results[key][piece.part] = res
        if len(self.results[key]) == len(self.plan[key]):
            rec = finish_method(self.test, self.spec, *key, self.master_seed, self.out, self.plan[key],
                                self.results[key])
            if self.progress:
                print(f"  {key[0]} seed {key[1]}: {'failed: ' + rec['error'] if rec['error'] else 'done'} "
                      f"({rec['cpu_s']:.1f} s CPU)", file=sys.stderr)


def run_amortised(config: ExperimentConfig, *, progress: bool = True, jobs: int = 1) -> int:
    """Run every unfinished (track, method, seed index) of ``config.amortised``; returns the number of failures
    in the final records.

    The independent pieces (:class:`Piece`: the test set's reference solves, a round of candidates at a time;
    then every per-condition optimiser run, every dataset baseline's reference solve and every ``rl`` run of the
    pending methods) run on ``jobs`` spawned worker processes, the main sweep's pool
    (:func:`experiments.runner._iter_local`, one pool per track fed stage by stage); a method's file is written
    as soon as its last piece is back. Every piece has its own seed and the files are assembled in a fixed
    order, so they are the same for any ``jobs``. On Ctrl-C / SIGTERM the running pieces are ended and the
    methods already written are kept (a rerun resumes from them, and reuses the saved test set when its
    definition matches).
    """
    from .runner import _iter_local

    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be a positive integer, got {jobs!r}")
    out = pathlib.Path(config.out)
    failed = 0
    for spec in config.amortised:
        pending = [(m, k) for m in spec.methods for k in range(spec.seeds)
                   if (r := read_method(config.out, spec, m, k, config.master_seed)) is None or r["error"]]
        if progress:
            print(f"qcar bench: amortised track {spec.name!r}: {len(pending)} method run(s) to do", file=sys.stderr)
        if pending:
            track = _Track(spec, config.master_seed, out, pending, progress)
            it = _iter_local([], out, jobs, fn=execute_piece, on_failure=_piece_failure, feed=track.feed)
            try:
                for piece, res in it:
                    track.take(piece, res)
            finally:  # also after Ctrl-C / SIGTERM: end the workers; the methods written so far are kept
                it.close()
        failed += sum(1 for m in spec.methods for k in range(spec.seeds)
                      if (r := read_method(config.out, spec, m, k, config.master_seed)) is None or r["error"])
    return failed


__all__ = ["CURVE_FRACTIONS", "HeldOutSet", "Piece", "draw_test_set", "execute_piece", "finish_method",
           "held_out_definition", "held_out_rounds", "method_path", "method_pieces", "read_method", "run_amortised",
           "run_method", "solve_condition", "track_dir"]
