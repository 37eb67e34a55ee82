"""A raw MAVLink 2 test client over UDP (pymavlink encoder/parser, our own socket): what a ground
station or controller puts on the wire, with nothing hidden."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from swarmctl.protocol.mavlink import FRAME_LOCAL_NED, VELOCITY_ONLY
from swarmctl.runtime.mavlink_frames import parse_datagram
from swarmctl.runtime.mavlink_signing import sign_outgoing


class MavClient:
    def __init__(
        self, port: int, sysid: int = 245, host: str = "127.0.0.1", heartbeat_every_s: float | None = 0.05,
        signing_key: bytes | None = None,
    ):  # fmt: skip
        self.addr = (host, port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.mav = mav.MAVLink(None, srcSystem=sysid, srcComponent=mav.MAV_COMP_ID_MISSIONPLANNER)
        if signing_key is not None:  # sign every frame we send (what we receive is parsed unchecked)
            sign_outgoing(self.mav, signing_key)
        self.log: list[tuple[float, Any]] = []
        self._pending: list[Any] = []  # received but not yet consumed by wait()
        # A controller heartbeats while it talks (wall seconds; None = silent, to test the failsafe).
        self.heartbeat_every_s = heartbeat_every_s
        self._last_hb = 0.0

    def close(self) -> None:
        self.sock.close()

    def send(self, msg: Any) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addr)

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.addr)

    def heartbeat(self) -> None:
        self.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))

    def pump(self, seconds: float) -> list[Any]:
        """Receive for `seconds` (wall); returns (and logs) every message not yet consumed, in order."""
        out, self._pending = self._pending, []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if self.heartbeat_every_s is not None and time.monotonic() - self._last_hb > self.heartbeat_every_s:
                self.heartbeat()
                self._last_hb = time.monotonic()
            try:
                data, _ = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            now = time.monotonic()
            for m in parse_datagram(data):
                if m.get_type() != "BAD_DATA":
                    self.log.append((now, m))
                    out.append(m)
        return out

    def wait(
        self, kind: str, timeout: float = 3.0, where: Callable[[Any], bool] = lambda m: True, sysid: int | None = None
    ) -> Any:
        """Consume the stream up to the first matching message; later ones stay for the next call."""
        end = time.monotonic() + timeout
        while True:
            batch = self.pump(0.02)
            for i, m in enumerate(batch):
                if m.get_type() == kind and where(m) and (sysid is None or m.get_srcSystem() == sysid):
                    self._pending = batch[i + 1 :]
                    return m
            if time.monotonic() >= end:
                raise TimeoutError(f"no {kind} within {timeout} s")

    def pump_vehicle_time(
        self, sim_s: float, sysid: int = 1, clock: str = "ATTITUDE", timeout: float = 30.0
    ) -> list[Any]:
        """Receive until the vehicle's own clock (time_boot_ms of its `clock` stream) has advanced by sim_s:
        what a vehicle does in simulated seconds, measured in its seconds, whatever the machine's load."""
        out: list[Any] = []
        start = None
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for m in self.pump(0.02):
                out.append(m)
                if m.get_type() == clock and m.get_srcSystem() == sysid:
                    start = m.time_boot_ms if start is None else start
                    if (m.time_boot_ms - start) / 1000.0 >= sim_s:
                        return out
        raise TimeoutError(f"the vehicle's clock did not advance {sim_s} s within {timeout} s")

    def command(self, cmd: int, *params: float, target: int = 1, timeout: float = 3.0) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.send(mav.MAVLink_command_long_message(target, 1, cmd, 0, *p))
        ack = self.wait("COMMAND_ACK", timeout, lambda m: m.command == cmd)
        return int(ack.result)

    def set_mode(self, mode: int, target: int = 1) -> int:
        return self.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode, target=target)

    def velocity(self, north: float, east: float, down: float = 0.0, target: int = 1) -> None:
        self.send(
            mav.MAVLink_set_position_target_local_ned_message(
                0, target, 1, FRAME_LOCAL_NED, VELOCITY_ONLY, 0, 0, 0, north, east, down, 0, 0, 0, 0, 0
            )
        )
