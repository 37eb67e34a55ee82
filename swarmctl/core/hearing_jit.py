"""The hear stage (stages/hear.py: apf.pair_geometry and the Rcom check) compiled with numba for the
batch engine.

The vectors are the same subtractions as numpy's and the lengths np.hypot's (jit_numpy.np_hypot;
tests/unit/test_hearing_jit.py compares them bit for bit). A pair whose squared distance is
beyond Rcom by more than rounding can explain is not heard, so its hypot is not needed: the one
shortcut, and it cannot change a result (the margin is 1e-9, the rounding of either form ~1e-16; for
any Rcom above 1e-150 m, whose square is a normal float).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from .jit_numpy import np_hypot

F64 = NDArray[np.float64]
B8 = NDArray[np.bool_]
I64 = NDArray[np.int64]


@numba.njit(cache=True)
def hear_rows(
    pos: F64, other: F64, slot: I64, valid: B8, comm_range_m: float, delta: F64, dist: F64, heard: B8
) -> None:
    """pos (B, 2); the neighbours' positions are rows slot (B, K) of other (R, 2); valid (B, K). Fill
    delta (B, K, 2) from each neighbour to the robot, dist (B, K) (+inf where not heard) and heard
    (B, K) (valid and within Rcom)."""
    b, k = valid.shape
    beyond = (comm_range_m * (1.0 + 1e-9)) ** 2
    for i in range(b):
        for j in range(k):
            q = slot[i, j]
            dx = pos[i, 0] - other[q, 0]
            dy = pos[i, 1] - other[q, 1]
            delta[i, j, 0], delta[i, j, 1] = dx, dy
            r = math.inf
            if valid[i, j] and not dx * dx + dy * dy > beyond:
                r = np_hypot(dx, dy)
            ok = r <= comm_range_m
            heard[i, j] = ok
            dist[i, j] = r if ok else math.inf
