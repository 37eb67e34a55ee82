"""The chaos proxy itself (tests/faults/chaos.py) on loopback: a rule for one message takes that frame
out of its datagram, and what is left goes on whole, as the vehicle host packed it."""

from __future__ import annotations

import socket

from pymavlink.dialects.v20 import ardupilotmega as mav

from tests.faults.chaos import Chaos, ChaosProxy


def test_an_ack_among_heartbeats_is_dropped_and_the_rest_of_its_datagram_goes_on_whole():
    enc = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    hb = mav.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(enc)
    ack = mav.MAVLink_command_ack_message(22, 0).pack(enc)
    text = mav.MAVLink_statustext_message(6, b"a text of some length").pack(enc)
    robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    robot.bind(("127.0.0.1", 0))
    robot.settimeout(5.0)  # a bound for a broken run only: each datagram is sent before its recv
    proxy = ChaosProxy(("127.0.0.1", 9), Chaos(drop_first_acks=2))
    try:
        proxy.client = robot.getsockname()
        proxy._forward("down", hb + ack + text)  # the proxy's own loop does this for what it reads
        assert robot.recv(65535) == hb + text
        proxy._forward("down", ack)  # the command's second ACK, alone: dropped, and no empty datagram sent
        proxy._forward("down", ack)  # the third passes
        assert robot.recv(65535) == ack  # (the next datagram: nothing came between)
        assert proxy.counts.acks_dropped == 2 and proxy.counts.forwarded == 2
    finally:
        proxy.close()
        robot.close()
