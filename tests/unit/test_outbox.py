"""The vehicle host's outbox (simulated_vehicles/outbox.py): a loop pass's frames for one address leave
in as few datagrams as MAX_DATAGRAM_BYTES allows, in order, each frame whole; a failed send is
counted and dropped."""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from simulated_vehicles.outbox import MAX_DATAGRAM_BYTES, Outbox, pack


class FakeSocket:
    """Records what is sent; fails every send to `refuse` (as the kernel fails one with no route)."""

    def __init__(self, refuse: tuple[str, int] | None = None) -> None:
        self.sent: list[tuple[bytes, Any]] = []
        self.refuse = refuse

    def sendto(self, data: bytes, addr: tuple[str, int], /) -> int:
        if addr == self.refuse:
            raise ConnectionRefusedError
        self.sent.append((bytes(data), addr))
        return len(data)


def _frames(n: int) -> list[bytes]:
    enc = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    return [mav.MAVLink_global_position_int_message(k, 1, 2, 3, 4, 5, 6, 7, 8).pack(enc) for k in range(n)]


def test_frames_are_packed_in_order_into_as_few_datagrams_as_the_size_allows():
    frames = _frames(100)  # 40 bytes each: 35 to a datagram
    out = pack(frames)
    assert b"".join(out) == b"".join(frames)
    assert all(len(d) <= MAX_DATAGRAM_BYTES for d in out)
    per = MAX_DATAGRAM_BYTES // len(frames[0])
    assert [len(d) // len(frames[0]) for d in out] == [per, per, 100 - 2 * per]
    assert pack([]) == [] and pack(frames[:1]) == frames[:1]
    big = bytes(300)  # longer than a cap of 100: sent alone, not dropped nor cut
    assert pack([b"ab", big, b"cd"], max_bytes=100) == [b"ab", big, b"cd"]


def test_a_pass_sends_one_datagram_per_address_and_counts_failed_sends():
    a, b, gone = ("127.0.0.1", 1), ("127.0.0.1", 2), ("127.0.0.1", 3)
    s = FakeSocket(refuse=gone)
    box = Outbox()
    fa, fb = _frames(3), _frames(2)
    for f in fa:
        box.put(s, a, f)
    for f in fb:
        box.put(s, b, f)
    box.put(s, gone, fa[0])
    assert box.flush() == (2, 1)
    assert sorted(s.sent, key=lambda x: x[1]) == [(b"".join(fa), a), (b"".join(fb), b)]
    assert box.flush() == (0, 0)  # nothing queued twice
