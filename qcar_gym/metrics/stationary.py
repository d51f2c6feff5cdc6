"""Exact stationary response of the model to an ISO 8608 random road, batched over designs.

Road-relative coordinates make the road a white-noise input: with ``y = z - 1 z_r`` (every coordinate relative
to the road) and the road velocity ``w = z_r'``, ``K 1 = k_y e_u`` and ``C 1 = 0`` (a chain of links ending in
the tyre spring) turn ``M z'' + C z' + K z = k_y e_u z_r`` into

    ``y' = z' - 1 w``,   ``M z'' = -K y - C z'``,

i.e. ``s' = A s + B w`` with the model's own ``A`` and ``B = [-1, 0]``. At speed ``v`` the ISO 8608 road
velocity is white with two-sided density ``q = 2 pi^2 G_d(n0) n0^2 v`` [m^2/s] (:func:`road_velocity_density`),
so the state covariance solves ``A P + P A^T + q B B^T = 0``.

That Lyapunov equation is solved in closed form in modal coordinates (:mod:`qcar_gym.model.modes`): with right
eigenvectors ``x_i = [v_i, lam_i v_i]`` and the input's modal weights ``g_i = k_y v_i[u] / (lam_i den_i)``,
``E[eta eta^H]_ij = -q g_i conj(g_j) / (lam_i + conj(lam_j))``. Every output is ``rho . eta`` (``rho_i = v_i[s] -
v_i[u]`` for the suspension deflection, ``v_i[u]`` for the tyre's, ``lam_i^2 v_i[k]`` for the acceleration of
coordinate ``k``: no feed-through, the road only pushes the unsprung mass). The Wk-weighted accelerations append
the fixed filter in its own modal form (:data:`qcar_gym.metrics.iso2631.WK_MODAL`: ``xi' = p xi + beta a``) and solve
the cross and filter blocks of the augmented Lyapunov equation the same way; every denominator is a sum of two
stable eigenvalues (``p_k + conj(lam_i)``, ``p_k + conj(p_l)``), never a difference, so a plant mode close to a
filter pole costs no accuracy. Designs whose eigenvectors are ill-conditioned (near-repeated modes,
``cond > COND_LIMIT``) are solved instead with ``scipy.linalg.solve_continuous_lyapunov`` on the augmented real
system (:func:`lyapunov_metrics`, also the tests' independent check).

Each design's numbers come from its own rows only (no reduction across the batch): they do not depend on its
batch neighbours, to the last bit. Large batches go in chunks of :data:`CHUNK` designs (one modal decomposition
each) and blocks of 1 024 (the ``(designs, 8, 8)`` covariances, in reused buffers).
"""

from __future__ import annotations

import numpy as np

from qcar_gym.metrics.iso2631 import WK_MODAL, wk_state_space
from qcar_gym.model.state_space import IP, IS, IT, IU, as_designs, first_order_matrix, mass_stiffness_damping
from qcar_gym.model.modes import COND_LIMIT, modes
from qcar_gym.model.params import Params
from qcar_gym.model.roads import ISO8608_GD0
from qcar_gym.model.workspace import FRESH, Workspace, thread_workspace

#: ISO 8608 reference spatial frequency [cycle/m].
N0 = 0.1
#: Gravity [m/s^2] of the static tyre load in ``DTL``.
G = 9.81
#: Stationary metrics, in this order, with units.
STATIONARY_METRICS: tuple[str, ...] = ("AW_seat", "AW_head", "HA_rms", "SMA_rms", "SD_rms", "TD_rms", "DTL")
UNITS: dict[str, str] = {
    "AW_seat": "m/s^2", "AW_head": "m/s^2", "HA_rms": "m/s^2", "SMA_rms": "m/s^2", "SD_rms": "m", "TD_rms": "m",
    "DTL": "1",
}


def road_velocity_density(road_class: str, speed: float) -> float:
    """Two-sided spectral density ``q = 2 pi^2 G_d(n0) n0^2 v`` [m^2/s] of the ISO 8608 road velocity at
    ``speed`` [m/s] (the one-sided displacement PSD in time frequency is ``G_d(n0) n0^2 v / f^2``)."""
    if road_class not in ISO8608_GD0:
        raise ValueError(f"road_class must be one of {sorted(ISO8608_GD0)}, got {road_class!r}")
    return 2.0 * np.pi**2 * ISO8608_GD0[road_class] * N0**2 * float(speed)


def _static_load(params: Params, m: np.ndarray | None = None) -> float | np.ndarray:
    return ((params.m if m is None else m) + params.m_s + params.m_u) * G


def _finish(params: Params, var: dict[str, np.ndarray], m: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """RMS metrics (and ``DTL``) from the variances ``AW_seat, AW_head, HA, SMA, SD, TD``."""
    out = {k: np.sqrt(np.maximum(var[k], 0.0)) for k in ("AW_seat", "AW_head")}
    out["HA_rms"] = np.sqrt(np.maximum(var["HA"], 0.0))
    out["SMA_rms"] = np.sqrt(np.maximum(var["SMA"], 0.0))
    out["SD_rms"] = np.sqrt(np.maximum(var["SD"], 0.0))
    out["TD_rms"] = np.sqrt(np.maximum(var["TD"], 0.0))
    out["DTL"] = params.k_y * out["TD_rms"] / _static_load(params, m)
    return {k: out[k] for k in STATIONARY_METRICS}


def _wk_coefficients() -> tuple[np.ndarray, np.ndarray]:
    p, beta, gamma = WK_MODAL.p, WK_MODAL.beta, WK_MODAL.gamma
    D = gamma[:, None] * np.conj(gamma)[None, :] / (p[:, None] + np.conj(p)[None, :])
    return np.conj(p), (beta @ D) * np.conj(beta)


_WK_CONJ_POLES, _WK_COEF = _wk_coefficients()


def _wk_kernel(lam: np.ndarray) -> np.ndarray:
    """``F(lam) = sum_k c_k / (conj(p_k) + lam)`` over the Wk filter's poles ``p_k``, elementwise on ``lam``."""
    return (_WK_COEF / (_WK_CONJ_POLES + lam[..., None])).sum(axis=-1)


_KEEP_FROM = 32  # blocks from this size use the kept workspace (below: plain arrays, fewer steps)
_BLOCK = 1024  # designs per block of the (designs, 8, 8) modal covariances (arrays reused block to block)


def _modal_variances(params: Params, X: np.ndarray, m: np.ndarray | None = None, ws: Workspace = FRESH
                     ) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Variances at unit road-velocity density (``q = 1``) by the modal closed form and each design's worst
    eigenvalue condition number (``m`` each row's driver mass ``(n,)`` or ``None``), for one chunk of designs
    (one modal decomposition; the covariances in blocks of :data:`_BLOCK` designs)."""
    ws = ws if X.shape[0] >= _KEEP_FROM else FRESH
    md = modes(params, X, m, ws=ws)  # its arrays in the kept buffers too (a chunk's modes: several MB)
    n = md.lam.shape[0]
    out = {k: np.empty(n) for k in ("HA", "SMA", "SD", "TD", "AW_seat", "AW_head")}
    for i in range(0, n, _BLOCK):
        j = min(i + _BLOCK, n)
        _block_variances(params, md.lam[i:j], md.v[i:j], md.den[i:j], {k: v[i:j] for k, v in out.items()}, ws)
    return out, md.cond.max(axis=1)


def _block_variances(params: Params, lam: np.ndarray, v: np.ndarray, den: np.ndarray, out: dict, ws: Workspace
                     ) -> None:
    """The variances of one block of designs into ``out`` (views of the chunk's arrays)."""
    b = lam.shape[0]
    g = np.multiply(v[..., IU], params.k_y, out=ws.get("st.g", (b, 8), complex))
    g /= np.multiply(lam, den, out=ws.get("st.t8", (b, 8), complex))  # modal weights of B = [-1, 0]
    gc = np.conj(g, out=ws.get("st.t8", (b, 8), complex))
    S = np.multiply(g[:, :, None], gc[:, None, :], out=ws.get("st.S", (b, 8, 8), complex))
    np.negative(S, out=S)
    lc = np.conj(lam, out=ws.get("st.t8", (b, 8), complex))
    S /= np.add(lam[:, :, None], lc[:, None, :], out=ws.get("st.D", (b, 8, 8), complex))  # (b, 8, 8)
    conj = ws.get("st.conj", (b, 8), complex)

    def var(rho: np.ndarray, key: str) -> None:
        out[key][...] = np.einsum("ni,nij,nj->n", rho, S, np.conj(rho, out=conj)).real

    lam2 = np.multiply(lam, lam, out=ws.get("st.lam2", (b, 8), complex))
    rho_seat = np.multiply(lam2, v[..., IP], out=ws.get("st.rho_seat", (b, 8), complex))
    rho_head = np.multiply(lam2, v[..., IT], out=ws.get("st.rho_head", (b, 8), complex))
    rho = ws.get("st.rho", (b, 8), complex)
    var(rho_head, "HA")
    var(np.multiply(lam2, v[..., IS], out=rho), "SMA")
    var(np.subtract(v[..., IS], v[..., IU], out=rho), "SD")
    var(v[..., IU], "TD")
    # Filter blocks: with D_kl = gamma_k conj(gamma_l) / (p_k + conj(p_l)) (Hermitian, fixed) the weighted
    # variance gamma^T E[xi xi^H] conj(gamma) collapses to 2 Re sum_i conj(m_i) rho_i F(lam_i), m = rho^T S,
    # F(lam) = sum_k c_k / (conj(p_k) + lam), c_k = (beta^T D)_k conj(beta_k): all denominators sums of poles.
    F = _wk_kernel(lam)
    for key, rho in (("AW_seat", rho_seat), ("AW_head", rho_head)):
        mS = np.einsum("ni,nij->nj", rho, S, out=ws.get("st.mS", (b, 8), complex))
        out[key][...] = np.einsum("nj,nj,nj->n", np.conj(mS, out=mS), rho, F).real
        out[key] *= 2.0


def augmented_system(params: Params, X: np.ndarray, m: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Real road-relative model with the Wk filter appended twice (seat, head): ``A`` (n, 24, 24), ``B`` (n, 24)
    for the road velocity, and output rows ``{"AW_seat", "AW_head", "HA", "SMA", "SD", "TD"}`` (n, 24)
    (``m`` (n,): each row's driver mass, default ``params.m``)."""
    X = np.atleast_2d(np.asarray(X, dtype=float))
    n = X.shape[0]
    M, K, C = mass_stiffness_damping(params, X, m)
    A8 = first_order_matrix(M, K, C)
    wk = wk_state_space()
    nf = wk.A.shape[0]
    N = 8 + 2 * nf
    A = np.zeros((n, N, N))
    A[:, :8, :8] = A8
    rows = {}
    for j, (key, coord) in enumerate((("AW_seat", IP), ("AW_head", IT))):
        sl = slice(8 + j * nf, 8 + (j + 1) * nf)
        A[:, sl, sl] = wk.A
        A[:, sl, :8] = wk.b[None, :, None] * A8[:, None, 4 + coord, :]  # filter input: that acceleration
        r = np.zeros((n, N))
        r[:, sl] = wk.c  # d = 0
        rows[key] = r
    B = np.zeros((n, N))
    B[:, :4] = -1.0
    for key, row in (("HA", A8[:, 4 + IT]), ("SMA", A8[:, 4 + IS])):
        r = np.zeros((n, N))
        r[:, :8] = row
        rows[key] = r
    for key, (i, j) in (("SD", (IS, IU)), ("TD", (IU, None))):
        r = np.zeros((n, N))
        r[:, i] = 1.0
        if j is not None:
            r[:, j] = -1.0
        rows[key] = r
    return A, B, rows


def _lyapunov_variances(params: Params, X, q: float | np.ndarray, m: np.ndarray | None = None
                        ) -> dict[str, np.ndarray]:
    from scipy.linalg import solve_continuous_lyapunov

    X = np.atleast_2d(np.asarray(X, dtype=float))
    A, B, rows = augmented_system(params, X, m)
    qs = np.broadcast_to(np.asarray(q, dtype=float), (X.shape[0],))
    var = {k: np.empty(X.shape[0]) for k in rows}
    for i in range(X.shape[0]):
        P = solve_continuous_lyapunov(A[i], -qs[i] * np.outer(B[i], B[i]))
        for k, r in rows.items():
            var[k][i] = r[i] @ P @ r[i]
    return var


def lyapunov_metrics(params: Params, X, q: float | np.ndarray, m: np.ndarray | None = None
                     ) -> dict[str, np.ndarray]:
    """The same metrics by ``scipy.linalg.solve_continuous_lyapunov`` per design on :func:`augmented_system`
    (slow; the fallback for ill-conditioned modes and the independent check of the closed form). ``q`` a float or
    one density per row, ``m`` each row's driver mass (n,) or ``None``."""
    return _finish(params, _lyapunov_variances(params, X, q, m), m)


#: Designs per modal decomposition of a large batch (one call of ``modes`` per chunk, its arrays and the blocks'
#: in the kept workspace: a few MB, so that a batch of 10^6 designs stays within about 260 MB).
CHUNK = 2048


def unit_variances(params: Params, X: np.ndarray, m: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Variances ``AW_seat, AW_head, HA, SMA, SD, TD`` (each (n,)) of validated designs ``X`` (n, 4) at unit
    road-velocity density ``q = 1`` m^2/s. Every variance is linear in ``q``: the road (class and speed) scales
    them, the design and the driver mass ``m`` ((n,) or ``None``) shape them. Ill-conditioned designs
    (``cond > COND_LIMIT``) come from the Lyapunov solver (:func:`lyapunov_metrics`). Large batches go in chunks
    of :data:`CHUNK` designs."""
    X = np.asarray(X, dtype=float)
    n = X.shape[0]
    ws = thread_workspace("stationary")  # the blocks' arrays, reused block to block, chunk to chunk, call to call
    if n <= CHUNK:
        var, cond = _modal_variances(params, X, m, ws)
    else:
        var, cond = {}, np.empty(n)
        for i in range(0, n, CHUNK):
            part, cond[i : i + CHUNK] = _modal_variances(params, X[i : i + CHUNK],
                                                         None if m is None else m[i : i + CHUNK], ws)
            for k, v in part.items():
                var.setdefault(k, np.empty(n))[i : i + CHUNK] = v
    bad = ~(cond <= COND_LIMIT)
    if bad.any():
        fix = _lyapunov_variances(params, X[bad], 1.0, None if m is None else m[bad])
        for k in var:
            var[k][bad] = fix[k]
    return var


def scaled_metrics(params: Params, unit: dict[str, np.ndarray], q: float | np.ndarray,
                   m: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The RMS metrics (:data:`STATIONARY_METRICS`) from :func:`unit_variances` ``unit`` at density ``q`` (a float
    or one per row), ``m`` the rows' driver masses (``None``: ``params.m``; it sets the static tyre load)."""
    q = np.asarray(q, dtype=float)
    return _finish(params, {k: q * v for k, v in unit.items()}, m)


def stationary_metrics(params: Params, X, q: float | np.ndarray, m: np.ndarray | None = None
                       ) -> dict[str, np.ndarray]:
    """Exact stationary RMS metrics of designs ``X`` (n, 4) (validated against ``params``' box) on a road whose
    velocity has two-sided density ``q`` [m^2/s]: ``AW_seat, AW_head, HA_rms, SMA_rms, SD_rms, TD_rms, DTL``,
    each (n,) (units in :data:`UNITS`).

    Per-row conditions: ``q`` may be one density per row ``(n,)`` (road class and speed only scale it) and ``m``
    each row's driver mass ``(n,)`` [kg] (default ``params.m``); row ``i`` is then evaluated at its own condition.
    The variances are those of :func:`unit_variances` times ``q``.
    """
    X = as_designs(X, params)
    n = X.shape[0]
    q = np.asarray(q, dtype=float)
    if q.ndim and q.shape != (n,):
        raise ValueError(f"q must be a float or one value per design, shape ({n},), got shape {q.shape}")
    if m is not None:
        m = np.asarray(m, dtype=float)
        if m.shape != (n,):
            raise ValueError(f"m must be one driver mass per design, shape ({n},), got shape {m.shape}")
    return scaled_metrics(params, unit_variances(params, X, m), q, m)


__all__ = ["G", "N0", "STATIONARY_METRICS", "UNITS", "augmented_system", "lyapunov_metrics", "output_psd",
           "road_velocity_density", "scaled_metrics", "stationary_metrics", "unit_variances"]


def output_psd(params: Params, X, road_class: str, speed: float, f) -> dict[str, np.ndarray]:
    """One-sided PSDs on the ISO 8608 road at frequencies ``f`` [Hz] (> 0), each (n, len(f)):
    ``"a_seat"``, ``"a_head"`` [(m/s^2)^2/Hz] (unweighted seat-surface and head accelerations), ``"aw_seat"``,
    ``"aw_head"`` (Wk-weighted) and ``"sd"`` [m^2/Hz] (suspension deflection): ``|H(j 2 pi f)|^2 G(f)`` with
    ``G(f) = G_d(n0) n0^2 v / f^2`` and ``H`` from the road by a linear solve per frequency (for plots; the RMS
    values come from the closed form)."""
    from qcar_gym.metrics.iso2631 import wk_response
    from qcar_gym.model.state_space import state_space

    X = as_designs(X, params)
    f = np.asarray(f, dtype=float)
    if f.ndim != 1 or not (np.isfinite(f).all() and (f > 0).all()):
        raise ValueError("f must be a 1-D array of finite frequencies > 0 [Hz]")
    q = road_velocity_density(road_class, speed)
    G = q / (np.pi**2 * f**2) / 2.0  # = G_d(n0) n0^2 v / f^2
    A, B = state_space(params, X)
    s = 2j * np.pi * f
    M = s[None, :, None, None] * np.eye(8) - A[:, None]
    Z = np.linalg.solve(M, np.broadcast_to(B[:, None, :, None], M.shape[:3] + (1,)).astype(complex))[..., 0]
    acc = s[None, :, None] * Z[..., 4:]
    W = wk_response(f)
    out = {"a_seat": acc[..., IP], "a_head": acc[..., IT]}
    out["aw_seat"], out["aw_head"] = W * out["a_seat"], W * out["a_head"]
    out["sd"] = Z[..., IS] - Z[..., IU]
    return {k: np.abs(v) ** 2 * G for k, v in out.items()}
