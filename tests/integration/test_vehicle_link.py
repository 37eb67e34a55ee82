"""A robot's MAVLink link on real UDP sockets: `wait` says whether anything arrived (the robot's loop
reads the link only then), and a frame it sends is signed with the time it leaves, however long the
link was not read."""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator
from contextlib import contextmanager

from pymavlink.dialects.v20 import ardupilotmega as mav

from swarmctl.runtime.mavlink_link import VehicleLink
from swarmctl.runtime.mavlink_signing import sign_outgoing, timestamp_now

KEY = bytes(range(32))
SYSID = 3


@contextmanager
def _link_and_vehicle() -> Iterator[tuple[VehicleLink, socket.socket]]:
    """A signed link (udpout, as `launch` gives its robots) and the vehicle's socket it speaks to."""
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    vehicle.settimeout(5.0)
    link = VehicleLink(f"udpout:127.0.0.1:{vehicle.getsockname()[1]}", sysid=SYSID, signing_key=KEY)
    try:
        yield link, vehicle
    finally:
        vehicle.close()
        link.close()


def _heartbeat() -> bytes:
    enc = mav.MAVLink(None, srcSystem=SYSID, srcComponent=1)
    sign_outgoing(enc, KEY)
    return bytes(enc.heartbeat_encode(2, 3, 1, 4, 4).pack(enc))


def test_wait_says_whether_a_datagram_arrived():
    with _link_and_vehicle() as (link, vehicle):
        link.send_heartbeat()  # udpout speaks first: the vehicle learns where the robot is
        _, robot = vehicle.recvfrom(1024)
        assert link.wait(0.01) is False
        assert link.poll() == []
        vehicle.sendto(_heartbeat(), robot)
        assert link.wait(5.0) is True
        assert len(link.poll()) == 1
        assert link.wait(0.0) is False  # drained: nothing left for the next pass


def test_a_frame_is_signed_with_the_time_it_leaves_however_long_the_link_was_not_read():
    """The robot's loop reads the link only when something arrived; its frames' signing timestamps
    must still keep up with real time (pymavlink adds only 10 us a frame), or a receiver that first
    hears a quiet robot later would take its frames for stale ones."""
    with _link_and_vehicle() as (link, vehicle):
        time.sleep(0.3)  # not read, nothing sent
        before = timestamp_now()
        link.send_heartbeat()
        frame, _ = vehicle.recvfrom(1024)
        assert frame[2] & mav.MAVLINK_IFLAG_SIGNED
        sent_at = int.from_bytes(frame[-12:-6], "little")  # the signing block's 48-bit timestamp
        assert sent_at >= before
