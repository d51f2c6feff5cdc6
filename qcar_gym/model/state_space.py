"""State-space form of the 4-DOF quarter car with driver (paper eqs. 1-4), batched over designs.

State ``x = (z_t, z_p, z_s, z_u, z_t', z_p', z_s', z_u')`` [m, m/s], input ``u = z_r`` [m]:
``x' = A x + B u``. Designs are rows ``(k_c, c_c, k_s, c_s)`` of an ``(n, 4)`` array.
"""

from __future__ import annotations

import functools

import numpy as np

from qcar_gym.model.params import DESIGN_NAMES, Params

#: Index of each coordinate in the state vector.
IT, IP, IS, IU = 0, 1, 2, 3
N_STATE = 8


def as_designs(X, params: Params | None = None, *, check_box: bool = True) -> np.ndarray:
    """Validate designs and return them as a float ``(n, 4)`` array (a ``(4,)`` input becomes ``(1, 4)``).

    Raises ``ValueError`` for a wrong shape, non-finite or non-positive values and, when ``check_box``,
    designs outside ``params.bounds`` (nothing is clipped).
    """
    try:
        raw = np.asarray(X)
    except (TypeError, ValueError):
        raw = np.asarray([], dtype=object)
    if raw.dtype.kind not in "iuf":  # no strings, booleans or objects: nothing is coerced
        raise ValueError(f"designs must be numeric (int or float) of shape (n, 4) or (4,) ordered {DESIGN_NAMES}, "
                         f"got dtype {raw.dtype}")
    arr = raw.astype(float)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 4 or arr.shape[0] == 0:
        raise ValueError(
            f"designs must have shape (n, 4) or (4,) ordered {DESIGN_NAMES}, got shape {np.shape(X)}"
        )
    bad = ~np.isfinite(arr)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise ValueError(f"design {r}: {DESIGN_NAMES[c]} must be finite, got {float(arr[r, c])!r}")
    if check_box and params is not None:
        b = params.bounds_array
        out = (arr < b[:, 0]) | (arr > b[:, 1])
        if out.any():
            r, c = np.argwhere(out)[0]
            raise ValueError(
                f"design {r}: {DESIGN_NAMES[c]}={float(arr[r, c])!r} is outside the design box "
                f"[{float(b[c, 0])!r}, {float(b[c, 1])!r}]"
            )
    nonpos = arr <= 0
    if nonpos.any():
        r, c = np.argwhere(nonpos)[0]
        raise ValueError(f"design {r}: {DESIGN_NAMES[c]} must be > 0, got {float(arr[r, c])!r}")
    return arr


def mass_vector(params: Params, m: np.ndarray | None = None) -> np.ndarray:
    """Masses ``(m_t, m_p, m_s, m_u)`` [kg]: ``(4,)`` from ``params``, or ``(n, 4)`` with the driver mass of each
    row taken from ``m`` ``(n,)`` (thorax ``2 m / 7``, pelvis ``5 m / 7``, as :class:`~qcar_gym.model.params.Params`)."""
    if m is None:
        return np.array([params.m_t, params.m_p, params.m_s, params.m_u])
    m = np.asarray(m, dtype=float)
    M = np.empty(m.shape + (4,))
    M[..., 0] = 2.0 * m / 7.0
    M[..., 1] = 5.0 * m / 7.0
    M[..., 2] = params.m_s
    M[..., 3] = params.m_u
    return M


@functools.lru_cache(maxsize=64)
def _chain_map(params: Params) -> tuple[np.ndarray, np.ndarray]:
    """``(L, b)`` with ``X @ L + b`` the rows ``(n, 32)`` of :func:`chain_matrices` (row ``i`` of ``K`` then of
    ``C``, for ``i = 0..3``): every entry is a constant of ``params`` plus design variables with coefficients 0 or
    +-1, so the one product rounds exactly as adding the links one by one."""
    L = np.zeros((4, 4, 2, 4))  # design variable, row i, matrix (K, C), column j
    b = np.zeros((4, 2, 4))
    links = [(IT, IP, params.k_t, params.c_t, None), (IP, IS, None, None, (0, 1)), (IS, IU, None, None, (2, 3))]
    for i, j, k, c, var in links:
        for r, q, sign in ((i, i, 1.0), (j, j, 1.0), (i, j, -1.0), (j, i, -1.0)):
            if var is None:
                b[r, 0, q] += sign * k
                b[r, 1, q] += sign * c
            else:
                L[var[0], r, 0, q] += sign
                L[var[1], r, 1, q] += sign
    b[IU, 0, IU] += params.k_y  # the tyre spring (no tyre damping)
    L, b = L.reshape(4, 32), b.reshape(32)
    L.setflags(write=False)
    b.setflags(write=False)
    return L, b


def chain_matrices(params: Params, X: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Stiffness and damping matrices of designs ``X`` ``(n, 4)`` side by side: ``(n, 4, 2, 4)``, ``[:, :, 0]``
    is ``K`` and ``[:, :, 1]`` is ``C`` (each ``(n, 4, 4)``, symmetric tridiagonal: a chain of links thorax-pelvis,
    pelvis-sprung (cushion), sprung-unsprung (suspension), unsprung-road (tyre spring)); into ``out`` (C-contiguous
    ``(n, 4, 2, 4)``) if given."""
    L, b = _chain_map(params)
    X = np.asarray(X, dtype=float)
    flat = np.matmul(X, L, out=None if out is None else out.reshape(X.shape[0], 32))
    flat += b
    return flat.reshape(-1, 4, 2, 4)


def mass_stiffness_damping(params: Params, X: np.ndarray, m: np.ndarray | None = None
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mass vector and stiffness / damping matrices ``(n, 4, 4)`` for designs ``X`` ``(n, 4)``.

    The masses are ``(4,)`` from ``params``, or ``(n, 4)`` when ``m`` gives each row's driver mass ``(n,)`` [kg]
    (:func:`mass_vector`); every consumer broadcasts either shape.
    """
    KC = chain_matrices(params, X)
    return mass_vector(params, m), np.ascontiguousarray(KC[:, :, 0]), np.ascontiguousarray(KC[:, :, 1])


_TOP = np.hstack([np.zeros((4, 4)), np.eye(4)])  # the upper half of A: z' = w


def chain_state_matrix(M: np.ndarray, KC: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """:func:`first_order_matrix` from masses ``(4,)`` or ``(n, 4)`` and :func:`chain_matrices` ``KC``
    ``(n, 4, 2, 4)`` (the same numbers, fewer operations), into ``out`` ``(n, 8, 8)`` if given."""
    n = KC.shape[0]
    A = np.empty((n, N_STATE, N_STATE)) if out is None else out
    A[:, :4] = _TOP
    np.negative(KC.reshape(n, 4, 8), out=A[:, 4:])
    A[:, 4:] /= M[..., :, None]
    return A


def state_space(params: Params, X, m: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Batched ``A`` ``(n, 8, 8)`` and ``B`` ``(n, 8)`` of ``x' = A x + B z_r`` for designs ``X`` (driver mass of
    each row from ``m`` ``(n,)`` when given, else ``params.m``)."""
    X = np.atleast_2d(np.asarray(X, dtype=float))
    M, K, C = mass_stiffness_damping(params, X, m)
    A = first_order_matrix(M, K, C)
    B = np.zeros((X.shape[0], N_STATE))
    B[:, 4 + IU] = params.k_y / params.m_u  # the tyre pushes the unsprung mass by k_y z_r
    return A, B


def first_order_matrix(M: np.ndarray, K: np.ndarray, C: np.ndarray) -> np.ndarray:
    """``A = [[0, I], [-M^-1 K, -M^-1 C]]`` ``(n, 8, 8)`` from masses ``(4,)`` or ``(n, 4)`` and ``K, C``
    ``(n, 4, 4)``."""
    A = np.zeros((K.shape[0], N_STATE, N_STATE))
    A[:, :4, 4:] = np.eye(4)
    A[:, 4:, :4] = -K / M[..., :, None]
    A[:, 4:, 4:] = -C / M[..., :, None]
    return A
