"""The compiled kernels' copy of numpy's hypot (swarmctl.core.jit_numpy.np_hypot) against np.hypot, bit
for bit, over the distances the kernels see and every edge the algorithm has; and the kernels' stale
caches dropped."""

from __future__ import annotations

import platform
from pathlib import Path

import numba
import numpy as np
import pytest

from swarmctl.core import jit_numpy
from swarmctl.core.jit_numpy import np_hypot, np_hypot_many

F64 = np.ndarray
_KINDS = ["area", "lopsided", "near-equal", "integers", "any-magnitude"]


@numba.njit  # not cached: numba's cache would not see a change to np_hypot (another module)
def _hypot_all(x: F64, y: F64, out: F64) -> None:
    for i in range(x.size):
        out[i] = np_hypot(x[i], y[i])


def _cases(kind: str, n: int) -> tuple[F64, F64]:
    g = np.random.default_rng(_KINDS.index(kind))
    a = g.uniform(0.0, 1000.0, (4, n))
    x, y = a[0] - a[1], a[2] - a[3]  # differences of positions in a 1 km area
    if kind == "lopsided":
        x = x * 1e-6
    elif kind == "near-equal":  # the other branch of Borges' correction
        y = x * (1.0 + g.standard_normal(n) * 1e-8)
    elif kind == "integers":
        x, y = np.round(x), np.round(y)
    elif kind == "any-magnitude":  # rescaled operands: huge, tiny, subnormal
        x = g.standard_normal(n) * 10.0 ** g.integers(-320, 308, n)
        y = g.standard_normal(n) * 10.0 ** g.integers(-320, 308, n)
    return x, y


@pytest.mark.parametrize("kind", _KINDS)
def test_hypot_is_numpys_bit_for_bit(kind: str) -> None:
    x, y = _cases(kind, 400_000)
    ref = np.hypot(x, y)
    for each in (_hypot_all, np_hypot_many):  # one call at a time, and the SIMD lanes
        out = np.full_like(x, -1.0)
        each(x, y, out)
        same = (out == ref) | (np.isnan(out) & np.isnan(ref))
        assert same.all(), (
            f"{each.__name__}: {int((~same).sum())} differ, first at x={x[~same][0]!r}, y={y[~same][0]!r}"
        )


def test_hypot_edges() -> None:
    v = [0.0, -0.0, 5e-324, -5e-324, 2.0**-459, 2.0**-460, 1.0, 3.0, 2.0**511, 2.0**512, 1.7976931348623157e308,
         np.inf, -np.inf, np.nan, -np.nan]  # fmt: skip
    x, y = (a.ravel().copy() for a in np.meshgrid(v, v))
    with np.errstate(over="ignore"):  # hypot(max, max) is inf, as it should be
        ref = np.hypot(x, y)
    for each in (_hypot_all, np_hypot_many):
        out = np.full_like(x, -1.0)
        each(x, y, out)
        assert np.array_equal(out, ref, equal_nan=True), each.__name__
        assert np.array_equal(np.signbit(out), np.signbit(ref)), each.__name__


def test_the_port_is_used_where_it_is_the_c_librarys_hypot(monkeypatch) -> None:
    """On x86-64 glibc >= 2.35 (a baseline build, like this one) the import-time check passes, so the
    tests above exercised the port; and the check fails against a hypot that rounds otherwise
    (sqrt(x^2 + y^2)): there the kernels call the C library's."""
    libc, version = platform.libc_ver()
    glibc_port = libc == "glibc" and tuple(map(int, version.split(".")[:2])) >= (2, 35)
    if glibc_port and platform.machine() == "x86_64":  # where the port is glibc's build: it must be used
        assert jit_numpy.HYPOT_IS_PORT and jit_numpy._port_is_libm()
    monkeypatch.setattr(np, "hypot", lambda x, y: np.sqrt(x * x + y * y))
    assert not jit_numpy._port_is_libm()


def test_kernel_caches_compiled_from_other_sources_are_dropped(tmp_path: Path) -> None:
    """numba checks a cache against its own module's source only; jit_numpy keeps a stamp of all the
    sources the kernels are compiled from, and drops every kernel cache when it changes."""
    names = ["a.f-1.py311.nbi", "a.f-1.py311.1.nbc", "b.g-2.py311.nbi", "notes.txt"]
    for name in names:
        (tmp_path / name).write_bytes(b"")
    assert jit_numpy.drop_stale_caches(tmp_path) == 3  # no stamp yet: every cache goes
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kernel_sources.stamp", "notes.txt"]
    assert (tmp_path / "kernel_sources.stamp").read_text() == jit_numpy.sources_stamp()
    (tmp_path / "c.h-3.py311.nbi").write_bytes(b"")
    assert jit_numpy.drop_stale_caches(tmp_path) == 0  # the same sources: kept
    (tmp_path / "kernel_sources.stamp").write_text("compiled from something else")
    assert jit_numpy.drop_stale_caches(tmp_path) == 1
    assert jit_numpy.drop_stale_caches(tmp_path / "missing") == 0
