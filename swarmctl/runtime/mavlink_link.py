"""MAVLink adapter: one robot's link to its vehicle (any MAVLink connection string pymavlink takes,
e.g. udpout:127.0.0.1:14560 for a simulated vehicle, or a SITL / serial / TCP URL).

Translates at the edge: GLOBAL_POSITION_INT (degE7, mm) becomes world metres through the shared
area origin (`Home`); NAMED_VALUE_FLOAT "SIG<k>" ... NAMED_VALUE_INT "SIGSEQ" become one sensor sample
{k: intensity}. Speaks as a companion computer: the vehicle's own system id, component 191, so the
vehicle counts its heartbeat (ArduPilot GCS failsafe) and tools do not mistake it for a ground station.
Messages from other systems on the link are ignored (pymavlink's recv does not filter by system id).
"""

from __future__ import annotations

import math
import os
import select
import time
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink is imported: speak MAVLink 2
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

from swarmctl.geo import Home  # noqa: E402
from swarmctl.protocol.ardupilot import CopterMode  # noqa: E402
from swarmctl.protocol.mavlink import AUTOPILOT_COMPONENT, COMPANION_COMPONENT, FRAME_LOCAL_NED, VELOCITY_ONLY  # noqa: E402
from swarmctl.protocol.sensor import SAMPLE_SEQ_NAME, frequency_of  # noqa: E402

LINK_LOST_AFTER_S = 3.0  # wall seconds without a vehicle heartbeat
POSITION_INTERVAL_US = 100_000  # GLOBAL_POSITION_INT at 10 Hz (vehicle time)


class LinkError(RuntimeError):
    """The vehicle cannot be reached or refuses what flight needs."""


@dataclass
class Telemetry:
    x_m: float = math.nan
    y_m: float = math.nan
    alt_m: float = 0.0
    vx_mps: float = 0.0
    vy_mps: float = 0.0
    mode: int = -1
    armed: bool = False
    landed_state: int = 0
    vehicle_time_s: float = 0.0  # the vehicle's clock (time_boot_ms)
    last_heartbeat_wall: float = 0.0
    failsafe: bool = False  # HEARTBEAT system_status CRITICAL: the autopilot acted on a failsafe


@dataclass
class LinkCounters:
    received: int = 0
    bad_data: int = 0
    foreign: int = 0
    commands_retried: int = 0
    link_losses: int = 0


@dataclass
class VehicleLink:
    url: str
    sysid: int
    home: Home = field(default_factory=Home)
    telemetry: Telemetry = field(default_factory=Telemetry)
    counters: LinkCounters = field(default_factory=LinkCounters)

    def __post_init__(self) -> None:
        try:
            self.conn = mavutil.mavlink_connection(
                self.url, source_system=self.sysid, source_component=COMPANION_COMPONENT, robust_parsing=True
            )
        except Exception as exc:  # pymavlink raises bare Exceptions for bad URLs
            raise LinkError(f"cannot open MAVLink connection {self.url!r}: {exc}") from None
        self._sample: dict[int, float] = {}
        self.samples: list[tuple[int, dict[int, float]]] = []
        self.acks: list[tuple[int, int]] = []
        self.statustext: list[str] = []
        self.lost = False

    # ------------------------------------------------------------ inbound
    def poll(self, timeout_s: float = 0.0) -> None:
        """Read everything pending (waiting up to timeout_s for the first datagram)."""
        fd = getattr(self.conn, "port", None)
        if timeout_s > 0 and fd is not None:
            select.select([fd], [], [], timeout_s)
        while True:
            try:
                m = self.conn.recv_msg()
            except (OSError, ValueError) as exc:  # a socket error or an undecodable frame
                self.counters.bad_data += 1
                if isinstance(exc, OSError):
                    return
                continue
            if m is None:
                return
            self._handle(m)

    def _handle(self, m: Any) -> None:
        kind = m.get_type()
        if kind == "BAD_DATA":
            self.counters.bad_data += 1
            return
        if m.get_srcSystem() != self.sysid:
            self.counters.foreign += 1
            return
        self.counters.received += 1
        t = self.telemetry
        if kind == "HEARTBEAT" and m.get_srcComponent() == AUTOPILOT_COMPONENT:
            t.mode = int(m.custom_mode)
            t.armed = bool(m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
            t.failsafe = m.system_status == mav.MAV_STATE_CRITICAL
            t.last_heartbeat_wall = time.monotonic()
            if self.lost:
                self.lost = False
        elif kind == "GLOBAL_POSITION_INT":
            t.x_m, t.y_m = self.home.to_local(m.lat * 1e-7, m.lon * 1e-7)
            t.alt_m = m.relative_alt / 1000.0
            t.vx_mps, t.vy_mps = m.vy / 100.0, m.vx / 100.0  # NED cm/s -> east, north m/s
            t.vehicle_time_s = m.time_boot_ms / 1000.0
        elif kind == "EXTENDED_SYS_STATE":
            t.landed_state = int(m.landed_state)
        elif kind == "NAMED_VALUE_FLOAT":
            name = m.name.rstrip("\x00") if isinstance(m.name, str) else m.name.decode(errors="replace")
            k = frequency_of(name)
            if k is not None and math.isfinite(m.value):
                self._sample[k] = float(m.value)
        elif kind == "NAMED_VALUE_INT":
            name = m.name.rstrip("\x00") if isinstance(m.name, str) else m.name.decode(errors="replace")
            if name == SAMPLE_SEQ_NAME:
                self.samples.append((int(m.value), self._sample))
                self._sample = {}
                t.vehicle_time_s = max(t.vehicle_time_s, m.time_boot_ms / 1000.0)
        elif kind == "COMMAND_ACK":
            self.acks.append((int(m.command), int(m.result)))
        elif kind == "STATUSTEXT":
            self.statustext.append(str(m.text))

    def check_link(self) -> bool:
        """True if the link has just been lost (no vehicle heartbeat for LINK_LOST_AFTER_S)."""
        if (
            not self.lost
            and self.telemetry.last_heartbeat_wall
            and time.monotonic() - self.telemetry.last_heartbeat_wall > LINK_LOST_AFTER_S
        ):
            self.lost = True
            self.counters.link_losses += 1
            return True
        return False

    # ------------------------------------------------------------ outbound
    def heartbeat(self) -> None:
        self.conn.mav.heartbeat_send(
            mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE
        )

    def velocity(self, east_mps: float, north_mps: float) -> None:
        self.conn.mav.set_position_target_local_ned_send(
            0, self.sysid, 1, FRAME_LOCAL_NED, VELOCITY_ONLY, 0, 0, 0, north_mps, east_mps, 0.0, 0, 0, 0, 0, 0
        )

    def command(self, cmd: int, *params: float, tries: int = 5, timeout_s: float = 1.0) -> int:
        """COMMAND_LONG, retried (confirmation field counting up) until its COMMAND_ACK."""
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(tries):
            self.acks = [a for a in self.acks if a[0] != cmd]
            self.conn.mav.command_long_send(self.sysid, 1, cmd, attempt, *p)
            end = time.monotonic() + timeout_s
            while time.monotonic() < end:
                self.poll(0.02)
                for c, result in self.acks:
                    if c == cmd:
                        return result
            self.counters.commands_retried += 1
            self.heartbeat()
        raise LinkError(f"vehicle {self.sysid} did not acknowledge command {cmd} after {tries} tries")

    def wait_heartbeat(self, timeout_s: float) -> None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.heartbeat()  # udpout links must speak first
            self.poll(0.2)
            if self.telemetry.last_heartbeat_wall:
                return
        raise LinkError(f"no heartbeat from vehicle {self.sysid} at {self.url} within {timeout_s:.0f} s")

    def take_off(self, altitude_m: float, timeout_s: float = 60.0) -> None:
        """GUIDED, arm, take off; waits until airborne. Safe to call again after a failsafe."""
        self.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, POSITION_INTERVAL_US)
        t = self.telemetry
        if t.landed_state == mav.MAV_LANDED_STATE_IN_AIR and t.armed:
            if t.mode != CopterMode.GUIDED:
                self._expect(
                    self.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, CopterMode.GUIDED),
                    "GUIDED",
                )
            return
        self._expect(
            self.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, CopterMode.GUIDED), "GUIDED"
        )
        if not t.armed:
            result = self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            if result not in (mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_TEMPORARILY_REJECTED):
                raise LinkError(f"vehicle {self.sysid} refused to arm (result {result})")
        self._expect(self.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, altitude_m), "take-off")
        end = time.monotonic() + timeout_s
        last_hb = 0.0
        while time.monotonic() < end:
            if time.monotonic() - last_hb > 0.2:
                self.heartbeat()
                last_hb = time.monotonic()
            self.poll(0.02)
            if t.landed_state == mav.MAV_LANDED_STATE_IN_AIR:
                return
        raise LinkError(f"vehicle {self.sysid} did not reach {altitude_m} m within {timeout_s:.0f} s")

    def land(self) -> None:
        try:
            self.command(mav.MAV_CMD_NAV_LAND, tries=2, timeout_s=0.5)
        except LinkError:
            pass

    def _expect(self, result: int, what: str) -> None:
        if result != mav.MAV_RESULT_ACCEPTED:
            raise LinkError(f"vehicle {self.sysid} refused {what} (result {result})")

    def close(self) -> None:
        self.conn.close()
