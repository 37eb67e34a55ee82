"""A robot's mission log: schema v1, JSON lines, one record per event, flushed and fsync'd as it
happens (so a robot killed at any moment loses nothing it logged; at worst a torn last line).

    {"t_wall": 1765000000.123, "event": "join", "step": 120, "target": 0}

`t_wall` is Unix time in seconds, `step` the sensor sample the event belongs to (absent for lifecycle
events). The first record is always `start` (with `"v": 1`), the last one `stop` unless the process was
killed. The fields of every event are listed in `LogEvent` and in docs/wire-formats.md.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

SCHEMA_VERSION = 1


class LogEvent(StrEnum):
    START = "start"  # v, robot, vehicle (connection string), seed, pid
    AIRBORNE = "airborne"  # alt_m, x_m, y_m: take-off done, the search begins
    PARAM_SET = "param_set"  # name, value: the vehicle echoed a parameter the robot set (GUID_TIMEOUT)
    PARAM_UNCONFIRMED = "param_unconfirmed"  # name, value: airborne without the vehicle confirming it
    TAKEOFF_WAIT = "takeoff_wait"  # peer, distance_m: a neighbour is (or may be) over us; arming waits
    REARM = "rearm"  # armed_s, rearms: the take-off never got through and the vehicle disarmed itself; arm again
    STEP_CLOCK = "step_clock"  # basis (utc | boot), speedup, first_step: the step clock is fixed, decisions begin
    MODE = "mode"  # from, to (SearchMode labels), target
    JOIN = "join"  # target: joined that target's alliance
    EXIT = "exit"  # target, punished_until: left by the exit rule (no improvement for K steps)
    DISPLACED = "displaced"  # target: left because Nmax better-ranked robots were on it
    CAPTURE = "capture"  # target, x_m, y_m: own reading reached the standard
    ESTIMATE = "estimate"  # target, x_m, y_m: a new AO estimate of the target (moved > 1 m)
    NEIGHBOURS = "neighbours"  # ids: whom the core listened to (within Rcom), logged when it changes
    PEER_JOINED = "peer_joined"  # peer: a liveliness token appeared
    PEER_LEFT = "peer_left"  # peer: a liveliness token went
    NEIGHBOUR_LOST = "neighbour_lost"  # peer, x_m, y_m: a close neighbour fell silent (or left); we hold near it
    NEIGHBOUR_BACK = "neighbour_back"  # peer, steps: heard again after that many steps; no longer a ghost
    NEIGHBOUR_FORGOTTEN = "neighbour_forgotten"  # peer, steps: silent so long it is taken as gone; no more holding
    LINK_LOST = "link_lost"  # the vehicle's heartbeat fell silent; the robot holds
    LINK_RESTORED = "link_restored"  # the vehicle speaks again
    OPERATOR_OVERRIDE = "operator_override"  # mode, armed: someone else took the vehicle; the robot yields
    HANDED_BACK = "handed_back"  # the vehicle is back in GUIDED and armed: the robot decides again
    RECOVER = "recover"  # mode, armed, landed_state: a failsafe acted; take off again
    RESUMED = "resumed"  # airborne again after a recovery
    RECOVER_FAILED = "recover_failed"  # error: a recovery attempt failed (retried)
    LANDING = "landing"  # reason: the robot was told to stop (or gave up) and commands a landing
    BAD_MESSAGE = "bad_message"  # key, error: a peer's message was dropped (first 20 logged)
    LATE_HOLD = "late_hold"  # late_s: the first step decided too late to fly; held (all counted in stop)
    SENSOR_SILENT = "sensor_silent"  # steps: no reading for this many steps; the robot coasts on its filters
    SENSOR_BACK = "sensor_back"  # silent_steps: readings again after that many silent steps
    BAD_READING = "bad_reading"  # source, error: a sensor reading was dropped (first 20 logged)
    ERROR = "error"  # error: the robot gives up (no router, no vehicle, the vehicle refuses to fly)
    STOP = "stop"  # steps, missed_samples, late_holds, bad_messages, decide_ms_max, cpu_s, zenoh{...}, mavlink{...}


@dataclass(frozen=True)
class LogRecord:
    t_wall: float
    event: str
    step: int | None = None
    fields: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, key: str) -> Any:
        """Records read like the JSON objects they are: rec["event"], rec["target"]."""
        if key in ("t_wall", "event", "step"):
            return getattr(self, key)
        return self.fields[key]

    def get(self, key: str, default: Any = None) -> Any:
        try:
            return self[key]
        except KeyError:
            return default


def encode_record(rec: LogRecord) -> str:
    obj: dict[str, Any] = {"t_wall": round(rec.t_wall, 3), "event": str(rec.event)}
    if rec.step is not None:
        obj["step"] = rec.step
    obj.update(rec.fields)
    return json.dumps(obj, separators=(",", ":"))


class BadLog(ValueError):
    """A mission log of a schema this reader does not know."""


def decode_lines(lines: list[str]) -> list[LogRecord]:
    """Every complete record; a torn line (the writer killed mid-write) is skipped. A log whose
    `start` record names another schema version is refused (BadLog)."""
    out = []
    for line in lines:
        try:
            obj = json.loads(line)
        except ValueError:
            continue
        if not isinstance(obj, dict) or "event" not in obj or "t_wall" not in obj:
            continue
        t, ev, step = obj.pop("t_wall"), obj.pop("event"), obj.pop("step", None)
        if ev == LogEvent.START and obj.get("v") != SCHEMA_VERSION:
            raise BadLog(f"mission log schema {obj.get('v')!r}, expected {SCHEMA_VERSION}")
        out.append(LogRecord(float(t), str(ev), step, obj))
    return out
