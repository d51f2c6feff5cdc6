"""The RL control track: every (task, agent, seed index) of a control config, one run each.

A run trains its agent (a stable-baselines3 algorithm, or any SB3-like class) on
:class:`qcar_gym.envs.sb3.ControlVecEnv` for ``steps`` env-steps inside :func:`optimizers.rl.torch_sandbox`, and at
``checkpoints`` equally spaced points evaluates its deterministic policy on ``eval_episodes`` held-out seeded
roads: one episode of ``T`` steps per sub-env of a :class:`~qcar_gym.envs.control.SeatSuspensionControlVectorEnv`
reset with :func:`evaluation_seed`, so every agent, seed, checkpoint and the report's baselines drive the SAME
roads (the road noise does not depend on the actions).

Seeds: a run's seed is :func:`~experiments.infra.seeds.run_seed` ``(master_seed, task, agent, index)``; the
algorithm and its training env get it modulo ``2**32`` (SB3 takes 32-bit seeds). The evaluation seed is at least
``2**32``, so no training env is ever seeded with it.

The gap closed of an evaluation is ``mean_i (R_i - R_passive,i) / (R_ref - R_passive)``: the numerator paired on the
same roads (the passive car's returns on them, computed in the run), the denominator exact (:func:`references`).

A run's record row holds :data:`SUMMARY_COLUMNS`; its trace one row per checkpoint of :data:`TRACE_KEYS`.
"""

from __future__ import annotations

import math
import pathlib
import time
import traceback
from dataclasses import dataclass

import numpy as np

from experiments.config.control import AgentSpec, ControlConfig, TaskSpec, resolve_algorithm
from experiments.infra.records import write_run_files
from experiments.infra.seeds import fingerprint, run_seed, stable_int
from experiments.infra.sweep import RunTrack

SUMMARY_COLUMNS = ("task", "actuator", "observation", "agent", "algorithm", "seed_index", "seed", "steps",
                   "return_mean", "return_se", "reference", "gap_closed", "gap_se", "saturation", "rattle",
                   "road_holding", "stop_fraction", "lift_fraction", "wall_s", "error")
TRACE_KEYS = ("steps", "return_mean", "return_se", "gap_closed", "gap_se", "saturation")
#: An action within this of +-1 counts as a decision at the actuator's limit (``u_max``, ``c_min`` or ``c_max``).
SATURATION_TOL = 1e-6
#: Seeds below this go to SB3 and the training envs; evaluation seeds are at least this.
SB3_SEED_RANGE = 2**32
#: Expected wall time per env-step relative to PPO (off-policy: one gradient step per env step of one sub-env).
EXPECTED_COST: dict[str, float] = {"sac": 10.0, "td3": 7.0, "ddpg": 6.0}


def evaluation_seed(master_seed: int) -> int:
    """Seed of the held-out roads of every run and baseline of a config: ``2**32`` plus 32 bits of
    ``SeedSequence(master_seed, spawn_key=(h("evaluation"),))`` (a key no run seed has; above every SB3 seed)."""
    ss = np.random.SeedSequence(master_seed, spawn_key=(stable_int("evaluation"),))
    return SB3_SEED_RANGE + int(ss.generate_state(1, dtype=np.uint32)[0])


@dataclass(frozen=True)
class ControlRun:
    """One run: a task, an agent, a seed index with its derived seed, the budget and the evaluation settings."""

    task: TaskSpec
    agent: AgentSpec
    seed_index: int
    seed: int
    steps: int
    checkpoints: int
    eval_episodes: int
    eval_seed: int

    @property
    def stem(self) -> pathlib.PurePosixPath:
        return pathlib.PurePosixPath(self.task.name, self.agent.name, f"seed-{self.seed_index:03d}")

    @property
    def definition(self) -> dict:
        return {"task": self.task.to_dict(), "agent": self.agent.to_dict(), "seed_index": self.seed_index,
                "seed": self.seed, "steps": self.steps, "checkpoints": self.checkpoints,
                "eval_episodes": self.eval_episodes, "eval_seed": self.eval_seed}

    @property
    def fingerprint(self) -> str:
        return fingerprint(self.definition)


def plan_control_runs(config: ControlConfig) -> list[ControlRun]:
    """Every run, task-major, then agent, then seed index."""
    ev = evaluation_seed(config.master_seed)
    return [ControlRun(t, a, k, run_seed(config.master_seed, t.name, a.name, k), config.steps, config.checkpoints,
                       config.eval_episodes, ev)
            for t in config.tasks for a in config.agents for k in range(config.seeds)]


def row_template(run: ControlRun) -> dict:
    row = dict.fromkeys(SUMMARY_COLUMNS)
    kw = run.task.kwargs()
    row.update(task=run.task.name, actuator=kw.get("actuator", "suspension"), observation=kw.get("observation",
               "state"), agent=run.agent.name, algorithm=run.agent.algorithm, seed_index=run.seed_index,
               seed=run.seed)
    return row


# Evaluation on the held-out roads ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Evaluation:
    """One policy on the held-out roads: episode returns ``(E,)``; the fraction of decisions at an actuator limit;
    the ride problem's constraint margins over every step, ``rattle = 3 SD_rms - s_max`` [m] and ``road_holding =
    DTL_rms - 1/3`` (``<= 0``: within them); the fractions of steps with ``|SD| > s_max`` (the suspension would
    hit its stops) and with ``DTL < -1`` (the tyre would lift off)."""

    returns: np.ndarray
    saturation: float
    rattle: float
    road_holding: float
    stop_fraction: float
    lift_fraction: float

    @property
    def mean(self) -> float:
        return float(self.returns.mean())

    @property
    def se(self) -> float:
        """Standard error of :attr:`mean` (``std / sqrt(E)``)."""
        return float(self.returns.std(ddof=1) / math.sqrt(self.returns.size))


def evaluate(act, envs, seed: int) -> Evaluation:
    """Run ``act(obs) -> actions (n, 1)`` (with ``act.reset(n)`` first where it has one) for one episode on every
    sub-env of ``envs`` (a :class:`~qcar_gym.envs.control.SeatSuspensionControlVectorEnv`) reset with ``seed``.
    Raises ``ValueError`` for actions of another size, outside ``[-1, 1]`` or not finite."""
    obs, _ = envs.reset(seed=seed)
    n, setup = envs.num_envs, envs.setup
    if callable(getattr(act, "reset", None)):
        act.reset(n)
    total = np.zeros(n)
    at_limit = stops = lifts = 0
    sd2 = dtl2 = 0.0
    for _ in range(setup.T):
        a = np.asarray(act(obs))
        if a.size != n:
            raise ValueError(f"the policy gave actions of shape {a.shape} for {n} observations; expected ({n}, 1)")
        a = a.reshape(n, 1)
        at_limit += int(np.count_nonzero(np.abs(a) >= 1.0 - SATURATION_TOL))
        obs, reward, _, _, info = envs.step(a)
        total += reward
        sd, dtl = info["SD"], info["DTL"]
        sd2 += float(sd @ sd)
        dtl2 += float(dtl @ dtl)
        stops += int(np.count_nonzero(np.abs(sd) > setup.s_max))
        lifts += int(np.count_nonzero(dtl < -1.0))
    N = n * setup.T
    return Evaluation(returns=total, saturation=at_limit / N, rattle=3.0 * math.sqrt(sd2 / N) - setup.s_max,
                      road_holding=math.sqrt(dtl2 / N) - 1.0 / 3.0, stop_fraction=stops / N, lift_fraction=lifts / N)


@dataclass(frozen=True)
class References:
    """Exact expected episode returns of a task (``T`` steps from the passive stationary start; minus the expected
    cost), all from :mod:`qcar_gym.control.riccati`: the passive car; the stationary ``controller`` law (``"LQR"``
    with the state, ``"LQG"`` with the sensors: the DARE gain, with the episode's time-varying Kalman filter),
    unclipped; the episode's optimum (finite-horizon LQR, or finite-horizon LQG with the sensors); and
    ``stationary_T`` = ``-T`` x the law's stationary cost per step, the long-run rate (NOT an episode's
    expectation: the episode starts from the passive car's law). ``bound``: the semi-active damper, for which the
    controller and optimum are of an unconstrained active force in its place (bounds, not policies it can play)."""

    controller: str
    passive: float
    controlled: float
    optimum: float
    stationary_T: float
    bound: bool


def references(setup) -> References:
    """The exact references of a :class:`~qcar_gym.control.setup.ControlSetup` at its nominal plant."""
    from qcar_gym.control.riccati import (finite_horizon_lqg, finite_horizon_lqr, kalman_gains, linear_feedback_cost,
                                          lq_model, lqg, lqg_cost, lqr)

    lq = lq_model(setup.nominal_plant, setup.sensor_noise)
    sol, T = lqr(lq), setup.T
    passive = -linear_feedback_cost(lq, np.zeros_like(sol.K), T)
    if setup.observation == "sensors":
        return References("LQG", passive, -lqg_cost(lq, sol.K, kalman_gains(lq, T).L, T), -finite_horizon_lqg(lq, T),
                          -T * lqg(lq).average_cost, setup.semi_active)
    return References("LQR", passive, -linear_feedback_cost(lq, sol.K, T), -finite_horizon_lqr(lq, T).expected_cost,
                      -T * sol.average_cost, setup.semi_active)


def gap_closed(agent: Evaluation, passive: Evaluation, ref: References) -> tuple[float, float]:
    """Fraction of the passive -> controller gap closed and its standard error: the mean paired difference of the
    returns on the same roads over the exact ``ref.controlled - ref.passive``."""
    d = agent.returns - passive.returns
    scale = ref.controlled - ref.passive
    return float(d.mean() / scale), float(d.std(ddof=1) / math.sqrt(d.size) / abs(scale))


# Training -------------------------------------------------------------------------------------------------------
def algorithm_kwargs(agent: AgentSpec) -> dict:
    """The agent's options as constructor keywords: ``train_freq`` arrays as tuples, ``action_noise`` tables as
    SB3 noise objects (one action), ``policy_kwargs.activation_fn`` names as ``torch.nn`` classes; ``device``
    ``"cpu"`` unless an option sets it."""
    kw = agent.kwargs()
    if isinstance(kw.get("train_freq"), list):
        kw["train_freq"] = tuple(kw["train_freq"])
    noise = kw.get("action_noise")
    if noise is not None:
        from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

        cls = NormalActionNoise if noise["kind"] == "normal" else OrnsteinUhlenbeckActionNoise
        kw["action_noise"] = cls(mean=np.zeros(1), sigma=float(noise["sigma"]) * np.ones(1))
    if "activation_fn" in kw.get("policy_kwargs", {}):
        import torch

        kw["policy_kwargs"]["activation_fn"] = getattr(torch.nn, kw["policy_kwargs"]["activation_fn"])
    kw.setdefault("device", "cpu")
    return kw


def _counting(venv):
    """``venv`` wrapped so that ``.steps`` counts the env-steps taken (summed over the sub-envs)."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class StepCounter(VecEnvWrapper):
        steps = 0

        def reset(self):
            return self.venv.reset()

        def step_wait(self):
            out = self.venv.step_wait()
            self.steps += self.num_envs
            return out

    return StepCounter(venv)


def train_and_evaluate(run: ControlRun) -> tuple[dict[str, np.ndarray], Evaluation, tuple[float, float], str]:
    """Train the run's agent and evaluate it at its checkpoints; the trace arrays, the last evaluation, its gap
    closed (and standard error) and the reference controller's name. Raises on any failure of the agent."""
    from optimizers.rl import torch_sandbox

    from qcar_gym.control.policies import PassivePolicy
    from qcar_gym.envs.control import SeatSuspensionControlVectorEnv
    from qcar_gym.envs.sb3 import ControlVecEnv

    setup = run.task.make_setup()
    ref = references(setup)
    envs = SeatSuspensionControlVectorEnv(run.eval_episodes, **run.task.kwargs())
    passive = evaluate(PassivePolicy(setup), envs, run.eval_seed)
    cls = resolve_algorithm(run.agent.algorithm)
    chunk = run.steps // run.checkpoints
    trace = {k: [] for k in TRACE_KEYS}
    with torch_sandbox():
        env = _counting(ControlVecEnv(run.agent.n_envs, **run.task.kwargs()))
        model = cls(run.agent.policy, env, seed=run.seed % SB3_SEED_RANGE, verbose=0, **algorithm_kwargs(run.agent))
        for k in range(1, run.checkpoints + 1):
            if k * chunk > env.steps:
                model.learn(total_timesteps=k * chunk - env.steps, reset_num_timesteps=k == 1)
            if env.steps != k * chunk:
                raise ValueError(f"the agent took {env.steps} env-steps by checkpoint {k}, which is at {k * chunk}: "
                                 "its rollouts (n_steps or train_freq x n_envs) must divide steps / checkpoints")
            ev = evaluate(lambda obs: model.predict(obs, deterministic=True)[0], envs, run.eval_seed)
            gap = gap_closed(ev, passive, ref)
            for key, v in zip(TRACE_KEYS, (env.steps, ev.mean, ev.se, *gap, ev.saturation)):
                trace[key].append(v)
    return {k: np.asarray(v) for k, v in trace.items()}, ev, gap, ref.controller


def execute_control_run(run: ControlRun, out_dir) -> dict:
    """Run one (task, agent, seed) and write its files (trace, then record); a failure is recorded, not raised."""
    json_path, npz_path = ControlTrack.paths(run, pathlib.Path(out_dir))
    row = row_template(run)
    tb = arrays = None
    try:
        t0 = time.perf_counter()
        arrays, ev, (gap, gap_se), controller = train_and_evaluate(run)
        row.update(steps=int(arrays["steps"][-1]), return_mean=ev.mean, return_se=ev.se, reference=controller,
                   gap_closed=gap, gap_se=gap_se, saturation=ev.saturation, rattle=ev.rattle,
                   road_holding=ev.road_holding, stop_fraction=ev.stop_fraction, lift_fraction=ev.lift_fraction,
                   wall_s=time.perf_counter() - t0)
    except Exception as exc:  # noqa: BLE001 - a failed run is recorded and the sweep goes on
        row["error"] = f"{type(exc).__name__}: {exc}"
        tb = traceback.format_exc()
        arrays = None
    write_run_files(json_path, npz_path, {"fingerprint": run.fingerprint, "definition": run.definition,
                                          "row": row, "traceback": tb}, arrays)
    return row


def read_control_trace(path) -> dict[str, np.ndarray]:
    """A run's learning curve: :data:`TRACE_KEYS`, one row per checkpoint."""
    from experiments.infra.records import read_trace

    return read_trace(path, TRACE_KEYS)


class ControlTrack(RunTrack):
    """The RL control sweep of a :class:`~experiments.config.control.ControlConfig`."""

    columns = SUMMARY_COLUMNS
    trace_keys = TRACE_KEYS
    execute = staticmethod(execute_control_run)

    def __init__(self, config: ControlConfig):
        self.config = config

    def plan(self) -> list[ControlRun]:
        return plan_control_runs(self.config)

    def row_template(self, run: ControlRun) -> dict:
        return row_template(run)

    def cost(self, run: ControlRun) -> float:
        """Training env-steps weighted by :data:`EXPECTED_COST` (off-policy: over the sub-envs)."""
        factor = EXPECTED_COST.get(run.agent.algorithm)
        return float(run.steps) * (1.0 if factor is None else max(1.0, factor / run.agent.n_envs))

    def order(self, runs: list[ControlRun]) -> list[ControlRun]:
        """Seed-major (every task x agent of seed 0, then of seed 1, ...): each stretch of the sweep has the same mix
        of agents, so the weighted bar's ETA stays steady (results do not depend on the order)."""
        return sorted(runs, key=lambda r: r.seed_index)


def run_control_sweep(config: ControlConfig, *, jobs: int = 1, scheduler: str | None = None, progress: bool = True,
                      config_text: str | None = None):
    """Run every unfinished run of a control config into ``config.out`` (the shared sweep on a
    :class:`ControlTrack`)."""
    from experiments.infra.sweep import run_track

    return run_track(ControlTrack(config), config.out, config_data=config.to_dict(), config_text=config_text,
                     jobs=jobs, scheduler=scheduler, progress=progress)


__all__ = ["ControlRun", "ControlTrack", "EXPECTED_COST", "Evaluation", "References", "SATURATION_TOL",
           "SB3_SEED_RANGE", "SUMMARY_COLUMNS", "TRACE_KEYS", "algorithm_kwargs", "evaluate", "evaluation_seed",
           "execute_control_run", "gap_closed", "plan_control_runs", "read_control_trace", "references",
           "row_template", "run_control_sweep", "train_and_evaluate"]
