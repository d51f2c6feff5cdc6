"""``qcar_gym/SeatSuspensionControl-v0``: control the seat or suspension of a quarter car on a random road, and
its batched vector env (one file, as Gymnasium's ``classic_control/cartpole.py``)."""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from qcar_gym.envs.control_core import ControlBatch, check_actions
from qcar_gym.control.setup import ControlSetup
from qcar_gym.envs.vector_autoreset import check_num_envs, parse_autoreset_mode


def _spaces(core: ControlBatch) -> tuple[spaces.Box, spaces.Box]:
    """Action and observation space: the scaled signals span the finite float32 range, a condition ``[0, 1]``."""
    big = np.finfo(np.float32).max
    low = np.full(core.obs_dim, -big, dtype=np.float32)
    high = np.full(core.obs_dim, big, dtype=np.float32)
    if core.n_conditions:
        low[-core.n_conditions:], high[-core.n_conditions:] = 0.0, 1.0
    obs = spaces.Box(low=low, high=high, dtype=np.float32)
    return spaces.Box(low=-1.0, high=1.0, shape=(1,), dtype=np.float32), obs


def _start(setup: ControlSetup, core: ControlBatch, idx: np.ndarray, rng: np.random.Generator, *,
           clear_noise: bool) -> dict[str, np.ndarray]:
    """Start episodes ``idx`` of ``core`` (drawing their conditions first, with a distribution); the drawn
    conditions ``{name: (len(idx),)}`` (empty without a distribution)."""
    conditions = {}
    space = setup.condition_distribution
    if space is not None:
        conditions = space.sample(rng, len(idx))
        core.set_plants(idx, setup.plant(conditions), space.normalise(conditions))
    core.reset(idx, rng, clear_noise=clear_noise)
    return conditions


class SeatSuspensionControlEnv(gym.Env[np.ndarray, np.ndarray]):
    """Control a quarter car with seated driver on an ISO 8608 random road: an active suspension, an active seat
    or a semi-active damper, for ride comfort within the suspension's travel and the tyre's grip.

    ## Description
    The ride problem's 4-DOF model (thorax, pelvis with seat, car body, wheel; :mod:`qcar_gym.problems.ride`)
    with the passive ``design = (k_c, c_c, k_s, c_s)`` and the ISO 2631-1 Wk filter on the seat acceleration,
    in road-relative coordinates driven by the white road velocity of the ride problem (density
    ``q = 2 pi^2 G_d(n0) n0^2 v``). It is sampled EXACTLY every ``dt`` with the force held (zero-order hold):
    ``x_{k+1} = Phi x_k + Gamma u_k + e_k`` (matrix exponential; Van Loan for the road noise ``e_k``;
    :mod:`qcar_gym.control.setup`). See ``docs/control.md``.

    ## Action Space
    ``Box(-1, 1, (1,), float32)``. ``actuator="suspension"`` (default): force ``u = u_max a`` [N] up on the body,
    down on the wheel (parallel to ``k_s, c_s``; ``u_max`` 2 000 N). ``"seat"``: up on the pelvis/seat, down on
    the body (500 N). ``"semi-active"``: damper coefficient ``c = c_min + (a + 1) / 2 (c_max - c_min)``
    (250-3 000 N s/m) in place of ``c_s``; its force beyond the design's ``c_s``, ``u = -(c - c_s)
    (z_s' - z_u')``, is held over the step, so the damper's force at each instant is ``-c (z_s' - z_u')``. An
    action outside ``[-1, 1]`` by more than one float32 ulp, non-finite or of another shape raises
    ``ValueError``.

    ## Observation Space
    ``Box(-big, big, (d,), float32)`` (``big`` the largest float32). ``observation="state"`` (default,
    ``d = 16``): the state ``(y_t, y_p, y_s, y_u, z_t', z_p', z_s', z_u', wk_1..wk_8)`` (road-relative
    positions, absolute velocities, Wk filter) divided by its passive stationary RMS at the nominal condition.
    ``"sensors"`` (``d = 5``): body and seat acceleration (with the force of the last step), suspension
    deflection and its rate, each with white noise of standard deviation ``sensor_noise`` (0.05 m/s^2,
    0.05 m/s^2, 0.5 mm, 0.01 m/s) and divided by its passive noise-free RMS, and the force of the last step over
    ``u_ref``. With a ``condition_distribution`` the episode's normalised condition
    (:meth:`~qcar_gym.problems.conditions.ConditionSpace.normalise`, in ``[0, 1]``) follows.

    ## Rewards
    ``reward = -l(x_k, u_k)``, ``l = a_w^2 + rho_sd (SD / (s_max / 3))^2 + rho_td (DTL / (1 / 3))^2 +
    rho_u (u / u_ref)^2`` at the instant the step starts: ``a_w`` the Wk-weighted seat acceleration [m/s^2],
    ``SD = z_s - z_u`` [m], ``DTL`` the dynamic tyre load over the static load. Passive, its expectation is
    ``AW_seat^2 + rho_sd (3 SD_rms / s_max)^2 + rho_td (3 DTL)^2`` of the ride problem.

    ## Starting State
    ``x_0`` drawn from the passive design's stationary distribution (with a distribution: at the episode's
    condition, drawn first); the road noise from ``self.np_random``.

    ## Episode End
    Never terminated; truncated after ``T`` steps (2 000, 10 s). Stepping before ``reset`` or after the end raises
    :class:`gymnasium.error.ResetNeeded`.

    ## Info
    ``step``: ``a_w`` [m/s^2], ``SD`` [m], ``DTL`` (signed) at ``x_k``, ``force`` ``u_k`` [N], the instantaneous
    margins ``rattle = |SD| - s_max`` [m] and ``road_holding = -1 - DTL`` (``> 0``: the tyre would lift off),
    and ``damping`` [N s/m] (semi-active). ``reset``: the drawn ``m``, ``speed``, ``road_class`` (distribution).

    ## Arguments
    ``gymnasium.make("qcar_gym/SeatSuspensionControl-v0", actuator="suspension", observation="state", m=65.0,
    road_class="C", speed=25.0, s_max=0.035, design=None, condition_distribution=None, dt=0.005, T=2000,
    rho_sd=0.1, rho_td=0.1, rho_u=0.01, u_ref=1000.0, u_max=None, c_min=250.0, c_max=3000.0,
    sensor_noise=(0.05, 0.05, 5e-4, 0.01), params=None)``: see :class:`~qcar_gym.control.setup.ControlSetup`
    (``design=None`` is the ride problem's ``AW_seat`` reference optimum at the nominal condition). The vector env
    is :class:`SeatSuspensionControlVectorEnv`; for stable-baselines3 :mod:`qcar_gym.envs.sb3`.

    ## Version History
    * v0: initial version (qcar-gym 0.1.0).
    """

    metadata: ClassVar[dict] = {"render_modes": [], "render_fps": 200}

    def __init__(self, render_mode: str | None = None, **kwargs):
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (this env does not render), got {render_mode!r}")
        self.render_mode = None
        self.setup = ControlSetup(**kwargs)
        self.core = ControlBatch(self.setup, 1)
        self.action_space, self.observation_space = _spaces(self.core)
        self._idx = np.zeros(1, dtype=np.int64)
        self._active = False

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if options:
            raise ValueError(f"reset takes no options, got keys {sorted(options)}")
        conditions = _start(self.setup, self.core, self._idx, self.np_random, clear_noise=True)
        self._active = True
        info = {k: (str(v[0]) if v.dtype.kind == "U" else float(v[0])) for k, v in conditions.items()}
        return self.core.observations()[0], info

    def step(self, action):
        if not self._active:
            raise ResetNeeded("call reset() before step() (and after an episode's last step)")
        a = check_actions(action, (1,))
        cost, y, u = self.core.step(a, self.np_random)
        truncated = int(self.core.t[0]) >= self.setup.T
        self._active = not truncated
        a_w, sd, dtl = y[0].tolist()
        info = self.setup.step_info(a_w, sd, dtl, float(u[0]), float(a[0]))
        return self.core.observations()[0], -float(cost[0]), False, truncated, info


class SeatSuspensionControlVectorEnv(VectorEnv):
    """``num_envs`` episodes of :class:`SeatSuspensionControlEnv` stepped in one batched call.

    ``gymnasium.make_vec("qcar_gym/SeatSuspensionControl-v0", num_envs=N, vectorization_mode="vector_entry_point",
    **env_kwargs)`` builds it. The sub-envs share ONE generator (``self.np_random``, seeded by ``reset(seed=s)``):
    seeded runs are reproducible, and with ``N = 1`` they are the single env's, draw for draw; the sub-envs are
    not N single envs seeded ``s + i``.

    Parameters
    ----------
    num_envs : int
        Number of sub-envs (>= 1).
    autoreset_mode : AutoresetMode or str
        ``NEXT_STEP`` (default, as Gymnasium's vector CartPole): a sub-env whose episode ended is reset by the next
        ``step`` (reward 0, not terminated or truncated, its action ignored). ``SAME_STEP``: reset in the step
        that ends it, the last observation in ``infos["final_obs"]`` and the step's infos in
        ``infos["final_info"]``. ``DISABLED``: the caller resets ended sub-envs with
        ``reset(options={"reset_mask": mask})``; stepping one first raises ``ValueError``.
    **kwargs
        As for the single env.

    Notes
    -----
    Infos are Gymnasium's dict of ``(N,)`` arrays with ``_key`` masks (keys as the single env's).
    """

    metadata: ClassVar[dict] = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, *, autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 render_mode: str | None = None, **kwargs):
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (this env does not render), got {render_mode!r}")
        self.num_envs = check_num_envs(num_envs)
        self.autoreset_mode = parse_autoreset_mode(autoreset_mode)
        self.metadata = {"render_modes": [], "autoreset_mode": self.autoreset_mode}
        self.render_mode = None
        self.setup = ControlSetup(**kwargs)
        self.core = ControlBatch(self.setup, self.num_envs)
        self.single_action_space, self.single_observation_space = _spaces(self.core)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._ended = np.zeros(self.num_envs, dtype=np.bool_)
        self._started = False

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset every sub-env, or those of ``options["reset_mask"]`` (a bool ``(N,)`` array)."""
        super().reset(seed=seed)
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if options:
            raise ValueError(f"reset options other than 'reset_mask' are not supported, got keys {sorted(options)}")
        if mask is None:
            mask = np.ones(self.num_envs, dtype=np.bool_)
        elif not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_ and mask.shape == (self.num_envs,)
                  and mask.any()):
            raise ValueError(f"options['reset_mask'] must be a bool ndarray of shape ({self.num_envs},) with a "
                             f"True, got {mask!r}")
        idx = np.flatnonzero(mask)
        conditions = _start(self.setup, self.core, idx, self.np_random,
                            clear_noise=seed is not None or len(idx) == self.num_envs)
        self._ended[idx] = False
        self._started = True
        return self.core.observations(), self._masked(conditions, idx)

    def _masked(self, columns: dict[str, np.ndarray], idx: np.ndarray) -> dict[str, np.ndarray]:
        """Gymnasium vector infos: ``columns`` rows of sub-envs ``idx`` in ``(N,)`` arrays with ``_key`` masks."""
        infos: dict[str, np.ndarray] = {}
        if not columns or len(idx) == 0:
            return infos
        mask = np.zeros(self.num_envs, dtype=np.bool_)
        mask[idx] = True
        for key, col in columns.items():
            full = np.zeros(self.num_envs, dtype=col.dtype) if len(col) != self.num_envs else col
            if full is not col:
                full[idx] = col
            infos[key], infos["_" + key] = full, mask.copy()
        return infos

    def step(self, actions):
        if not self._started:
            raise ResetNeeded("call reset() before step()")
        n = self.num_envs
        a = check_actions(actions, (n, 1))
        if self.autoreset_mode == AutoresetMode.DISABLED and self._ended.any():
            raise ValueError(f"sub-envs {np.flatnonzero(self._ended).tolist()} have ended (autoreset_mode DISABLED): "
                             "reset them with reset(options={'reset_mask': mask}) before stepping")
        resetting = self._ended if self.autoreset_mode == AutoresetMode.NEXT_STEP else np.zeros(n, np.bool_)
        cost, y, u = self.core.step(a, self.np_random)
        rewards = -cost
        truncated = self.core.t >= self.setup.T
        terminated = np.zeros(n, dtype=np.bool_)
        info = self.setup.step_info(y[:, 0], y[:, 1], y[:, 2], u, a)
        if resetting.any():  # NEXT_STEP: these sub-envs start again instead
            idx, kept = np.flatnonzero(resetting), np.flatnonzero(~resetting)
            infos = self._masked({k: v[kept] for k, v in info.items()}, kept)
            infos.update(self._masked(_start(self.setup, self.core, idx, self.np_random, clear_noise=False), idx))
            rewards[idx] = 0.0
            truncated[idx] = False
        elif self.autoreset_mode == AutoresetMode.SAME_STEP and truncated.any():
            idx, kept = np.flatnonzero(truncated), np.flatnonzero(~truncated)
            before = self.core.observations()
            final_obs = np.full(n, None, dtype=object)
            for i in idx:
                final_obs[i] = before[i]
            infos = {"final_obs": final_obs, "_final_obs": truncated.copy(),
                     "final_info": self._masked({k: v[idx] for k, v in info.items()}, idx),
                     "_final_info": truncated.copy(), **self._masked({k: v[kept] for k, v in info.items()}, kept)}
            infos.update(self._masked(_start(self.setup, self.core, idx, self.np_random, clear_noise=False), idx))
        else:
            infos = self._masked(info, np.arange(n))
        self._ended = truncated.copy() if self.autoreset_mode != AutoresetMode.SAME_STEP else np.zeros(n, np.bool_)
        return self.core.observations(), rewards, terminated, truncated, infos


__all__ = ["SeatSuspensionControlEnv", "SeatSuspensionControlVectorEnv"]
