"""Auxiliary orientation (paper §4.2-4.3): where is the source, from ranges d = sqrt(P/I) (Eq. 7)?

* `circle_intersections` solves Eq. 8 for two robots' range circles;
* `choose_intersection` is Eq. 10: the third robot's range picks one of the two points;
* `three_robot_estimate` chains them for the best three robots of a sub-swarm;
* `history_estimate` is §4.3: a lone detecting robot multilaterates from its own stored
  (position, intensity) pairs, as a direction-finding antenna would by moving.
All functions are batched over any leading shape; invalid estimates are NaN.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


def circle_intersections(p1: F64, d1: F64, p2: F64, d2: F64) -> tuple[F64, F64, NDArray[np.bool_]]:
    """Both solutions of Eq. 8. With noisy ranges the circles may miss each other: then both points
    are the point on the line of centres that best fits both ranges (tangent case), and `ok` is
    still True as long as the centres differ. `ok` is False for coincident centres or bad ranges."""
    delta = p2 - p1
    dist = np.hypot(delta[..., 0], delta[..., 1])
    ok = (dist > 1e-9) & np.isfinite(d1) & np.isfinite(d2)
    safe = np.where(ok, dist, 1.0)
    a = (d1 * d1 - d2 * d2 + safe * safe) / (2.0 * safe)
    a = np.where(ok, a, 0.0)
    h2 = np.where(ok, d1 * d1 - a * a, 0.0)
    h = np.sqrt(np.maximum(h2, 0.0))
    ex = delta / safe[..., None]
    mid = p1 + a[..., None] * ex
    perp = np.stack([-ex[..., 1], ex[..., 0]], axis=-1)
    s1 = mid + h[..., None] * perp
    s2 = mid - h[..., None] * perp
    return s1, s2, ok


def choose_intersection(s1: F64, s2: F64, p3: F64, d3: F64, tolerance_m: F64 | float) -> F64:
    """Eq. 9-10: the intersection whose distance to robot 3 matches d3 within h while the other does
    not. Where Eq. 10 is silent (both or neither within h) and the two points lie within h of each
    other, either choice errs by less than h, so the closer match is taken; otherwise the choice is
    ambiguous and the result is NaN (the caller falls back to the sub-swarm best)."""
    e1 = np.abs(np.linalg.norm(p3 - s1, axis=-1) - d3)
    e2 = np.abs(np.linalg.norm(p3 - s2, axis=-1) - d3)
    pick1 = (e1 < tolerance_m) & (tolerance_m < e2)
    pick2 = (e2 < tolerance_m) & (tolerance_m < e1)
    close = (np.linalg.norm(s1 - s2, axis=-1) < tolerance_m) & (np.minimum(e1, e2) < tolerance_m)
    pick1 = pick1 | (close & (e1 <= e2))
    pick2 = pick2 | (close & (e2 < e1))
    return np.where(pick1[..., None], s1, np.where(pick2[..., None], s2, np.nan))


def three_robot_estimate(p: F64, d: F64, tolerance_m: F64 | float) -> F64:
    """p (..., 3, 2) positions of the three best robots (best first), d (..., 3) their ranges."""
    s1, s2, ok = circle_intersections(p[..., 0, :], d[..., 0], p[..., 1, :], d[..., 1])
    est = choose_intersection(s1, s2, p[..., 2, :], d[..., 2], tolerance_m)
    return np.where(ok[..., None], est, np.nan)


def history_estimate(
    pos: F64,
    intensity: F64,
    variance: F64,
    valid: NDArray[np.bool_],
    *,
    power: float,
    max_sigma_m: float,
    max_range_m: float,
) -> F64:
    """§4.3 single-robot estimate by weighted linear least-squares multilateration.

    pos (..., H, 2), intensity and variance (..., H) are stored filtered readings (Kalman mean and
    variance), valid (..., H). Subtracting the weighted mean of the circle equations
    |s - x_k|^2 = d_k^2 (d_k from Eq. 7) leaves the linear system 2 (x_k - xbar) . s = r_k with
    r_k = (|x_k|^2 - mean|x|^2) - (d_k^2 - mean d^2). Through Eq. 7 a reading's variance becomes
    var(d_k^2) = d_k^4 var(I_k) / I_k^2, whose inverse weights the fit; the fit's own covariance
    (4 sum w dx dx')^-1 then says how far to trust it. An estimate whose standard deviation exceeds
    `max_sigma_m` (too little spread of positions, or readings too weak) is NaN: a straight track,
    or a short baseline far from the source, cannot place it. Nor can a point farther than
    `max_range_m` (Rmax) from any of the positions, since the source was detected from each.
    """
    v = valid & (intensity > 0) & (variance > 0)
    n = v.sum(axis=-1)
    i_safe = np.where(v, intensity, 1.0)
    d2 = power / i_safe
    w = np.where(v, i_safe * i_safe / (d2 * d2 * np.where(v, variance, 1.0)), 0.0)
    ws = np.maximum(w.sum(axis=-1), 1e-300)
    xbar = (pos * w[..., None]).sum(axis=-2) / ws[..., None]
    dx = pos - xbar[..., None, :]
    sq = (pos * pos).sum(axis=-1)
    dd = np.where(v, d2, 0.0)
    rhs = (sq - ((sq * w).sum(axis=-1) / ws)[..., None]) - (dd - ((dd * w).sum(axis=-1) / ws)[..., None])
    sxx = (w * dx[..., 0] * dx[..., 0]).sum(axis=-1)
    sxy = (w * dx[..., 0] * dx[..., 1]).sum(axis=-1)
    syy = (w * dx[..., 1] * dx[..., 1]).sum(axis=-1)
    bx = (w * dx[..., 0] * rhs).sum(axis=-1)
    by = (w * dx[..., 1] * rhs).sum(axis=-1)
    det = sxx * syy - sxy * sxy
    ok = (n >= 3) & (det > 0)
    safe_det = np.where(ok, det, 1.0)
    sigma = np.sqrt(np.where(ok, (sxx + syy) / (4.0 * safe_det), np.inf))
    good = ok & (sigma <= max_sigma_m)
    sx = 0.5 * (syy * bx - sxy * by) / safe_det
    sy = 0.5 * (sxx * by - sxy * bx) / safe_det
    est = np.stack([sx, sy], axis=-1)
    far = np.linalg.norm(pos - est[..., None, :], axis=-1) > max_range_m
    good &= ~(far & v).any(axis=-1)
    return np.where(good[..., None], est, np.nan)
