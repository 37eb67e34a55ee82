"""The time late ticks spent behind schedule, split by the thread's schedstat snapshots, marked as the
host's loop marks them: at each pass's start, and when its wait for sockets returns
(simulated_vehicles/lateness.py)."""

from __future__ import annotations

import pytest

from simulated_vehicles.lateness import LagMeter, SchedStat

PERIOD_S = 0.0025  # speed-up 20


class FakeStat:
    """A thread's cumulative (on-CPU s, waiting s), set by the test before each mark."""

    def __init__(self) -> None:
        self.cpu_s = self.wait_s = 0.0

    def __call__(self) -> tuple[float, float]:
        return self.cpu_s, self.wait_s


def meter(st: FakeStat) -> LagMeter:
    return LagMeter(st)


def split(m: LagMeter) -> tuple[float, float, float]:
    return m.split.late_computing_s, m.split.late_waiting_s, m.split.late_other_s


def test_only_the_work_after_the_deadline_counts_as_computing():
    st = FakeStat()
    m = meter(st)
    m.mark(0.0, 0.001)  # a pass starts 1 ms before the deadline at 1 ms and computes 4 ms straight,
    st.cpu_s = 0.004
    m.mark(0.004, 0.001)  # the next pass starts; then the thread stands still (its counters do not move)
    m.mark(0.008, 0.001)
    m.late(0.001, 0.008)
    assert split(m) == pytest.approx((0.003, 0.0, 0.004))


def test_a_wait_that_ends_queued_for_a_cpu_counts_its_queueing_after_the_deadline():
    st = FakeStat()
    m = meter(st)
    m.mark(0.0, 0.002)  # the loop waits for sockets from 0; deadline at 2 ms; woken at 3 ms, queued to 5 ms
    st.wait_s = 0.002
    m.mark(0.005, 0.002, after_wait=True)  # the wait returns
    st.cpu_s = 0.0005
    m.mark(0.0055, 0.002)  # 0.5 ms of draining, then the tick's pass starts
    m.late(0.002, 0.0055)
    # the queueing is at the wait's end, so all of it is after the deadline (a straight line across the
    # wait would have put a third of it before)
    assert split(m) == pytest.approx((0.0005, 0.002, 0.001))


def test_a_run_of_late_ticks_counts_each_stretch_once():
    st = FakeStat()
    m = meter(st)
    m.mark(0.0, 0.0)
    m.mark(0.010, 0.0)  # stalled 10 ms (counters still): four ticks due at 0, 2.5, 5, 7.5 ms are late
    m.late(0.0, 0.010)
    for k in range(1, 4):  # the catch-up: each tick takes 0.5 ms of CPU
        st.cpu_s += 0.0005
        m.mark(0.010 + 0.0005 * k, PERIOD_S * k)
        m.late(PERIOD_S * k, 0.010 + 0.0005 * k)
    # 11.5 ms behind in all, once: 10 ms of stall, 1.5 ms of catching up; not the overlapping windows
    # (10 + 8 + 6 + 4 ms)
    assert split(m) == pytest.approx((0.0015, 0.0, 0.010))


def test_snapshots_before_the_deadline_go_but_the_last_one_at_or_before_it_stays():
    st = FakeStat()
    m = meter(st)
    for k in range(1000):  # 1000 marks 0.1 ms apart, computing throughout, the deadline at 75 ms
        st.cpu_s = 0.0001 * k
        m.mark(0.0001 * k, 0.075)
    assert len(m._snaps) < 300  # those after 75 ms, and one at it
    m.late(0.075, 0.0999)  # 25 ms behind: all computing
    assert split(m) == pytest.approx((0.0249, 0.0, 0.0))


def test_a_deadline_inside_a_wait_then_a_long_stall_keeps_the_waits_queueing():
    st = FakeStat()
    m = meter(st)
    m.mark(0.0, 0.001)  # a wait for sockets from 0, the deadline at 1 ms; woken at 1 ms, queued 2 ms
    st.wait_s = 0.002
    m.mark(0.003, 0.001, after_wait=True)
    for k in range(1, 400):  # then 40 ms of marks with nothing moving (a stalled virtual CPU)
        m.mark(0.003 + 0.0001 * k, 0.001)
    m.late(0.001, 0.003 + 0.0001 * 399)
    assert split(m) == pytest.approx((0.0, 0.002, 0.0399))  # 41.9 ms behind in all


def test_the_split_never_exceeds_the_time_behind():
    st = FakeStat()
    m = meter(st)
    m.mark(0.0, 0.0)
    st.cpu_s, st.wait_s = 0.010, 0.010  # counters that grew more than the wall time (coarse clocks)
    m.mark(0.003, 0.0)
    m.late(0.0, 0.003)
    assert split(m) == pytest.approx((0.003, 0.0, 0.0))


def test_without_schedstat_nothing_is_attributed():
    m = LagMeter(None)
    m.mark(0.0, 0.0)
    m.late(0.0, 0.01)
    assert not m.available
    assert split(m) == (0.0, 0.0, 0.0)


def test_this_threads_schedstat_reads_as_growing_seconds():
    stat = SchedStat.open()
    if stat is None:
        pytest.skip("no /proc/self/task/<tid>/schedstat on this kernel")
    try:
        cpu0_s, wait0_s = stat.read()
        sum(i * i for i in range(200_000))  # some CPU on this thread
        cpu1_s, wait1_s = stat.read()
    finally:
        stat.close()
    assert cpu1_s > cpu0_s > 0.0
    assert wait1_s >= wait0_s >= 0.0


def test_a_read_that_fails_stops_the_meter():
    def broken() -> tuple[float, float]:
        raise OSError("gone")

    m = LagMeter(broken)
    m.mark(0.0, 0.0)
    m.late(0.0, 0.01)
    assert not m.available and m.read_errors == 1
    assert split(m) == (0.0, 0.0, 0.0)
