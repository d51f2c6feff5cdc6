"""The batched simulation core of the control env: ``n`` plants stepped with a few fused numpy calls.

:class:`ControlBatch` holds the states of ``n`` episodes and advances them all at once,

    ``x <- x Phi^T + u Gamma^T + e``,   ``e = xi L^T``,   ``xi ~ N(0, I_r)``,

with one shared plant (one GEMM per step, which also gives the outputs and the stage cost) or one plant per
episode (a condition or design per episode: batched matrix-vector products). The standard normals are drawn from the caller's generator in blocks of several steps
(``rng.standard_normal((B * n, r))``, then one GEMM), so a step costs a handful of numpy calls. The single env
(``n = 1``) and the vector env both run this class: same seed, same draws, same numbers.
"""

from __future__ import annotations

import numpy as np

from qcar_gym.control.plant import N_AUG
from qcar_gym.control.setup import ControlSetup, DiscretePlant
from qcar_gym.envs.spaces import ACTION_TOLERANCE

#: Standard normals drawn per block: ``B = clip(NOISE_BLOCK // n, 1, MAX_BLOCK_STEPS)`` steps at a time.
NOISE_BLOCK = 1 << 16
MAX_BLOCK_STEPS = 256


def check_actions(actions, shape: tuple[int, ...]) -> np.ndarray:
    """Validated actions as a float64 ``(n,)`` copy (``n = prod(shape)``).

    Raises ``ValueError`` for a non-numeric dtype, a shape other than ``shape``, a non-finite component, or a
    component outside ``[-1, 1]`` by more than :data:`~qcar_gym.envs.spaces.ACTION_TOLERANCE` (one float32 ulp;
    within it the action is pinned onto the bound, as :func:`qcar_gym.envs.spaces.action_to_design` does).
    """
    arr = np.asarray(actions)
    if arr.dtype.kind not in "iuf":
        raise ValueError(f"action must be a real numeric array of shape {shape}, got dtype {arr.dtype} ({actions!r})")
    if arr.shape != shape:
        raise ValueError(f"action must have shape {shape}, got shape {arr.shape}")
    a = arr.astype(np.float64).reshape(-1)
    top = abs(a.item()) if a.size == 1 else np.abs(a).max()  # one sub-env: a Python float is cheaper
    if not top <= 1.0:  # NaN fails too
        bad = ~np.isfinite(a)
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f"action[{i}] must be finite, got {float(a[i])!r}")
        if top > 1.0 + ACTION_TOLERANCE:
            i = int(np.argmax(np.abs(a)))
            raise ValueError(f"action[{i}] = {float(a[i])!r} is outside the action space [-1, 1] "
                             f"(tolerance {ACTION_TOLERANCE:.3g}); clip actions before stepping")
        np.clip(a, -1.0, 1.0, out=a)
    return a


#: Columns of the core's state buffers: ``[x (16) | u | y (3) | sqrt(w) y (3) | sqrt(r) u]``.
WIDTH = N_AUG + 1 + 3 + 4


class _Views:
    """Fixed views of one state buffer ``(n, WIDTH)``."""

    def __init__(self, buf: np.ndarray):
        N = N_AUG
        self.buf, self.x, self.u, self.xu = buf, buf[:, :N], buf[:, N], buf[:, :N + 1]
        self.y, self.root_cost = buf[:, N + 1:N + 4], buf[:, N + 4:]


def _rowmat(x: np.ndarray, MT: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Row-wise ``x_i @ MT_i``: ``x`` (n, k) with one ``MT`` (1, k, m) for all rows or one per row (n, k, m)."""
    if MT.shape[0] == 1:
        return np.matmul(x, MT[0], out=out)
    res = np.matmul(x[:, None, :], MT)[:, 0, :]
    if out is None:
        return res
    out[...] = res
    return out


class ControlBatch:
    """States, plants and observations of ``n`` control episodes, stepped together.

    Parameters
    ----------
    setup : ControlSetup
        The task (actuator, cost, observation, nominal plant).
    n : int
        Number of episodes.
    per_episode : bool or None
        Whether every episode has its own plant (:meth:`set_plants`; e.g. a design per episode); default: when
        ``setup`` has a condition distribution.

    Without per-episode plants all episodes share the nominal plant. Observations are float32 copies: the state divided by its passive stationary RMS at the
    nominal condition (``"state"``), or the noisy sensors so scaled and the last force over ``u_ref``
    (``"sensors"``); with a condition distribution the normalised condition follows.
    """

    def __init__(self, setup: ControlSetup, n: int, per_episode: bool | None = None):
        self.setup = setup
        self.n = n
        nominal = setup.nominal_plant
        has_distribution = setup.condition_distribution is not None
        self.per_episode = has_distribution if per_episode is None else bool(per_episode)
        if has_distribution and not self.per_episode:
            raise ValueError("a setup with a condition_distribution needs per_episode=True (a plant per episode)")
        self.n_conditions = len(setup.condition_distribution.names) if has_distribution else 0
        self._load(np.arange(n) if self.per_episode else None, nominal)
        N = nominal.Phi.shape[-1]
        # two alternating buffers [x (N) | u (1) | y (3) | sqrt(w) y (3), sqrt(r) u (1)]; the step product writes
        # the next one from the current one, so the views below are made once
        self._bufs = [np.zeros((n, WIDTH)), np.zeros((n, WIDTH))]
        self._views = [_Views(b) for b in self._bufs]
        self._cur = 0
        self._ones = np.ones(4)
        self.t = np.zeros(n, dtype=np.int64)
        self.sensors_obs = setup.observation == "sensors"
        self._inv_scale = 1.0 / (setup.sensor_scale if self.sensors_obs else setup.state_scale)
        self._sigma = np.asarray(setup.sensor_noise)
        self.obs_dim = (5 if self.sensors_obs else N) + self.n_conditions
        self.condition_obs = np.zeros((n, self.n_conditions), dtype=np.float32)
        self._v = np.zeros((n, 4))  # the sensor noise of the current observation
        self._block = int(np.clip(NOISE_BLOCK // n, 1, MAX_BLOCK_STEPS))
        self._e = self._vbuf = None
        self._j = self._block  # next row of the noise buffer; == block: empty

    # Plants -------------------------------------------------------------------------------------
    def _load(self, idx: np.ndarray | None, plant: DiscretePlant) -> None:
        """Store ``plant`` (rows for ``idx``; ``None``: the one shared plant) in transposed, step-ready form."""
        arrays = {"stepT": self._step_matrix(plant), "noiseT": np.swapaxes(plant.noise, 1, 2),
                  "P0T": np.swapaxes(plant.P0_factor, 1, 2),
                  "sensT": np.concatenate([np.swapaxes(plant.sensors, 1, 2), plant.sensor_feedthrough[:, None, :]],
                                          axis=1),
                  "c_s": plant.c_s}
        for name, value in arrays.items():
            if idx is None:
                setattr(self, "_" + name, np.ascontiguousarray(value))
            else:
                if not hasattr(self, "_" + name) or getattr(self, "_" + name).shape[0] != self.n:
                    setattr(self, "_" + name, np.zeros((self.n,) + value.shape[1:]))
                getattr(self, "_" + name)[idx] = value[0] if value.shape[0] == 1 else value
        self._shared_c_s = float(plant.c_s[0]) if idx is None else None

    def _step_matrix(self, plant: DiscretePlant) -> np.ndarray:
        """``(b, WIDTH, WIDTH)``: a buffer row ``[x, u, ...] @ it`` is ``[Phi x + Gamma u, u, y, sqrt(w) y,
        sqrt(r) u]`` with the outputs ``y = (a_w, SD, DTL)`` at ``x``: one product gives the next state (before
        its noise), keeps the force, and gives the outputs and the stage cost's square roots."""
        b, N = plant.Phi.shape[:2]
        M = np.zeros((b, WIDTH, WIDTH))
        M[:, :N, :N] = np.swapaxes(plant.Phi, 1, 2)
        M[:, N, :N] = plant.Gamma
        M[:, N, N] = 1.0
        outT = np.swapaxes(plant.outputs, 1, 2)
        M[:, :N, N + 1:N + 4] = outT
        M[:, :N, N + 4:N + 7] = outT * np.sqrt(self.setup.output_weights)
        M[:, N, N + 7] = np.sqrt(self.setup.force_weight)
        return M

    def set_plants(self, idx: np.ndarray, plant: DiscretePlant, condition_obs: np.ndarray | None = None) -> None:
        """Give episodes ``idx`` the plant rows of ``plant`` (one per index, or one for all of them; e.g. from
        :meth:`ControlSetup.plant <qcar_gym.control.setup.ControlSetup.plant>`) and, with a condition
        distribution, their normalised conditions ``(len(idx), k)``."""
        if not self.per_episode:
            raise ValueError("set_plants needs per_episode=True (one plant per episode)")
        if self.n_conditions and condition_obs is None:
            raise ValueError("with a condition distribution set_plants needs the episodes' normalised conditions")
        self._load(idx, plant)
        if self.n_conditions:
            self.condition_obs[idx] = condition_obs
        self._j = self._block  # the drawn-ahead road noise was shaped by the old plants: draw afresh

    # Episodes -----------------------------------------------------------------------------------
    def reset(self, idx: np.ndarray, rng: np.random.Generator, *, clear_noise: bool) -> None:
        """Start episodes ``idx``: ``x_0`` from the passive stationary law, step 0, no last force, and (sensors)
        the first observation's noise; ``clear_noise`` discards the drawn-ahead road noise (a seeded reset)."""
        if clear_noise:
            self._j = self._block
        k, N = len(idx), self.x.shape[1]
        xi = rng.standard_normal((k, N))
        P0T = self._P0T
        buf = self._bufs[self._cur]
        buf[idx, :N] = xi @ P0T[0] if P0T.shape[0] == 1 else np.matmul(xi[:, None, :], P0T[idx])[:, 0, :]
        buf[idx, N] = 0.0
        self.t[idx] = 0
        if self.sensors_obs:
            self._v[idx] = rng.standard_normal((k, 4)) * self._sigma

    def _noise(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray | None]:
        """This step's road noise ``(n, 16)`` and next observation's sensor noise ``(n, 4)`` (or ``None``)."""
        if self._j == self._block:
            B, n, r = self._block, self.n, self._noiseT.shape[1]
            xi = rng.standard_normal((B * n, r))
            if self._noiseT.shape[0] == 1:
                self._e = (xi @ self._noiseT[0]).reshape(B, n, -1)
            else:
                self._e = np.swapaxes(np.matmul(xi.reshape(B, n, r).swapaxes(0, 1), self._noiseT), 0, 1)
            self._vbuf = (rng.standard_normal((B, n, 4)) * self._sigma) if self.sensors_obs else None
            self._j = 0
        j = self._j
        self._j += 1
        return self._e[j], (None if self._vbuf is None else self._vbuf[j])

    def step(self, actions: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance every episode one period under validated ``actions`` ``(n,)``.

        Returns the stage costs ``(n,)``, the outputs ``(n, 3)`` ``(a_w, SD, DTL)`` at the state the step
        started from and the held forces ``(n,)`` [N].
        """
        cur, nxt = self._views[self._cur], self._views[1 - self._cur]
        c_s = self._shared_c_s if self._shared_c_s is not None else self._c_s
        u = self.setup.forces(actions, cur.x, c_s)
        cur.u[...] = u
        e, v = self._noise(rng)
        _rowmat(cur.buf, self._stepT, out=nxt.buf)
        nxt.x += e
        # the sum of squares as a matrix-vector product: cheaper than a reduction for small n
        cost = np.dot(nxt.root_cost * nxt.root_cost, self._ones)
        self._cur = 1 - self._cur
        self.t += 1
        if v is not None:
            self._v = v
        return cost, nxt.y.copy(), u

    @property
    def x(self) -> np.ndarray:
        """The current states ``(n, 16)`` (a view: write only through :meth:`reset` and :meth:`step`)."""
        return self._views[self._cur].x

    @property
    def u_prev(self) -> np.ndarray:
        """The force [N] held over the last step ``(n,)`` (0 after a reset; a view)."""
        return self._views[self._cur].u

    def observations(self) -> np.ndarray:
        """Current observations, a fresh float32 ``(n, obs_dim)`` array."""
        if not (self.sensors_obs or self.n_conditions):  # the state alone: one product, in float32
            return np.multiply(self.x, self._inv_scale, dtype=np.float32)
        obs = np.empty((self.n, self.obs_dim), dtype=np.float32)
        if self.sensors_obs:
            s = _rowmat(self._views[self._cur].xu, self._sensT)  # sensors @ x + feed-through * (last force)
            s += self._v
            np.multiply(s, self._inv_scale, out=obs[:, :4], casting="unsafe")
            np.multiply(self.u_prev, 1.0 / self.setup.u_ref, out=obs[:, 4], casting="unsafe")
            k = 5
        else:
            k = self.x.shape[1]
            np.multiply(self.x, self._inv_scale, out=obs[:, :k], casting="unsafe")
        if self.n_conditions:
            obs[:, k:] = self.condition_obs
        return obs


__all__ = ["ControlBatch", "MAX_BLOCK_STEPS", "NOISE_BLOCK", "check_actions"]
