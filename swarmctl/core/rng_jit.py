"""The counter-based random numbers of swarmctl.core.rng, compiled with numba for the batch engine.

SplitMix64 is integer arithmetic modulo 2**64 and one exact conversion to a float in [0, 1), so this
gives the numpy code's draws bit for bit by construction (tests/unit/test_rng.py compares them).
Only the batch engine and the simulated world use it; a robot process draws with numpy and never
imports numba (docs/architecture.md "Compiled stages").
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from .jit_numpy import drop_stale_caches  # noqa: F401  (its import checks the kernel caches)

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_TO_UNIT = 1.0 / 9007199254740992.0  # 2**-53


@numba.njit(cache=True)
def _mix(z: np.uint64) -> np.uint64:
    """rng._mix for one value: SplitMix64's finaliser (uint64 throughout: numba would make a float of
    a uint64 mixed with a signed integer)."""
    z = z + _GOLDEN
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@numba.njit(cache=True)
def _key(seed: NDArray[np.uint64], robot: NDArray[np.uint64], step: NDArray[np.uint64], i: int) -> np.uint64:
    """The hash of draw i's (seed, robot, step); an input of length 1 is broadcast."""
    a = seed[i if seed.shape[0] > 1 else 0]
    b = robot[i if robot.shape[0] > 1 else 0]
    c = step[i if step.shape[0] > 1 else 0]
    return _mix(_mix(_mix(a) ^ b) ^ c)


@numba.njit(cache=True)
def _fill(out: NDArray[np.float64], i: int, h: np.uint64, lanes: int) -> None:
    """Row i of out: the draws of stream hash h (rng.uniform's lanes; lanes = 0: one draw)."""
    if lanes == 0:
        out[i, 0] = np.float64(h >> _S11) * _TO_UNIT
    else:
        for j in range(lanes):
            g = _mix(h + np.uint64(j + 1) * _GOLDEN)
            out[i, j] = np.float64(g >> _S11) * _TO_UNIT


@numba.njit(cache=True)
def lane_uniform(seed: np.uint64, robot: np.uint64, step: np.uint64, stream: np.uint64, lane: int) -> float:
    """One draw: rng.uniform(seed, robot, step, stream, lanes)[..., lane], for a kernel that needs it for
    a few rows only (lane < the lanes' count)."""
    h = _mix(_mix(_mix(_mix(seed) ^ robot) ^ step) ^ stream)
    return np.float64(_mix(h + np.uint64(lane + 1) * _GOLDEN) >> _S11) * _TO_UNIT


@numba.njit(cache=True)
def uniform_rows(
    seed: NDArray[np.uint64], robot: NDArray[np.uint64], step: NDArray[np.uint64], stream: np.uint64, lanes: int,
    n: int,
) -> NDArray[np.float64]:  # fmt: skip
    """(n, lanes) draws for n (seed, robot, step) triples, as rng.uniform; lanes = 0 gives (n, 1).
    Each input has n values or one (broadcast)."""
    out = np.empty((n, max(lanes, 1)))
    for i in range(n):
        _fill(out, i, _mix(_key(seed, robot, step, i) ^ stream), lanes)
    return out


@numba.njit(cache=True)
def uniform_pair_rows(
    seed: NDArray[np.uint64], robot: NDArray[np.uint64], step: NDArray[np.uint64], stream_a: np.uint64,
    stream_b: np.uint64, lanes: int, n: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:  # fmt: skip
    """uniform_rows for two streams of the same triples at once (rng.normal's Box-Muller pair)."""
    out_a, out_b = np.empty((n, max(lanes, 1))), np.empty((n, max(lanes, 1)))
    for i in range(n):
        key = _key(seed, robot, step, i)
        _fill(out_a, i, _mix(key ^ stream_a), lanes)
        _fill(out_b, i, _mix(key ^ stream_b), lanes)
    return out_a, out_b


@numba.njit(cache=True)
def uniform_lane_pair_rows(
    seed: NDArray[np.uint64], robot: NDArray[np.uint64], step: NDArray[np.uint64], lane: NDArray[np.uint64],
    stream_a: np.uint64, stream_b: np.uint64, n: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:  # fmt: skip
    """uniform_pair_rows' draws of one lane per triple (lane[i] of triple i), (n, 1) each; every input
    has n values or one."""
    out_a, out_b = np.empty((n, 1)), np.empty((n, 1))
    for i in range(n):
        key = _key(seed, robot, step, i)
        j = lane[i if lane.shape[0] > 1 else 0] + np.uint64(1)
        out_a[i, 0] = np.float64(_mix(_mix(key ^ stream_a) + j * _GOLDEN) >> _S11) * _TO_UNIT
        out_b[i, 0] = np.float64(_mix(_mix(key ^ stream_b) + j * _GOLDEN) >> _S11) * _TO_UNIT
    return out_a, out_b
