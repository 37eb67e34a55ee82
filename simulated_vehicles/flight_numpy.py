"""The flight step of simulated_vehicles.kinematics in numpy, for the vehicle host.

Why a twin: the host flies one world (E = 1) of 6 to 100 vehicles one 50 ms tick at a time, where
numpy costs tens of microseconds a tick; numba's import and the set-up of its code generator, which
loading even a cached kernel pays, cost a new host process ~0.9 s before its first tick. That was
most of the wait before a launch could start its robots.

The same model bit for bit (tests/unit/test_kinematics.py runs both kernels against one plain-Python
reference): each element goes through the same IEEE operations in the same order (+, -, *, /, sqrt
are correctly rounded, in numpy's SIMD loops as in a scalar one), with the same selects where the
compiled kernel writes `a if c else b`. Contacts are counted as the compiled kernel's docstring
defines them, checking every pair at every segment: the compiled kernel skips the pairs that cannot
touch yet and arrives at the same counts. That is simple here and cheap at a host's sizes (a 100 x 100
matrix a tick); for the batch engine's thousands of episodes it is not, hence the compiled kernel.
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.typing import NDArray

from .bodies import F64, Bodies, Limits


@functools.cache
def _upper(n: int) -> NDArray[np.bool_]:
    """(N, N): True where i < j. Cached: a host asks for the same one every tick (~9 us to build)."""
    up = np.triu(np.ones((n, n), bool), 1)
    up.flags.writeable = False
    return up


def fly_step(bodies: Bodies, cmd: F64, targets: F64, lim: Limits, segments: int) -> None:
    """kinematics.fly_step in numpy: fly every vehicle for `segments` (>= 1) segments of lim.dt under
    its setpoint (E, N, 2), updating `bodies` in place, and count the contacts that begin. The same
    numbers as the compiled kernel for limits that are finite and not negative (a World's)."""
    if segments < 1:
        raise ValueError(f"a flight step has at least one segment, not {segments}")
    pos, vel, path = bodies.pos, bodies.vel, bodies.path
    e_n, n, _ = pos.shape
    dt, vmax, robot_r = lim.dt, lim.vmax, lim.robot_r
    dvmax = lim.amax * dt
    rr2 = (2.0 * robot_r) ** 2
    rt2 = (robot_r + lim.target_r) ** 2
    with np.errstate(all="ignore"):  # as numba's error model: discarded lanes, huge setpoints
        c0, c1 = cmd[..., 0].astype(np.float64), cmd[..., 1].astype(np.float64)
        bad = ~(np.isfinite(c0) & np.isfinite(c1))  # a bad setpoint is a stop
        c0[bad] = 0.0
        c1[bad] = 0.0
        s = np.sqrt(c0 * c0 + c1 * c1)
        fast = s > vmax
        c0 = np.where(fast, c0 * (vmax / s), c0)
        c1 = np.where(fast, c1 * (vmax / s), c1)
        pairs = _upper(n)  # the pairs i < j, as the compiled kernel keeps them
        if bodies.parked.any():  # flying over a parked robot at two radii or more is no contact
            climb = bodies.alt[:, None, :] - bodies.alt[:, :, None]  # [e, i, j]: j's altitude above i's
            over = (bodies.parked[:, :, None] & (climb >= 2.0 * robot_r)) | (
                bodies.parked[:, None, :] & (-climb >= 2.0 * robot_r)
            )  # (a NaN altitude compares False: counted)
            pairs = pairs & ~over
        rr, rt = bodies.rr_touch & pairs, bodies.rt_touch
        # views: every segment makes new arrays of them, and the bodies are written only after the loop
        x, y, u0, u1, pth = pos[..., 0], pos[..., 1], vel[..., 0], vel[..., 1], path
        for _ in range(segments):
            d0, d1 = c0 - u0, c1 - u1
            dn = np.sqrt(d0 * d0 + d1 * d1)
            big = dn > dvmax
            k = dvmax / dn
            d0 = np.where(big, d0 * k, d0)
            d1 = np.where(big, d1 * k, d1)
            f = np.where(big, 1.0, dn / dvmax) if dvmax > 0.0 else np.ones_like(dn)  # the share accelerating
            v0, v1 = u0 + d0, u1 + d1
            x0, y0 = x, y
            # exact for the piecewise-linear velocity (the same operations as kinematics._segment)
            x = x0 + ((u0 + v0) * 0.5 * f + v0 * (1.0 - f)) * dt
            y = y0 + ((u1 + v1) * 0.5 * f + v1 * (1.0 - f)) * dt
            xl, xh, yl, yh = x < lim.lo_x, x > lim.hi_x, y < lim.lo_y, y > lim.hi_y  # the fence stops it
            x = np.where(xl, lim.lo_x, np.where(xh, lim.hi_x, x))
            v0 = np.where(xl | xh, 0.0, v0)
            y = np.where(yl, lim.lo_y, np.where(yh, lim.hi_y, y))
            v1 = np.where(yl | yh, 0.0, v1)
            sx, sy = x - x0, y - y0
            pth = pth + np.sqrt(sx * sx + sy * sy)
            u0, u1 = v0, v1
            dx, dy = x[:, :, None] - x[:, None, :], y[:, :, None] - y[:, None, :]
            t = (dx * dx + dy * dy < rr2) & pairs
            bodies.robot_contacts[:] += (t & ~rr).sum(axis=(1, 2))
            rr = t
            dx, dy = x[:, :, None] - targets[:, None, :, 0], y[:, :, None] - targets[:, None, :, 1]
            t = dx * dx + dy * dy < rt2
            bodies.target_contacts[:] += (t & ~rt).sum(axis=(1, 2))
            rt = t
    np.copyto(bodies.rr_touch, rr, where=_upper(n))  # pairs i < j: the slots i >= j are not the kernel's
    bodies.rt_touch[:] = rt
    pos[..., 0], pos[..., 1], vel[..., 0], vel[..., 1] = x, y, u0, u1
    path[:] = pth
