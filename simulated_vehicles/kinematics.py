"""The world's hot loop, compiled with numba: point-mass flight of every vehicle over one step, in
segments, with the geofence and contact counting.

Why compiled: at 10 segments per step and a contact check between every pair of bodies at every
segment, this loop dominated the batch engine in numpy (~40 % of an experiment). It is the
simulator's physics, not the robots' logic: the search core stays numpy and identical in both
runtimes.

Model (per vehicle, per segment of dt = step / segments): the velocity moves towards the setpoint
by at most a_max dt (acceleration limit), the setpoint having been clamped to Vmax first, so the
speed never exceeds Vmax; the position integrates that piecewise-linear velocity exactly and is held
inside the area, a blocked
velocity component being zeroed (the fence stops the vehicle). A contact is counted when two
bodies that were apart come within the sum of their radii.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray


class Bodies(NamedTuple):
    """The world's bodies and what their flight accumulates; every array is updated in place."""

    pos: NDArray[np.float64]  # (E, N, 2)
    vel: NDArray[np.float64]  # (E, N, 2)
    path: NDArray[np.float64]  # (E, N) distance flown
    rr_touch: NDArray[np.bool_]  # (E, N, N) robot pairs in contact now
    rt_touch: NDArray[np.bool_]  # (E, N, M) robot-target pairs in contact now
    robot_contacts: NDArray[np.int64]  # (E,) contacts counted so far
    target_contacts: NDArray[np.int64]  # (E,)


class Limits(NamedTuple):
    dt: float  # one segment, s
    vmax: float
    amax: float
    lo_x: float  # the fence (the area shrunk by the robot radius)
    lo_y: float
    hi_x: float
    hi_y: float
    robot_r: float
    target_r: float


@numba.njit(cache=True, fastmath=False)
def fly_step(
    bodies: Bodies,
    cmd: NDArray[np.float64],  # (E, N, 2) velocity setpoints
    targets: NDArray[np.float64],  # (E, M, 2)
    lim: Limits,
    segments: int,
) -> None:
    pos, vel, path, rr_touch, rt_touch = bodies.pos, bodies.vel, bodies.path, bodies.rr_touch, bodies.rt_touch
    robot_contacts, target_contacts = bodies.robot_contacts, bodies.target_contacts
    dt, vmax, amax, robot_r, target_r = lim.dt, lim.vmax, lim.amax, lim.robot_r, lim.target_r
    lo_x, lo_y, hi_x, hi_y = lim.lo_x, lim.lo_y, lim.hi_x, lim.hi_y
    e_n, n, _ = pos.shape
    m = targets.shape[1]
    dvmax = amax * dt
    rr2 = (2.0 * robot_r) ** 2
    rt2 = (robot_r + target_r) ** 2
    # pairs that cannot meet this step are skipped (two bodies close at most 2 Vmax per step)
    reach = 2.0 * robot_r + 2.0 * vmax * dt * segments
    reach2 = reach * reach
    treach = robot_r + target_r + vmax * dt * segments
    treach2 = treach * treach
    for e in range(e_n):
        cx = np.empty(n)
        cy = np.empty(n)
        for i in range(n):
            c0 = cmd[e, i, 0]
            c1 = cmd[e, i, 1]
            if not (math.isfinite(c0) and math.isfinite(c1)):
                c0 = 0.0
                c1 = 0.0
            s = math.sqrt(c0 * c0 + c1 * c1)
            if s > vmax:
                c0 *= vmax / s
                c1 *= vmax / s
            cx[i] = c0
            cy[i] = c1
        # candidate pairs for this step
        near = np.zeros((n, n), dtype=np.bool_)
        any_near = False
        for i in range(n):
            for j in range(i + 1, n):
                dx = pos[e, i, 0] - pos[e, j, 0]
                dy = pos[e, i, 1] - pos[e, j, 1]
                if dx * dx + dy * dy < reach2:
                    near[i, j] = True
                    any_near = True
                else:
                    rr_touch[e, i, j] = False
        tnear = np.zeros((n, m), dtype=np.bool_)
        for i in range(n):
            for j in range(m):
                dx = pos[e, i, 0] - targets[e, j, 0]
                dy = pos[e, i, 1] - targets[e, j, 1]
                if dx * dx + dy * dy < treach2:
                    tnear[i, j] = True
                else:
                    rt_touch[e, i, j] = False
        for _ in range(segments):
            for i in range(n):
                u0 = vel[e, i, 0]
                u1 = vel[e, i, 1]
                d0 = cx[i] - u0
                d1 = cy[i] - u1
                dn = math.sqrt(d0 * d0 + d1 * d1)
                # The fraction of the segment spent accelerating (the rest is at the setpoint).
                f = 1.0
                if dn > dvmax:
                    d0 *= dvmax / dn
                    d1 *= dvmax / dn
                elif dvmax > 0.0:
                    f = dn / dvmax
                v0 = u0 + d0
                v1 = u1 + d1
                # Exact for the piecewise-linear velocity (the separation layer predicts with the same model).
                x = pos[e, i, 0] + ((u0 + v0) * 0.5 * f + v0 * (1.0 - f)) * dt
                y = pos[e, i, 1] + ((u1 + v1) * 0.5 * f + v1 * (1.0 - f)) * dt
                if x < lo_x:
                    x = lo_x
                    v0 = 0.0
                elif x > hi_x:
                    x = hi_x
                    v0 = 0.0
                if y < lo_y:
                    y = lo_y
                    v1 = 0.0
                elif y > hi_y:
                    y = hi_y
                    v1 = 0.0
                sx = x - pos[e, i, 0]
                sy = y - pos[e, i, 1]
                path[e, i] += math.sqrt(sx * sx + sy * sy)
                pos[e, i, 0] = x
                pos[e, i, 1] = y
                vel[e, i, 0] = v0
                vel[e, i, 1] = v1
            if any_near:
                for i in range(n):
                    for j in range(i + 1, n):
                        if near[i, j]:
                            dx = pos[e, i, 0] - pos[e, j, 0]
                            dy = pos[e, i, 1] - pos[e, j, 1]
                            t = dx * dx + dy * dy < rr2
                            if t and not rr_touch[e, i, j]:
                                robot_contacts[e] += 1
                            rr_touch[e, i, j] = t
            for i in range(n):
                for j in range(m):
                    if tnear[i, j]:
                        dx = pos[e, i, 0] - targets[e, j, 0]
                        dy = pos[e, i, 1] - targets[e, j, 1]
                        t = dx * dx + dy * dy < rt2
                        if t and not rt_touch[e, i, j]:
                            target_contacts[e] += 1
                        rt_touch[e, i, j] = t


def warm_up() -> None:
    """Load (or compile) the kernel now, so the first real step is not the slow one."""
    z = np.zeros((1, 1, 2))
    bodies = Bodies(z.copy(), z.copy(), np.zeros((1, 1)), np.zeros((1, 1, 1), np.bool_), np.zeros((1, 1, 1), np.bool_),
                    np.zeros(1, np.int64), np.zeros(1, np.int64))  # fmt: skip
    fly_step(bodies, z.copy(), z.copy(), Limits(0.05, 5.0, 10.0, 0.0, 0.0, 10.0, 10.0, 0.5, 1.0), 1)
