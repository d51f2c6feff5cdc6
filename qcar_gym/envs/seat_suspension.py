"""``qcar_gym/SeatSuspension-v0``: design the seat cushion and suspension of a quarter car in one step."""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.error import ResetNeeded

from qcar_gym.envs.context import context_space
from qcar_gym.envs.design_task import DesignTask, info_row
from qcar_gym.envs.spaces import action_space


class SeatSuspensionEnv(gym.Env[np.ndarray, np.ndarray]):
    """Choose the seat cushion ``(k_c, c_c)`` and suspension ``(k_s, c_s)`` of a quarter car with seated driver.

    Each episode is one design decision: the agent observes the (fixed) context, proposes a design, and is
    rewarded with minus the ride objective of that design (Gündoğdu 2007; the problem statement is ``docs/problem.md``).

    ## Action Space
    ``Box(-1, 1, (4,), float32)``, mapped affinely onto the design box (``prob.bounds``) in the order
    ``(k_c, c_c, k_s, c_s)``, in float64: ``x = lo + (a + 1) / 2 * (hi - lo)``
    (:func:`qcar_gym.envs.spaces.action_to_design`). Paper box: ``k_c`` 2 500-20 000 N/m, ``c_c`` 131.59-1 649.3
    N s/m, ``k_s`` 8 000-24 000 N/m, ``c_s`` 490-1 470 N s/m. A component outside ``[-1, 1]`` by more than one
    float32 ulp (:data:`~qcar_gym.envs.spaces.ACTION_TOLERANCE`), a non-finite component or a wrong shape
    raises ``ValueError`` (clip before stepping); within that rounding the design is pinned onto the box edge.

    ## Observation Space
    ``Box(0, high, (12,), float32)`` (``high`` 1 for flags, the largest float32 for ratios): the normalised
    context (driver, vehicle, road) of :mod:`qcar_gym.envs.context` -- ``m/65, m_s/240, m_u/36, k_y/160000,
    c_t/1360, k_t/45005.3``, a one-hot road type (step, bump, ISO 8608), the road level, speed and length.
    It is the same for every episode of one env (a random ISO road changes its phases, not its class or speed),
    so a contextual env can keep this API. With ``problem="robust"`` it is the base problem's context with the
    mass distribution's mean as ``m`` (80 kg for the default uniform 50-110 kg).

    ## Rewards
    ``reward = -J(x)`` for the design ``x`` of the action, where ``J`` is the chosen objective: ``"mixed"``
    (default) ``J_mixed = sum_i ((J_i - J_i*) / J_i*)^2`` over ``HA, CF, SD, TD`` with the ideal point ``J_i*``
    of the episode's problem, or one of ``"HA"``, ``"CF"``, ``"SD"``, ``"TD"``, ``"SMA"``. The best reward of the
    paper scenario is ``-0.3213698026`` at ``x = (2500, 145.868, 8000, 1470)``.

    With ``problem="ride"`` (the constrained random-road problem, :mod:`qcar_gym.problems.ride.problem`) the reward is
    ``-(f(x) + penalty * v(x))``: ``f`` one stationary metric (``objective="AW_seat"`` by default, or ``"AW_head"``,
    ``"HA_rms"``, ``"SMA_rms"``, ``"SD_rms"``, ``"TD_rms"``, ``"DTL"``) and ``v = max(rattle, 0) +
    max(road_holding, 0)`` the total constraint violation. The default ``penalty`` is
    :meth:`~qcar_gym.problems.ride.problem.RideProblem.default_penalty`, the project's one exact-penalty rule
    (:mod:`qcar_gym.problems.penalty`): ``P = 10 max(r, s)`` over a ``7^4`` grid of the box, ``r`` the largest ``(f* - f(x))
    / v(x)`` over its infeasible designs (``f*`` the best feasible value) and ``s = (max f - min f) / max v``, so
    that no infeasible design scores better than the constrained optimum (an exact penalty: the best reward is
    ``-f*``; a linear penalty cannot make EVERY infeasible design worse than every feasible one, the violation
    tends to 0 at the boundary). 389.7 (m/s^2 per unit violation) for ``AW_seat`` in the default scenario, where
    the best reward is ``-0.2801717``.

    With ``problem="robust"`` (one seat for a driver-mass distribution, :mod:`qcar_gym.problems.robust.problem`) the reward is
    ``-(f(x) + penalty * v(x))`` the same way: ``f`` a robust objective -- the mean (Gauss quadrature) or the
    worst case over the masses of a base metric (default the robust problem's own: ``AW_seat`` with
    ``statistic="mean"``, i.e. ``AW_seat_mean``; name ``"AW_seat_worst"`` or pass ``statistic="worst"`` for the
    other) -- and ``v`` the total violation of the constraints required for EVERY driver (each the max over the
    masses). The default ``penalty`` is :meth:`~qcar_gym.problems.robust.problem.RobustProblem.default_penalty`, the same rule on
    the robust objective (294.6 for ``AW_seat_mean`` in the default robust problem, where the best reward is
    ``-0.2544049``; it costs the robust reference solve, about 11 s CPU at construction -- pass ``penalty=`` to
    skip it).

    ## Starting State
    There is no dynamic state: ``reset`` returns the context. On a random ISO 8608 road (``road="iso8608"``
    with no ``"seed"`` in ``road_kwargs``) reset draws the episode's road seed from ``self.np_random``.

    ## Episode End
    Every episode is one step: ``terminated=True``, ``truncated=False``. Stepping again before ``reset`` raises
    :class:`gymnasium.error.ResetNeeded`.

    ## Info
    ``reset``: ``{}``, or ``{"road_seed": int}`` on a random road. ``step``: ``"x"`` the physical design
    ``(4,)`` float64, every metric ``"HA", "CF", "SD", "TD", "SMA", "VDV"`` (float), ``"J_mixed"`` (float) and
    ``"ideal"`` (``{"HA", "CF", "SD", "TD"} -> float``) unless ``mixed_info=False`` with an individual objective,
    and ``"road_seed"`` on a random road. With ``problem="ride"``: ``"x"``, every metric ``"AW_seat", "AW_head",
    "HA_rms", "SMA_rms", "SD_rms", "TD_rms", "DTL"``, each constraint value ``"rattle"`` [m] and
    ``"road_holding"`` (``<= 0`` feasible), ``"violation"`` (float) and ``"feasible"`` (bool). With
    ``problem="robust"``: ``"x"``, ``"<metric>_mean"`` and ``"<metric>_worst"`` of every base metric (ride base:
    ``AW_seat_mean, ..., DTL_worst``), each constraint's max over the masses, ``"violation"`` and ``"feasible"``
    (for every driver).

    ## Rendering
    ``render_mode=None`` (default) or ``"rgb_array"`` (what stable-baselines3 passes when it builds an env from its
    id): ``render()`` returns an RGB ``uint8`` array ``(320, 480, 3)`` of the last step's design -- its response on
    the episode's road with the design values and objective in the title (before the first step, a frame that says
    no design was chosen yet).

    ## Arguments
    ``gymnasium.make("qcar_gym/SeatSuspension-v0", objective="mixed", road="step", road_kwargs=None,
    mixed_info=True, preset="paper", render_mode=None, **overrides)``, or
    ``gymnasium.make("qcar_gym/SeatSuspension-v0", problem="ride", objective="AW_seat", road_class="C",
    speed=25.0, s_max=0.035, penalty=None, render_mode=None, **overrides)``, or
    ``gymnasium.make("qcar_gym/SeatSuspension-v0", problem="robust", objective=None, base="ride",
    statistic="mean", distribution="uniform", penalty=None, render_mode=None, **base_keywords)``

    * ``problem``: ``"paper"`` (default), ``"ride"`` or ``"robust"``. ``road``, ``road_kwargs``, ``mixed_info``
      and ``preset`` belong to the paper problem, ``road_class``, ``speed``, ``s_max`` and ``penalty`` (finite,
      >= 0) to the ride problem; giving one to the other raises ``ValueError``. The ride problem's road is
      stationary: there is no road seed, and its observation is that of an ISO 8608 road of its class and speed.
    * ``problem="robust"`` takes the keywords of ``qcar_gym.make_problem("robust", ...)``: ``base`` (``"ride"``
      or ``"paper"``), ``statistic``, ``distribution`` (``"uniform"``, ``"normal"`` or a
      :class:`~qcar_gym.problems.robust.problem.MassDistribution`) and the base problem's keywords (``road_class=``, ``speed=``,
      ``s_max=``, Params overrides except ``m``; ``road=``/``road_kwargs=``/``preset=`` for ``base="paper"``),
      and ``penalty``; ``mixed_info`` or a keyword its base does not take raises ``ValueError``. With
      ``base="paper"`` it has no constraints: ``v = 0``, and ``penalty`` is refused. ``render()`` draws the base
      problem's sampled response at the distribution's mean mass.

    * ``objective``: ``"mixed"`` (alias ``"J_mixed"``), ``"HA"``, ``"CF"``, ``"SD"``, ``"TD"``, ``"SMA"``;
      anything else raises ``ValueError``.
    * ``road``, ``road_kwargs``: ``"step"`` (the paper's), ``"bump"`` or ``"iso8608"`` and that road's
      arguments (:func:`qcar_gym.make_road`); ``road_kwargs={"seed": s}`` fixes an ISO road.
    * ``mixed_info``: see Info. The ideal point of a problem other than the paper preset on the step road is not
      cached in the package: the reference solver computes it on first use and memoises it in the process. That
      is expensive -- about 10 s for the step road with an override, 1 to 1.5 min for the bump or an ISO road,
      and that again for EVERY new random ISO road with ``objective="mixed"`` (each episode draws a new road). Individual objectives
      with ``mixed_info=False`` are cheap (one simulation per step).
    * ``**overrides``: any preset override of :func:`qcar_gym.make_problem` (``m, m_s, m_u, k_y, c_t, k_t,
      h, T, dt, bounds, ...``); unknown names raise ``ValueError``.

    The vector version (``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``) is
    :class:`~qcar_gym.envs.seat_suspension_vector.SeatSuspensionVectorEnv`; for stable-baselines3 see
    :mod:`qcar_gym.envs.sb3`.

    ## Example
    >>> import gymnasium as gym, numpy as np, qcar_gym
    >>> env = gym.make("qcar_gym/SeatSuspension-v0")
    >>> obs, info = env.reset(seed=0)
    >>> obs[:6]
    array([1., 1., 1., 1., 1., 1.], dtype=float32)
    >>> _, reward, terminated, truncated, info = env.step(np.array([-1, -1, -1, 1], dtype=np.float32))
    >>> round(float(reward), 4), terminated, truncated
    (-0.3409, True, False)
    >>> info["x"]
    array([2500.  ,  131.59, 8000.  , 1470.  ])

    ## Version History
    * v0: initial version (qcar-gym 0.1.0).
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 1}

    def __init__(self, objective: str | None = None, *, problem: str = "paper", road=None,
                 road_kwargs: dict | None = None, mixed_info: bool | None = None, preset: str | None = None,
                 penalty: float | None = None, render_mode: str | None = None, **overrides):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self._last: tuple[np.ndarray, float] | None = None  # (design, objective value) of the last step
        self.task = DesignTask(objective, problem=problem, road=road, road_kwargs=road_kwargs,
                               mixed_info=mixed_info, preset=preset, penalty=penalty, **overrides)
        self.action_space = action_space(len(self.task.bounds))
        self.observation_space = context_space()
        self._road_seed: int | None = None
        self._problem = None if self.task.draws_road else self.task.problem_for(None)
        self._needs_reset = True

    @property
    def problem(self):
        """The :class:`~qcar_gym.problems.paper.problem.Problem` of the current (or last) episode; ``None`` before the first
        reset on a random road."""
        return self._problem

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._road_seed, self._problem, obs, info = self.task.start_episode(self.np_random, options)
        self._needs_reset = False
        return obs, info

    def step(self, action):
        if self._needs_reset:
            raise ResetNeeded("call reset() before step(): every episode of this env is a single step")
        out = self.task.outcome(self._problem, action, self._road_seed, batched=False)
        self._needs_reset = True
        self._last = (out.info["x"][0].copy(), -float(out.rewards[0]))
        return self.task.observation.copy(), float(out.rewards[0]), True, False, info_row(out.info, 0)

    def render(self) -> np.ndarray | None:
        """With ``render_mode="rgb_array"``: an RGB ``uint8`` image ``(320, 480, 3)`` of the last step's design --
        its response on the episode's road (road, body and thorax displacement, head acceleration) with the design
        values and objective in the title (:func:`qcar_gym.envs.render.design_frame`); before the first step a
        frame of the same size saying so. Always ``None`` with ``render_mode=None``."""
        if self.render_mode is None:
            return None
        from qcar_gym.envs.render import design_frame, empty_frame

        if self._last is None:
            return empty_frame()

        x, value = self._last
        return design_frame(self.task.shown_problem(self._problem), x, value, self.task.metric)


__all__ = ["SeatSuspensionEnv"]
