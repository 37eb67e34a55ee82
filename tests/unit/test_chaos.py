"""The chaos proxy's frame splitter (tests/faults/chaos.py): its rules for particular messages act on
each MAVLink frame of a datagram, so it must cut datagrams where the frames end, signed or not,
MAVLink 1 or 2. (The proxy forwarding what is left: tests/faults/test_chaos_proxy.py.)"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mav

from swarmctl.runtime.mavlink_signing import sign_outgoing
from tests.faults.chaos import frames


def _frames(signed: bool) -> list[bytes]:
    enc = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    if signed:
        sign_outgoing(enc, bytes(range(32)))
    return [
        mav.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(enc),
        mav.MAVLink_command_ack_message(22, 0).pack(enc),
        mav.MAVLink_statustext_message(6, b"a text of some length").pack(enc),
    ]


def test_a_datagram_of_frames_is_cut_where_each_frame_ends_signed_or_not():
    for signed in (False, True):
        parts = _frames(signed)
        assert frames(b"".join(parts)) == parts


def test_mavlink1_frames_and_trailing_garbage_go_on_as_they_came():
    v1 = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    v1.WIRE_PROTOCOL_VERSION = "1.0"
    one = mav.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(v1, force_mavlink1=True)
    assert one[0] == mav.PROTOCOL_MARKER_V1
    two = _frames(False)[0]
    assert frames(one + two) == [one, two]
    assert frames(two + b"\x00junk") == [two, b"\x00junk"]
    assert frames(two + two[:5]) == [two, two[:5]]  # a frame cut short
    assert frames(b"") == []
