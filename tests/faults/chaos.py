"""A UDP chaos proxy: what a lossy radio does to a MAVLink link, made on purpose and reproducibly.

This kernel has no `tc netem`, so the faults are ours: between a robot (which connects to the
proxy's port) and its vehicle, each datagram is dropped with probability `loss`, duplicated with
probability `duplicate`, held back and sent after the next one with probability `reorder`, and every
`stall_every_s` the link freezes for `stall_s` (everything queued, then released at once, as a radio
that lost its lock does). A datagram goes whole, with every frame the vehicle host packed in it (a
loop pass's frames for one address), as a real link loses or repeats them together. The rules for
particular messages act on each frame inside it: `drop_acks` / `duplicate_acks` on the vehicle's
COMMAND_ACKs only (a duplicate rides in the same datagram, right behind the original, and shares its
fate); `drop_until_disarm` loses one command's COMMAND_LONGs until a heartbeat shows the
vehicle disarmed after one showed it armed, and the heartbeats that show the disarm until that
command's ACK has gone through (so the robot hears the refusal first): a take-off lost until the
vehicle disarmed itself. Seeded: the same seed gives the same faults for the same traffic.
"""

from __future__ import annotations

import random
import select
import socket
import threading
import time
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mav


@dataclass
class Chaos:
    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    stall_every_s: float = 0.0  # 0: never
    stall_s: float = 0.5
    drop_acks: float = 0.0  # of the vehicle's COMMAND_ACKs
    drop_first_acks: int = 0  # the first N COMMAND_ACKs of each command id, whatever the timing: a sure retry
    duplicate_acks: float = 0.0
    drop_until_disarm: int | None = None  # MAV_CMD (see the module docstring)
    seed: int = 1


@dataclass
class ChaosCounts:
    forwarded: int = 0
    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0
    stalls: int = 0
    acks_dropped: int = 0
    acks_duplicated: int = 0
    commands_dropped: int = 0
    heartbeats_dropped: int = 0
    by_direction: dict[str, int] = field(default_factory=lambda: {"up": 0, "down": 0})


def frames(data: bytes) -> list[bytes]:
    """A datagram's MAVLink frames, by their headers' lengths (MAVLink 2: 10 header bytes, the
    payload, 2 of CRC and 13 of signature if the incompat flag says signed; MAVLink 1: 6, payload, 2).
    Bytes that do not start a frame, or a frame cut short, go on as one last piece, as they came."""
    out: list[bytes] = []
    i = 0
    while i < len(data):
        if data[i] == mav.PROTOCOL_MARKER_V2 and i + 3 <= len(data):
            n = 12 + data[i + 1] + (13 if data[i + 2] & mav.MAVLINK_IFLAG_SIGNED else 0)
        elif data[i] == mav.PROTOCOL_MARKER_V1 and i + 2 <= len(data):
            n = 8 + data[i + 1]
        else:
            break
        if i + n > len(data):
            break
        out.append(data[i : i + n])
        i += n
    if i < len(data):
        out.append(data[i:])
    return out


def _is_ack(data: bytes) -> bool:
    """A MAVLink 2 COMMAND_ACK frame (message id 77), signed or not."""
    return len(data) > 10 and data[0] == mav.PROTOCOL_MARKER_V2 and (data[7] | data[8] << 8 | data[9] << 16) == 77


def _acked_command(data: bytes) -> int:
    """The command a COMMAND_ACK answers: its payload's first field (MAVLink 2 trims trailing zeros)."""
    return data[10] | (data[11] << 8 if data[1] >= 2 else 0)


def _long_command(data: bytes) -> int | None:
    """The command of a MAVLink 2 COMMAND_LONG frame (message id 76), signed or not: the uint16 after
    its seven float params (never trimmed: target_system, non-zero, follows it)."""
    if len(data) > 40 and data[0] == mav.PROTOCOL_MARKER_V2 and (data[7] | data[8] << 8 | data[9] << 16) == 76:
        return data[38] | data[39] << 8
    return None


def _heartbeat_armed(data: bytes) -> bool | None:
    """Whether an autopilot's MAVLink 2 HEARTBEAT frame (message id 0, component 1) shows the vehicle
    armed (base_mode's SAFETY_ARMED flag, the payload's seventh byte); None for any other frame."""
    hb = len(data) > 16 and data[0] == mav.PROTOCOL_MARKER_V2 and (data[7] | data[8] << 8 | data[9] << 16) == 0
    if hb and data[6] == mav.MAV_COMP_ID_AUTOPILOT1:
        return bool(data[16] & mav.MAV_MODE_FLAG_SAFETY_ARMED)
    return None


class ChaosProxy:
    """Listens on 127.0.0.1:<port>; forwards to `target` and back to whoever spoke to it last."""

    def __init__(self, target: tuple[str, int], chaos: Chaos):
        self.target, self.chaos = target, chaos
        self.rng = random.Random(chaos.seed)
        self.counts = ChaosCounts()
        self._acks_seen: dict[int, int] = {}  # command id -> its ACKs dropped by drop_first_acks
        self._armed_seen = False  # drop_until_disarm: the vehicle was seen armed,
        self._disarm_seen = False  # then disarmed,
        self._ack_passed = False  # and the command's ACK went through
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the robot's side
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the vehicle's side
        self.up.bind(("127.0.0.1", 0))
        self.client: tuple[str, int] | None = None
        self._held: dict[str, bytes | None] = {"up": None, "down": None}
        self._stalled: list[tuple[socket.socket, bytes, tuple[str, int]]] = []
        self._stall_until = 0.0
        self._next_stall = time.monotonic() + chaos.stall_every_s if chaos.stall_every_s > 0 else float("inf")
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self._stop.set()
        self.thread.join(timeout=2)
        self.sock.close()
        self.up.close()

    def _send(self, s: socket.socket, data: bytes, to: tuple[str, int]) -> None:
        now = time.monotonic()
        if now < self._stall_until:
            self._stalled.append((s, data, to))
            return
        try:
            s.sendto(data, to)
            self.counts.forwarded += 1
        except OSError:
            pass

    def _forward(self, direction: str, data: bytes) -> None:
        c, r = self.chaos, self.rng
        s, to = (self.up, self.target) if direction == "up" else (self.sock, self.client)
        if to is None:
            return
        self.counts.by_direction[direction] += 1
        kept = [copy for frame in frames(data) for copy in self._frame_faults(direction, frame)]
        if not kept:
            return
        data = b"".join(kept)
        if r.random() < c.loss:
            self.counts.dropped += 1
            return
        copies = 2 if r.random() < c.duplicate else 1
        self.counts.duplicated += copies - 1
        held = self._held[direction]
        if held is None and r.random() < c.reorder:
            self._held[direction] = data  # goes out after the next one
            self.counts.reordered += 1
            return
        for _ in range(copies):
            self._send(s, data, to)
        if held is not None:
            self._held[direction] = None
            self._send(s, held, to)

    def _frame_faults(self, direction: str, frame: bytes) -> list[bytes]:
        """What the rules for particular messages leave of one frame: [] (dropped), it, or it twice."""
        c, r = self.chaos, self.rng
        if c.drop_until_disarm is not None and self._drop_until_disarm(direction, frame, c.drop_until_disarm):
            return []
        if direction == "down" and _is_ack(frame):
            cmd = _acked_command(frame)
            if self._acks_seen.get(cmd, 0) < c.drop_first_acks:
                self._acks_seen[cmd] = self._acks_seen.get(cmd, 0) + 1
                self.counts.acks_dropped += 1
                return []
            if r.random() < c.drop_acks:
                self.counts.acks_dropped += 1
                return []
            if r.random() < c.duplicate_acks:
                self.counts.acks_duplicated += 1
                return [frame, frame]
        return [frame]

    def _drop_until_disarm(self, direction: str, data: bytes, command: int) -> bool:
        if direction == "up":
            lost = _long_command(data) == command and not self._disarm_seen  # (sent only once armed)
            self.counts.commands_dropped += lost
            return lost
        if _is_ack(data) and _acked_command(data) == command and self._disarm_seen:
            self._ack_passed = True  # (this frame is not dropped: the only other rules are for ACKs)
            return False
        armed = _heartbeat_armed(data)
        if armed is None:
            return False
        self._armed_seen = self._armed_seen or armed
        self._disarm_seen = self._disarm_seen or (self._armed_seen and not armed)
        lost = self._disarm_seen and not armed and not self._ack_passed
        self.counts.heartbeats_dropped += lost
        return lost

    def _run(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= self._next_stall:
                self._stall_until = now + self.chaos.stall_s
                self._next_stall = now + self.chaos.stall_every_s
                self.counts.stalls += 1
            if self._stalled and now >= self._stall_until:
                queued, self._stalled = self._stalled, []
                for s, data, to in queued:
                    self._send(s, data, to)
            readable, _, _ = select.select([self.sock, self.up], [], [], 0.01)
            for s in readable:
                try:
                    data, addr = s.recvfrom(65535)
                except OSError:
                    continue
                if s is self.sock:
                    self.client = addr
                self._forward("up" if s is self.sock else "down", data)
