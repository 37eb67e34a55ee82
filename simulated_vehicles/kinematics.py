"""The world's hot loop, compiled with numba: point-mass flight of every vehicle over one step, in
segments, with the geofence and contact counting.

Why compiled: at 10 segments per step and a contact check between every pair of bodies at every
segment, this loop dominated the batch engine in numpy (~40 % of an experiment). It is the
simulator's physics, not the robots' logic: the search core stays numpy and identical in both
runtimes.

Model (per vehicle, per segment of dt = step / segments): the velocity moves towards the setpoint
by at most a_max dt (acceleration limit), the setpoint having been clamped to Vmax first, so the
speed never exceeds Vmax; the position integrates it and is held inside the area, a blocked
velocity component being zeroed (the fence stops the vehicle). A contact is counted when two
bodies that were apart come within the sum of their radii.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray


@numba.njit(cache=True, fastmath=False)
def fly_step(
    pos: NDArray[np.float64],  # (E, N, 2) in/out
    vel: NDArray[np.float64],  # (E, N, 2) in/out
    cmd: NDArray[np.float64],  # (E, N, 2)
    targets: NDArray[np.float64],  # (E, M, 2)
    path: NDArray[np.float64],  # (E, N) in/out
    rr_touch: NDArray[np.bool_],  # (E, N, N) in/out
    rt_touch: NDArray[np.bool_],  # (E, N, M) in/out
    robot_contacts: NDArray[np.int64],  # (E,) in/out
    target_contacts: NDArray[np.int64],  # (E,) in/out
    segments: int,
    dt: float,
    vmax: float,
    amax: float,
    lo_x: float,
    lo_y: float,
    hi_x: float,
    hi_y: float,
    robot_r: float,
    target_r: float,
) -> None:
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
                v0 = vel[e, i, 0]
                v1 = vel[e, i, 1]
                d0 = cx[i] - v0
                d1 = cy[i] - v1
                dn = math.sqrt(d0 * d0 + d1 * d1)
                if dn > dvmax:
                    d0 *= dvmax / dn
                    d1 *= dvmax / dn
                v0 += d0
                v1 += d1
                x = pos[e, i, 0] + v0 * dt
                y = pos[e, i, 1] + v1 * dt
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
    fly_step(
        z.copy(),
        z.copy(),
        z.copy(),
        z.copy(),
        np.zeros((1, 1)),
        np.zeros((1, 1, 1), np.bool_),
        np.zeros((1, 1, 1), np.bool_),
        np.zeros(1, np.int64),
        np.zeros(1, np.int64),
        1,
        0.05,
        5.0,
        10.0,
        0.0,
        0.0,
        10.0,
        10.0,
        0.5,
        1.0,
    )
