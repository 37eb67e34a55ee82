"""numpy's rules, compiled: what a numba kernel needs to give a numpy stage's results bit for bit.

* `np_sum`: numpy's pairwise summation along a contiguous axis (what `.sum(axis=-1)` does): a running
  total below eight terms, eight partial sums up to 128, halves above, all added to the reduction's
  start of +0 (so a sum of -0s is +0). A running total would differ in the last bits, and a kernel's
  candidates are chosen on near-ties.
* `np_max`, `np_min`: `np.maximum` and `np.minimum`, NaN if either is NaN and the second argument on
  a tie between +0 and -0.
* `np_clip`: `np.clip` with array bounds (as every caller's are): minimum(maximum(x, lo), hi), so NaN
  is kept and a tie between +0 and -0 gives the bound. (With two scalar bounds numpy gives x itself.)
* `np_nan_to_num`: `np.nan_to_num` for one float.
* `np_norm2`: `np.linalg.norm` over a last axis of two: the square root of numpy's sum of squares, from
  +0 (not hypot, which rounds differently).
* `np_hypot`: `np.hypot`, which is the C library's hypot. The kernels need it for every neighbour
  of every robot at every step, and a call into libm cost 23-26 ns here, so this is the algorithm
  glibc uses since 2.35 (C. F. Borges, "An improved algorithm for hypot(a, b)", arXiv:1904.09481,
  2019: sqrt(x^2 + y^2) and one correction step, as glibc builds it for x86-64 without FMA), inlined:
  14 ns in the same loop. `np_hypot_many` does it for whole arrays in SIMD lanes. Other C libraries
  (glibc before 2.35, glibc's FMA build on aarch64, musl, macOS) round some lengths differently, so
  importing this module first checks the port against np.hypot on 40,000 pairs, and where they
  differ the kernels call the C library's hypot instead (`HYPOT_IS_PORT`): slower, still exact.

And one piece of the core's geometry that two kernels share, in numpy's arithmetic:
* `circle_points`: orientation.circle_intersections (Eq. 8) for one pair of circles.

Importing this module also drops kernel caches compiled from other code (`drop_stale_caches`). Every
kernel module imports it at its own import, before numba loads any cache (numba loads a kernel's
cache at its first call).
"""

from __future__ import annotations

import hashlib
import math
import uuid
from pathlib import Path

import numba
import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
_F64_MAX = 1.7976931348623157e308  # np.nan_to_num's stand-in for +inf


@numba.njit(cache=True)
def np_max(a: float, b: float) -> float:
    """np.maximum: NaN if either is NaN; on a tie (+0 and -0) the second."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a > b else b


@numba.njit(cache=True)
def np_min(a: float, b: float) -> float:
    """np.minimum: NaN if either is NaN; on a tie (+0 and -0) the second."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a < b else b


@numba.njit(cache=True)
def np_clip(x: float, lo: float, hi: float) -> float:
    """np.clip with array bounds: np.minimum(np.maximum(x, lo), hi)."""
    return np_min(np_max(x, lo), hi)


@numba.njit(cache=True)
def np_nan_to_num(x: float) -> float:
    if x != x:
        return 0.0
    if x == math.inf:
        return _F64_MAX
    if x == -math.inf:
        return -_F64_MAX
    return x


@numba.njit(cache=True)
def np_norm2(x: float, y: float) -> float:
    """np.linalg.norm([x, y]): sqrt((0 + x*x) + y*y)."""
    return math.sqrt((0.0 + x * x) + y * y)


_SCALE = 2.0**-600  # hypot's rescaling of huge or tiny operands (an exact power of two)
_LARGE = 2.0**511
_TINY = 2.0**-459
_EPS = 2.0**-54  # below this ratio the smaller operand cannot change the rounded result


@numba.njit(cache=True, inline="always")
def _ordered(x: float, y: float) -> tuple[float, float, bool]:
    """|x| and |y| as (larger, smaller), and whether they are Borges' common case (`_hypot_kernel`
    applies). With a NaN one of the tests fails, whatever the ordering made of it."""
    ux, uy = abs(x), abs(y)
    ax, ay = (uy, ux) if ux < uy else (ux, uy)
    return ax, ay, ax <= _LARGE and ay >= _TINY and ay > ax * _EPS


@numba.njit(cache=True, error_model="numpy")
def _hypot_kernel(ax: float, ay: float) -> float:
    """Borges' corrected sqrt(ax^2 + ay^2) for ax >= ay >= 0 whose squares neither overflow nor
    underflow. Both branches are computed and one picked: a select, not a mispredicted jump. (numpy's
    error model: np_hypot_many runs it on lanes outside that case too, and discards them.)"""
    h = math.sqrt(ax * ax + ay * ay)
    d1 = h - ay
    t1a = ax * (2.0 * d1 - ax)
    t2a = (d1 - 2.0 * (ax - ay)) * d1
    d2 = h - ax
    t1b = 2.0 * d2 * (ax - 2.0 * ay)
    t2b = (4.0 * d2 - ay) * ay + d2 * d2
    near = h <= 2.0 * ay
    t1 = t1a if near else t1b
    t2 = t2a if near else t2b
    return h - (t1 + t2) / (2.0 * h)


@numba.njit(cache=True)
def _hypot_edges(x: float, y: float) -> float:
    """hypot outside the common case: infinities, NaN (whose sign x + y keeps, as glibc's does), zero,
    and operands that need rescaling."""
    if not (math.isfinite(x) and math.isfinite(y)):
        return math.inf if (math.isinf(x) or math.isinf(y)) else x + y
    ax, ay, _ = _ordered(x, y)
    if ax > _LARGE:
        if ay <= ax * _EPS:
            return ax + ay
        return _hypot_kernel(ax * _SCALE, ay * _SCALE) / _SCALE
    if ay < _TINY:
        if ax >= ay / _EPS:
            return ax + ay
        return _hypot_kernel(ax / _SCALE, ay / _SCALE) * _SCALE
    return ax + ay  # ay <= ax * EPS


@numba.njit(cache=True)
def _port_hypot(x: float, y: float) -> float:
    """glibc's (>= 2.35) hypot(x, y): see the module's docstring."""
    ax, ay, common = _ordered(x, y)
    if common:
        return _hypot_kernel(ax, ay)
    return _hypot_edges(x, y)


@numba.njit(cache=True, error_model="numpy")
def _port_hypot_many(x: F64, y: F64, out: F64) -> None:
    """_port_hypot for flat arrays in two passes: the common case for every element, branch-free so
    that the loop runs in SIMD lanes (3.4 ns an element here, against 13 ns one call at a time), with
    NaN where it does not apply; then the other cases for those alone. `out` must not alias x or y."""
    for i in range(x.size):
        ax, ay, common = _ordered(x[i], y[i])
        h = _hypot_kernel(ax, ay)
        out[i] = h if common else math.nan
    for i in range(x.size):
        if out[i] != out[i]:
            out[i] = _hypot_edges(x[i], y[i])


def _port_is_libm(n: int = 20_000) -> bool:
    """Does the port give np.hypot's lengths, bit for bit, here? Differences of positions in a 1 km
    area, the same with one coordinate nearly equal to the other (the correction's other branch),
    and the edge cases."""
    # four well-spread sequences in [0, 1) (fractional parts of multiples of irrationals: no generator)
    i = np.arange(1, n + 1, dtype=np.float64)[None, :]
    a = (i * np.array([[2.0**0.5], [3.0**0.5], [5.0**0.5], [7.0**0.5]])) % 1.0 * 1000.0
    x = np.concatenate([a[0] - a[1], a[0] - a[1], [0.0, -0.0, 5e-324, 2.0**-460, 2.0**512, np.inf, np.nan, 1.0]])
    y = np.concatenate([a[2] - a[3], (a[0] - a[1]) * (1.0 + (a[2] - 500.0) * 2e-11),
                        [-0.0, 3.0, 1.0, 2.0**-459, 1.0, np.nan, -np.inf, -np.nan]])  # fmt: skip
    out = np.empty_like(x)
    _port_hypot_many(x, y, out)
    with np.errstate(over="ignore", invalid="ignore"):
        ref = np.hypot(x, y)
    return bool(np.array_equal(out, ref, equal_nan=True) and np.array_equal(np.signbit(out), np.signbit(ref)))


HYPOT_IS_PORT: bool = _port_is_libm()  # fixed for this process: the kernels compile it in


@numba.njit(cache=True)
def np_hypot(x: float, y: float) -> float:
    """np.hypot(x, y): the port where it is the C library's (HYPOT_IS_PORT), else the C library."""
    if HYPOT_IS_PORT:
        return _port_hypot(x, y)
    return math.hypot(x, y)


@numba.njit(cache=True, error_model="numpy")
def np_hypot_many(x: F64, y: F64, out: F64) -> None:
    """out[i] = np_hypot(x[i], y[i]) for flat arrays; `out` must not alias x or y."""
    if HYPOT_IS_PORT:
        _port_hypot_many(x, y, out)
    else:
        for i in range(x.size):
            out[i] = math.hypot(x[i], y[i])


_HERE = Path(__file__).resolve().parent
# What the kernels' machine code is compiled from besides their own module: numba's cache checks only
# that module's source, so a change here (np_hypot), in perception_jit (which search_jit calls), in
# spiral.py or in the protocol's mode numbers would leave the other kernels running their old copies.
_SOURCES = (
    *sorted(_HERE.glob("*_jit.py")), _HERE / "jit_numpy.py", _HERE / "spiral.py",
    _HERE.parent / "protocol" / "state.py",
)  # fmt: skip


def sources_stamp() -> str:
    """What the kernel caches in this package's __pycache__ were compiled from: a hash of `_SOURCES`'
    contents, and HYPOT_IS_PORT (compiled into every kernel that measures a length)."""
    h = hashlib.sha256(f"hypot-port={HYPOT_IS_PORT}\n".encode())
    for p in _SOURCES:
        h.update(p.name.encode() + b"\0" + p.read_bytes())
    return h.hexdigest()


def drop_stale_caches(cache_dir: Path = _HERE / "__pycache__") -> int:
    """Where `cache_dir`'s stamp file is not `sources_stamp()`, delete its numba cache files (.nbi
    index, .nbc code) and write the stamp: numba then compiles every kernel once. Returns how many
    files went. By content, not modification times (which `cp -p`, `tar` and clock skew keep or
    skew). Not covered: a cache elsewhere (NUMBA_CACHE_DIR, or numba's user-wide cache, which a
    read-only install uses), and a process still running old code that compiles a new variant after
    the stamp changed. Failures (a read-only directory, a source inside a zip) change nothing."""
    stamp_file = cache_dir / "kernel_sources.stamp"
    try:
        stamp = sources_stamp()
        if stamp_file.exists() and stamp_file.read_bytes() == stamp.encode():
            return 0
        files = [p for p in cache_dir.iterdir() if p.suffix in (".nbi", ".nbc")]
    except OSError:
        return 0
    dropped = 0
    for p in files:
        try:
            p.unlink()
            dropped += 1
        except OSError:
            pass
    try:  # written whole, then renamed: a process reading it sees the old stamp or the new one
        tmp = stamp_file.with_suffix(f".{uuid.uuid4().hex}.tmp")
        tmp.write_text(stamp)
        tmp.replace(stamp_file)
    except OSError:
        pass
    return dropped


drop_stale_caches()


@numba.njit(cache=True)
def circle_points(
    qx: float, qy: float, dx: float, dy: float, dist: float, d1: float, d2: float
) -> tuple[float, float, float, float, bool]:
    """orientation.circle_intersections for circles of radius d1 about (qx, qy) and d2 about
    (qx + dx, qy + dy), dist = hypot(dx, dy) given by the caller: (s1x, s1y, s2x, s2y, ok)."""
    ok = dist > 1e-9 and math.isfinite(d1) and math.isfinite(d2)
    safe = dist if ok else 1.0
    a = (d1 * d1 - d2 * d2 + safe * safe) / (2.0 * safe) if ok else 0.0
    h = math.sqrt(np_max(d1 * d1 - a * a if ok else 0.0, 0.0))
    ex, ey = dx / safe, dy / safe
    mx, my = qx + a * ex, qy + a * ey
    return mx + h * -ey, my + h * ex, mx - h * -ey, my - h * ex, ok


@numba.njit(cache=True, inline="always")
def _sum_block(a: F64, lo: int, n: int) -> float:
    """numpy's pairwise sum of a[lo:lo+n] for n <= 128: a running total below 8, else eight."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - (n % 8):
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return float(res)


@numba.njit(cache=True, inline="always")
def np_sum(a: F64, lo: int, n: int) -> float:
    """numpy's pairwise sum of a[lo:lo+n] (what `.sum(axis=-1)` does along a contiguous axis).

    Inlined into its callers (numba's inline="always"), as `_sum_block` is into it, so that the usual
    case makes no call: a function that passes an array on to another pays numba's reference counting
    and the call, several times the sum of a few terms (measured in a loop: 30 ns a call as a plain
    function, 5 ns inlined)."""
    if n <= 128:
        return 0.0 + _sum_block(a, lo, n)  # numpy adds the pairwise sum to its reduction's start, +0
    return _sum_large(a, lo, n)


@numba.njit(cache=True)
def _sum_large(a: F64, lo: int, n: int) -> float:
    """np_sum above 128 terms: numpy recurses, sum(first n2) + sum(rest) with n2 = n/2 rounded down to
    a multiple of 8; the same tree is walked here with a stack (numba's cache mishandles recursive
    functions)."""
    los = np.empty(64, np.int64)
    ns = np.empty(64, np.int64)
    left = np.empty(64)
    stage = np.zeros(64, np.int64)  # 0 new, 1 left child pending, 2 right child pending
    top = 0
    los[0], ns[0] = lo, n
    while True:
        if ns[top] > 128:
            stage[top] = 1
            n2 = ns[top] // 2
            n2 -= n2 % 8
            los[top + 1], ns[top + 1], stage[top + 1] = los[top], n2, 0
            top += 1
            continue
        result = _sum_block(a, los[top], ns[top])
        top -= 1
        while top >= 0:
            if stage[top] == 1:  # the left half is done: now the right one
                left[top], stage[top] = result, 2
                n2 = ns[top] // 2
                n2 -= n2 % 8
                los[top + 1], ns[top + 1], stage[top + 1] = los[top] + n2, ns[top] - n2, 0
                top += 1
                break
            result = left[top] + result
            top -= 1
        if top < 0:
            return 0.0 + result
