"""Gymnasium environments of qcar-gym; the ONE place where their ids are registered (lazy ``"module:Class"``
entry points: registering imports no env module).

* ``qcar_gym/SeatSuspension-v0`` -- :class:`~qcar_gym.envs.design.SeatSuspensionEnv` (one design decision per
  episode on any registered problem), with :class:`~qcar_gym.envs.design.SeatSuspensionVectorEnv` as its
  ``vector_entry_point``.
* ``qcar_gym/SeatSuspensionContext-v0`` -- :class:`~qcar_gym.envs.contextual.SeatSuspensionContextEnv` (a condition
  per episode), with :class:`~qcar_gym.envs.contextual.SeatSuspensionContextVectorEnv`.
* ``qcar_gym/SeatSuspensionMO-v0`` -- :class:`~qcar_gym.envs.mo.SeatSuspensionMOEnv`, vector reward.
* ``qcar_gym/SeatSuspensionControl-v0`` -- :class:`~qcar_gym.envs.control.SeatSuspensionControlEnv` (active or
  semi-active control on a random road, 2 000 steps), with
  :class:`~qcar_gym.envs.control.SeatSuspensionControlVectorEnv`.

``gymnasium.make("qcar_gym:qcar_gym/SeatSuspension-v0")`` imports the package first, so it needs no prior import.
The stable-baselines3 adapters live in :mod:`qcar_gym.envs.sb3` (imported on demand: it pulls in torch).
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

#: ``id -> (entry_point, vector_entry_point or None)`` of every env of this package.
ENV_SPECS: dict[str, tuple[str, str | None]] = {
    "qcar_gym/SeatSuspension-v0": ("qcar_gym.envs.design:SeatSuspensionEnv",
                                   "qcar_gym.envs.design:SeatSuspensionVectorEnv"),
    "qcar_gym/SeatSuspensionContext-v0": ("qcar_gym.envs.contextual:SeatSuspensionContextEnv",
                                          "qcar_gym.envs.contextual:SeatSuspensionContextVectorEnv"),
    "qcar_gym/SeatSuspensionMO-v0": ("qcar_gym.envs.mo:SeatSuspensionMOEnv", None),
    "qcar_gym/SeatSuspensionControl-v0": ("qcar_gym.envs.control:SeatSuspensionControlEnv",
                                          "qcar_gym.envs.control:SeatSuspensionControlVectorEnv"),
}
#: Ids registered by this package.
ENV_IDS: tuple[str, ...] = tuple(ENV_SPECS)

for _id, (_entry, _vector) in ENV_SPECS.items():
    if _id not in registry:
        register(id=_id, entry_point=_entry, **({"vector_entry_point": _vector} if _vector else {}))


def __getattr__(name: str):
    lazy = {"SeatSuspensionEnv": "design", "SeatSuspensionVectorEnv": "design",
            "SeatSuspensionContextEnv": "contextual", "SeatSuspensionContextVectorEnv": "contextual",
            "SeatSuspensionMOEnv": "mo", "SeatSuspensionControlEnv": "control",
            "SeatSuspensionControlVectorEnv": "control", "action_to_design": "spaces", "design_to_action": "spaces"}
    if name not in lazy:
        raise AttributeError(f"module 'qcar_gym.envs' has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(f"qcar_gym.envs.{lazy[name]}"), name)


__all__ = ["ENV_IDS", "ENV_SPECS", "SeatSuspensionContextEnv", "SeatSuspensionContextVectorEnv",
           "SeatSuspensionControlEnv", "SeatSuspensionControlVectorEnv", "SeatSuspensionEnv", "SeatSuspensionMOEnv",
           "SeatSuspensionVectorEnv", "action_to_design", "design_to_action"]
