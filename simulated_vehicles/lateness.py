"""Where a late tick's lag went: the host's own work, a wait for a CPU, or neither.

A tick is late when it starts more than a period after its scheduled time (host.VehicleHost.run). Three
different things make it so, and each asks for a different fix:
* computing: the host's thread was on a CPU (the passes before it took too long: fewer vehicles, a
  lower speed-up, or cheaper code);
* waiting for a CPU: it was runnable but other processes had the cores (a busier machine, priority);
* neither: it was asleep past its deadline, or on a virtual machine its virtual CPU was stopped by the
  hypervisor, which the guest's kernel cannot see (the same stalls as the benchmark's idle floor).
Linux keeps, per thread, the time spent on a CPU and waiting on a run queue (/proc/.../schedstat, in
ns). The loop marks a snapshot at each pass's start and when its wait returns; a late tick's lag,
from its deadline to its start, is split by the snapshots around it (linear between two). Where the
file does not exist (another OS, a kernel without schedstat), nothing is attributed.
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
    """Seconds of late ticks' lag, summed over the late ticks."""

    computing_s: float = 0.0
    waiting_s: float = 0.0
    other_s: float = 0.0


def schedstat_reader() -> Callable[[], Reading] | None:
    """A reader of the calling thread's schedstat, or None where there is none. One open file, read in
    place (~2 us a read)."""
    path = f"/proc/self/task/{threading.get_native_id()}/schedstat"
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None

    def read() -> Reading:
        on_cpu_ns, waiting_ns, _ = os.pread(fd, 128, 0).split()
        return int(on_cpu_ns) * 1e-9, int(waiting_ns) * 1e-9

    try:
        read()
    except (OSError, ValueError):
        os.close(fd)
        return None
    return read


class LagMeter:
    """Snapshots of one thread's schedstat at the moments its loop marks, and the split of late lags."""

    def __init__(self, reader: Callable[[], Reading] | None, keep: int = 32) -> None:
        self._read = reader
        self._snaps: deque[tuple[float, float, float]] = deque(maxlen=keep)  # (wall s, on-CPU s, waiting s)
        self.split = LagSplit()

    @property
    def available(self) -> bool:
        return self._read is not None

    def mark(self, wall_s: float) -> None:
        if self._read is not None:
            self._snaps.append((wall_s, *self._read()))

    def late(self, deadline_s: float, now_s: float) -> None:
        """A tick due at `deadline_s` starts at `now_s` (marked just before): split its lag."""
        if self._read is None or not self._snaps or self._snaps[-1][0] < now_s:
            return
        lag = now_s - deadline_s
        cpu0, wait0 = self._at(deadline_s)
        _, cpu1, wait1 = self._snaps[-1]
        computing = min(max(cpu1 - cpu0, 0.0), lag)
        waiting = min(max(wait1 - wait0, 0.0), lag - computing)
        self.split.computing_s += computing
        self.split.waiting_s += waiting
        self.split.other_s += lag - computing - waiting

    def _at(self, t: float) -> tuple[float, float]:
        """The counters at wall time t: linear between the snapshots around it (the oldest one if t is
        before every snapshot kept)."""
        snaps = self._snaps
        prev = snaps[0]
        if t <= prev[0]:
            return prev[1], prev[2]
        for s in snaps:
            if s[0] >= t:
                f = (t - prev[0]) / (s[0] - prev[0]) if s[0] > prev[0] else 1.0
                return prev[1] + f * (s[1] - prev[1]), prev[2] + f * (s[2] - prev[2])
            prev = s
        return prev[1], prev[2]
