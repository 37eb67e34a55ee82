"""What the operator sees, as plain data: built from MAVLink and Zenoh traffic, never from ground truth."""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from swarmctl.protocol.ardupilot import FS_GCS_TIMEOUT_DEFAULT_S
from swarmctl.protocol.mavlink import robot_id_of, vehicle_system_id
from swarmctl.protocol.state import SearchMode, StateRecord

# The operator's display marks a vehicle LOST after this much heartbeat silence: longer than a robot's own
# link-loss timeout (3 s, RuntimeSettings), as long as the vehicle's GCS failsafe (FS_GCS_TIMEOUT), so a
# vehicle shown LOST is one whose failsafe has had time to act.
GCS_LINK_LOST_AFTER_S = FS_GCS_TIMEOUT_DEFAULT_S
SEARCHING = SearchMode.SEARCH.label  # robots show their search mode by its label


@dataclass
class VehicleView:
    sysid: int
    flight_mode: str = "?"
    armed: bool = False
    x_m: float = math.nan
    y_m: float = math.nan
    alt_m: float = math.nan
    speed_mps: float = math.nan
    heading_deg: float = math.nan  # GLOBAL_POSITION_INT.hdg: compass, 0 = north, clockwise
    last_heartbeat: float = 0.0
    critical: bool = False
    lost_alerted: bool = False  # the LOST alert was raised for the current silence
    track: deque = field(default_factory=lambda: deque(maxlen=20000))  # (x, y)

    def heartbeat_age_s(self, now: float) -> float:
        return now - self.last_heartbeat if self.last_heartbeat else math.inf

    def link(self, now: float) -> str:
        return "OK" if self.heartbeat_age_s(now) <= GCS_LINK_LOST_AFTER_S else "LOST"


@dataclass
class RobotView:
    robot_id: int
    step: int = -1
    mode: str = "?"
    target: int = -1
    x_m: float = math.nan
    y_m: float = math.nan
    estimate: tuple[float, float] | None = None
    alive: bool = True
    captured: list[bool] = field(default_factory=list)
    search_points: list[tuple[float, float, int]] = field(default_factory=list)  # (x, y, target) while searching
    estimates: list[tuple[float, float, int]] = field(default_factory=list)
    captures: list[tuple[float, float, int]] = field(default_factory=list)
    swept: bytes = b""  # its swept-ground grid as it last sent it (sector sweep only)
    last_heard: float = 0.0  # the picture's clock at its last state message

    def heard_age_s(self, now: float) -> float:
        return now - self.last_heard if self.last_heard else math.inf

    def link(self, now: float) -> str:
        """OK while its state messages keep coming and its liveliness token stands; LOST otherwise."""
        return "OK" if self.alive and self.heard_age_s(now) <= GCS_LINK_LOST_AFTER_S else "LOST"


class SwarmPicture:
    """The aggregate the dashboard, --once --json and --plot all read."""

    def __init__(self, clock=time.monotonic):
        self.clock = clock
        self.vehicles: dict[int, VehicleView] = {}
        self.robots: dict[int, RobotView] = {}
        self.alerts: deque = deque(maxlen=50)
        self.n_targets = 0
        self.mavlink_count = 0
        self.zenoh_count = 0
        self.bad_zenoh = 0
        self.bad_mavlink = 0  # undecodable frames, and datagrams the parser gave up on
        self.first_step: int | None = None  # the first sensed step heard
        self.first_sysid = 1  # robot i flies system id first_sysid + i (a launch's session says)
        self._rate_marks: deque = deque(maxlen=400)  # (t, mavlink_count, zenoh_count)

    # ---- feeding
    def forget_swarm(self) -> None:
        """Another launch is watched from now on: its vehicles and robots start afresh (alerts and
        message counts stay)."""
        self.vehicles.clear()
        self.robots.clear()
        self.n_targets, self.first_step = 0, None

    def vehicle(self, sysid: int) -> VehicleView:
        return self.vehicles.setdefault(sysid, VehicleView(sysid))

    def alert(self, text: str) -> None:
        stamp = time.strftime("%H:%M:%S")
        if not self.alerts or self.alerts[-1][1] != text:
            self.alerts.append((stamp, text))

    def robot_state(self, rec: StateRecord) -> None:
        r = self.robots.setdefault(rec.robot_id, RobotView(rec.robot_id))
        if rec.step < r.step:
            return
        r.last_heard = self.clock()
        if rec.sensed and rec.step >= 0:  # swarm steps count from 2026-01-01: the mission's from its first
            self.first_step = rec.step if self.first_step is None else min(self.first_step, rec.step)
        self.n_targets = max(self.n_targets, rec.n_targets)
        name = rec.mode.label
        target = -1 if rec.target is None else rec.target
        pos = rec.pos_m
        if rec.mode == SearchMode.CAPTURE and r.mode != name:
            r.captures.append((pos[0], pos[1], target))
            self.alert(f"robot {rec.robot_id} captured target {target}")
        r.step, r.mode, r.target, (r.x_m, r.y_m) = rec.step, name, target, pos
        if rec.mode == SearchMode.SEARCH:
            r.search_points.append((pos[0], pos[1], target))
        estimate = rec.estimate_for_target()
        if estimate is not None and (r.estimate is None or math.dist(estimate, r.estimate) > 1.0):
            r.estimates.append((estimate[0], estimate[1], target))
        r.estimate = estimate
        r.captured = list(rec.captured)
        r.swept = rec.swept

    def robot_alive(self, robot_id: int, alive: bool) -> None:
        r = self.robots.get(robot_id)
        if r is not None:
            r.alive = alive
        if not alive:
            self.alert(f"robot {robot_id} left the swarm")

    def tick_rates(self) -> None:
        self._rate_marks.append((self.clock(), self.mavlink_count, self.zenoh_count))

    # ---- reading
    def rates(self) -> tuple[float, float]:
        now = self.clock()
        old = next((m for m in self._rate_marks if now - m[0] <= 5.0), None)
        if old is None or now - old[0] < 0.5:
            return 0.0, 0.0
        dt = now - old[0]
        return (self.mavlink_count - old[1]) / dt, (self.zenoh_count - old[2]) / dt

    def step(self) -> int:
        return max((r.step for r in self.robots.values()), default=-1)

    def mission_step(self) -> int:
        """Steps since the first decision heard (the swarm's step numbers are UTC-based)."""
        return -1 if self.first_step is None else self.step() - self.first_step

    def captured(self) -> list[bool]:
        out = [False] * self.n_targets
        for r in self.robots.values():
            for k, c in enumerate(r.captured[: self.n_targets]):
                out[k] |= c
        return out

    def targets(self) -> list[dict[str, Any]]:
        caps = self.captured()
        out = []
        for k in range(self.n_targets):
            members = sorted(r.robot_id for r in self.robots.values() if r.mode == SEARCHING and r.target == k)
            ests = [r.estimate for r in self.robots.values() if r.target == k and r.estimate is not None]
            est = (
                None
                if not ests
                else (round(sum(e[0] for e in ests) / len(ests), 1), round(sum(e[1] for e in ests) / len(ests), 1))
            )
            out.append({"frequency": k, "found": caps[k], "alliance": members, "estimate_m": est})
        return out

    def snapshot(self) -> dict[str, Any]:
        now = self.clock()
        mav_rate, zen_rate = self.rates()
        rows = []
        base = self.first_sysid - 1
        ids = sorted(set(self.robots) | {robot_id_of(s - base) for s in self.vehicles})
        for rid in ids:
            r = self.robots.get(rid)
            v = self.vehicles.get(vehicle_system_id(rid) + base)
            rows.append(
                {
                    "robot_id": rid,
                    "sysid": vehicle_system_id(rid) + base,
                    "flight_mode": v.flight_mode if v else None,
                    "armed": v.armed if v else None,
                    "search_mode": r.mode if r else None,
                    "position_m": [round(v.x_m, 1), round(v.y_m, 1)]
                    if v and math.isfinite(v.x_m)
                    else (None if r is None or not math.isfinite(r.x_m) else [round(r.x_m, 1), round(r.y_m, 1)]),
                    "alt_m": None if v is None or not math.isfinite(v.alt_m) else round(v.alt_m, 1),
                    "speed_mps": None if v is None or not math.isfinite(v.speed_mps) else round(v.speed_mps, 2),
                    "heartbeat_age_s": None
                    if v is None or not math.isfinite(v.heartbeat_age_s(now))
                    else round(v.heartbeat_age_s(now), 2),
                    "link": v.link(now) if v else "UNSEEN",
                    "target": None if r is None or r.target < 0 else r.target,
                    "alliance": None if r is None or r.mode != SEARCHING else r.target,
                    "estimate_m": None if r is None or r.estimate is None else [round(c, 1) for c in r.estimate],
                    "alive": r.alive if r else None,
                    # the robot (its controller on Zenoh), as `link` is its vehicle (MAVLink heartbeats)
                    "robot_link": r.link(now) if r else "UNSEEN",
                    "robot_heard_age_s": None
                    if r is None or not math.isfinite(r.heard_age_s(now))
                    else round(r.heard_age_s(now), 2),
                }
            )
        caps = self.captured()
        return {
            "step": self.step(),
            "mission_step": self.mission_step(),
            "captured": sum(caps),
            "targets_total": self.n_targets,
            "robots": rows,
            "targets": self.targets(),
            "mavlink_msgs_per_s": round(mav_rate, 1),
            "zenoh_msgs_per_s": round(zen_rate, 1),
            "alerts": [f"{t} {a}" for t, a in self.alerts],
            "bad_zenoh_messages": self.bad_zenoh,
            "bad_mavlink_frames": self.bad_mavlink,
        }
