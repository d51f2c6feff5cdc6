"""Exact ISO 2631-1 Wk weighting of the model's sampled seat and head accelerations, batched over designs.

The Wk filter's 8 continuous states are appended to the model twice (one filter driven by the seat-surface
acceleration ``z_p''``, one by the head acceleration ``z_t''``: neither has a direct road term), and the
augmented 24-state system is discretised exactly for a road linear between samples (first-order hold, as
:func:`qcar_gym.model.simulate.simulate`): the weighted signals are the analog filter's output at the samples, not an
IIR approximation. The model part of the recursion is the sampled response itself, so one pass gives both.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qcar_gym.metrics.iso2631 import foh_matrices, vibration_metrics, wk_state_space
from qcar_gym.model.state_space import IP, IT, N_STATE, state_space
from qcar_gym.model.params import Params
from qcar_gym.model.simulate import Response, foh_states


@dataclass(frozen=True)
class WeightedResponse:
    """A sampled response with its Wk-weighted seat and head accelerations.

    Attributes
    ----------
    response : Response
        The model's sampled response (identical to :func:`qcar_gym.model.simulate.simulate`'s).
    aw_seat, aw_head : ndarray (n, n_samples)
        Wk-weighted seat-surface (``z_p''``) and head (``z_t''``) accelerations [m/s^2].
    dt : float
        Sampling step [s].
    """

    response: Response
    aw_seat: np.ndarray
    aw_head: np.ndarray
    dt: float

    @property
    def t(self) -> np.ndarray:
        return self.response.t

    @property
    def a_seat(self) -> np.ndarray:
        """Unweighted seat-surface acceleration ``z_p''`` [m/s^2]."""
        return self.response.a[:, IP]

    def metrics(self) -> dict[str, np.ndarray]:
        """ISO 2631-1 values over the record, each (n,): ``AW_seat, VDV_seat, MTVV_seat, AW_head, VDV_head,
        MTVV_head`` (AW, MTVV in m/s^2, VDV in m/s^1.75; :func:`qcar_gym.metrics.iso2631.vibration_metrics`). MTVV needs
        a record of at least 1 s."""
        out = {}
        for where, aw in (("seat", self.aw_seat), ("head", self.aw_head)):
            for k, v in vibration_metrics(aw, self.dt).items():
                out[f"{k}_{where}"] = v
        return out


def weighted_response(params: Params, X: np.ndarray, z_r: np.ndarray) -> WeightedResponse:
    """Sampled response and exact Wk-weighted seat/head accelerations of designs ``X`` (n, 4) (validated) to
    road samples ``z_r`` (one per ``params.t``), the system and filters starting at rest."""
    X = np.atleast_2d(np.asarray(X, dtype=float))
    z_r = np.asarray(z_r, dtype=float)
    t = params.t
    if z_r.shape != t.shape:
        raise ValueError(f"z_r must have one value per sample, shape {t.shape}, got {z_r.shape}")
    A8, B8 = state_space(params, X)
    wk = wk_state_space()
    nf = wk.A.shape[0]
    n, N = X.shape[0], N_STATE + 2 * nf
    A = np.zeros((n, N, N))
    A[:, :N_STATE, :N_STATE] = A8
    out_rows = np.zeros((n, 2, N))
    for j, coord in enumerate((IP, IT)):
        sl = slice(N_STATE + j * nf, N_STATE + (j + 1) * nf)
        A[:, sl, sl] = wk.A
        A[:, sl, :N_STATE] = wk.b[None, :, None] * A8[:, None, 4 + coord, :]  # B8 has no z_p'', z_t'' entry
        out_rows[:, j, sl] = wk.c  # the filter's d is 0
    B = np.zeros((n, N))
    B[:, :N_STATE] = B8
    Phi, G0, G1 = foh_matrices(A, B, params.dt)
    K = t.size
    xs = foh_states(Phi, G0, G1, z_r)  # (n, K, N)
    p = xs[:, :, :N_STATE]
    acc = np.einsum("nij,nkj->nki", A8[:, 4:, :], p) + B8[:, None, 4:] * z_r[None, :, None]
    aw = np.einsum("nji,nki->njk", out_rows, xs)  # (n, 2, K)
    resp = Response(
        t=t,
        z_r=np.broadcast_to(z_r, (n, K)).copy(),
        z=np.moveaxis(p[:, :, :4], 2, 1).copy(),
        v=np.moveaxis(p[:, :, 4:], 2, 1).copy(),
        a=np.moveaxis(acc, 2, 1).copy(),
        m_t=params.m_t,
    )
    return WeightedResponse(response=resp, aw_seat=aw[:, 0].copy(), aw_head=aw[:, 1].copy(), dt=params.dt)


__all__ = ["WeightedResponse", "weighted_response"]
