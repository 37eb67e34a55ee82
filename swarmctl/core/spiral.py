"""Spiral roaming (Eq. 2), re-parameterised by arc length so the robot never exceeds Vmax.

Eq. 2 is the Archimedean spiral r = (v/w) * phi around a centre, starting at angle pi/4. We fix its
pitch (gap between turns, 2*pi*v/w) at <= 2*Rmax so the detection discs of successive turns touch
(no gaps, docs/model.md) and advance the angle by Vmax*dt / |ds/dphi| per step, so the carrot moves at Vmax.

The robot pursues a carrot on the spiral. The carrot only runs ahead by what the robot can cover this
step, so it waits while the robot is behind (after an APF push or a wall) and never runs away. Parts
of the spiral that lie outside the area are skipped: a robot released in a corner would otherwise
spend 3/4 of every turn pressed against the geofence. A spiral that has left the area entirely restarts at the robot.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

# Skipping the outside of a turn tests the spiral at this angular resolution.
SKIP_STEPS = 96
SKIP_DPHI = 2.0 * np.pi / 64.0


def spiral_point(center: F64, phi: F64, pitch_m: float, start_angle: F64 | float) -> F64:
    r = pitch_m / (2.0 * np.pi) * phi
    ang = start_angle + phi
    return center + np.stack([r * np.cos(ang), r * np.sin(ang)], axis=-1)


def _inside(p: F64, area: tuple[float, float]) -> NDArray[np.bool_]:
    return (p[..., 0] >= 0.0) & (p[..., 0] <= area[0]) & (p[..., 1] >= 0.0) & (p[..., 1] <= area[1])


def advance(
    center: F64,
    phi: F64,
    pos: F64,
    *,
    pitch_m: float,
    start_angle: F64 | float,
    step_m: float,
    area: tuple[float, float],
) -> tuple[F64, F64, F64]:
    """One step along the spiral. Returns (center, phi, carrot) for robots at `pos`; `start_angle` is
    one for all or one per robot."""
    a = pitch_m / (2.0 * np.pi)
    carrot = spiral_point(center, phi, pitch_m, start_angle)
    lag = np.linalg.norm(carrot - pos, axis=-1)
    # Advance the carrot by what the robot can still cover this step (arc length ds = a sqrt(1+phi^2) dphi).
    dphi = np.maximum(step_m - lag, 0.0) / (a * np.sqrt(phi * phi + 1.0))
    phi = phi + dphi
    # Skip arcs outside the area: march at a fixed angular step, only the robots still outside.
    idx = np.nonzero(~_inside(spiral_point(center, phi, pitch_m, start_angle), area))[0]
    out = np.zeros(phi.shape, bool)
    if idx.size:
        c_sub, p_sub = center[idx], phi[idx]
        a_sub = start_angle[idx] if isinstance(start_angle, np.ndarray) else start_angle
        still = np.ones(idx.size, bool)
        for _ in range(SKIP_STEPS):
            p_sub = np.where(still, p_sub + SKIP_DPHI, p_sub)
            still &= ~_inside(spiral_point(c_sub, p_sub, pitch_m, a_sub), area)
            if not still.any():
                break
        phi = phi.copy()
        phi[idx] = p_sub
        out[idx] = still
    # Exhausted (a whole turn outside, or radius beyond the area's diagonal): restart at the robot.
    diag = float(np.hypot(*area))
    restart = out | (a * phi > diag)
    center = np.where(restart[..., None], pos, center)
    phi = np.where(restart, 0.0, phi)
    return center, phi, spiral_point(center, phi, pitch_m, start_angle)
