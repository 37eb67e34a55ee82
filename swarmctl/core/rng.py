"""Counter-based random numbers: a draw is a pure function of (seed, robot, step, stream, lane).

Why not one `numpy.random.Generator` stepped through the episode: the batch engine decides for
thousands of robots at once while a robot process decides for one, and the draws must not depend on
how robots are batched. Hashing the coordinates of each draw (SplitMix64, Steele et al. 2014) gives the
same number to robot 7 at step 120 in both runtimes, so a seed reproduces an episode exactly whatever
the batching. The key is still an argument: nothing here is global.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .kernels import kernel

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_MASK64 = (1 << 64) - 1

# Streams: one per purpose, so adding a draw somewhere never shifts another.
STREAM_RESPONSE = 1  # task-division response (threshold model)
STREAM_PSO = 2  # Eq. 11 rand() terms
STREAM_NOISE = 3  # Eq. 1 eta (world side)
STREAM_NOISE2 = 4  # second uniform for Box-Muller
STREAM_SPIRAL = 5  # a robot's own spiral phase (spiral_heading = random)


def _mix(z: NDArray[np.uint64]) -> NDArray[np.uint64]:
    """SplitMix64's finaliser, in place on a fresh copy (two allocations, not nine: it is the core's
    most called function)."""
    with np.errstate(over="ignore"):
        z = np.array(z, dtype=np.uint64)  # a copy (the caller's array is never written), 0-d for one draw
        z += _GOLDEN
        t = np.right_shift(z, np.uint64(30), out=np.empty_like(z))
        z ^= t
        z *= _M1
        np.right_shift(z, np.uint64(27), out=t)
        z ^= t
        z *= _M2
        np.right_shift(z, np.uint64(31), out=t)
        z ^= t
        return z


def lane_keys(seed: ArrayLike, step: int) -> tuple[NDArray[np.uint64], np.uint64]:
    """The (B,) seeds as C-ordered uint64 bit patterns and the step as one, for a kernel that draws
    its own lanes (rng_jit.lane_uniform: the divide kernel's responses, the search kernel's Eq. 11
    terms): the same bits as `_u64` gives them."""
    return np.ascontiguousarray(seed, np.int64).view(np.uint64), np.uint64(int(step) & _MASK64)


def _u64(x: ArrayLike) -> NDArray[np.uint64]:
    """Reinterpret integers (possibly negative) as uint64 bit patterns."""
    a = np.asarray(x)
    if a.dtype.kind == "u":
        return a.astype(np.uint64)
    if a.dtype.kind == "i":
        return a.astype(np.int64).view(np.uint64)
    return np.asarray(int(a) & _MASK64, dtype=np.uint64)


def uniform(
    seed: ArrayLike, robot: ArrayLike, step: ArrayLike, stream: int, lanes: tuple[int, ...] = (), *,
    compiled: bool = False,
) -> NDArray[np.float64]:  # fmt: skip
    """Uniform [0, 1) draws of shape broadcast(seed, robot, step) + lanes. `compiled`: the same draws
    from the numba kernel (swarmctl.core.rng_jit), for the batch engine."""
    if compiled:
        return _uniform_compiled(seed, robot, step, stream, lanes)
    h = _mix(_u64(seed))
    with np.errstate(over="ignore"):
        h = _mix(h ^ _u64(robot))
        h = _mix(h ^ _u64(step))
        h = _mix(h ^ np.uint64(stream))
        if lanes:
            n = int(np.prod(lanes))
            h = np.asarray(h)[..., None] + np.arange(1, n + 1, dtype=np.uint64) * _GOLDEN
            h = _mix(h).reshape(h.shape[:-1] + lanes)
    return (np.asarray(h) >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


def _flat_keys(
    seed: ArrayLike, robot: ArrayLike, step: ArrayLike
) -> tuple[tuple[int, ...], list[NDArray[np.uint64]]]:  # fmt: skip
    """The draws' shape, and each coordinate as the kernel takes it: all its values, or one."""
    keys = [_u64(seed), _u64(robot), _u64(step)]
    shape = np.broadcast_shapes(*(k.shape for k in keys))
    return shape, [_flat(k, shape) for k in keys]


def _flat(k: NDArray[np.uint64], shape: tuple[int, ...]) -> NDArray[np.uint64]:
    """A coordinate as a kernel takes it: its one value, or all its values broadcast to `shape`, flat."""
    if k.size == 1:
        return k.reshape(1)
    return k.ravel() if k.shape == shape else np.broadcast_to(k, shape).ravel()  # ravel: C-ordered


def _uniform_compiled(
    seed: ArrayLike, robot: ArrayLike, step: ArrayLike, stream: int, lanes: tuple[int, ...]
) -> NDArray[np.float64]:
    shape, (s, r, t) = _flat_keys(seed, robot, step)
    n = math.prod(lanes) if lanes else 0
    if lanes and n == 0:
        return np.empty(shape + lanes)
    return _shaped(kernel("rng_jit").uniform_rows(s, r, t, np.uint64(stream), n, math.prod(shape)), shape, lanes)


def _shaped(out: NDArray[np.float64], shape: tuple[int, ...], lanes: tuple[int, ...]) -> NDArray[np.float64]:
    """A kernel's (n, lanes) draws in the draw's shape; a scalar for a 0-d draw, as numpy's."""
    drawn: NDArray[np.float64] = out.reshape(shape + lanes)[()]
    return drawn


def normal(
    seed: ArrayLike, robot: ArrayLike, step: ArrayLike, lanes: tuple[int, ...] = (), *, compiled: bool = False
) -> NDArray[np.float64]:
    """Standard normal draws (Box-Muller over two independent streams). `compiled`: the two uniform
    draws by one kernel call (the transforms stay numpy's: its log1p is not the C library's)."""
    if compiled:
        u1, u2 = _uniform_pair_compiled(seed, robot, step, lanes)
    else:
        u1 = uniform(seed, robot, step, STREAM_NOISE, lanes)
        u2 = uniform(seed, robot, step, STREAM_NOISE2, lanes)
    return _box_muller(u1, u2)


def normal_at(
    seed: ArrayLike, robot: ArrayLike, step: ArrayLike, lane: ArrayLike, *, compiled: bool = False
) -> NDArray[np.float64]:
    """Lane `lane` of `normal(seed, robot, step, lanes)`, for each entry of the broadcast of the four
    (lane < the lanes' count; 1-D lanes): the draws a world needs only where its sensor detects a
    target, without drawing every other lane. The same numbers bit for bit; numpy's log1p, sqrt and
    cos give each element the same result whichever elements surround it (tests/unit/test_rng.py)."""
    if compiled:
        u1, u2 = _uniform_lane_pair_compiled(seed, robot, step, lane)
    else:
        u1 = _lane_uniform(seed, robot, step, STREAM_NOISE, lane)
        u2 = _lane_uniform(seed, robot, step, STREAM_NOISE2, lane)
    return _box_muller(u1, u2)


def _box_muller(u1: NDArray[np.float64], u2: NDArray[np.float64]) -> NDArray[np.float64]:
    """Two independent uniform draws in [0, 1) to one standard normal draw (numpy's log1p, sqrt, cos)."""
    out: NDArray[np.float64] = np.sqrt(-2.0 * np.log1p(-u1)) * np.cos(2.0 * np.pi * u2)
    return out


def _lane_uniform(
    seed: ArrayLike, robot: ArrayLike, step: ArrayLike, stream: int, lane: ArrayLike
) -> NDArray[np.float64]:
    """uniform(seed, robot, step, stream, lanes)[..., lane], drawing that lane alone."""
    h = _mix(_u64(seed))
    with np.errstate(over="ignore"):
        h = _mix(h ^ _u64(robot))
        h = _mix(h ^ _u64(step))
        h = _mix(h ^ np.uint64(stream))
        h = _mix(h + (_u64(lane) + np.uint64(1)) * _GOLDEN)
    return (np.asarray(h) >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


def _uniform_lane_pair_compiled(
    seed: ArrayLike, robot: ArrayLike, step: ArrayLike, lane: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    keys = [_u64(seed), _u64(robot), _u64(step), _u64(lane)]
    shape = np.broadcast_shapes(*(k.shape for k in keys))
    s, r, t, j = (_flat(k, shape) for k in keys)
    a, b = kernel("rng_jit").uniform_lane_pair_rows(
        s, r, t, j, np.uint64(STREAM_NOISE), np.uint64(STREAM_NOISE2), math.prod(shape)
    )
    return _shaped(a, shape, ()), _shaped(b, shape, ())


def _uniform_pair_compiled(
    seed: ArrayLike, robot: ArrayLike, step: ArrayLike, lanes: tuple[int, ...]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    shape, (s, r, t) = _flat_keys(seed, robot, step)
    n = math.prod(lanes) if lanes else 0
    if lanes and n == 0:
        return np.empty(shape + lanes), np.empty(shape + lanes)
    a, b = kernel("rng_jit").uniform_pair_rows(
        s, r, t, np.uint64(STREAM_NOISE), np.uint64(STREAM_NOISE2), n, math.prod(shape)
    )
    return _shaped(a, shape, lanes), _shaped(b, shape, lanes)
