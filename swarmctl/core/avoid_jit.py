"""The avoid stage (stages/avoid.py: collision avoidance, the Vmax clamp and the geofence) compiled
with numba, one robot at a time, for the batch engine.

The numpy code remains the definition, and this repeats its arithmetic in its order
(tests/unit/test_avoid_jit.py compares them exactly). The repulsion is numpy's sum over the
neighbours, a running total from zero, and it takes every slot: a slot out of range adds its
vector times zero, as numpy's does. numpy's NaN and signed-zero rules are kept.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from swarmctl.protocol.state import SearchMode

from .jit_numpy import np_clip, np_hypot, np_hypot_many, np_max

F64 = NDArray[np.float64]
B8 = NDArray[np.bool_]
I64 = NDArray[np.int64]

_ROAMING, _SEARCH, _CAPTURE, _DONE = (int(m) for m in SearchMode)


@numba.njit(cache=True)
def avoid_rows(
    command: F64, mode: I64, pos: F64, dist: F64, nb_pos: F64, nb_vel: F64, slot: I64,
    close_m: float, gain: float, range_m: float, vmax: float, dt: float,
    lo_x: float, lo_y: float, hi_x: float, hi_y: float, out: F64,
) -> None:  # fmt: skip
    """out (B, 2): the setpoints stages/avoid.py `avoid` returns. dist (B, K) is hear's distance to
    each neighbour (+inf where not heard)."""
    b, k = dist.shape
    out_of_range2 = range_m * range_m * (1.0 + 1e-9)
    cxs, cys, speed = np.empty(b), np.empty(b), np.empty(b)  # the setpoints before the clamp, their lengths
    for i in range(b):
        px, py = pos[i, 0], pos[i, 1]
        fx, fy = 0.0, 0.0  # the push: zero for a robot with nobody close
        any_close = False
        for j in range(k):
            any_close |= dist[i, j] < close_m
        if any_close:
            # apf.pair_geometry against where each neighbour will be, then apf.avoidance_force. One pass:
            # every slot's term is summed as numpy sums it (one not close adds dx * 0); the push is
            # kept only if a neighbour is within range (numpy's `near.any()`), else it is zero.
            any_near = False
            for j in range(k):
                q = slot[i, j]
                dx = px - (nb_pos[q, 0] + nb_vel[q, 0] * dt)
                dy = py - (nb_pos[q, 1] + nb_vel[q, 1] * dt)
                # hypot(dx, dy) only where it may be within range: beyond it by the squares (with a
                # margin far above their rounding) the pair adds dx * 0 whatever its length
                s2 = dx * dx + dy * dy
                r = np_hypot(dx, dy) if dist[i, j] < close_m and not s2 >= out_of_range2 else math.inf
                mag = 0.0
                if r < range_m:
                    any_near = True
                    rr = np_max(r, 0.5)
                    mag = gain / (rr * rr * np_max(r, 1e-9))
                fx += dx * mag
                fy += dy * mag
            if not any_near:
                fx, fy = 0.0, 0.0
        moving = mode[i] == _ROAMING or mode[i] == _SEARCH
        cxs[i] = command[i, 0] + fx if moving else 0.0
        cys[i] = command[i, 1] + fy if moving else 0.0
    # apf.clamp_speed's lengths, all at once: the port runs in SIMD lanes that way (3.4 ns a length
    # here against 13 ns one call at a time)
    np_hypot_many(cxs, cys, speed)
    for i in range(b):
        px, py, cx, cy, s, md = pos[i, 0], pos[i, 1], cxs[i], cys[i], speed[i], mode[i]
        scale = vmax / np_max(s, 1e-12) if s > vmax else 1.0
        cx, cy = cx * scale, cy * scale
        cx = (np_clip(px + cx * dt, lo_x, hi_x) - px) / dt  # the geofence
        cy = (np_clip(py + cy * dt, lo_y, hi_y) - py) / dt
        if md == _CAPTURE or md == _DONE:
            cx, cy = 0.0, 0.0
        out[i, 0], out[i, 1] = cx, cy
