"""A late tick's lag split by the thread's schedstat snapshots (simulated_vehicles/lateness.py)."""

from __future__ import annotations

import pytest

from simulated_vehicles.lateness import LagMeter, schedstat_reader


class FakeStat:
    """A thread's cumulative (on-CPU s, waiting s), set by the test before each mark."""

    def __init__(self) -> None:
        self.cpu = self.wait = 0.0

    def __call__(self) -> tuple[float, float]:
        return self.cpu, self.wait


def test_only_the_work_after_the_deadline_counts_as_computing():
    st = FakeStat()
    m = LagMeter(st)
    m.mark(0.0)  # a pass starts 1 ms before the deadline at 1 ms and computes 4 ms straight,
    st.cpu = 0.004
    m.mark(0.004)
    m.mark(0.008)  # then the thread stands still for 4 ms (its counters do not move)
    m.late(0.001, 0.008)
    assert m.split.computing_s == pytest.approx(0.003)  # only the work after the deadline
    assert m.split.waiting_s == pytest.approx(0.0)
    assert m.split.other_s == pytest.approx(0.004)


def test_a_wait_for_a_cpu_and_an_oversleep_are_told_apart():
    st = FakeStat()
    m = LagMeter(st)
    m.mark(0.0)  # asleep until the deadline at 2 ms, then 1 ms more asleep, 2 ms on a run queue, 0.5 ms work
    m.mark(0.003)
    st.wait = 0.002
    m.mark(0.005)
    st.cpu = 0.0005
    m.mark(0.0055)
    m.late(0.002, 0.0055)
    assert m.split.computing_s == pytest.approx(0.0005)
    assert m.split.waiting_s == pytest.approx(0.002)
    assert m.split.other_s == pytest.approx(0.001)


def test_late_ticks_add_up_and_the_split_never_exceeds_the_lag():
    st = FakeStat()
    m = LagMeter(st)
    m.mark(0.0)
    st.cpu, st.wait = 0.010, 0.010  # counters that grew more than the wall time (coarse clocks)
    m.mark(0.003)
    m.late(0.0, 0.003)
    m.mark(0.004)
    m.late(0.003, 0.004)  # nothing happened in between: all of this lag is "neither"
    s = m.split
    assert s.computing_s == pytest.approx(0.003)
    assert s.waiting_s == pytest.approx(0.0)
    assert s.other_s == pytest.approx(0.001)


def test_without_schedstat_nothing_is_attributed():
    m = LagMeter(None)
    m.mark(0.0)
    m.late(0.0, 0.01)
    assert not m.available
    assert (m.split.computing_s, m.split.waiting_s, m.split.other_s) == (0.0, 0.0, 0.0)


def test_this_threads_schedstat_reads_as_growing_seconds():
    read = schedstat_reader()
    if read is None:
        pytest.skip("no /proc/self/task/<tid>/schedstat on this kernel")
    cpu0, wait0 = read()
    sum(i * i for i in range(200_000))  # some CPU on this thread
    cpu1, wait1 = read()
    assert cpu1 > cpu0 >= 0.0
    assert wait1 >= wait0 >= 0.0
