"""The hear stage (stages/hear.py: apf.pair_geometry and the Rcom check) compiled with numba for the
batch engine.

The vectors are the same subtractions as numpy's and the lengths np.hypot's (jit_numpy.np_hypot_many;
tests/unit/test_hearing_jit.py compares them bit for bit).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from .jit_numpy import np_hypot_many

F64 = NDArray[np.float64]
B8 = NDArray[np.bool_]
I64 = NDArray[np.int64]

_BLOCK_SLOTS = 2048  # slots per block: three scratch arrays of 16 KiB


@numba.njit(cache=True)
def hear_rows(
    pos: F64, other: F64, slot: I64, valid: B8, comm_range_m: float, vectors: bool, delta: F64, dist: F64,
    heard: B8,
) -> None:  # fmt: skip
    """pos (B, 2); the neighbours' positions are rows slot (B, K) of other (R, 2); valid (B, K). Fill
    dist (B, K) (+inf where not heard), heard (B, K) (valid and within Rcom) and, if `vectors`, delta
    (B, K, 2) from each neighbour to the robot. Every slot's length is computed, in SIMD lanes (np_hypot_many):
    cheaper than deciding slot by slot which ones need it."""
    b, k = valid.shape
    # In blocks of rows, so that the lengths' scratch stays in the core's cache: over the whole batch at
    # once (10,800 rows in the paper's largest batches) it spilled, and a row cost 2.2x as much.
    block = max(1, _BLOCK_SLOTS // max(k, 1))
    xs, ys, lengths = np.empty(block * k), np.empty(block * k), np.empty(block * k)
    for i0 in range(0, b, block):
        n = min(block, b - i0)
        for i in range(n):
            px, py = pos[i0 + i, 0], pos[i0 + i, 1]
            for j in range(k):
                q = slot[i0 + i, j]
                dx, dy = px - other[q, 0], py - other[q, 1]
                if vectors:
                    delta[i0 + i, j, 0], delta[i0 + i, j, 1] = dx, dy
                xs[i * k + j], ys[i * k + j] = dx, dy
        np_hypot_many(xs[: n * k], ys[: n * k], lengths[: n * k])
        for i in range(n):
            for j in range(k):
                # an unheard slot is at +inf, as numpy's pair_geometry puts it (so Rcom = inf hears it)
                d = lengths[i * k + j] if valid[i0 + i, j] else math.inf
                ok = d <= comm_range_m
                heard[i0 + i, j] = ok
                dist[i0 + i, j] = d if ok else math.inf
