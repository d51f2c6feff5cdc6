"""Gymnasium environments of qcar-gym; the ONE place where their ids are registered.

Importing :mod:`qcar_gym` registers:

* ``qcar_gym/SeatSuspension-v0`` -- :class:`~qcar_gym.envs.seat_suspension.SeatSuspensionEnv`, with the batched
  :class:`~qcar_gym.envs.seat_suspension_vector.SeatSuspensionVectorEnv` as its ``vector_entry_point``.
* ``qcar_gym/SeatSuspensionContext-v0`` -- :class:`~qcar_gym.envs.seat_suspension_context.SeatSuspensionContextEnv`
  (a condition per episode), with :class:`~qcar_gym.envs.seat_suspension_context_vector.SeatSuspensionContextVectorEnv`
  as its ``vector_entry_point``.
* ``qcar_gym/SeatSuspensionMO-v0`` -- :class:`~qcar_gym.envs.seat_suspension_mo.SeatSuspensionMOEnv`, vector reward.

``gymnasium.make("qcar_gym:qcar_gym/SeatSuspension-v0")`` imports the package first, so it needs no prior import.
The stable-baselines3 adapter lives in :mod:`qcar_gym.envs.sb3` (imported on demand: it pulls in torch).
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from qcar_gym.envs.seat_suspension import SeatSuspensionEnv
from qcar_gym.envs.seat_suspension_context import SeatSuspensionContextEnv
from qcar_gym.envs.seat_suspension_context_vector import SeatSuspensionContextVectorEnv
from qcar_gym.envs.seat_suspension_vector import SeatSuspensionVectorEnv
from qcar_gym.envs.spaces import action_to_design, design_to_action

#: Ids registered by this package.
ENV_IDS: tuple[str, ...] = ("qcar_gym/SeatSuspension-v0", "qcar_gym/SeatSuspensionContext-v0",
                          "qcar_gym/SeatSuspensionMO-v0", "qcar_gym/SeatSuspensionControl-v0")

if ENV_IDS[0] not in registry:
    register(
        id=ENV_IDS[0],
        entry_point="qcar_gym.envs.seat_suspension:SeatSuspensionEnv",
        vector_entry_point="qcar_gym.envs.seat_suspension_vector:SeatSuspensionVectorEnv",
    )
if ENV_IDS[2] not in registry:  # vector reward, MO-Gymnasium convention (reward_space)
    register(id=ENV_IDS[2], entry_point="qcar_gym.envs.seat_suspension_mo:SeatSuspensionMOEnv")

if ENV_IDS[1] not in registry:
    register(
        id=ENV_IDS[1],
        entry_point="qcar_gym.envs.seat_suspension_context:SeatSuspensionContextEnv",
        vector_entry_point="qcar_gym.envs.seat_suspension_context_vector:SeatSuspensionContextVectorEnv",
    )

if ENV_IDS[3] not in registry:  # active / semi-active control on a random road (qcar_gym.envs.control)
    register(
        id=ENV_IDS[3],
        entry_point="qcar_gym.envs.control:SeatSuspensionControlEnv",
        vector_entry_point="qcar_gym.envs.control:SeatSuspensionControlVectorEnv",
    )

__all__ = ["ENV_IDS", "SeatSuspensionContextEnv", "SeatSuspensionContextVectorEnv", "SeatSuspensionEnv",
           "SeatSuspensionVectorEnv", "action_to_design", "design_to_action"]
