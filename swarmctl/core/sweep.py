"""Sector sweep (beyond the paper): at release the swarm splits the area into angular sectors of equal
area around its release point, one per robot heard, and each robot sweeps its own sector outward in arcs 2 Rmax
apart, so the swarm's detection front grows as fast as the robots fly. Swept ground is shared: a
coarse grid of cells, one bit each, travels in every message and is OR-ed into what a robot knows;
sweep waypoints over ground someone has swept are skipped, and a robot whose sector is done (or that
comes back from a capture with nothing left in it) heads for the nearest unswept cell that no
neighbour it hears is closer to.

Everything here is a pure function of the robot's own state, its position and what it heard.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from swarmctl.protocol.swept_grid import grid_bytes as grid_bytes  # re-exported: the core's callers use it
from swarmctl.protocol.swept_grid import grid_shape

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
B8 = NDArray[np.bool_]
U8 = NDArray[np.uint8]

_ANGLE_SAMPLES = 720


# ------------------------------------------------------------------------------------ the grid
# Its shape is protocol (swarmctl.protocol.swept_grid): it travels in state messages.


def cell_of(p: F64, area: tuple[float, float], detect_range_m: float) -> I64:
    """(...) flat cell index of points (..., 2) (clipped into the grid)."""
    nx, ny, cell = grid_shape(area, detect_range_m)
    ix = np.clip((p[..., 0] // cell).astype(np.int64), 0, nx - 1)
    iy = np.clip((p[..., 1] // cell).astype(np.int64), 0, ny - 1)
    out: I64 = iy * nx + ix
    return out


def is_swept(swept: U8, cells: I64) -> B8:
    """swept (B, G8) packed bits; cells (B, ...) flat indices -> (B, ...) bool."""
    rows = np.arange(swept.shape[0]).reshape((-1,) + (1,) * (cells.ndim - 1))
    out: B8 = ((swept[rows, cells // 8] >> (cells % 8).astype(np.uint8)) & 1).astype(bool)
    return out


def mark_swept(swept: U8, pos_m: F64, rows: NDArray[np.intp], area: tuple[float, float], detect_range_m: float) -> U8:
    """A copy of `swept` with the cells whose centre lies within 0.7 Rmax of each row's position set."""
    out = swept.copy()
    if rows.size == 0 or out.shape[1] == 0:
        return out
    nx, ny, cell = grid_shape(area, detect_range_m)
    p = pos_m[rows]
    cx = (p[:, 0] // cell).astype(np.int64)
    cy = (p[:, 1] // cell).astype(np.int64)
    off = np.arange(-2, 3)
    ix = cx[:, None, None] + off[None, :, None]
    iy = cy[:, None, None] + off[None, None, :]
    ix, iy = np.broadcast_arrays(ix, iy)
    centre_x, centre_y = (ix + 0.5) * cell, (iy + 0.5) * cell
    near = np.hypot(centre_x - p[:, 0, None, None], centre_y - p[:, 1, None, None]) <= 0.7 * detect_range_m
    near &= (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
    r_idx, a, b = np.nonzero(near)
    flat = iy[r_idx, a, b] * nx + ix[r_idx, a, b]
    np.bitwise_or.at(out, (rows[r_idx], flat // 8), (1 << (flat % 8)).astype(np.uint8))
    return out


def merge_heard(swept: U8, heard: B8, theirs: U8) -> U8:
    """OR into each robot's grid (B, G8) the grids (B, K, G8) of the neighbours it heard (B, K)."""
    if swept.shape[1] == 0 or heard.shape[1] == 0:
        return swept
    masked = np.where(heard[..., None], theirs, np.uint8(0))
    out: U8 = swept | np.bitwise_or.reduce(masked, axis=1)
    return out


def nearest_unswept(
    swept: U8, pos_m: F64, others_m: F64, others_valid: B8, area: tuple[float, float], detect_range_m: float
) -> F64:
    """(R, 2): for each robot the centre of the nearest unswept cell that no neighbour it hears
    (others (R, K, 2)) is closer to; if every unswept cell has a closer neighbour, the nearest
    unswept one; NaN where the whole area is swept."""
    nx, ny, cell = grid_shape(area, detect_range_m)
    g = nx * ny
    bits = np.unpackbits(swept, axis=1, bitorder="little")[:, :g].astype(bool)
    idx = np.arange(g)
    centres = np.stack([(idx % nx + 0.5) * cell, (idx // nx + 0.5) * cell], axis=-1)  # (G, 2)
    d_me = np.hypot(centres[None, :, 0] - pos_m[:, None, 0], centres[None, :, 1] - pos_m[:, None, 1])
    d_me = np.where(bits, np.inf, d_me)
    if others_m.shape[1]:
        d_o = np.hypot(
            centres[None, None, :, 0] - others_m[:, :, None, 0], centres[None, None, :, 1] - others_m[:, :, None, 1]
        )
        d_o = np.where(others_valid[..., None], d_o, np.inf).min(axis=1)
        mine = np.where(d_o < d_me, np.inf, d_me)
    else:
        mine = d_me
    pick = np.where(np.isfinite(mine.min(axis=1)), mine.argmin(axis=1), d_me.argmin(axis=1))
    out: F64 = centres[pick]
    out[~np.isfinite(d_me.min(axis=1))] = np.nan
    return out


# ---------------------------------------------------------------------------------- the sectors
def _ray_length(origin: F64, theta: F64, area: tuple[float, float]) -> F64:
    """(R, A): distance from each origin (R, 2) to the area's boundary along each angle (A,)."""
    c, s = np.cos(theta)[None, :], np.sin(theta)[None, :]
    ox, oy = origin[:, 0:1], origin[:, 1:2]
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(c > 1e-12, (area[0] - ox) / c, np.where(c < -1e-12, -ox / c, np.inf))
        ty = np.where(s > 1e-12, (area[1] - oy) / s, np.where(s < -1e-12, -oy / s, np.inf))
    out: F64 = np.maximum(np.minimum(tx, ty), 0.0)
    return out


def plan_sectors(
    origin_m: F64, pos_m: F64, heard_m: F64, heard_valid: B8, area: tuple[float, float]
) -> tuple[F64, F64]:
    """Each robot's share of the area: (sector [theta_a, theta_b] (R, 2), reach (R,): the farthest
    the area extends within it). The full turn around the release point `origin_m` (R, 2) is cut
    into as many sectors of equal area as the robot hears robots (itself included), handed out in
    the order of the robots' bearings from the origin (robots fly their sectors radially, so their
    bearings, and the order, hold while late robots join)."""
    r = pos_m.shape[0]
    everyone = np.concatenate([pos_m[:, None, :], heard_m], axis=1)  # (R, 1+K, 2)
    valid = np.concatenate([np.ones((r, 1), bool), heard_valid], axis=1)
    n = valid.sum(axis=1)
    theta: F64 = np.arange(_ANGLE_SAMPLES, dtype=np.float64) * (2.0 * np.pi / _ANGLE_SAMPLES)
    length = _ray_length(origin_m, theta, area)
    # Start the partition where the area is thinnest (outside the area from a corner or an edge).
    start = np.argmin(length, axis=1)
    roll = (np.arange(_ANGLE_SAMPLES)[None, :] + start[:, None]) % _ANGLE_SAMPLES
    length = np.take_along_axis(length, roll, axis=1)
    theta0 = theta[start]
    w = length * length
    cum = np.concatenate([np.zeros((r, 1)), np.cumsum(w, axis=1)], axis=1)
    cum = cum / np.maximum(cum[:, -1:], 1e-12)
    rel = everyone - origin_m[:, None, :]
    bearing = (np.arctan2(rel[..., 1], rel[..., 0]) - theta0[:, None]) % (2.0 * np.pi)
    bearing = np.where(valid, bearing, np.inf)
    rank = (bearing < bearing[:, :1]).sum(axis=1)
    lo_frac, hi_frac = rank / n, (rank + 1) / n
    grid = np.arange(_ANGLE_SAMPLES + 1) * (2.0 * np.pi / _ANGLE_SAMPLES)
    a = np.array([np.interp(lo_frac[i], cum[i], grid) for i in range(r)]) + theta0
    b = np.array([np.interp(hi_frac[i], cum[i], grid) for i in range(r)]) + theta0
    inside = (grid[None, :-1] >= (a - theta0)[:, None]) & (grid[None, :-1] <= (b - theta0)[:, None])
    reach = np.where(inside, length, 0.0).max(axis=1)
    return np.stack([a, b], axis=-1), reach


def _inset(rho: F64, sector: F64, detect_range_m: float) -> tuple[F64, F64]:
    """The arc a ring at radius rho flies: the sector inset by Rmax of arc at each side (none when
    the sector is narrower than 2 Rmax there: then the ring is a point on the centre line)."""
    width = sector[:, 1] - sector[:, 0]
    inset = np.minimum(detect_range_m / np.maximum(rho, 1e-9), width / 2.0)
    return sector[:, 0] + inset, sector[:, 1] - inset


def ring_points(rho: F64, sector: F64, detect_range_m: float) -> I64:
    """Segments of each ring's arc, at most Rmax of arc each."""
    a, b = _inset(rho, sector, detect_range_m)
    out: I64 = np.maximum(np.ceil((b - a) * rho / detect_range_m), 1).astype(np.int64)
    return out


def ring_radius(ring: I64, detect_range_m: float) -> F64:
    """Rings 2 Rmax apart, the first at Rmax: ring j senses the band [2 j Rmax, 2 (j+1) Rmax]."""
    out: F64 = detect_range_m * (1.0 + 2.0 * ring.astype(np.float64))
    return out


def waypoint(origin: F64, sector: F64, ring: I64, idx: I64, detect_range_m: float) -> F64:
    """(R, 2): point idx of ring `ring`; even rings run from theta_a to theta_b, odd ones back."""
    rho = ring_radius(ring, detect_range_m)
    a, b = _inset(rho, sector, detect_range_m)
    n = ring_points(rho, sector, detect_range_m)
    frac = np.clip(idx / n, 0.0, 1.0)
    ang = np.where(ring % 2 == 0, a + (b - a) * frac, b - (b - a) * frac)
    out: F64 = origin + rho[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    return out


def next_waypoint(
    origin: F64,
    sector: F64,
    reach: F64,
    ring: I64,
    idx: I64,
    swept: U8,
    *,
    area: tuple[float, float],
    detect_range_m: float,
    margin_m: float,
) -> tuple[I64, I64, F64, B8]:
    """From point (ring, idx), the next point worth flying to: over unswept ground and near enough
    the area to sense some of it (clipped into the area). Returns (ring, idx, point, done): done where
    the sector has no ring left that reaches into the area."""
    ring, idx = ring.copy(), idx + 1
    r = ring.shape[0]
    point = np.full((r, 2), np.nan)
    done = np.zeros(r, bool)
    todo = np.ones(r, bool)
    lo = np.array([margin_m, margin_m])
    hi = np.array(area) - margin_m
    for _ in range(4096):  # bounded: each pass moves every unfinished robot one point on
        rows = np.nonzero(todo)[0]
        if rows.size == 0:
            break
        rho = ring_radius(ring[rows], detect_range_m)
        n = ring_points(rho, sector[rows], detect_range_m)
        over = idx[rows] > n
        ring[rows] = np.where(over, ring[rows] + 1, ring[rows])
        idx[rows] = np.where(over, 0, idx[rows])
        rho = ring_radius(ring[rows], detect_range_m)
        gone = rho - detect_range_m >= reach[rows]
        p = waypoint(origin[rows], sector[rows], ring[rows], idx[rows], detect_range_m)
        clipped = np.clip(p, lo, hi)
        senses = np.hypot(*(p - clipped).T) < 0.9 * detect_range_m
        ok = ~gone & senses
        if swept.shape[1]:
            ok &= ~is_swept(swept[rows], cell_of(clipped, area, detect_range_m)[:, None])[:, 0]
        point[rows] = np.where(ok[:, None], clipped, point[rows])
        done[rows] = gone
        todo[rows] = ~(ok | gone)
        idx[rows] = np.where(todo[rows], idx[rows] + 1, idx[rows])
    return ring, idx, point, done
