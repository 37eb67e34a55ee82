"""Where the time a vehicle host spent behind its tick schedule went: its own work, a wait for a CPU,
or neither.

A tick is late when it starts more than a period after its scheduled time (host.VehicleHost.run). Three
different things make it so, and each asks for a different fix:
* computing: the host's thread was on a CPU (the passes before it took too long: fewer vehicles, a
  lower speed-up, or cheaper code);
* waiting for a CPU: it was runnable but other processes had the cores (a busier machine, priority);
* neither: it was asleep past its deadline, or on a virtual machine its virtual CPU was stopped by the
  hypervisor, which the guest's kernel cannot see (the same stalls as the benchmark's idle floor).
Linux keeps, per thread, the time spent on a CPU and waiting on a run queue (/proc/.../schedstat, in
ns). The loop marks a snapshot at the start of each pass, and when its wait for sockets returns. A
late tick's window runs from its deadline to its start; the windows of a run of late ticks overlap
(each covers the stall before it), so each stretch of time is counted once, from the end of the last
window counted. The counters at a window's start come from the snapshots around it: linear across a
stretch of work, but taken at the end of a wait (asleep, then woken and perhaps queued for a CPU,
the counters move only at its end). Where the file does not exist (another OS, a kernel without
schedstat), nothing is attributed.
"""

from __future__ import annotations

import os
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

Reading = tuple[float, float]  # (s on a CPU, s waiting for one), cumulative for the thread


@dataclass
class LagSplit:
    """Seconds behind schedule over the late ticks (each stretch once), by where they went (the
    vehicle host's stats are one)."""

    late_computing_s: float = 0.0  # on a CPU: the thread's own work
    late_waiting_s: float = 0.0  # runnable, waiting for a CPU other processes had
    late_other_s: float = 0.0  # neither: asleep past the deadline, or a stalled virtual CPU


class SchedStat:
    """The calling thread's schedstat: one open file, read in place (~2 us a read)."""

    def __init__(self, fd: int) -> None:
        self._fd = fd

    @classmethod
    def open(cls) -> SchedStat | None:
        """This thread's, or None where the kernel gives none (or gives zeros)."""
        try:
            fd = os.open(f"/proc/self/task/{threading.get_native_id()}/schedstat", os.O_RDONLY)
        except OSError:
            return None
        stat = cls(fd)
        try:
            on_cpu_s, _ = stat.read()
        except (OSError, ValueError):
            on_cpu_s = 0.0
        if on_cpu_s <= 0.0:  # a thread that runs this code has been on a CPU: the counters are not kept
            stat.close()
            return None
        return stat

    def read(self) -> Reading:
        on_cpu_ns, waiting_ns, _ = os.pread(self._fd, 128, 0).split()
        return int(on_cpu_ns) * 1e-9, int(waiting_ns) * 1e-9

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


class LagMeter:
    """Snapshots of one thread's counters at the moments its loop marks, and the split of late time."""

    def __init__(self, reader: Callable[[], Reading] | None, split: LagSplit | None = None) -> None:
        """`split`: where to add up (a host's stats, across its runs); a new one by default."""
        self._read = reader
        # (wall s, on-CPU s, waiting s, whether the stretch before it was a wait for sockets)
        self._snaps: deque[tuple[float, float, float, bool]] = deque()
        self._counted_to_s = -float("inf")  # the end of the last late window attributed
        self.split = LagSplit() if split is None else split
        self.read_errors = 0  # reads that failed: the meter then stops (the split is no longer known)

    @property
    def available(self) -> bool:
        return self._read is not None

    def mark(self, wall_s: float, deadline_s: float, *, after_wait: bool = False) -> None:
        """A snapshot now. `deadline_s`: the next tick's scheduled time, which only grows (a late
        window never starts before it): snapshots before the last one at or before it are dropped.
        `after_wait`: the thread was waiting for sockets since the last snapshot."""
        if self._read is None:
            return
        try:
            on_cpu_s, waiting_s = self._read()
        except (OSError, ValueError):  # the file went (it should not): stop rather than guess
            self.read_errors += 1
            self._read = None
            return
        snaps = self._snaps
        snaps.append((wall_s, on_cpu_s, waiting_s, after_wait))
        while len(snaps) > 2 and snaps[1][0] <= deadline_s:
            snaps.popleft()

    def late(self, deadline_s: float, now_s: float) -> None:
        """A tick due at `deadline_s` starts at `now_s` (marked just before): attribute its window,
        less what an earlier late tick's window already covered."""
        if self._read is None or not self._snaps or self._snaps[-1][0] < now_s:
            return
        start_s = max(deadline_s, self._counted_to_s)
        self._counted_to_s = now_s
        window_s = now_s - start_s
        if window_s <= 0.0:
            return
        cpu0_s, wait0_s = self._at(start_s)
        _, cpu1_s, wait1_s, _ = self._snaps[-1]
        computing_s = min(max(cpu1_s - cpu0_s, 0.0), window_s)
        waiting_s = min(max(wait1_s - wait0_s, 0.0), window_s - computing_s)
        self.split.late_computing_s += computing_s
        self.split.late_waiting_s += waiting_s
        self.split.late_other_s += window_s - computing_s - waiting_s

    def _at(self, t_s: float) -> Reading:
        """The counters at wall time t_s, from the snapshots around it (the oldest kept if t_s is
        before them all, which the pruning in `mark` does not let happen)."""
        snaps = self._snaps
        prev = snaps[0]
        if t_s <= prev[0]:
            return prev[1], prev[2]
        for s in snaps:
            if s[0] >= t_s:
                if s[0] == t_s:
                    return s[1], s[2]
                if s[3]:  # a wait for sockets: asleep, then perhaps queued for a CPU: all at its end
                    return prev[1], prev[2]
                f = (t_s - prev[0]) / (s[0] - prev[0]) if s[0] > prev[0] else 1.0
                return prev[1] + f * (s[1] - prev[1]), prev[2] + f * (s[2] - prev[2])
            prev = s
        return prev[1], prev[2]
