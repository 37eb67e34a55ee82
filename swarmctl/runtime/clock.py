"""The robot's step clock: its own monotonic clock, running at the vehicle's pace, on the swarm's steps.

A robot steps every `step_s` seconds of *vehicle* time (1 s by default, the paper's step). On a real
aircraft vehicle time is real time; a simulated vehicle may run faster (speed-up 20: a step every
50 ms of wall time). The clock learns that rate from the vehicle's own timestamps (time_boot_ms of
GLOBAL_POSITION_INT, SYSTEM_TIME) against the robot's monotonic clock, and extrapolates between
messages, so steps fall due on the robot's clock even while no message arrives.

Mission time is the vehicle's UTC (SYSTEM_TIME.time_unix_usec, which ArduPilot takes from GPS) less
STEP_EPOCH_UNIX_S: robots on different vehicles then agree on step numbers (swarmctl.protocol.sensor).
Until a vehicle reports UTC, its boot clock stands in (correct only for vehicles booted together).

Pure: times are arguments (`now_s` is the robot's monotonic clock), nothing here reads a clock.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from swarmctl.protocol.sensor import STEP_EPOCH_UNIX_S

RATE_WINDOW_S = 10.0  # robot s of history the rate is measured over (long: bursts of queued messages average out)
RATE_MIN_BASELINE_S = 0.5  # no rate measured over less than this
ANCHOR_SPACING_S = 1.0
MAX_EXTRAPOLATION_STEPS = 2.0  # a silent vehicle's clock stops this far past its last message


@dataclass
class VehicleClock:
    step_s: float
    rate: float = 1.0  # vehicle s per robot s (the simulation's speed-up; 1 on an aircraft)
    utc_offset_s: float | None = None  # mission s - vehicle boot s, once SYSTEM_TIME (or a numbered sample) told us
    use_utc: bool | None = None  # fixed by freeze(): steps must not jump when UTC turns up mid-search
    _last_vt: float | None = None  # newest vehicle (boot) time seen, and when (robot clock)
    _last_now: float = 0.0
    _anchors: deque[tuple[float, float]] = field(default_factory=deque)  # (robot s, vehicle s), 1 s apart

    @property
    def has_utc(self) -> bool:
        return self.utc_offset_s is not None

    def observe(self, vehicle_s: float, now_s: float) -> None:
        """A vehicle timestamp (time_boot_ms) that arrived at robot time now_s. Messages read in one
        burst share a now_s: the newest of them stands for the vehicle's time then."""
        if self._last_vt is not None and vehicle_s < self._last_vt - 1.0:
            self._anchors.clear()  # the vehicle rebooted: start over (its UTC offset with it)
            self._last_vt = None
            if self.use_utc is None:
                self.utc_offset_s = None
        if self._last_vt is not None and vehicle_s <= self._last_vt:
            return  # older than what we know (reordered, or an earlier message of the same burst)
        self._last_vt, self._last_now = vehicle_s, now_s
        a = self._anchors
        if not a or now_s - a[-1][0] >= ANCHOR_SPACING_S:
            a.append((now_s, vehicle_s))
        while len(a) > 2 and now_s - a[1][0] >= RATE_WINDOW_S:
            a.popleft()
        t0, v0 = a[0]
        if now_s - t0 >= RATE_MIN_BASELINE_S and vehicle_s > v0:
            self.rate = (vehicle_s - v0) / (now_s - t0)

    def observe_utc(self, unix_s: float, vehicle_s: float) -> None:
        """SYSTEM_TIME: the vehicle's UTC and boot clocks at one moment."""
        if unix_s >= STEP_EPOCH_UNIX_S:  # (0, or a clock before 2026: no UTC yet)
            self.observe_mission(unix_s - STEP_EPOCH_UNIX_S, vehicle_s)

    def observe_mission(self, mission_s: float, vehicle_s: float) -> None:
        """Mission time and vehicle time at one moment (from UTC, or a sample numbered on the steps)."""
        self.utc_offset_s = mission_s - vehicle_s

    def vehicle_now(self, now_s: float) -> float | None:
        """The vehicle's boot time now, extrapolated on the robot's clock (None before any message)."""
        if self._last_vt is None:
            return None
        ahead = min((now_s - self._last_now) * self.rate, MAX_EXTRAPOLATION_STEPS * self.step_s)
        return self._last_vt + max(ahead, 0.0)

    def freeze(self) -> None:
        """Keep the current basis (UTC if known, else boot time) from now on."""
        self.use_utc = self.has_utc

    def mission_s(self, vehicle_s: float) -> float:
        """Mission time of a vehicle (boot) timestamp."""
        utc = self.has_utc if self.use_utc is None else self.use_utc
        return vehicle_s + ((self.utc_offset_s or 0.0) if utc else 0.0)

    def vehicle_s_of(self, mission_s: float) -> float:
        """The vehicle (boot) time of a moment of mission time."""
        return mission_s - self.mission_s(0.0)

    def mission_now(self, now_s: float) -> float | None:
        vt = self.vehicle_now(now_s)
        return None if vt is None else self.mission_s(vt)
