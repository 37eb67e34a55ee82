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
def uniform_rows(
    seed: NDArray[np.uint64], robot: NDArray[np.uint64], step: NDArray[np.uint64], stream: np.uint64, lanes: int
) -> NDArray[np.float64]:
    """(n, lanes) draws for n (seed, robot, step) triples, as rng.uniform; lanes = 0 gives (n, 1)."""
    n = seed.shape[0]
    out = np.empty((n, max(lanes, 1)))
    for i in range(n):
        h = _mix(_mix(_mix(_mix(seed[i]) ^ robot[i]) ^ step[i]) ^ stream)
        if lanes == 0:
            out[i, 0] = np.float64(h >> _S11) * _TO_UNIT
        else:
            for j in range(lanes):
                g = _mix(h + np.uint64(j + 1) * _GOLDEN)
                out[i, j] = np.float64(g >> _S11) * _TO_UNIT
    return out
