"""A simulated autopilot's stream schedule (a heap of due streams) sends what a scan of every stream
at every tick sends, in the same order, through interval changes, streams turned off and on, and a
builder that raises (simulated_vehicles/autopilot.py)."""

from __future__ import annotations

import random
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from simulated_vehicles import autopilot
from simulated_vehicles.autopilot import Autopilot
from swarmctl.geo import Home

TICK_S = 0.05


class Tagged:
    def __init__(self, msg_id: int) -> None:
        self.msg_id = msg_id


def vehicle(sysid: int) -> Autopilot:
    streams = {mid: (lambda ap, mid=mid: Tagged(mid)) for mid in autopilot.STREAMABLE}
    return Autopilot(sysid=sysid, home=Home(47.0, 8.0, 400.0), home_x_m=0.0, home_y_m=0.0, streams=streams)


def scan(ap: Autopilot, due_s: dict[int, float], now_s: float) -> list[int]:
    """The schedule as a scan (the code before the heap): every stream, every tick."""
    out = []
    for msg_id, interval in ap.intervals_s.items():
        if interval is None or msg_id == mav.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT:
            continue
        due = due_s.get(msg_id)
        if due is None:
            due = due_s[msg_id] = now_s + interval * autopilot._stream_phase(ap.sysid, msg_id)
        if now_s + 1e-9 >= due:
            out.append(msg_id)
            due_s[msg_id] = now_s + interval
    return out


class Cmd:
    command = mav.MAV_CMD_SET_MESSAGE_INTERVAL

    def __init__(self, msg_id: int, interval_us: float) -> None:
        self.param1, self.param2 = msg_id, interval_us


def test_the_heap_sends_what_a_scan_sends_in_the_same_order_through_interval_changes():
    rng = random.Random(7)
    aps = [vehicle(k) for k in (1, 2, 3, 7)]
    ref_due: list[dict[int, float]] = [{} for _ in aps]
    ids = sorted(autopilot.STREAMABLE)
    sent = 0
    for tick in range(1, 6001):
        now_s = tick * TICK_S
        for ap, due in zip(aps, ref_due, strict=True):
            if rng.random() < 0.01:  # a SET_MESSAGE_INTERVAL: off, default, or a rate
                interval_us = rng.choice([-1.0, 0.0, 50_000.0, 130_000.0, 2_000_000.0])
                ap._link = None
                assert ap._cmd_message_interval(Cmd(rng.choice(ids), interval_us)) == mav.MAV_RESULT_ACCEPTED
            want = scan(ap, due, now_s)
            ap.emit_due_streams(now_s)
            got = [m.msg_id for m in ap.take_outbox() if isinstance(m, Tagged)]
            assert got == want, (tick, ap.sysid)
            sent += len(got)
    assert sent > 50_000  # the default streams, over 300 s of four vehicles, were all on the way


def test_a_builder_that_raises_loses_one_message_not_its_stream():
    ap = vehicle(1)
    calls = {"n": 0}

    def flaky(_: Any) -> Tagged:
        calls["n"] += 1
        if calls["n"] == 2:
            raise RuntimeError("builder failed")
        return Tagged(mav.MAVLINK_MSG_ID_HEARTBEAT)

    ap.streams = {**ap.streams, mav.MAVLINK_MSG_ID_HEARTBEAT: flaky}
    beats = 0
    failed = 0
    for tick in range(1, 201):  # 10 s: a 1 Hz heartbeat is due ten times
        try:
            ap.emit_due_streams(tick * TICK_S)
        except RuntimeError:
            failed += 1
        beats += sum(isinstance(m, Tagged) and m.msg_id == mav.MAVLINK_MSG_ID_HEARTBEAT for m in ap.take_outbox())
    assert failed == 1
    assert beats == 9


def test_turning_every_stream_off_leaves_nothing_due():
    ap = vehicle(1)
    for msg_id in list(ap.intervals_s):
        ap.set_interval(msg_id, None)
    ap.emit_due_streams(1.0)
    assert ap.take_outbox() == []
    assert ap._schedule == []  # nothing will ever be due


@pytest.mark.parametrize("interval_s", [0.02, 0.25, 1.0])
def test_a_stream_set_by_set_interval_comes_at_its_rate(interval_s):
    ap = vehicle(1)
    for msg_id in list(ap.intervals_s):
        ap.set_interval(msg_id, None)
    ap.set_interval(mav.MAVLINK_MSG_ID_ATTITUDE, interval_s)
    n = 0
    for tick in range(1, 201):
        ap.emit_due_streams(tick * TICK_S)
        n += len(ap.take_outbox())
    assert n == pytest.approx(10.0 / max(interval_s, TICK_S), abs=1)  # at most one a tick
