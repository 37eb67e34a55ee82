"""MAVLink side of the ground station: listens where vehicles send their GCS copy (UDP 14550 by
default), or attaches to a vehicle host's ground-station port (a launch's session file) by sending it
a heartbeat every second, as MAVProxy's udpout does; keeps every vehicle's health, and sends operator
commands back to where each was heard."""

from __future__ import annotations

import math
import socket
import time
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from swarmctl.geo import DEFAULT_HOME, Home
from swarmctl.protocol.ardupilot import mode_name
from swarmctl.protocol.mavlink import (
    AUTOPILOT_COMPONENT,
    GCS_COMPONENT,
    GCS_SYSTEM_ID,
    MAX_VEHICLE_SYSTEM_ID,
    SystemStatus,
)
from swarmctl.runtime.mavlink_frames import next_frame, parse_datagram
from swarmctl.runtime.mavlink_signing import FrameGuard, advance_clock, sign_outgoing

from .fleet_command import Action, FleetCommand
from .model import SwarmPicture

ATTACH_HEARTBEAT_S = 1.0
UINT16_UNKNOWN = 65535  # GLOBAL_POSITION_INT.hdg when the vehicle does not know its heading


class MavlinkWatch:
    def __init__(self, picture: SwarmPicture, bind: tuple[str, int], home: Home = DEFAULT_HOME,
                 attach: tuple[str, int] | None = None, signing_key: bytes | None = None):  # fmt: skip
        """Listen on `bind`; with `attach`, bind any free port and announce ourselves there instead;
        with `signing_key`, sign what we send and believe only correctly signed vehicle frames."""
        self.picture, self.home, self.attach = picture, home, attach
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind((attach[0], 0) if attach is not None else bind)
        self.sock.setblocking(False)
        self.enc = mav.MAVLink(None, srcSystem=GCS_SYSTEM_ID, srcComponent=GCS_COMPONENT)
        self._announced = -1e9
        self.addr: dict[int, tuple[str, int]] = {}  # sysid -> where its stream comes from
        self.command: FleetCommand | None = None  # the operator command in flight (its ACKs go to it)
        self.key: bytes | None = None
        self.guards: dict[int, FrameGuard] = {}  # one per vehicle (system id): its own streams to remember
        self.set_key(signing_key)

    def set_key(self, key: bytes | None) -> None:
        """Sign with `key` from now on (None: unsigned; vehicles with signing on refuse our commands)."""
        self.key, self.guards = key, {}
        if key is None:
            self.enc.signing.secret_key, self.enc.signing.sign_outgoing = None, False
        else:
            sign_outgoing(self.enc, key)

    def forget(self) -> None:
        """Another launch from now on: no vehicle heard yet, no command in flight, no stream remembered."""
        self.addr.clear()
        self.command = None
        self.guards = {}

    def reattach(self, attach: tuple[str, int] | None) -> None:
        """Announce ourselves at `attach` from now on (None: listen only), starting at once."""
        self.attach, self._announced = attach, -1e9

    def _believed(self, m: Any) -> bool:
        """With the key: only a correctly signed, fresh frame of its vehicle is believed."""
        if self.key is None:
            return True
        g = self.guards.get(m.get_srcSystem())
        if g is None:
            g = self.guards[m.get_srcSystem()] = FrameGuard(self.key)
        return g.check(m.get_msgbuf()) is None

    def _announce(self) -> None:
        """A GCS heartbeat to the attach port (the host streams to whoever speaks to it)."""
        now = time.monotonic()
        if self.attach is None or now - self._announced < ATTACH_HEARTBEAT_S:
            return
        self._announced = now
        hb = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE, 3)
        try:
            self.sock.sendto(next_frame(hb, self.enc), self.attach)
        except OSError:  # the launch has gone (ICMP refused): the links will show LOST
            pass

    def poll(self) -> None:
        if self.key is not None:
            advance_clock(self.enc)
        self._announce()
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            for m in parse_datagram(data):  # a vehicle host packs many vehicles' frames in one
                if m.get_type() == "BAD_DATA":
                    self.picture.bad_mavlink += 1
                    continue
                if not self._believed(m):
                    continue  # counted by its guard: not a frame of this swarm's vehicles
                self._handle(m, addr)

    def _handle(self, m: Any, addr: tuple[str, int]) -> None:
        sysid = m.get_srcSystem()
        if not 1 <= sysid <= MAX_VEHICLE_SYSTEM_ID or m.get_srcComponent() != AUTOPILOT_COMPONENT:
            return  # not an autopilot
        self.picture.mavlink_count += 1
        self.addr[sysid] = addr
        v = self.picture.vehicle(sysid)
        kind = m.get_type()
        if kind == "HEARTBEAT":
            v.flight_mode = mode_name(int(m.custom_mode))
            v.armed = bool(m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
            v.last_heartbeat = self.picture.clock()
            crit = m.system_status == SystemStatus.CRITICAL
            if crit and not v.critical:
                self.picture.alert(f"vehicle {sysid}: CRITICAL (failsafe)")
            v.critical = crit
        elif kind == "GLOBAL_POSITION_INT":
            v.x_m, v.y_m = self.home.to_local(m.lat * 1e-7, m.lon * 1e-7)
            v.alt_m = m.relative_alt / 1000.0
            v.speed_mps = math.hypot(m.vx, m.vy) / 100.0
            if m.hdg != UINT16_UNKNOWN:
                v.heading_deg = m.hdg / 100.0
            if not v.track or math.dist(v.track[-1], (v.x_m, v.y_m)) > 1.0:
                v.track.append((v.x_m, v.y_m))
        elif kind == "STATUSTEXT":
            text = m.text if isinstance(m.text, str) else m.text.decode(errors="replace")
            if any(w in text for w in ("Fence", "Failsafe", "failsafe")):
                self.picture.alert(f"vehicle {sysid}: {text}")
        elif kind == "COMMAND_ACK":
            if self.command is not None:
                self.command.on_ack(sysid, int(m.command), int(m.result))

    def check_links(self) -> None:
        now = self.picture.clock()
        for v in self.picture.vehicles.values():
            if not v.last_heartbeat:  # streaming, but no heartbeat yet (they come at 1 Hz): not a lost link
                continue
            lost = v.link(now) == "LOST"
            if lost and not v.lost_alerted:
                self.picture.alert(f"vehicle {v.sysid}: link LOST")
            v.lost_alerted = lost

    def start_command(
        self, action: Action, tries: int = 3, timeout_s: float = 1.0, only: list[int] | None = None
    ) -> FleetCommand:
        """`action` to every vehicle heard so far (or those of `only` among them); step it with
        `FleetCommand.step` while `poll` feeds it the ACKs."""
        targets = {s: a for s, a in self.addr.items() if only is None or s in only}
        self.command = FleetCommand(action, targets, self.sock, self.enc, time.monotonic, tries, timeout_s)
        self.command.step()
        return self.command

    def command_all(self, action: Action, tries: int = 3, timeout_s: float = 1.0) -> dict[int, int | None]:
        """`action` to every vehicle heard, retried until each COMMAND_ACK: system id -> result (None: none)."""
        cmd = self.start_command(action, tries, timeout_s)
        while not cmd.done:
            self.poll()
            cmd.step()
            time.sleep(0.01)
        return dict(cmd.results)

    def close(self) -> None:
        self.sock.close()
