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
   exact-penalty rule pooled over the test conditions, :func:`qcar_gym.penalty.penalty_over_conditions`: exact on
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
(conditions, ``f*``, penalty) and ``<method>/seed-<k>.json`` (the curve: evaluations, per-test-condition regrets
and feasibility at each point, the final designs). A finished method file with the same definition is reused on
rerun.
"""

from __future__ import annotations

import hashlib
import json
import pathlib
import sys
import time
import traceback
from typing import Any

import numpy as np

from qcar_gym.fileio import atomic_write_text
from qcar_gym.penalty import penalty_over_conditions, penalty_rule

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
class HeldOutSet:
    """The held-out conditions of a track with their optima and the scoring function."""

    def __init__(self, spec: AmortisedSpec, master_seed: int):
        import qcar_gym

        self.spec = spec
        self.space = spec.space()
        self.base = qcar_gym.make_problem(spec.problem)
        self.objective = spec.objective if spec.objective is not None else self.base.objective_names[0]
        rng = np.random.default_rng(run_seed(master_seed, _key(spec), "test-set", 0))
        conds, optima = [], []
        draws = 0
        while len(conds) < spec.test_size:
            if draws >= MAX_DRAWS_FACTOR * spec.test_size:
                raise ValueError(f"amortised {spec.name!r}: only {len(conds)} of {draws} drawn conditions have a "
                                 f"feasible design; narrow amortised.ranges (e.g. road_class = ['A', 'B', 'C'])")
            c = self.space.row(self.space.sample(rng, 1), 0)
            draws += 1
            try:
                f = qcar_gym.reference_for(spec.problem, c, self.objective)
            except ValueError as err:
                if "no feasible design" in str(err):
                    continue
                raise
            conds.append(c)
            optima.append(float(f.fun))
        self.conditions: list[dict[str, Any]] = conds
        self.optimum = np.array(optima)
        self.columns = {k: np.array([c[k] for c in conds]) for k in self.space.names}
        self.constrained = bool(self.base.constraint_names)
        if not self.constrained:
            self.penalty = 0.0
        elif spec.penalty is not None:
            self.penalty = float(spec.penalty)
        else:
            self.penalty = penalty_over_conditions(self.base, self.objective, conds, optima)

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


# Methods -----------------------------------------------------------------------------------------------------
def _point(test: HeldOutSet, evaluations: int, X: np.ndarray) -> dict:
    r, ok = test.regret(X)
    return {"evaluations": int(evaluations), "regret": r.tolist(), "feasible": ok.tolist()}


def run_per_condition(test: HeldOutSet, method: str, budget: int, seed: int, options: dict) -> tuple[list, np.ndarray]:
    """A registered optimiser from scratch on each test condition, ``budget // len(test)`` evaluations each."""
    import optimizers

    each = budget // len(test)
    seqs = np.random.SeedSequence(seed).spawn(len(test))  # one independent stream per test condition
    best_x = np.empty((len(test), test.base.bounds.shape[0]))
    traces = []
    for i, c in enumerate(test.conditions):
        cond = {k: np.array([v]) for k, v in c.items()}

        def f(X, cond=cond):
            n = np.asarray(X).shape[0]
            return test.score(X, {k: np.repeat(v, n) for k, v in cond.items()})[0]

        res = optimizers.minimize(method, f, test.base.bounds, budget=each,
                                  seed=int(seqs[i].generate_state(1, np.uint64)[0] >> np.uint64(1)), **options)
        X = np.asarray(res.history.X, dtype=float)
        fx = np.asarray(res.history.f, dtype=float)
        traces.append((X, fx))
        best_x[i] = np.asarray(res.x, dtype=float)
    curve = []
    for frac in CURVE_FRACTIONS:
        e = max(1, int(round(frac * each)))
        Xe = np.array([X[: min(e, len(fx))][np.argmin(fx[: min(e, len(fx))])] for X, fx in traces])
        curve.append(_point(test, e * len(test), Xe))
    return curve, best_x


def run_dataset(test: HeldOutSet, spec: AmortisedSpec, seed: int, idw: bool) -> tuple[list, np.ndarray, dict]:
    """Nearest (or inverse-distance weighted) reference designs of ``K`` solved training conditions."""
    import qcar_gym

    rng = np.random.default_rng(seed)
    K = max(spec.dataset_sizes)
    train = [test.space.row(test.space.sample(rng, 1), 0) for _ in range(K)]
    designs, nfev, usable = [], [], []
    for c in train:
        try:
            r = qcar_gym.reference_for(spec.problem, c, test.objective)
            designs.append(np.asarray(r.x, dtype=float))
            nfev.append(int(r.nfev))
            usable.append(True)
        except ValueError as err:  # an infeasible condition: solved (and charged) for nothing
            if "no feasible design" not in str(err):
                raise
            designs.append(np.full(test.base.bounds.shape[0], np.nan))
            nfev.append(_infeasible_cost(test.base))
            usable.append(False)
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
        raise ValueError(f"none of the {K} dataset conditions has a feasible design")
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


def run_method(test: HeldOutSet, spec: AmortisedSpec, method: str, index: int, master_seed: int,
               out: str | pathlib.Path) -> dict:
    """Run one method for one seed index and write its file; a failure is recorded, not raised."""
    definition = method_definition(spec, method, index, master_seed)
    seed = definition["seed"]
    rec: dict = {"fingerprint": _fingerprint(definition), "definition": definition, "error": None}
    t0 = time.process_time()
    try:
        opts = spec.method_options(method)
        if method == "rl":
            curve, X = run_rl(test, spec, seed, opts)
        elif method in ("dataset", "dataset-idw"):
            curve, X, extra = run_dataset(test, spec, seed, idw=method == "dataset-idw")
            rec.update(extra)
        else:
            curve, X = run_per_condition(test, method, spec.budget, seed, opts)
        rec.update(curve=curve, designs=np.asarray(X).tolist())
    except Exception as exc:  # noqa: BLE001 - recorded, the sweep goes on
        rec["error"] = f"{type(exc).__name__}: {exc}"
        rec["traceback"] = traceback.format_exc()
    rec["cpu_s"] = time.process_time() - t0
    atomic_write_text(method_path(out, spec, method, index), json.dumps(rec, indent=1))
    return rec


def read_method(out, spec: AmortisedSpec, method: str, index: int, master_seed: int) -> dict | None:
    """The method's record when it exists and matches its definition, else ``None``."""
    p = method_path(out, spec, method, index)
    try:
        rec = json.loads(p.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None
    return rec if rec.get("fingerprint") == _fingerprint(method_definition(spec, method, index, master_seed)) else None


def run_amortised(config: ExperimentConfig, *, progress: bool = True) -> int:
    """Run every unfinished (track, method, seed index) of ``config.amortised``; returns the number of failures
    in the final records."""
    failed = 0
    for spec in config.amortised:
        pending = [(m, k) for m in spec.methods for k in range(spec.seeds)
                   if (r := read_method(config.out, spec, m, k, config.master_seed)) is None or r["error"]]
        if progress:
            print(f"qcar bench: amortised track {spec.name!r}: {len(pending)} method run(s) to do", file=sys.stderr)
        if pending:
            test = HeldOutSet(spec, config.master_seed)
            atomic_write_text(track_dir(config.out, spec) / "test_set.json", json.dumps(test.to_dict(), indent=1))
            for m, k in pending:
                rec = run_method(test, spec, m, k, config.master_seed, config.out)
                if progress:
                    print(f"  {m} seed {k}: {'failed: ' + rec['error'] if rec['error'] else 'done'} "
                          f"({rec['cpu_s']:.1f} s CPU)", file=sys.stderr)
        failed += sum(1 for m in spec.methods for k in range(spec.seeds)
                      if (r := read_method(config.out, spec, m, k, config.master_seed)) is None or r["error"])
    return failed


__all__ = ["CURVE_FRACTIONS", "HeldOutSet", "method_path", "read_method", "run_amortised", "run_method", "track_dir"]
