"""The controlled quarter car with seated driver: continuous road-relative model with the seat Wk filter, batched.

State ``x = (y_t, y_p, y_s, y_u, z_t', z_p', z_s', z_u', xi_1..xi_8)`` (16): the four coordinates relative to
the road ``y = z - z_r`` [m], the absolute velocities [m/s] and the states of the ISO 2631-1 Wk filter driven by
the pelvis (seat) acceleration (:func:`qcar_gym.metrics.iso2631.wk_state_space`). With the road velocity
``w = z_r'`` and an actuator force ``u`` [N]

    ``x' = A x + B_u u + B_w w``,   ``B_w = [-1, -1, -1, -1, 0, ..., 0]``

(the ride problem's model of :mod:`qcar_gym.metrics.stationary` with the filter appended and a force input).
The filter's input is the pelvis acceleration INCLUDING the force's direct part (the seat actuator pushes the
pelvis), so ``B_u`` has filter rows ``b_wk * B_u[z_p'']``.

Actuators (:data:`ACTUATORS`): ``"suspension"`` -- ``u`` up on the body, down on the wheel, in parallel with
``k_s, c_s``; ``"seat"`` -- ``u`` up on the pelvis/seat, down on the body; ``"semi-active"`` -- the suspension
input (the variable damper's force beyond the design's ``c_s``, see :mod:`qcar_gym.control.setup`).

Outputs at a sample instant (rows of :attr:`ContinuousModel.outputs`, no feed-through): the Wk-weighted seat
acceleration ``a_w`` [m/s^2], the suspension deflection ``SD = z_s - z_u`` [m] and the dynamic tyre load over
the static load ``DTL = k_y (z_r - z_u) / ((m + m_s + m_u) g)`` (signed, compression positive). Sensors
(:data:`SENSOR_NAMES`): body and seat acceleration (with the force's feed-through), ``SD`` and its rate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qcar_gym.metrics.iso2631 import wk_state_space
from qcar_gym.metrics.stationary import G
from qcar_gym.model.params import Params
from qcar_gym.model.state_space import IP, IS, IU, first_order_matrix, mass_stiffness_damping

#: Actuator kinds, the first the default.
ACTUATORS: tuple[str, ...] = ("suspension", "seat", "semi-active")
#: Size of the augmented state (8 mechanical + 8 Wk filter states).
N_AUG = 16
#: Names of the augmented state's components, in order.
STATE_NAMES: tuple[str, ...] = ("y_t", "y_p", "y_s", "y_u", "v_t", "v_p", "v_s", "v_u",
                                *(f"wk_{i}" for i in range(1, 9)))
#: Names of the stage-cost outputs, in the row order of :attr:`ContinuousModel.outputs`.
OUTPUT_NAMES: tuple[str, ...] = ("a_w", "SD", "DTL")
#: Names of the sensors, in the row order of :attr:`ContinuousModel.sensors`.
SENSOR_NAMES: tuple[str, ...] = ("a_body", "a_seat", "SD", "SD_rate")
#: Row of the suspension's relative velocity ``z_s' - z_u'`` [m/s] in the augmented state.
V_REL_ROW: np.ndarray = np.zeros(N_AUG)
V_REL_ROW[4 + IS], V_REL_ROW[4 + IU] = 1.0, -1.0
V_REL_ROW.setflags(write=False)


def check_actuator(actuator) -> str:
    """``actuator`` if it is one of :data:`ACTUATORS`, else ``ValueError`` naming the allowed ones."""
    if not isinstance(actuator, str) or actuator not in ACTUATORS:
        raise ValueError(f"actuator must be one of {list(ACTUATORS)}, got {actuator!r}")
    return actuator


@dataclass(frozen=True)
class ContinuousModel:
    """Batched continuous model ``x' = A x + B_u u + B_w w`` of ``n`` (design, driver mass) rows.

    Attributes
    ----------
    A : ndarray (n, 16, 16)
    B_u : ndarray (n, 16)
        Force input [per N].
    B_w : ndarray (16,)
        Road-velocity input ``[-1, -1, -1, -1, 0, ...]``.
    outputs : ndarray (n, 3, 16)
        Rows of ``a_w`` [m/s^2], ``SD`` [m], ``DTL`` [1] (:data:`OUTPUT_NAMES`).
    sensors : ndarray (n, 4, 16), sensor_feedthrough : ndarray (n, 4)
        ``sensors @ x + sensor_feedthrough * u``: body and seat acceleration [m/s^2], ``SD`` [m], its rate [m/s].
    """

    A: np.ndarray
    B_u: np.ndarray
    B_w: np.ndarray
    outputs: np.ndarray
    sensors: np.ndarray
    sensor_feedthrough: np.ndarray


def force_input(masses: np.ndarray, actuator: str) -> np.ndarray:
    """Accelerations ``(n, 4)`` [m/s^2 per N] of ``(z_t, z_p, z_s, z_u)`` from a unit actuator force, for masses
    ``(n, 4)`` ``(m_t, m_p, m_s, m_u)`` [kg]."""
    check_actuator(actuator)
    b = np.zeros(masses.shape)
    if actuator == "seat":
        b[:, IP], b[:, IS] = 1.0 / masses[:, IP], -1.0 / masses[:, IS]
    else:  # suspension and semi-active: the force acts between body and wheel
        b[:, IS], b[:, IU] = 1.0 / masses[:, IS], -1.0 / masses[:, IU]
    return b


def continuous_model(params: Params, designs: np.ndarray, m: np.ndarray, actuator: str) -> ContinuousModel:
    """The controlled model of validated designs ``(n, 4)`` ``(k_c, c_c, k_s, c_s)`` with driver masses ``m``
    ``(n,)`` [kg] (the vehicle's other parameters from ``params``) and actuator ``actuator``."""
    designs = np.atleast_2d(np.asarray(designs, dtype=float))
    n = designs.shape[0]
    m = np.broadcast_to(np.asarray(m, dtype=float), (n,))
    M, K, C = mass_stiffness_damping(params, designs, m)
    A8 = first_order_matrix(M, K, C)
    wk = wk_state_space()
    A = np.zeros((n, N_AUG, N_AUG))
    A[:, :8, :8] = A8
    A[:, 8:, 8:] = wk.A
    A[:, 8:, :8] = wk.b[None, :, None] * A8[:, None, 4 + IP, :]  # filter input: the pelvis acceleration
    acc_u = force_input(M, actuator)
    B_u = np.zeros((n, N_AUG))
    B_u[:, 4:8] = acc_u
    B_u[:, 8:] = wk.b[None, :] * acc_u[:, IP, None]  # the force's direct part of the pelvis acceleration
    B_w = np.zeros(N_AUG)
    B_w[:4] = -1.0
    outputs = np.zeros((n, 3, N_AUG))
    outputs[:, 0, 8:] = wk.c  # d = 0: no feed-through
    outputs[:, 1, IS], outputs[:, 1, IU] = 1.0, -1.0
    outputs[:, 2, IU] = -params.k_y / ((m + params.m_s + params.m_u) * G)
    sensors = np.zeros((n, 4, N_AUG))
    sensors[:, 0, :8] = A8[:, 4 + IS]
    sensors[:, 1, :8] = A8[:, 4 + IP]
    sensors[:, 2, IS], sensors[:, 2, IU] = 1.0, -1.0
    sensors[:, 3] = V_REL_ROW
    feed = np.zeros((n, 4))
    feed[:, 0], feed[:, 1] = acc_u[:, IS], acc_u[:, IP]
    return ContinuousModel(A=A, B_u=B_u, B_w=B_w, outputs=outputs, sensors=sensors, sensor_feedthrough=feed)


def zoh_matrices(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation ``x_{k+1} = Phi x_k + Gamma u_k`` of ``x' = A x + B u`` (batched
    ``A`` (n, N, N), ``B`` (n, N)) over ``dt`` [s]: one matrix exponential of ``[[A, B], [0, 0]] dt``."""
    from scipy.linalg import expm

    n, N = A.shape[0], A.shape[-1]
    Mx = np.zeros((n, N + 1, N + 1))
    Mx[:, :N, :N] = A
    Mx[:, :N, N] = B
    E = expm(Mx * dt)
    return E[:, :N, :N], E[:, :N, N]


def van_loan_noise(A: np.ndarray, B_w: np.ndarray, dt: float) -> np.ndarray:
    """Covariance ``(n, N, N)`` of the noise ``e_k = int_0^dt e^{A (dt - s)} B_w w(s) ds`` for a white ``w`` of
    unit two-sided density (``E w(t) w(s) = delta(t - s)``), by Van Loan's matrix exponential of
    ``[[-A, B_w B_w^T], [0, A^T]] dt``: with blocks ``F12, F22`` it is ``F22^T F12`` (symmetrised)."""
    from scipy.linalg import expm

    n, N = A.shape[0], A.shape[-1]
    V = np.zeros((n, 2 * N, 2 * N))
    V[:, :N, :N] = -A
    V[:, :N, N:] = np.outer(B_w, B_w)
    V[:, N:, N:] = np.swapaxes(A, 1, 2)
    E = expm(V * dt)
    Qd = np.swapaxes(E[:, N:, N:], 1, 2) @ E[:, :N, N:]
    return 0.5 * (Qd + np.swapaxes(Qd, 1, 2))


def stationary_covariance(A: np.ndarray, B_w: np.ndarray) -> np.ndarray:
    """Stationary state covariance ``(n, N, N)`` of ``x' = A x + B_w w`` (stable ``A``, unit-density white ``w``):
    ``A P + P A^T + B_w B_w^T = 0`` by ``scipy.linalg.solve_continuous_lyapunov`` per row (the sampled process
    has the same covariance, so it also solves the exact discrete Lyapunov equation)."""
    from scipy.linalg import solve_continuous_lyapunov

    P = np.empty(A.shape)
    W = np.outer(B_w, B_w)
    for i in range(A.shape[0]):
        P[i] = solve_continuous_lyapunov(A[i], -W)
    return 0.5 * (P + np.swapaxes(P, 1, 2))


def covariance_factor(P: np.ndarray, rank: int | None = None) -> np.ndarray:
    """``L`` ``(n, N, r)`` with ``L L^T = P`` for symmetric positive semi-definite ``P`` ``(n, N, N)``, from the
    eigen-decomposition (eigenvalues clipped at 0: rounding only). ``rank``: keep the ``r`` largest eigenpairs
    (default all ``N``); the dropped part is measured by :func:`dropped_fraction`."""
    lam, V = np.linalg.eigh(P)  # ascending
    lam = np.maximum(lam, 0.0)
    r = P.shape[-1] if rank is None else int(rank)
    lam, V = lam[:, ::-1][:, :r], V[:, :, ::-1][:, :, :r]
    return V * np.sqrt(lam)[:, None, :]


def numerical_rank(P: np.ndarray, rtol: float) -> int:
    """The largest over the batch of the number of eigenvalues of ``P`` ``(n, N, N)`` above ``rtol`` times its
    largest one."""
    lam = np.linalg.eigvalsh(P)
    return int((lam > rtol * lam[:, -1:]).sum(axis=1).max())


def dropped_fraction(P: np.ndarray, rank: int) -> float:
    """The largest eigenvalue ``P`` loses in a rank-``rank`` factor (:func:`covariance_factor`), relative to its
    largest eigenvalue, over the batch."""
    lam = np.linalg.eigvalsh(P)[:, ::-1]
    if rank >= P.shape[-1]:
        return 0.0
    return float((np.maximum(lam[:, rank], 0.0) / lam[:, 0]).max())


__all__ = ["ACTUATORS", "ContinuousModel", "N_AUG", "OUTPUT_NAMES", "SENSOR_NAMES", "STATE_NAMES", "V_REL_ROW",
           "check_actuator", "continuous_model", "covariance_factor", "dropped_fraction", "force_input",
           "numerical_rank", "stationary_covariance", "van_loan_noise", "zoh_matrices"]
