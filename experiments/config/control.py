"""The RL control benchmark config (``[experiment] track = "control"``): tasks x agents x seeds at one budget of
training env-steps, each run evaluated on the same held-out seeded roads.

::

    [experiment]
    track = "control"
    steps = 20000          # training env-steps per run (summed over the agent's sub-envs)
    seeds = 3              # runs per (task, agent)
    master_seed = 2007
    out = "results/control"
    eval_episodes = 64     # held-out seeded roads per evaluation (>= 2: the standard error needs two)
    checkpoints = 5        # evaluations during training, at steps/checkpoints, 2 steps/checkpoints, ... steps

    [[tasks]]              # keywords of qcar_gym/SeatSuspensionControl-v0 (qcar_gym.control.ControlSetup)
    name = "suspension"    # label; default: the actuator (with "-sensors" for the sensors observation)
    actuator = "suspension"
    # observation, m, road_class, speed, s_max, design, dt, T, rho_sd, rho_td, rho_u, u_ref, u_max, c_min, c_max,
    # sensor_noise; not condition_distribution or params (objects, not TOML values)

    [[agents]]
    name = "ppo"           # label; algorithm defaults to it
    algorithm = "ppo"      # ppo, sac, td3, a2c, ddpg (stable-baselines3), or any SB3-like class as "module:Class"
    n_envs = 8             # sub-envs of the training ControlVecEnv (default 1)
    policy = "MlpPolicy"   # the algorithm's policy (default "MlpPolicy")
    [agents.options]       # keyword options of the algorithm's constructor
    n_steps = 250
    policy_kwargs = { net_arch = [64, 64], activation_fn = "Tanh" }
    # off-policy: train_freq = 4 or [4, "step"]; action_noise = { kind = "normal", sigma = 0.1 }

Every check runs when the config loads: unknown keys, labels that are no file names, ``steps``/``seeds`` not
positive, env keywords (by building the task's ``ControlSetup``), algorithms (resolved), option names against the
algorithm's constructor, options the track sets itself, and checkpoints that an algorithm's rollouts cannot hit
exactly (an on-policy algorithm learns in rollouts of ``n_steps x n_envs`` env-steps).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from experiments.config.control_agents import (ACTION_NOISES, ACTIVATIONS, ALGORITHMS, RESERVED_OPTIONS,
                                               check_options, resolve_algorithm, rollout_steps)
from experiments.config.common import (NO_ENTRIES, Table, check_keys, check_label, freeze, plain, positive_int,
                                       thaw)

#: The value of ``[experiment] track`` that selects this track.
TRACK = "control"
#: Env keywords a task may not set (they take Python objects).
OBJECT_KEYWORDS = ("condition_distribution", "params")

_EXPERIMENT_KEYS = ("track", "name", "steps", "seeds", "master_seed", "out", "eval_episodes", "checkpoints")
_AGENT_KEYS = ("name", "algorithm", "n_envs", "policy", "options")


def _env_keywords() -> tuple[str, ...]:
    from qcar_gym.control.setup import ControlSetup

    return tuple(f.name for f in dataclasses.fields(ControlSetup) if f.name not in OBJECT_KEYWORDS)


@dataclasses.dataclass(frozen=True)
class TaskSpec:
    """A control task: keywords of the env (:class:`~qcar_gym.control.setup.ControlSetup`) under a label."""

    name: str
    env_kwargs: Table = NO_ENTRIES

    def kwargs(self) -> dict:
        """The env keywords as Python values (arrays as tuples)."""
        return {k: thaw(v) for k, v in self.env_kwargs}

    def make_setup(self):
        """The task's validated :class:`~qcar_gym.control.setup.ControlSetup`."""
        from qcar_gym.control.setup import ControlSetup

        return ControlSetup(**self.kwargs())

    def to_dict(self) -> dict:
        return {"name": self.name, **plain(self.kwargs())}


@dataclasses.dataclass(frozen=True)
class AgentSpec:
    """An RL agent: an SB3(-like) algorithm (``"module:Class"``), its policy, sub-envs and options, under a label."""

    name: str
    algorithm: str
    n_envs: int = 1
    policy: str = "MlpPolicy"
    options: Table = NO_ENTRIES

    def kwargs(self) -> dict:
        """The options as plain Python values (TOML arrays as lists)."""
        return plain(thaw(self.options))

    def to_dict(self) -> dict:
        return {"name": self.name, "algorithm": self.algorithm, "n_envs": self.n_envs, "policy": self.policy,
                "options": self.kwargs()}


@dataclasses.dataclass(frozen=True)
class ControlConfig:
    """A parsed control config (see the module docstring)."""

    steps: int
    seeds: int
    master_seed: int
    out: str
    tasks: tuple[TaskSpec, ...]
    agents: tuple[AgentSpec, ...]
    eval_episodes: int = 64
    checkpoints: int = 5
    name: str = "RL control benchmark"

    def to_dict(self) -> dict:
        return {"experiment": {"track": TRACK, "name": self.name, "steps": self.steps, "seeds": self.seeds,
                               "master_seed": self.master_seed, "out": self.out,
                               "eval_episodes": self.eval_episodes, "checkpoints": self.checkpoints},
                "tasks": [t.to_dict() for t in self.tasks], "agents": [a.to_dict() for a in self.agents]}

    def replace(self, **changes) -> "ControlConfig":
        return dataclasses.replace(self, **changes)

    def narrowed(self, *, agents: list[str] | None = None, seeds: int | None = None, steps: int | None = None,
                 out: str | None = None) -> "ControlConfig":
        """The config for a quick run (the CLI's ``--optimizers`` (agent labels), ``--seeds``, ``--budget`` (training
        env-steps) and ``--out``), checked again; ``ValueError`` for a label not in the config."""
        data = self.to_dict()
        exp = data["experiment"]
        for key, value in (("seeds", seeds), ("steps", steps), ("out", out)):
            if value is not None:
                exp[key] = value
        if agents is not None:
            known = [a["name"] for a in data["agents"]]
            unknown = [n for n in agents if n not in known]
            if unknown:
                raise ValueError(f"--optimizers names agents {unknown} that are not in the config; allowed: {known}")
            data["agents"] = [next(a for a in data["agents"] if a["name"] == n) for n in agents]
        return control_config_from_dict(data)


def is_control_config(data: dict) -> bool:
    """Whether a parsed config selects this track (``[experiment] track = "control"``)."""
    return isinstance(data.get("experiment"), dict) and data["experiment"].get("track") == TRACK


def _task(i: int, t: Any) -> TaskSpec:
    where = f"tasks[{i}]"
    objects = sorted(set(t) & set(OBJECT_KEYWORDS)) if isinstance(t, dict) else []
    if objects:
        raise ValueError(f"{where}: the env keyword(s) {objects} take Python objects and cannot be set in a config; "
                         f"allowed: {list(_env_keywords())}")
    check_keys(where, t, ("name", *_env_keywords()))
    kwargs = {k: v for k, v in t.items() if k != "name"}
    spec = TaskSpec(name="-", env_kwargs=freeze(where, kwargs))
    try:
        setup = spec.make_setup()
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{where}: {exc}") from None
    default = setup.actuator + ("-sensors" if setup.observation != "state" else "")
    return dataclasses.replace(spec, name=check_label(f"{where}.name", t.get("name", default)))


def _agent(i: int, t: Any, steps: int, checkpoints: int, check_agents: bool) -> AgentSpec:
    from qcar_gym.utils.extras import available

    where = f"agents[{i}]"
    check_keys(where, t, _AGENT_KEYS)
    if "name" not in t:
        raise ValueError(f"{where}.name is required (a label; algorithm defaults to it)")
    name = check_label(f"{where}.name", t["name"])
    algorithm = t.get("algorithm", name)
    if not isinstance(algorithm, str) or not (algorithm in ALGORITHMS or ":" in algorithm):
        raise ValueError(f"{where}.algorithm={algorithm!r}; allowed: {sorted(ALGORITHMS)} or an SB3-like class as "
                         "'module:Class'")
    n_envs = positive_int(f"{where}.n_envs", t.get("n_envs", 1))
    policy = t.get("policy", "MlpPolicy")
    if not isinstance(policy, str) or not policy:
        raise ValueError(f"{where}.policy must be the name of the algorithm's policy (e.g. 'MlpPolicy'), got "
                         f"{policy!r}")
    opts = t.get("options", {})
    if not isinstance(opts, dict):
        raise ValueError(f"{where}.options must be a table of the algorithm's keyword options, got {opts!r}")
    spec = AgentSpec(name=name, algorithm=algorithm, n_envs=n_envs, policy=policy, options=freeze(where, opts))
    # stable-baselines3 itself missing: the extras check names the extra once, after the config has loaded
    cls = None
    if check_agents and (ALGORITHMS.get(algorithm, algorithm).split(":")[0].split(".")[0] != "stable_baselines3"
                         or available("stable_baselines3")):
        try:
            cls = resolve_algorithm(algorithm)
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
    check_options(f"{where}.options", spec.kwargs(), cls)
    if cls is not None:
        chunk, grain = steps // checkpoints, rollout_steps(cls, n_envs, spec.kwargs())
        if chunk % grain:
            raise ValueError(f"{where} ({algorithm}) learns in rollouts of {grain} env-steps (n_steps or train_freq "
                             f"x n_envs), which do not divide the {chunk} env-steps between two checkpoints "
                             "(experiment.steps / experiment.checkpoints): change its options or the steps")
    return spec


def _labels(what: str, items) -> None:
    if not items:
        raise ValueError(f"the config has no [[{what}]]; allowed: at least one")
    labels = [x.name for x in items]
    if len(set(labels)) != len(labels):
        raise ValueError(f"[[{what}]] labels repeat: {labels}")


def control_config_from_dict(data: dict, *, check_agents: bool = True) -> ControlConfig:
    """Validate a parsed control config; every problem raises ``ValueError`` naming the field, the value and what
    is allowed. ``check_agents=False`` (a saved config, read for its report) does not import the algorithms."""
    check_keys("the config", data, ("experiment", "tasks", "agents"))
    exp = data.get("experiment", {})
    check_keys("[experiment]", exp, _EXPERIMENT_KEYS)
    if exp.get("track") != TRACK:
        raise ValueError(f"[experiment] track={exp.get('track')!r}; allowed: {TRACK!r} for this track")
    for key in ("tasks", "agents"):
        if not isinstance(data.get(key, []), list):
            raise ValueError(f"{key} must be an array of tables ([[{key}]]), got {data[key]!r}")
    steps = positive_int("experiment.steps", exp.get("steps", 20000))
    checkpoints = positive_int("experiment.checkpoints", exp.get("checkpoints", 5))
    if steps % checkpoints:
        raise ValueError(f"experiment.steps ({steps}) must be a multiple of experiment.checkpoints ({checkpoints}): "
                         "the evaluations are at equal numbers of env-steps")
    eval_episodes = positive_int("experiment.eval_episodes", exp.get("eval_episodes", 64))
    if eval_episodes < 2:
        raise ValueError(f"experiment.eval_episodes must be at least 2 (the standard error needs two), got "
                         f"{eval_episodes!r}")
    tasks = [_task(i, t) for i, t in enumerate(data.get("tasks", []))]
    agents = [_agent(i, t, steps, checkpoints, check_agents) for i, t in enumerate(data.get("agents", []))]
    _labels("tasks", tasks)
    _labels("agents", agents)
    master = exp.get("master_seed", 2007)
    if isinstance(master, bool) or not isinstance(master, int) or master < 0:
        raise ValueError(f"experiment.master_seed must be a non-negative integer, got {master!r}")
    out = exp.get("out", "results/control")
    if not isinstance(out, str) or not out:
        raise ValueError(f"experiment.out must be a non-empty path string, got {out!r}")
    name = exp.get("name", ControlConfig.name)
    if not isinstance(name, str):
        raise ValueError(f"experiment.name must be a string, got {name!r}")
    return ControlConfig(steps=steps, seeds=positive_int("experiment.seeds", exp.get("seeds", 3)),
                         master_seed=master, out=out, tasks=tuple(tasks), agents=tuple(agents),
                         eval_episodes=eval_episodes, checkpoints=checkpoints, name=name)


#: Keys of a ``[control]`` table inside a single-objective config (the experiment's own keys come from it).
EMBEDDED_KEYS = ("steps", "seeds", "eval_episodes", "checkpoints", "tasks", "agents")


def embedded_control(table, *, name: str, master_seed: int, out: str, check_agents: bool = True) -> ControlConfig:
    """The ``[control]`` table of a single-objective config (``steps``, ``seeds``, ``eval_episodes``,
    ``checkpoints``, ``[[control.tasks]]``, ``[[control.agents]]``) as a control config run after the sweep, with
    the sweep's master seed and its output folder's ``control/``; errors name the table."""
    if not isinstance(table, dict):
        raise ValueError(f"[control] must be a table, got {table!r}")
    check_keys("[control]", table, EMBEDDED_KEYS)
    exp = {"track": TRACK, "name": f"{name}: RL control", "master_seed": master_seed, "out": out,
           **{k: table[k] for k in ("steps", "seeds", "eval_episodes", "checkpoints") if k in table}}
    try:
        return control_config_from_dict({"experiment": exp, "tasks": table.get("tasks", []),
                                         "agents": table.get("agents", [])}, check_agents=check_agents)
    except ValueError as exc:
        raise ValueError(f"[control]: {exc}") from None


def embedded_to_dict(config: ControlConfig) -> dict:
    """The ``[control]`` table :func:`embedded_control` reads back."""
    data = config.to_dict()
    return {**{k: data["experiment"][k] for k in ("steps", "seeds", "eval_episodes", "checkpoints")},
            "tasks": data["tasks"], "agents": data["agents"]}


def needed_modules(config: ControlConfig) -> list[tuple[str, str]]:
    """``(module, what needs it)``: torch and stable-baselines3 for every run (the training env is an SB3
    ``VecEnv``), and the top-level module of each agent's ``module:Class``."""
    needs = [(mod, "the control track (SB3 VecEnv, torch)") for mod in ("torch", "stable_baselines3")]
    for a in config.agents:
        module = ALGORITHMS.get(a.algorithm, a.algorithm).split(":")[0]
        needs.append((module.split(".")[0], f"agent {a.name!r} ({a.algorithm})"))
    return needs


__all__ = ["ACTIVATIONS", "ACTION_NOISES", "ALGORITHMS", "AgentSpec", "ControlConfig", "EMBEDDED_KEYS",
           "OBJECT_KEYWORDS", "RESERVED_OPTIONS", "TRACK", "TaskSpec", "check_options", "control_config_from_dict",
           "embedded_control", "embedded_to_dict", "is_control_config", "needed_modules", "resolve_algorithm",
           "rollout_steps"]
