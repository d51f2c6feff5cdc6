"""The agents of the RL control track: the algorithms an ``[[agents]]`` table may name, and the checks of its
options (run when a config loads, before any training)."""

from __future__ import annotations

import importlib
import inspect
import math
from typing import Any

#: Short names of the stable-baselines3 algorithms with continuous actions.
ALGORITHMS: dict[str, str] = {"ppo": "stable_baselines3:PPO", "sac": "stable_baselines3:SAC",
                              "td3": "stable_baselines3:TD3", "a2c": "stable_baselines3:A2C",
                              "ddpg": "stable_baselines3:DDPG"}
#: Constructor keywords the track sets itself (an agent's options may not).
RESERVED_OPTIONS = ("policy", "env", "seed", "verbose", "tensorboard_log", "_init_setup_model")
#: Activation functions an option ``policy_kwargs.activation_fn`` may name (``torch.nn`` classes).
ACTIVATIONS = ("ReLU", "Tanh", "ELU", "LeakyReLU", "SiLU", "GELU")
#: Kinds of an ``action_noise`` option (``stable_baselines3.common.noise``).
ACTION_NOISES = ("normal", "ornstein-uhlenbeck")

def resolve_algorithm(algorithm: str) -> type:
    """The class an agent's ``algorithm`` names (a short name of :data:`ALGORITHMS` or ``"module:Class"``).

    Raises ``ValueError`` naming the value and what is allowed (no such module or class, or a class without
    ``learn`` and ``predict``); :class:`~qcar_gym.utils.extras.MissingExtraError` for a stable-baselines3 name
    without the ``rl`` extra.
    """
    from qcar_gym.utils.extras import require

    path = ALGORITHMS.get(algorithm, algorithm)
    module, _, cls_name = path.partition(":")
    if not module or not cls_name:
        raise ValueError(f"algorithm {algorithm!r}: allowed: {sorted(ALGORITHMS)} or an SB3-like class as "
                         "'module:Class'")
    if module.split(".")[0] == "stable_baselines3":
        mod = require(module, f"the control track's agent {algorithm!r}")
    else:
        try:
            mod = importlib.import_module(module)
        except ImportError as exc:
            raise ValueError(f"algorithm {algorithm!r}: module {module!r} cannot be imported ({exc})") from None
    cls = getattr(mod, cls_name, None)
    if not (isinstance(cls, type) and callable(getattr(cls, "learn", None))
            and callable(getattr(cls, "predict", None))):
        raise ValueError(f"algorithm {algorithm!r}: {module} has no class {cls_name!r} with learn() and predict() "
                         "(an SB3 algorithm or one like it)")
    return cls


def rollout_steps(cls: type, n_envs: int, options: dict) -> int:
    """The env-steps an agent of class ``cls`` takes between two chances to stop: ``n_steps x n_envs`` for an SB3
    on-policy algorithm, ``train_freq x n_envs`` for an off-policy one, ``n_envs`` otherwise."""
    try:
        from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
        from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
    except ImportError:
        return n_envs
    params = inspect.signature(cls.__init__).parameters

    def option(key: str, fallback: Any) -> Any:
        default = params[key].default if key in params else inspect.Parameter.empty
        return options.get(key, fallback if default is inspect.Parameter.empty else default)

    if issubclass(cls, OnPolicyAlgorithm):
        return int(option("n_steps", 1)) * n_envs
    if issubclass(cls, OffPolicyAlgorithm):
        freq = option("train_freq", 1)
        return int(freq[0] if isinstance(freq, (list, tuple)) else freq) * n_envs
    return n_envs


def _check_number(where: str, value: Any, *, low: float = 0.0, high: float = math.inf,
                  integer: bool = False) -> None:
    ok = isinstance(value, int) if integer else isinstance(value, (int, float))
    if isinstance(value, bool) or not ok or not (math.isfinite(value) and low < value <= high):
        kind = "an integer" if integer else "a finite number"
        raise ValueError(f"{where} must be {kind} in ({low:g}, {high:g}], got {value!r}")


def check_options(where: str, options: dict, cls: type | None) -> None:
    """``ValueError`` naming the option, its value and what is allowed: an option the track sets, an
    ``action_noise``, ``train_freq`` or ``policy_kwargs.activation_fn`` it cannot build, a bad common value, or
    (with the class) a name its constructor does not take."""
    reserved = sorted(set(options) & set(RESERVED_OPTIONS))
    if reserved:
        raise ValueError(f"{where}: option(s) {reserved} are set by the control track (policy: the agent's 'policy' "
                         f"key); not allowed: {list(RESERVED_OPTIONS)}")
    for key in ("learning_rate", "tau"):
        if key in options:
            _check_number(f"{where}.{key}", options[key], high=1.0 if key == "tau" else math.inf)
    if "gamma" in options:
        _check_number(f"{where}.gamma", options["gamma"], high=1.0)
    for key in ("n_steps", "batch_size", "n_epochs", "buffer_size", "learning_starts"):
        if key in options:
            _check_number(f"{where}.{key}", options[key], low=-1 if key == "learning_starts" else 0, integer=True)
    freq = options.get("train_freq", 1)
    if isinstance(freq, list) and len(freq) == 2 and freq[1] == "step":
        freq = freq[0]
    if isinstance(freq, bool) or not isinstance(freq, int) or freq < 1:
        raise ValueError(f"{where}.train_freq must be a positive number of steps (or [n, \"step\"]; the "
                         f"checkpoints count env-steps, not episodes), got {options['train_freq']!r}")
    noise = options.get("action_noise")
    if noise is not None:
        if not (isinstance(noise, dict) and set(noise) == {"kind", "sigma"} and noise["kind"] in ACTION_NOISES):
            raise ValueError(f"{where}.action_noise must be a table {{kind = ..., sigma = ...}} with kind one of "
                             f"{list(ACTION_NOISES)}, got {noise!r}")
        _check_number(f"{where}.action_noise.sigma", noise["sigma"])
    pk = options.get("policy_kwargs", {})
    if not isinstance(pk, dict):
        raise ValueError(f"{where}.policy_kwargs must be a table (e.g. {{net_arch = [64, 64]}}), got {pk!r}")
    if "activation_fn" in pk and pk["activation_fn"] not in ACTIVATIONS:
        raise ValueError(f"{where}.policy_kwargs.activation_fn must be one of {list(ACTIVATIONS)} (torch.nn), got "
                         f"{pk['activation_fn']!r}")
    if cls is None:
        return
    params = inspect.signature(cls.__init__).parameters
    if not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        allowed = [k for k in list(params)[1:] if k not in RESERVED_OPTIONS]
        unknown = sorted(set(options) - set(allowed))
        if unknown:
            raise ValueError(f"{where}: unknown option(s) {unknown} of {cls.__module__}.{cls.__name__}; allowed: "
                             f"{allowed}")


__all__ = ["ACTION_NOISES", "ACTIVATIONS", "ALGORITHMS", "RESERVED_OPTIONS", "check_options", "resolve_algorithm",
           "rollout_steps"]
