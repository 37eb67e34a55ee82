"""One simulated vehicle's autopilot: an ArduPilot Copter as MAVLink tools see it.

Messages in are dispatched through a dict of handlers; messages out are collected in `outbox` as
pymavlink message objects for the host to take (`take_outbox`), pack and send. The autopilot keeps
its own stream schedule (SET_MESSAGE_INTERVAL) and builds each streamed message with the builder the
host gave it at construction (`streams`: the host knows where the vehicle is). Time is an argument (`now_s`, simulation
seconds since boot): nothing here reads a clock or a socket.

What it implements (ArduCopter behaviour, custom_mode numbers from its mode table):
* modes STABILIZE, ALT_HOLD, AUTO, GUIDED, LOITER, RTL, LAND, BRAKE; take-off only in GUIDED;
  LAND descends and disarms on touch-down; RTL flies home and lands; the others hold position;
* arming (armable modes, on the ground), disarming (on the ground, or forced with 21196);
* SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED, type_mask bits marking what to IGNORE:
  position or velocity targets, speed clamped to WPNAV_SPEED; NaN/inf or absurd values refused;
* failsafes: velocity setpoints stale for GUID_TIMEOUT s -> brake and hold (ArduPilot's guided
  timeout); controller heartbeat lost for FS_GCS_TIMEOUT s -> FS_GCS_ENABLE action (5 land, 7 brake);
* the PARAM protocol over the real parameters above; the mission protocol (upload, download, clear,
  as ArduPilot keeps it: item 0 is always home, so an empty mission has count 1; MISSION_REQUEST is
  answered with MISSION_ITEM, MISSION_REQUEST_INT with MISSION_ITEM_INT; AUTO is accepted once a
  mission is loaded and holds position: no mission is flown);
* a GPS that gets its 3D fix GPS_FIX_DELAY_S after boot: until then EKF_STATUS_REPORT has no good
  position flags and arming is refused with ArduPilot's pre-arm text;
* STATUSTEXT on mode changes, refusals and failsafes, as ArduPilot words them.
Everything a peer gets wrong is counted in `counters`, never raised.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from swarmctl.geo import Home
from swarmctl.protocol.ardupilot import (
    ARMABLE_MODES,
    FORCE_DISARM_MAGIC,
    FS_GCS_TIMEOUT_DEFAULT_S,
    GUID_TIMEOUT_DEFAULT_S,
    WPNAV_SPEED_DEFAULT_CMPS,
    CopterMode,
    GcsFailsafe,
    flight_sw_version,
)
from swarmctl.protocol.mavlink import (
    AUTOPILOT_COMPONENT,
    FRAME_LOCAL_NED,
    IGNORE_POSITION,
    IGNORE_VELOCITY,
    IGNORE_VZ,
    IGNORE_Z,
)
from swarmctl.protocol.sensor import SAMPLE_SEQ_NAME, signal_name

# what a peer could sensibly ask: beyond this a setpoint is garbage, not a wish
MAX_SANE_SPEED_MPS = 100.0
MAX_SANE_DISTANCE_M = 100_000.0

# Parameters: name -> (default, MAV_PARAM_TYPE, min, max); ArduCopter names and units.
PARAMS: dict[str, tuple[float, int, float, float]] = {
    "SYSID_THISMAV": (1, mav.MAV_PARAM_TYPE_INT16, 1, 250),
    "WPNAV_SPEED": (WPNAV_SPEED_DEFAULT_CMPS, mav.MAV_PARAM_TYPE_REAL32, 20.0, 2000.0),  # cm/s horizontal speed limit
    "PILOT_SPEED_UP": (250, mav.MAV_PARAM_TYPE_INT16, 50, 500),  # cm/s climb rate
    "LAND_SPEED": (100, mav.MAV_PARAM_TYPE_INT16, 30, 200),  # cm/s final descent
    "GUID_TIMEOUT": (
        GUID_TIMEOUT_DEFAULT_S,
        mav.MAV_PARAM_TYPE_REAL32,
        0.1,
        5.0,
    ),  # s without velocity setpoints -> brake
    "FS_GCS_ENABLE": (GcsFailsafe.LAND, mav.MAV_PARAM_TYPE_INT8, 0, 7),  # 0 off, 5 land, 7 brake
    "FS_GCS_TIMEOUT": (FS_GCS_TIMEOUT_DEFAULT_S, mav.MAV_PARAM_TYPE_REAL32, 2.0, 120.0),  # s of controller silence
    "FENCE_ENABLE": (1, mav.MAV_PARAM_TYPE_INT8, 0, 1),  # stop at the area's edge
    "DISARM_DELAY": (10, mav.MAV_PARAM_TYPE_INT8, 0, 127),  # s armed on the ground before auto-disarm
}

SENSORS = (
    mav.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mav.MAV_SYS_STATUS_SENSOR_GPS
    | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mav.MAV_SYS_STATUS_GEOFENCE
    | mav.MAV_SYS_STATUS_AHRS
    | mav.MAV_SYS_STATUS_PREARM_CHECK
)

CAPABILITIES = (
    mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
)
FLIGHT_SW_VERSION = flight_sw_version(4, 5, 7)  # we claim to behave as ArduCopter 4.5.7

TAKEOFF_DEFAULT_ALT_M = 10.0
GPS_FIX_DELAY_S = 1.0  # simulation s from boot to a 3D fix (a real GPS takes longer; tests need no wait)
MAX_MISSION_ITEMS = 700  # ArduCopter on a 2 MB board holds about this many
AIRBORNE_ALT_M = 0.2
POSITION_GAIN = 0.8  # 1/s: position target -> velocity (P controller), clamped to WPNAV_SPEED


# Streams and their default intervals (simulation seconds); SET_MESSAGE_INTERVAL changes them.
DEFAULT_INTERVALS_S: dict[int, float | None] = {
    mav.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mav.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mav.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.25,
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.25,
    mav.MAVLINK_MSG_ID_ATTITUDE: 0.25,
    mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    mav.MAVLINK_MSG_ID_HOME_POSITION: 5.0,
    mav.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: 1.0,  # the signal sensor: one sample per control step
    mav.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,  # UTC (GPS time): robots number their steps on it
    mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 1.0,
    mav.MAVLINK_MSG_ID_VFR_HUD: 0.25,
    mav.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
}


def _stream_phase(sysid: int, msg_id: int) -> float:
    """Where in its interval a stream starts, in [0, 1): spread over vehicles and messages, so that a
    host flying many vehicles does not pack every 1 Hz message of every vehicle in the same tick (a
    burst that made ticks late at high speed-ups). Real autopilots' streams are not aligned either."""
    return ((sysid * 7 + msg_id * 13) % 20) / 20.0


STREAMABLE = set(DEFAULT_INTERVALS_S) | {mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION}
MIN_INTERVAL_S = 0.02


@dataclass
class Counters:
    rx_messages: int = 0
    rx_bad_data: int = 0  # garbage, truncated frames, bad CRC, unknown message ids
    rx_foreign: int = 0  # commands or setpoints for another system
    rx_unhandled: int = 0  # valid messages we have no use for
    setpoints_refused: int = 0  # NaN/inf, absurd, wrong frame, or not flying in GUIDED
    fence_stops: int = 0
    failsafes: int = 0
    guided_timeouts: int = 0  # braked because no velocity setpoint came for GUID_TIMEOUT s


@dataclass
class Autopilot:
    sysid: int
    home: Home
    home_x_m: float
    home_y_m: float
    now_s: float = 0.0
    mode: CopterMode = CopterMode.STABILIZE
    armed: bool = False
    armed_at_s: float = 0.0
    alt_m: float = 0.0
    climb_target_m: float | None = None
    landed_state: int = mav.MAV_LANDED_STATE_ON_GROUND
    vel_target: tuple[float, float] | None = None  # (east, north) m/s
    vz_target_mps: float = 0.0  # up positive
    pos_target: tuple[float, float] | None = None  # (east, north) m
    alt_target_m: float | None = None
    last_velocity_setpoint_s: float = -1e9
    last_controller_heartbeat_s: float | None = None
    failsafe_active: bool = False
    braked_by_timeout: bool = False
    params: dict[str, float] = field(default_factory=dict)
    counters: Counters = field(default_factory=Counters)
    outbox: list[Any] = field(default_factory=list)
    at_fence: bool = False
    mission: list[Any] = field(default_factory=list)  # MISSION_ITEM_INT 1.. of the loaded mission (0 is home)
    _upload: list[Any] | None = None  # items received so far while a peer uploads
    _upload_count: int = 0
    _upload_peer: tuple[int, int] = (0, 0)
    # How to build each streamed message (the host knows where the vehicle is), and the schedule.
    streams: Mapping[int, Callable[[Autopilot], Any]] = field(default_factory=dict)
    intervals_s: dict[int, float | None] = field(default_factory=lambda: dict(DEFAULT_INTERVALS_S))  # set_interval
    due_s: dict[int, float] = field(default_factory=dict)
    # (due_s, rank in intervals_s, msg_id, interval_s) of every stream on, as a heap (its first is the
    # earliest due: ticks before it have none to send, most ticks); None: rebuild it at the next emit
    # (the intervals changed)
    _schedule: list[tuple[float, int, int, float]] | None = None
    muted: dict[Any, set[int]] = field(default_factory=dict)  # link -> stream ids turned off on it
    _link: Any = None  # the link the message being handled came on (None: a caller that names none)

    def __post_init__(self) -> None:
        self.params = {k: float(v[0]) for k, v in PARAMS.items()}
        self.params["SYSID_THISMAV"] = float(self.sysid)
        self._handlers: dict[str, Callable[[Any], None]] = {
            "HEARTBEAT": self._on_heartbeat,
            "COMMAND_LONG": self._on_command_long,
            "SET_MODE": self._on_set_mode,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_setpoint,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
            "MISSION_REQUEST_LIST": self._on_mission_request_list,
            "MISSION_REQUEST_INT": self._on_mission_request,
            "MISSION_REQUEST": self._on_mission_request,
            "MISSION_COUNT": self._on_mission_count,
            "MISSION_ITEM_INT": self._on_mission_item,
            "MISSION_ITEM": self._on_mission_item,
            "MISSION_CLEAR_ALL": self._on_mission_clear_all,
            "MISSION_ACK": lambda m: None,  # the end of a download: nothing to do
            "TIMESYNC": self._on_timesync,
        }

    # ---------------------------------------------------------------- inbound
    def handle(self, msg: Any, now_s: float, link: Any = None) -> None:
        """One decoded message from a peer (any system) on `link` (who it came from, for per-link
        stream settings). Never raises on peer input."""
        self.now_s = now_s
        self._link = link
        kind = msg.get_type()
        if kind == "BAD_DATA" or kind.startswith("UNKNOWN"):
            self.counters.rx_bad_data += 1
            return
        self.counters.rx_messages += 1
        target = getattr(msg, "target_system", None)
        if target is not None and target not in (0, self.sysid):
            self.counters.rx_foreign += 1
            return
        handler = self._handlers.get(kind)
        if handler is None:
            self.counters.rx_unhandled += 1
            return
        try:
            handler(msg)
        except (ValueError, TypeError, OverflowError):  # a field we cannot use: the peer's fault
            self.counters.rx_bad_data += 1

    def _on_heartbeat(self, msg: Any) -> None:
        # Any other component speaking to us is our controller: a ground station (its own system
        # id) or a companion computer (our system id, another component), as ArduPilot counts them.
        if (msg.get_srcSystem(), msg.get_srcComponent()) != (self.sysid, AUTOPILOT_COMPONENT):
            self.last_controller_heartbeat_s = self.now_s

    def _ack(self, command: int, result: int, msg: Any) -> None:
        self.outbox.append(
            mav.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        )

    def _on_command_long(self, msg: Any) -> None:
        cmd = msg.command
        handlers: dict[int, Callable[[Any], int]] = {
            mav.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm,
            mav.MAV_CMD_NAV_TAKEOFF: self._cmd_takeoff,
            mav.MAV_CMD_NAV_LAND: self._cmd_land,
            mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda m: self._set_mode(CopterMode.RTL),
            mav.MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            mav.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_message_interval,
            mav.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: lambda m: self._send_once(mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
            mav.MAV_CMD_GET_HOME_POSITION: lambda m: self._send_once(mav.MAVLINK_MSG_ID_HOME_POSITION),
        }
        h = handlers.get(cmd)
        mark = len(self.outbox)
        result = h(msg) if h else mav.MAV_RESULT_UNSUPPORTED
        replies = self.outbox[mark:]
        del self.outbox[mark:]
        self._ack(cmd, result, msg)  # the ACK first, then what the command produced, as ArduPilot does
        self.outbox.extend(replies)

    def _cmd_arm(self, msg: Any) -> int:
        if msg.param1 == 1.0:
            if self.armed:
                return mav.MAV_RESULT_TEMPORARILY_REJECTED  # already armed: refuse, do not re-arm
            if self.mode not in ARMABLE_MODES or self.landed_state != mav.MAV_LANDED_STATE_ON_GROUND:
                self.text(mav.MAV_SEVERITY_CRITICAL, f"Arm: Mode not armable ({CopterMode(self.mode).name})")
                return mav.MAV_RESULT_FAILED
            if not self.gps_fixed:
                self.text(mav.MAV_SEVERITY_CRITICAL, "PreArm: GPS 1: Bad fix")
                return mav.MAV_RESULT_FAILED
            self.armed, self.armed_at_s = True, self.now_s
            self.text(mav.MAV_SEVERITY_INFO, "Arming motors")
            return mav.MAV_RESULT_ACCEPTED
        if msg.param1 == 0.0:
            if not self.armed:
                return mav.MAV_RESULT_ACCEPTED
            if self.flying and int(msg.param2) != FORCE_DISARM_MAGIC:
                return mav.MAV_RESULT_FAILED
            self._disarm()
            return mav.MAV_RESULT_ACCEPTED
        return mav.MAV_RESULT_DENIED

    def _cmd_takeoff(self, msg: Any) -> int:
        if self.mode != CopterMode.GUIDED:
            self.text(mav.MAV_SEVERITY_WARNING, "Takeoff: not in GUIDED")
            return mav.MAV_RESULT_FAILED
        if not self.armed:
            return mav.MAV_RESULT_TEMPORARILY_REJECTED
        if self.flying:
            return mav.MAV_RESULT_FAILED
        alt = float(msg.param7)
        if not math.isfinite(alt) or alt < 0 or alt > 1000:
            return mav.MAV_RESULT_DENIED
        self.climb_target_m = alt if alt > 0 else TAKEOFF_DEFAULT_ALT_M
        self.landed_state = mav.MAV_LANDED_STATE_TAKEOFF
        self.vel_target = self.pos_target = None
        return mav.MAV_RESULT_ACCEPTED

    def _cmd_land(self, msg: Any) -> int:
        return self._set_mode(CopterMode.LAND)

    def _cmd_set_mode(self, msg: Any) -> int:
        if not int(msg.param1) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return mav.MAV_RESULT_DENIED
        return self._set_mode(int(msg.param2))

    def _on_set_mode(self, msg: Any) -> None:  # legacy SET_MODE: ArduPilot answers with a COMMAND_ACK too
        ok = msg.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        result = self._set_mode(int(msg.custom_mode)) if ok else mav.MAV_RESULT_DENIED
        self._ack(mav.MAVLINK_MSG_ID_SET_MODE, result, msg)

    def _set_mode(self, requested: int) -> int:
        try:
            mode = CopterMode(requested)
        except ValueError:  # a mode number ArduCopter has but we do not simulate, or garbage
            self.text(mav.MAV_SEVERITY_WARNING, f"Mode change to {requested} failed: not supported")
            return mav.MAV_RESULT_DENIED
        if mode == CopterMode.AUTO and not self.mission:
            self.text(mav.MAV_SEVERITY_WARNING, "Mode change to AUTO failed: no mission")
            return mav.MAV_RESULT_FAILED
        if mode != self.mode:
            self.mode = mode
            self.vel_target = self.pos_target = None
            self.braked_by_timeout = False
            if self.landed_state == mav.MAV_LANDED_STATE_LANDING and mode != CopterMode.LAND:
                self.landed_state = mav.MAV_LANDED_STATE_IN_AIR  # a landing interrupted: hold where it is
            if mode != CopterMode.LAND and mode != CopterMode.RTL:
                self.failsafe_active = False
            self.text(mav.MAV_SEVERITY_INFO, f"Mode {mode.name}")
        return mav.MAV_RESULT_ACCEPTED

    def _cmd_message_interval(self, msg: Any) -> int:
        msg_id, interval_us = int(msg.param1), float(msg.param2)
        if msg_id not in STREAMABLE:
            return mav.MAV_RESULT_DENIED
        link = self._link
        if link is not None and interval_us == -1:
            # As ArduPilot applies SET_MESSAGE_INTERVAL to the channel it came on: "off" silences the
            # stream on that link only (a robot mutes what it does not read; the GCS copy keeps it).
            self.muted.setdefault(link, set()).add(msg_id)
            return mav.MAV_RESULT_ACCEPTED
        if link is not None:
            self.muted.get(link, set()).discard(msg_id)
        if interval_us == -1:
            self.set_interval(msg_id, None)
        elif interval_us == 0:
            self.set_interval(msg_id, DEFAULT_INTERVALS_S.get(msg_id))
        elif interval_us > 0 and math.isfinite(interval_us):
            self.set_interval(msg_id, max(interval_us * 1e-6, MIN_INTERVAL_S))
        else:
            return mav.MAV_RESULT_DENIED
        return mav.MAV_RESULT_ACCEPTED

    def set_interval(self, msg_id: int, interval_s: float | None) -> None:
        """Stream `msg_id` every `interval_s` of simulation time (None: off). The way to change
        `intervals_s`: the schedule is rebuilt from it at the next tick."""
        self.intervals_s[msg_id] = interval_s
        self._schedule = None

    def _cmd_request_message(self, msg: Any) -> int:
        return self._send_once(int(msg.param1))

    def _send_once(self, msg_id: int) -> int:
        builder = self.streams.get(msg_id)
        if builder is None:
            return mav.MAV_RESULT_DENIED
        self.outbox.append(builder(self))
        return mav.MAV_RESULT_ACCEPTED

    def _on_setpoint(self, msg: Any) -> None:
        c = self.counters
        if msg.coordinate_frame != FRAME_LOCAL_NED:
            c.setpoints_refused += 1
            return
        mask = int(msg.type_mask)
        use_pos = (mask & IGNORE_POSITION) != IGNORE_POSITION
        use_vel = (mask & IGNORE_VELOCITY) != IGNORE_VELOCITY
        vals = [msg.x, msg.y, msg.z] if use_pos else [msg.vx, msg.vy, msg.vz]
        if not (use_pos or use_vel) or not all(math.isfinite(v) for v in vals):
            c.setpoints_refused += 1
            return
        limit = MAX_SANE_DISTANCE_M if use_pos else MAX_SANE_SPEED_MPS
        if any(abs(v) > limit for v in vals):
            c.setpoints_refused += 1
            return
        if self.mode != CopterMode.GUIDED or not self.armed or self.landed_state != mav.MAV_LANDED_STATE_IN_AIR:
            c.setpoints_refused += 1
            return
        if use_pos:
            # local NED (origin: this vehicle's home, its start point) -> world: east = x, north = y
            self.pos_target = (self.home_x_m + float(msg.y), self.home_y_m + float(msg.x))
            self.alt_target_m = -float(msg.z) if not mask & IGNORE_Z else None
            self.vel_target = None
        else:
            self.vel_target = (float(msg.vy), float(msg.vx))
            self.vz_target_mps = -float(msg.vz) if not mask & IGNORE_VZ else 0.0
            self.pos_target = None
            self.last_velocity_setpoint_s = self.now_s
            self.braked_by_timeout = False

    def _on_param_request_list(self, msg: Any) -> None:
        for i, name in enumerate(PARAMS):
            self.outbox.append(self._param_value(name, i))

    def _on_param_request_read(self, msg: Any) -> None:
        names = list(PARAMS)
        if msg.param_index >= 0:
            if msg.param_index < len(names):
                self.outbox.append(self._param_value(names[msg.param_index], msg.param_index))
            return
        name = _param_name(msg.param_id)
        if name in PARAMS:
            self.outbox.append(self._param_value(name, names.index(name)))

    def _on_param_set(self, msg: Any) -> None:
        name = _param_name(msg.param_id)
        if name not in PARAMS:
            return  # ArduPilot ignores unknown names
        _, ptype, lo, hi = PARAMS[name]
        v = float(msg.param_value)
        if math.isfinite(v) and lo <= v <= hi and name != "SYSID_THISMAV":
            self.params[name] = float(round(v)) if ptype != mav.MAV_PARAM_TYPE_REAL32 else v
        self.outbox.append(self._param_value(name, list(PARAMS).index(name)))  # echo (old value if refused)

    def _param_value(self, name: str, index: int) -> Any:
        return mav.MAVLink_param_value_message(name.encode(), self.params[name], PARAMS[name][1], len(PARAMS), index)

    # ---------------------------------------------------------------- the mission protocol
    def _mission_ack(self, msg: Any, result: int, mission_type: int = 0) -> None:
        self.outbox.append(
            mav.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(), result, mission_type)
        )

    def _on_mission_request_list(self, msg: Any) -> None:
        kind = getattr(msg, "mission_type", 0)
        n = 1 + len(self.mission) if kind == mav.MAV_MISSION_TYPE_MISSION else 0  # home first; no fence or rally
        self.outbox.append(mav.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(), n, kind))

    def _home_item(self) -> Any:
        lat, lon = self.home.to_global(self.home_x_m, self.home_y_m)
        return mav.MAVLink_mission_item_int_message(
            0, 0, 0, mav.MAV_FRAME_GLOBAL, mav.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, int(lat * 1e7),
            int(lon * 1e7), self.home.alt_m, 0,
        )  # fmt: skip

    def _on_mission_request(self, msg: Any) -> None:
        seq = int(msg.seq)
        if getattr(msg, "mission_type", 0) != mav.MAV_MISSION_TYPE_MISSION or not 0 <= seq <= len(self.mission):
            self._mission_ack(msg, mav.MAV_MISSION_INVALID_SEQUENCE, getattr(msg, "mission_type", 0))
            return
        it = self._home_item() if seq == 0 else self.mission[seq - 1]
        to = (msg.get_srcSystem(), msg.get_srcComponent())
        common = (it.frame, it.command, int(seq == 0), it.autocontinue, it.param1, it.param2, it.param3, it.param4)
        if msg.get_type() == "MISSION_REQUEST":  # the float form (DroneKit, older tools)
            self.outbox.append(mav.MAVLink_mission_item_message(
                *to, seq, *common, it.x * 1e-7, it.y * 1e-7, it.z, mav.MAV_MISSION_TYPE_MISSION))  # fmt: skip
        else:
            self.outbox.append(mav.MAVLink_mission_item_int_message(
                *to, seq, *common, it.x, it.y, it.z, mav.MAV_MISSION_TYPE_MISSION))  # fmt: skip

    def _on_mission_count(self, msg: Any) -> None:
        kind, n = getattr(msg, "mission_type", 0), int(msg.count)
        if kind != mav.MAV_MISSION_TYPE_MISSION:
            self._mission_ack(msg, mav.MAV_MISSION_UNSUPPORTED, kind)
            return
        if n > MAX_MISSION_ITEMS:
            self._mission_ack(msg, mav.MAV_MISSION_NO_SPACE)
            return
        if n <= 1:  # nothing beyond home
            self.mission = []
            self._mission_ack(msg, mav.MAV_MISSION_ACCEPTED)
            return
        self._upload, self._upload_count = [], n
        self._upload_peer = (msg.get_srcSystem(), msg.get_srcComponent())
        self.outbox.append(mav.MAVLink_mission_request_int_message(*self._upload_peer, 0, kind))

    def _on_mission_item(self, msg: Any) -> None:
        up = self._upload
        if up is None or (msg.get_srcSystem(), msg.get_srcComponent()) != self._upload_peer:
            return  # no upload under way with this peer
        if int(msg.seq) != len(up):
            self.outbox.append(mav.MAVLink_mission_request_int_message(*self._upload_peer, len(up), 0))  # ask again
            return
        if msg.get_type() == "MISSION_ITEM":  # the float form: store as MISSION_ITEM_INT does
            msg = mav.MAVLink_mission_item_int_message(
                0, 0, msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1, msg.param2,
                msg.param3, msg.param4, int(msg.x * 1e7), int(msg.y * 1e7), msg.z, 0,
            )  # fmt: skip
        up.append(msg)
        if len(up) < self._upload_count:
            self.outbox.append(mav.MAVLink_mission_request_int_message(*self._upload_peer, len(up), 0))
            return
        self.mission, self._upload = up[1:], None  # item 0 is home's place: ArduPilot keeps its own home
        self._mission_ack(_Peer(*self._upload_peer), mav.MAV_MISSION_ACCEPTED)
        self.text(mav.MAV_SEVERITY_INFO, f"Flight plan received: {len(self.mission)} items")

    def _on_mission_clear_all(self, msg: Any) -> None:
        kind = getattr(msg, "mission_type", 0)
        if kind in (mav.MAV_MISSION_TYPE_MISSION, mav.MAV_MISSION_TYPE_ALL):
            self.mission, self._upload = [], None
            if self.mode == CopterMode.AUTO:
                self._set_mode(CopterMode.LOITER)
        self._mission_ack(msg, mav.MAV_MISSION_ACCEPTED, kind)

    def _on_timesync(self, msg: Any) -> None:
        if msg.tc1 == 0:  # a request: answer with our clock, echoing theirs
            self.outbox.append(mav.MAVLink_timesync_message(int(self.now_s * 1e9), msg.ts1))

    def text(self, severity: int, text: str) -> None:
        """A STATUSTEXT to every listener (at most 50 characters, as MAVLink's field)."""
        self.outbox.append(mav.MAVLink_statustext_message(severity, text.encode()[:50]))

    def set_fence_hold(self, held: bool) -> None:
        """The host reports whether the fence is holding the vehicle back this tick."""
        if held and not self.at_fence:
            self.counters.fence_stops += 1
            self.text(mav.MAV_SEVERITY_WARNING, "Fence: holding at the area edge")
        self.at_fence = held

    # ---------------------------------------------------------------- outbound
    def emit_due_streams(self, now_s: float) -> None:
        """Every streamed message whose interval has come round (the sensor is reported separately)."""
        schedule = self._schedule
        if schedule is not None and (not schedule or now_s + 1e-9 < schedule[0][0]):
            return
        if schedule is None:
            schedule = self._schedule = []
            for rank, (msg_id, interval) in enumerate(self.intervals_s.items()):
                if interval is None or msg_id == mav.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT:
                    continue
                due = self.due_s.get(msg_id)
                if due is None:  # first scheduled: a phase of its own (see _stream_phase)
                    due = self.due_s[msg_id] = now_s + interval * _stream_phase(self.sysid, msg_id)
                heapq.heappush(schedule, (due, rank, msg_id, interval))
        # Only the streams due come off the heap (one or two of the thirteen in most ticks that have
        # any: a loop over all of them was an eighth of a 12-vehicle host's tick, docs/results.md),
        # sent in the schedule's order as before.
        fired: list[tuple[int, int, float]] = []
        while schedule and now_s + 1e-9 >= schedule[0][0]:
            fired.append(heapq.heappop(schedule)[1:])
        fired.sort()
        for rank, msg_id, interval in fired:  # rescheduled before any is built: a builder that raises
            due = self.due_s[msg_id] = now_s + interval  # loses this tick's messages, not their streams
            heapq.heappush(schedule, (due, rank, msg_id, interval))
        for _, msg_id, _ in fired:
            self.outbox.append(self.streams[msg_id](self))

    def report_signal(self, time_boot_ms: int, seq: int, hits: list[tuple[int, float]]) -> None:
        """One sensor sample, if the sensor's stream is on: SIG<k> per detected frequency, then SIGSEQ."""
        if self.intervals_s.get(mav.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT) is None:
            return
        for k, val in hits:
            self.outbox.append(mav.MAVLink_named_value_float_message(time_boot_ms, signal_name(k).encode(), val))
        self.outbox.append(mav.MAVLink_named_value_int_message(time_boot_ms, SAMPLE_SEQ_NAME.encode(), seq))

    def take_outbox(self) -> list[Any]:
        out, self.outbox = self.outbox, []
        return out

    @property
    def sensor_period_s(self) -> float | None:
        return self.intervals_s.get(mav.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT)

    def _disarm(self) -> None:
        self.armed = False
        self.vel_target = self.pos_target = None
        self.climb_target_m = None
        self.text(mav.MAV_SEVERITY_INFO, "Disarming motors")

    # ---------------------------------------------------------------- state
    @property
    def flying(self) -> bool:
        return self.landed_state in (
            mav.MAV_LANDED_STATE_IN_AIR,
            mav.MAV_LANDED_STATE_TAKEOFF,
            mav.MAV_LANDED_STATE_LANDING,
        )

    @property
    def gps_fixed(self) -> bool:
        return self.now_s >= GPS_FIX_DELAY_S

    @property
    def speed_limit_mps(self) -> float:
        return self.params["WPNAV_SPEED"] / 100.0

    def horizontal_command(self, x_m: float, y_m: float) -> tuple[float, float]:
        """Velocity setpoint (east, north) for the world's point-mass physics this tick."""
        if self.landed_state != mav.MAV_LANDED_STATE_IN_AIR:
            return 0.0, 0.0
        v = self.speed_limit_mps
        if self.mode == CopterMode.GUIDED and self.vel_target is not None:
            return _clamp(self.vel_target, v)
        if self.mode == CopterMode.GUIDED and self.pos_target is not None:
            return _clamp((POSITION_GAIN * (self.pos_target[0] - x_m), POSITION_GAIN * (self.pos_target[1] - y_m)), v)
        if self.mode == CopterMode.RTL:
            hx, hy = self.home_x_m, self.home_y_m
            if math.hypot(hx - x_m, hy - y_m) < 1.0:
                self.mode = CopterMode.LAND
                return 0.0, 0.0
            return _clamp((POSITION_GAIN * (hx - x_m), POSITION_GAIN * (hy - y_m)), v)
        return 0.0, 0.0  # LOITER, BRAKE, LAND, ALT_HOLD, STABILIZE: hold position

    def tick(self, now_s: float, dt_s: float) -> None:
        """Timers, failsafes and the vertical axis; called once per physics tick."""
        self.now_s = now_s
        p = self.params
        if (
            self.armed
            and self.mode == CopterMode.GUIDED
            and self.vel_target is not None
            and now_s - self.last_velocity_setpoint_s > p["GUID_TIMEOUT"]
        ):
            self.vel_target = None  # ArduPilot's guided timeout: brake and hold
            self.braked_by_timeout = True
            self.counters.guided_timeouts += 1
        hb = self.last_controller_heartbeat_s
        if (
            self.armed
            and self.flying
            and not self.failsafe_active
            and p["FS_GCS_ENABLE"] > 0
            and hb is not None
            and now_s - hb > p["FS_GCS_TIMEOUT"]
        ):
            self.failsafe_active = True
            self.counters.failsafes += 1
            action = CopterMode.LAND if int(p["FS_GCS_ENABLE"]) == GcsFailsafe.LAND else CopterMode.BRAKE
            self.mode = action
            self.vel_target = self.pos_target = None
            self.text(mav.MAV_SEVERITY_CRITICAL, f"Failsafe: controller lost, {action.name}")
        if self.armed and not self.flying and p["DISARM_DELAY"] > 0 and now_s - self.armed_at_s > p["DISARM_DELAY"]:
            self._disarm()
        self._vertical(dt_s)

    def _vertical(self, dt: float) -> None:
        up = self.params["PILOT_SPEED_UP"] / 100.0
        if self.landed_state == mav.MAV_LANDED_STATE_TAKEOFF and self.climb_target_m is not None:
            self.alt_m = min(self.climb_target_m, self.alt_m + up * dt)
            if self.alt_m >= self.climb_target_m - 0.05:
                self.landed_state = mav.MAV_LANDED_STATE_IN_AIR
                self.climb_target_m = None
        elif self.landed_state == mav.MAV_LANDED_STATE_IN_AIR:
            if self.mode == CopterMode.LAND:
                self.landed_state = mav.MAV_LANDED_STATE_LANDING
            elif self.mode == CopterMode.GUIDED and self.pos_target is not None and self.alt_target_m is not None:
                err = self.alt_target_m - self.alt_m
                self.alt_m += max(-up * dt, min(up * dt, POSITION_GAIN * err * dt))
            elif self.mode == CopterMode.GUIDED and self.vel_target is not None:
                self.alt_m = max(AIRBORNE_ALT_M, self.alt_m + max(-up, min(up, self.vz_target_mps)) * dt)
        if self.landed_state == mav.MAV_LANDED_STATE_LANDING:
            self.alt_m = max(0.0, self.alt_m - max(self.params["LAND_SPEED"] / 100.0, min(up, self.alt_m)) * dt)
            if self.alt_m <= 0.0:
                self.landed_state = mav.MAV_LANDED_STATE_ON_GROUND
                self.alt_m = 0.0
                if self.armed:
                    self._disarm()  # ArduCopter disarms on landing
                self.armed_at_s = self.now_s


@dataclass(frozen=True)
class _Peer:
    """Who a reply goes to, where no message of theirs is at hand."""

    system: int
    component: int

    def get_srcSystem(self) -> int:  # noqa: N802 (pymavlink's spelling)
        return self.system

    def get_srcComponent(self) -> int:  # noqa: N802
        return self.component


def _param_name(raw: Any) -> str:
    s = raw.decode("ascii", "replace") if isinstance(raw, (bytes, bytearray)) else str(raw)
    return s.split("\x00", 1)[0].strip()


def _clamp(v: tuple[float, float], limit: float) -> tuple[float, float]:
    s = math.hypot(v[0], v[1])
    return v if s <= limit else (v[0] * limit / s, v[1] * limit / s)
