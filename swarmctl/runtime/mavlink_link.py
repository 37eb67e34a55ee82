"""MAVLink adapter: one robot's link to its vehicle, translating frames to events and actions to frames.

Any connection string pymavlink takes works (udpout:127.0.0.1:14560 for a simulated vehicle, or a
SITL / serial / TCP URL). It speaks as the vehicle's companion computer (the vehicle's own system id,
component 191), so the vehicle counts its heartbeat as its controller's and tools do not mistake it
for a ground station. Frames from other systems on the link are counted and ignored (pymavlink's recv
does not filter by system id). At the edge: GLOBAL_POSITION_INT (degE7, mm, cm/s) becomes swarm-frame
metres and m/s around the swarm origin (`Home`), never the vehicle's own LOCAL_POSITION_NED (whose
origin is that vehicle's EKF origin, different on every aircraft); SYSTEM_TIME gives the vehicle's
UTC; NAMED_VALUE_FLOAT "SIG<k>" from any component of the vehicle's system (a sensor board is usually
not the autopilot) becomes a `SensorReading`, and our simulator's NAMED_VALUE_INT "SIGSEQ" closes a
`SensorSample`; COMMAND_ACK becomes a `CommandAck` of the request it answers. Setpoints are velocities
(SET_POSITION_TARGET_LOCAL_NED with position ignored), which mean the same whatever the vehicle's
local origin is.
"""

from __future__ import annotations

import math
import os
import select
from dataclasses import dataclass
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from swarmctl.geo import DEFAULT_HOME, Home
from swarmctl.protocol.ardupilot import SWARM_MODE
from swarmctl.protocol.mavlink import (
    AUTOPILOT_COMPONENT,
    COMPANION_COMPONENT,
    FRAME_LOCAL_NED,
    VELOCITY_ONLY,
    LandedState,
    ModeFlag,
    SystemStatus,
)
from swarmctl.protocol.sensor import SAMPLE_SEQ_NAME, detected, frequency_of

from .events import (
    CommandAck,
    Event,
    ParamValue,
    Request,
    SensorBad,
    SensorReading,
    SensorSample,
    SystemTime,
    VehicleHeartbeat,
    VehicleLanded,
    VehiclePosition,
)
from .mavlink_signing import FrameGuard, SigningCounters, advance_clock, guard_parser, sign_outgoing

# Each request as the COMMAND_LONG it is (the acknowledgement names the command id).
COMMAND_OF: dict[Request, int] = {
    Request.SET_POSITION_RATE: mav.MAV_CMD_SET_MESSAGE_INTERVAL,
    Request.SET_GUIDED: mav.MAV_CMD_DO_SET_MODE,
    Request.ARM: mav.MAV_CMD_COMPONENT_ARM_DISARM,
    Request.TAKEOFF: mav.MAV_CMD_NAV_TAKEOFF,
    Request.LAND: mav.MAV_CMD_NAV_LAND,
}
REQUEST_OF = {cmd: req for req, cmd in COMMAND_OF.items()}
SYSTEM_TIME_INTERVAL_S = 1.0  # asked for with the position rate: the vehicle's UTC for step numbers
# Streams a robot does not read, turned off on its link with the position rate (ArduPilot applies
# SET_MESSAGE_INTERVAL per channel; a ground station's copy keeps them): less to decode every step.
UNREAD_STREAMS = (
    mav.MAVLINK_MSG_ID_ATTITUDE, mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mav.MAVLINK_MSG_ID_VFR_HUD,
    mav.MAVLINK_MSG_ID_BATTERY_STATUS, mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT, mav.MAVLINK_MSG_ID_GPS_RAW_INT,
    mav.MAVLINK_MSG_ID_SYS_STATUS,
)  # fmt: skip


class LinkError(RuntimeError):
    """The vehicle's connection cannot be opened."""


@dataclass
class LinkCounters:
    received: int = 0
    bad_data: int = 0
    foreign: int = 0  # frames from other systems on the link
    sensor_foreign: int = 0  # of which sensor readings (a sensor on the wrong system id)
    sensor_readings: int = 0
    no_fix_positions: int = 0  # GLOBAL_POSITION_INT at 0, 0: sent before the GPS fix, dropped
    sensor_other_component: int = 0  # SIG<k> from a component other than --sensor-component


def _name(raw: Any) -> str:
    return raw.rstrip("\x00") if isinstance(raw, str) else bytes(raw).decode(errors="replace").rstrip("\x00")


def _speak_mavlink2() -> None:
    """mavutil chooses MAVLink 1 or 2 from MAVLINK20 when it sets its dialect: ask for 2."""
    if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":
        os.environ["MAVLINK20"] = "1"
        mavutil.set_dialect("ardupilotmega")


class VehicleLink:
    def __init__(
        self, url: str, sysid: int, home: Home = DEFAULT_HOME, sensor_component: int = 0,
        signing_key: bytes | None = None,
    ):  # fmt: skip
        """`home` is the swarm origin; `sensor_component` the sensor's component id (0: any of the
        vehicle's); `signing_key` the swarm's MAVLink 2 signing secret (None: unsigned, as a vehicle
        without a key expects): every frame out is signed, every frame in must be."""
        self.url, self.sysid, self.home, self.sensor_component = url, sysid, home, sensor_component
        self.counters = LinkCounters()
        _speak_mavlink2()
        try:
            self.conn = mavutil.mavlink_connection(
                url, source_system=sysid, source_component=COMPANION_COMPONENT, robust_parsing=True
            )
        except Exception as exc:  # pymavlink raises bare Exceptions for bad URLs
            raise LinkError(f"cannot open MAVLink connection {url!r}: {exc}") from None
        self._sample: dict[int, float] = {}
        self.guard: FrameGuard | None = None
        if signing_key is not None:
            self.guard = FrameGuard(signing_key)
            sign_outgoing(self.conn.mav, signing_key)
            guard_parser(self.conn.mav, self.guard)

    @property
    def signing(self) -> SigningCounters | None:
        return None if self.guard is None else self.guard.counters

    # ------------------------------------------------------------ inbound
    def wait(self, timeout_s: float) -> None:
        """Wait up to timeout_s for the first datagram (returns at once if the link has no fd)."""
        fd = getattr(self.conn, "port", None)
        if timeout_s > 0 and fd is not None:
            select.select([fd], [], [], timeout_s)

    def poll(self) -> list[Event]:
        """Everything pending, as events."""
        out: list[Event] = []
        advance_clock(self.conn.mav, self.guard)  # our signing timestamps keep up with real time
        while True:
            try:
                m = self.conn.recv_msg()
            except (OSError, ValueError) as exc:  # a socket error or an undecodable frame
                self.counters.bad_data += 1
                if isinstance(exc, OSError):
                    return out
                continue
            if m is None:
                return out
            ev = self._translate(m)
            if ev is not None:
                out.append(ev)

    def _translate(self, m: Any) -> Event | None:
        kind = m.get_type()
        if kind == "BAD_DATA":  # undecodable, or refused by the signing guard (counted there by reason)
            if not str(getattr(m, "reason", "")).startswith("signing: "):
                self.counters.bad_data += 1
            return None
        if m.get_srcSystem() != self.sysid:
            self.counters.foreign += 1
            if kind == "NAMED_VALUE_FLOAT" and frequency_of(_name(m.name)) is not None:
                self.counters.sensor_foreign += 1  # a sensor on another system id is not ours: dropped
            return None
        self.counters.received += 1
        if kind == "HEARTBEAT" and m.get_srcComponent() == AUTOPILOT_COMPONENT:
            return VehicleHeartbeat(
                int(m.custom_mode), bool(m.base_mode & ModeFlag.SAFETY_ARMED), m.system_status == SystemStatus.CRITICAL
            )
        if kind == "GLOBAL_POSITION_INT":
            if m.lat == 0 and m.lon == 0:  # ArduPilot's stale zeros before its EKF has an origin: no position
                self.counters.no_fix_positions += 1
                return None
            x, y = self.home.to_local(m.lat * 1e-7, m.lon * 1e-7)
            # vx is north, vy east (cm/s)
            return VehiclePosition(x, y, m.relative_alt / 1000.0, m.time_boot_ms / 1000.0, m.vy / 100.0, m.vx / 100.0)
        if kind == "SYSTEM_TIME":
            if m.time_unix_usec == 0:  # no GPS time yet
                return None
            return SystemTime(m.time_unix_usec * 1e-6, m.time_boot_ms / 1000.0)
        if kind == "EXTENDED_SYS_STATE":
            try:
                return VehicleLanded(LandedState(int(m.landed_state)))
            except ValueError:
                return None
        if kind == "NAMED_VALUE_FLOAT":
            k = frequency_of(_name(m.name))
            if k is None:
                return None
            if self.sensor_component and m.get_srcComponent() != self.sensor_component:
                self.counters.sensor_other_component += 1  # another component's values of that name
                return None
            if not math.isfinite(m.value):
                return SensorBad(f"mavlink {self.sysid}/{m.get_srcComponent()}", f"{_name(m.name)} = {m.value}")
            self.counters.sensor_readings += 1
            v = float(m.value)
            if detected(v):
                self._sample[k] = v
            return SensorReading({k: v if detected(v) else math.nan})  # NaN: reported, nothing detected
        if kind == "NAMED_VALUE_INT" and _name(m.name) == SAMPLE_SEQ_NAME:
            sample, self._sample = self._sample, {}
            return SensorSample(int(m.value), sample, m.time_boot_ms / 1000.0)
        if kind == "COMMAND_ACK":
            # Every client of the vehicle may hear every ack (the vehicle streams to all its peers):
            # take only those addressed to us, or to nobody in particular (MAVLink 1 acks carry no target).
            to_sys, to_comp = getattr(m, "target_system", 0), getattr(m, "target_component", 0)
            if (to_sys, to_comp) not in ((0, 0), (self.sysid, COMPANION_COMPONENT)):
                self.counters.foreign += 1
                return None
            req = REQUEST_OF.get(int(m.command))
            return None if req is None else CommandAck(req, int(m.result))
        if kind == "PARAM_VALUE" and m.get_srcComponent() == AUTOPILOT_COMPONENT:
            value = float(m.param_value)
            return ParamValue(_name(m.param_id), value) if math.isfinite(value) else None
        return None

    # ------------------------------------------------------------ outbound
    def send_heartbeat(self) -> None:
        self.conn.mav.heartbeat_send(
            mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0, SystemStatus.ACTIVE
        )

    def send_velocity(self, east_mps: float, north_mps: float) -> None:
        self.conn.mav.set_position_target_local_ned_send(
            0, self.sysid, AUTOPILOT_COMPONENT, FRAME_LOCAL_NED, VELOCITY_ONLY, 0, 0, 0, north_mps, east_mps, 0.0,
            0, 0, 0, 0, 0,
        )  # fmt: skip

    def send_param(self, name: str, value: float) -> None:
        """PARAM_SET (REAL32) to the autopilot; it echoes the value it holds in PARAM_VALUE."""
        self.conn.mav.param_set_send(
            self.sysid, AUTOPILOT_COMPONENT, name.encode(), value, mav.MAV_PARAM_TYPE_REAL32
        )  # fmt: skip

    def send_command(self, request: Request, attempt: int, arg: float) -> None:
        """COMMAND_LONG for a request; `attempt` goes in the confirmation field (0, then 1, 2 on retries)."""
        p = [0.0] * 7
        if request == Request.SET_POSITION_RATE:
            p[0], p[1] = mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, arg * 1e6  # interval in microseconds
        elif request == Request.SET_GUIDED:
            p[0], p[1] = ModeFlag.CUSTOM_MODE_ENABLED, SWARM_MODE
        elif request == Request.ARM:
            p[0] = 1.0
        elif request == Request.TAKEOFF:
            p[6] = arg  # altitude
        self.conn.mav.command_long_send(self.sysid, AUTOPILOT_COMPONENT, COMMAND_OF[request], attempt, *p)
        if request == Request.SET_POSITION_RATE:  # and the vehicle's UTC, for step numbers (no ACK awaited)
            asks = [(mav.MAVLINK_MSG_ID_SYSTEM_TIME, SYSTEM_TIME_INTERVAL_S * 1e6)]
            asks += [(msg_id, -1.0) for msg_id in UNREAD_STREAMS]
            for msg_id, interval_us in asks:
                self.conn.mav.command_long_send(
                    self.sysid, AUTOPILOT_COMPONENT, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, interval_us,
                    0, 0, 0, 0, 0,
                )  # fmt: skip

    def close(self) -> None:
        self.conn.close()
