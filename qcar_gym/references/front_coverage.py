"""Fill the gaps of a two-objective front until together they can hide at most a set share of its hypervolume.

Two neighbours ``p = (a_p, b_p)`` and ``q = (a_q, b_q)`` of a Pareto front (``a_p < a_q``, ``b_p > b_q``) bound
the only place where front points between them can lie: the rectangle ``[a_p, a_q] x [b_q, b_p]``. Whatever the
true front does there, the hypervolume it adds to ``{p, q}`` is at most that rectangle's area, so the area (in the
front's normalised objectives, ``z = (f - ideal) / (nadir - ideal)``, the reference point ``(1.1, 1.1)`` of the MO
report) bounds what the gap hides. :func:`fill_gaps` takes the gap of largest bound and halves its rectangle along
its longer side with one ε-constraint solve at the midpoint:

* along ``b`` (``ε`` = the rectangle's middle ``b``): ``min a s.t. b <= ε`` returns ``r``; no design has
  ``b <= ε`` and ``a < a_r``, so the gap splits into ``(p, r)``, whose rectangle keeps ``b >= ε``, and
  ``(r, q)``; when ``r`` is ``q`` itself the lower half of the rectangle is empty and only its upper half remains;
* along ``a``, the same with the roles swapped.

Every solve halves a side of a rectangle or splits one, so the bounds shrink until their sum is below
``coverage`` times the front's hypervolume (or ``max_points`` is reached): then the true front's hypervolume
exceeds the points' by at most that share, and no single gap hides more. The bound is a certificate to the
accuracy of the ε-constraint solves: it needs no dense sample of the box.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from qcar_gym.references.dominance import nondominated_mask

#: The MO report's hypervolume reference point in normalised objectives.
HV_REFERENCE = 1.1


def staircase_hv(Z: np.ndarray) -> float:
    """Hypervolume of normalised non-dominated points ``Z`` ``(m, 2)`` (sorted by ``a``) up to ``(1.1, 1.1)``."""
    a = np.append(Z[:, 0], HV_REFERENCE)
    return float(np.sum(np.diff(a) * (HV_REFERENCE - Z[:, 1])))


def gap_bounds(Z: np.ndarray, known: dict | None = None, ids: list | None = None) -> np.ndarray:
    """Per neighbour pair of ``Z`` (sorted by ``a``), the area of the rectangle still open between them: the full
    ``[a_i, a_(i+1)] x [b_(i+1), b_i]`` or what ``known[(ids[i], ids[i+1])]`` (``(a_lo, a_hi, b_lo, b_hi)``)
    left of it."""
    out = np.empty(max(Z.shape[0] - 1, 0))
    for i in range(out.size):
        rect = (known or {}).get((ids[i], ids[i + 1])) if ids is not None else None
        if rect is None:
            rect = (Z[i, 0], Z[i + 1, 0], Z[i + 1, 1], Z[i, 1])
        out[i] = max(rect[1] - rect[0], 0.0) * max(rect[3] - rect[2], 0.0)
    return out


def fill_gaps(points: list, solve: Callable[[int, int, float, np.ndarray], np.ndarray],
              value: Callable[[np.ndarray], np.ndarray], *, coverage: float, max_points: int,
              progress: Callable[[int, int, str], None] | None = None, pair=("a", "b")
              ) -> tuple[list, float, float]:
    """Add ε-constraint points to a front until its gaps' bounds sum to at most ``coverage`` of its hypervolume.

    Parameters
    ----------
    points : list of (u, v)
        Non-dominated front points: design ``u`` (unit coordinates) and objective values ``v`` ``(2,)``; the
        anchors (each objective's minimum) among them.
    solve : callable
        ``solve(obj, con, eps, starts) -> u``: the best design of ``min f_obj s.t. f_con <= eps`` from the start
        designs ``starts`` ``(k, d)`` (unit coordinates; the first start is feasible).
    value : callable
        ``value(u) -> (2,)``, the objectives of a design.
    coverage, max_points : float, int
        Stop when the gaps' bounds sum to at most ``coverage`` times the hypervolume, or at ``max_points``.
    progress : callable, optional
        ``progress(solves, estimated_total, message)`` after each solve; the estimate assumes the bounds' sum
        falls as one over the number of points, as it does on a smooth front.

    Returns
    -------
    points, gap_bound, hv_bound
        The front's points (sorted by the first objective), the largest gap bound and the sum of all of them,
        both as fractions of the front's normalised hypervolume.
    """
    V = np.array([v for _, v in points])
    ideal, span = V.min(axis=0), np.maximum(np.ptp(V, axis=0), 1e-300)
    pts = {i: (u, v) for i, (u, v) in enumerate(points)}
    next_id = len(pts)
    known: dict[tuple[int, int], tuple[float, float, float, float]] = {}

    def state():
        ids = [i for i in pts]
        Vs = np.array([pts[i][1] for i in ids])
        keep = nondominated_mask(Vs)
        ids = [i for i, k in zip(ids, keep) if k]
        ids.sort(key=lambda i: (pts[i][1][0], pts[i][1][1]))
        Z = (np.array([pts[i][1] for i in ids]) - ideal) / span
        return ids, Z, gap_bounds(Z, known, ids), staircase_hv(Z)

    ids, Z, bounds, hv = state()
    solves = 0
    while bounds.size and bounds.sum() > coverage * hv and len(ids) < max_points:
        k = int(np.argmax(bounds))
        left, right = ids[k], ids[k + 1]
        a_lo, a_hi, b_lo, b_hi = known.get((left, right), (Z[k, 0], Z[k + 1, 0], Z[k + 1, 1], Z[k, 1]))
        mid_u = 0.5 * (pts[left][0] + pts[right][0])
        if b_hi - b_lo >= a_hi - a_lo:  # min a s.t. b <= eps: the right neighbour is feasible
            eps_z = 0.5 * (b_lo + b_hi)
            u = solve(0, 1, ideal[1] + eps_z * span[1], np.vstack([pts[right][0], mid_u, pts[left][0]]))
            z = (value(u) - ideal) / span
            if z[0] < Z[k + 1, 0] - 1e-12 and z[1] <= eps_z + 1e-12:
                pts[next_id] = (u, value(u))
                known[(left, next_id)] = (a_lo, z[0], eps_z, b_hi)
                known[(next_id, right)] = (z[0], a_hi, b_lo, z[1])
                next_id += 1
            else:
                known[(left, right)] = (a_lo, a_hi, eps_z, b_hi)
        else:  # min b s.t. a <= eps: the left neighbour is feasible
            eps_z = 0.5 * (a_lo + a_hi)
            u = solve(1, 0, ideal[0] + eps_z * span[0], np.vstack([pts[left][0], mid_u, pts[right][0]]))
            z = (value(u) - ideal) / span
            if z[1] < Z[k, 1] - 1e-12 and z[0] <= eps_z + 1e-12:
                pts[next_id] = (u, value(u))
                known[(left, next_id)] = (a_lo, z[0], z[1], b_hi)
                known[(next_id, right)] = (eps_z, a_hi, b_lo, z[1])
                next_id += 1
            else:
                known[(left, right)] = (eps_z, a_hi, b_lo, b_hi)
        solves += 1
        ids, Z, bounds, hv = state()
        if progress is not None:
            need = len(ids) * bounds.sum() / (coverage * hv) if bounds.size else len(ids)
            estimate = solves + int(np.ceil(min(max(need - len(ids), 0.0), max_points - len(ids))))
            progress(solves, estimate, f"{pair[0]}-{pair[1]} gaps: {solves} solves, {len(ids)} points, largest gap "
                     f"{bounds.max() / hv:.1e}, all gaps {bounds.sum() / hv:.2e} of the HV (target {coverage:.0e})")
    points = [pts[i] for i in ids]
    return points, (float(bounds.max() / hv) if bounds.size else 0.0), (float(bounds.sum() / hv) if bounds.size
                                                                         else 0.0)


__all__ = ["HV_REFERENCE", "fill_gaps", "gap_bounds", "staircase_hv"]
