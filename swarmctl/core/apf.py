"""Artificial potential fields: the roaming rings of Eq. 3-5 and short-range collision avoidance.

Eq. 3 as printed, u(r) - u(r-R1) - k u(r-R2) + k u(r-R3), does not give the rings its own text
describes (attraction between R1 and R2, nothing between R2 and R3, repulsion inside R3). docs/model.md
settles it: implement the text. With R3 < R2 < R1 the factor on G m1 m2 / r^2 is

    +1 (repulsion) for r < R3,   0 for R3 <= r < R2,   -k (attraction) for R2 <= r < R1,   0 beyond R1.

Eq. 5 sums the forces of all neighbours; Eq. 6 adds the sum to the velocity, so a force here is
already a velocity increment in m/s (one step = 1 s).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


def ring_factor(r: F64, r1: float, r2: float, r3: float, k: float) -> F64:
    """Sign and weight of the ring force: +1 repulsive, -k attractive, 0 neutral (text of §3.3)."""
    return np.where(r < r3, 1.0, np.where(r < r2, 0.0, np.where(r < r1, -k, 0.0)))


def pair_geometry(pos: F64, other: F64, mask: NDArray[np.bool_]) -> tuple[F64, F64]:
    """pos (B, 2), other (B, K, 2) -> vectors from each neighbour to the robot (B, K, 2) and their
    lengths (B, K), +inf where the slot is not valid. Computed once per step for both fields."""
    delta = pos[:, None, :] - other
    r = np.hypot(delta[..., 0], delta[..., 1])  # not a reduction over a length-2 axis: 3x faster
    return delta, np.where(mask, r, np.inf)


def roaming_force(delta: F64, r: F64, *, gm2: float, r1: float, r2: float, r3: float, k: float) -> F64:
    """Eq. 3 + 5: sum over neighbours of G m1 m2 / r^2 * ring_factor, directed away from each."""
    rr = np.maximum(r, 1.0)
    mag = np.where(np.isfinite(r), gm2 / (rr * rr * rr) * ring_factor(r, r1, r2, r3, k), 0.0)
    return np.stack([(delta[..., 0] * mag).sum(axis=1), (delta[..., 1] * mag).sum(axis=1)], axis=-1)


def avoidance_force(delta: F64, r: F64, gain: float, range_m: float) -> F64:
    """Short-range inverse-square repulsion (§2.5, after Hoang 2016) from neighbours within range_m."""
    near = r < range_m
    out = np.zeros((r.shape[0], 2))
    rows = np.nonzero(near.any(axis=1))[0]
    if rows.size:
        rs, nr = r[rows], near[rows]
        rr = np.maximum(rs, 0.5)
        mag = np.where(nr, gain / (rr * rr * np.maximum(rs, 1e-9)), 0.0)
        out[rows] = (delta[rows] * mag[..., None]).sum(axis=1)
    return out


def clamp_speed(v: F64, vmax: float) -> F64:
    """Paper §2.5: a speed above the maximum is set to the maximum, direction kept."""
    s = np.hypot(v[..., 0], v[..., 1])
    scale = np.where(s > vmax, vmax / np.maximum(s, 1e-12), 1.0)
    return v * scale[..., None]
