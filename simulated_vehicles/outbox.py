"""The vehicle host's outgoing datagrams: MAVLink frames queued per (socket, address) during one pass of
the host's loop, then sent as datagrams of frames back to back.

Why: one `sendto` per frame was over a quarter of the host's CPU (docs/results.md, "One datagram per
address"). MAVLink over UDP allows several frames in a datagram (3DR Solo's link bundled them;
pymavlink's mavutil, and so the robots, MAVProxy and MAVSDK, parse every frame of a packet:
mavlink/mavlink#476, #485). A datagram holds at most MAX_DATAGRAM_BYTES, under a 1500-byte Ethernet
MTU less IP and UDP headers, so that nothing fragments on the way to another host.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Protocol

MAX_DATAGRAM_BYTES = 1400  # a MAVLink 2 frame is at most 280 bytes, so every frame fits

Address = tuple[str, int]


class Sender(Protocol):
    """What the outbox sends through: a UDP socket."""

    def sendto(self, data: bytes, address: Address, /) -> int: ...


def pack(frames: Iterable[bytes], max_bytes: int = MAX_DATAGRAM_BYTES) -> list[bytes]:
    """The frames, in order, as datagrams of at most `max_bytes` (a frame longer than that alone)."""
    out: list[bytes] = []
    buf = bytearray()
    for f in frames:
        if buf and len(buf) + len(f) > max_bytes:
            out.append(bytes(buf))
            buf.clear()
        buf += f
    if buf:
        out.append(bytes(buf))
    return out


class Outbox:
    """Frames waiting for the end of the loop pass, per socket and address, in the order queued."""

    def __init__(self, max_bytes: int = MAX_DATAGRAM_BYTES) -> None:
        self.max_bytes = max_bytes
        self._queued: dict[tuple[Sender, Address], list[bytes]] = {}

    def put(self, sock: Sender, addr: Address, frame: bytes) -> None:
        self._queued.setdefault((sock, addr), []).append(frame)

    def flush(self) -> tuple[int, int]:
        """Send everything queued: (datagrams sent, datagrams that failed). A failed send (a full
        buffer, no route to the host) is dropped, as a radio would drop it."""
        if not self._queued:
            return 0, 0
        queued, self._queued = self._queued, {}
        sent = failed = 0
        for (sock, addr), frames in queued.items():
            for datagram in pack(frames, self.max_bytes):
                try:
                    sock.sendto(datagram, addr)
                    sent += 1
                except OSError:
                    failed += 1
        return sent, failed
