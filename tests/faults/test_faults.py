"""What real fleets meet, on purpose: a lossy radio, a router that dies, a frozen robot, a robot
restarted, a flooding member, strangers on the ports, lost and repeated command ACKs, a robot killed
mid-write. Each case says what a user expects and measures it (printed: `pytest -m faults -s`; the
table in docs/security.md). Every case ends the same way: no contact, no false or duplicate capture,
and the mission completes (or, where the fault makes that impossible, every vehicle is safe)."""

from __future__ import annotations

import os
import random
import signal
import socket
import time

import pytest
import zenoh
from pymavlink.dialects.v20 import ardupilotmega as mav

import swarmctl.credentials as credentials
from simulated_vehicles.autopilot import CopterMode
from swarmctl.protocol import access, keys
from swarmctl.protocol.mission_log import LogRecord
from swarmctl.protocol.state import SearchMode, StateRecord, encode
from swarmctl.runtime.mission_log import MissionLog, read_log
from swarmctl.runtime.zenoh_link import session_config
from tests.faults.chaos import Chaos
from tests.faults.swarm import MiniSwarm, wait_deciding

MISSION_S = 240.0  # wall bound of a broken run; a healthy mission takes well under a minute


def _finish(sw: MiniSwarm, case: str, **measured: object) -> dict:
    """The common end: the mission completes (the truth confirms every target); no contact; no false
    capture. Measured too: how many robots claimed each capture (the alliance's members may each
    reach the standard; a robot that claims a target the swarm had captured long before did not hear)."""
    assert sw.run_until(lambda: sw.completed, MISSION_S), f"{case}: the mission did not complete"
    assert sw.contacts == 0, f"{case}: {sw.contacts} contacts"
    assert int(sw.ref.book.false_captures[0]) == 0
    codes = sw.stop_robots()
    stops = sw.stops()
    claims = [e for i in range(sw.n) for e in sw.log(i) if e.event == "capture"]
    first = min((e.step for e in claims), default=None)
    late = [e for e in claims if first is not None and e.step - first > 5]  # claimed 5+ steps after the first
    measured = {"capture_claims": len(claims), "late_claims": len(late), **measured}
    out = {"case": case, "completed": True, "contacts": sw.contacts, "exit_codes": sorted(set(codes.values())),
           "missed_samples": sum(s["missed_samples"] for s in stops.values()),
           "decide_ms_max": max(s["decide_ms_max"] for s in stops.values()), **measured}  # fmt: skip
    print(f"\nFAULT {out}")
    return out


@pytest.fixture
def swarm_factory(tmp_path):
    made: list[MiniSwarm] = []

    def make(**kw: object) -> MiniSwarm:
        sw = MiniSwarm(tmp_path / f"s{len(made)}", **kw)  # type: ignore[arg-type]
        made.append(sw)
        return sw

    yield make
    for sw in made:
        sw.close()


def test_a_lossy_reordering_duplicating_stalling_radio_link_is_flown_through(swarm_factory):
    """20 % loss, 5 % duplicates, 5 % reordered, a 500 ms stall every 5 s, on two robots' links.
    A command and its ACK both cross the link, so a try fails a third of the time (more during a
    stall): the robots get command_tries = 10 (as a lossy radio calls for; 5 by default, which gave
    up once in CI: 5 tries lost in a row at ~0.6 % per command, times the take-off's commands)."""
    radio = Chaos(loss=0.2, duplicate=0.05, reorder=0.05, stall_every_s=5.0, stall_s=0.5, seed=7)
    sw = swarm_factory(chaos={0: radio, 1: Chaos(**{**radio.__dict__, "seed": 8})}, speedup=2.0, command_tries=10)
    wait_deciding(sw)
    out = _finish(sw, "lossy radio")
    px = sw.proxies[0].counts
    stops = sw.stops()
    assert px.dropped > 0 and px.stalls > 0 and px.reordered > 0 and px.duplicated > 0
    assert stops[0]["mavlink"]["signing"]["replayed"] > 0  # the duplicates, refused by signing
    print(f"FAULT lossy radio: proxy 0 {px}; robot 0 retried {stops[0]['mavlink']['commands_retried']} commands, "
          f"{stops[0]['missed_samples']} missed steps of {stops[0]['steps']}; {out}")  # fmt: skip


def test_the_router_killed_and_restarted_mid_mission_is_survived(swarm_factory):
    sw = swarm_factory()
    wait_deciding(sw)
    sw.router.send_signal(signal.SIGKILL)
    sw.router.communicate()
    killed = time.time()
    time.sleep(3.0)
    sw.router = sw.start_router()
    restarted = time.time()

    def heard_again() -> bool:  # every robot hears a neighbour again after the restart
        return all(any(e.event == "neighbours" and e.t_wall > restarted and e["ids"] for e in sw.log(i))
                   or any(e.event == "neighbour_back" and e.t_wall > restarted for e in sw.log(i))
                   for i in range(sw.n))  # fmt: skip

    assert sw.run_until(heard_again, 60), "robots did not hear each other after the router came back"
    rejoin_s = max(min([e.t_wall for e in sw.log(i) if e.t_wall > restarted and e.event in ("neighbours",
                   "neighbour_back", "peer_joined")] or [restarted]) for i in range(sw.n)) - restarted  # fmt: skip
    assert all(p.poll() is None for p in sw.robots.values())  # nobody gave up
    _finish(sw, "router killed and restarted", down_s=round(restarted - killed, 1), rejoined_s=round(rejoin_s, 1))


def test_a_robot_frozen_for_ten_seconds_fails_safe_and_flies_on_when_resumed(swarm_factory):
    sw = swarm_factory(speedup=2.0)
    wait_deciding(sw)
    ap = sw.host.vehicle(1)
    os.kill(sw.robots[1].pid, signal.SIGSTOP)
    frozen = time.time()
    assert sw.run_until(lambda: ap.mode != CopterMode.GUIDED, 30), "the vehicle did not fail safe"
    failsafe_after_s = time.time() - frozen
    time.sleep(max(0.0, 10.0 - failsafe_after_s))
    os.kill(sw.robots[1].pid, signal.SIGCONT)
    assert sw.run_until(lambda: "resumed" in sw.events(1) or "recover" in sw.events(1), 60)
    held = sum(e.event == "neighbour_lost" for i in (0, 2, 3) for e in sw.log(i) if e.t_wall >= frozen)
    _finish(sw, "robot SIGSTOPped 10 s", vehicle_failsafe_after_s=round(failsafe_after_s, 1),
            vehicle_mode_after=int(ap.mode), neighbours_holding=held)  # fmt: skip


def test_a_robot_restarted_with_the_same_id_takes_its_vehicle_back_and_its_log_goes_on(swarm_factory):
    sw = swarm_factory()
    wait_deciding(sw)
    before = len(sw.log(2))
    sw.robots[2].send_signal(signal.SIGKILL)
    sw.robots[2].communicate()
    sw.robots[2] = sw.start_robot(2)
    assert sw.run_until(lambda: sum(e == "start" for e in sw.events(2)) == 2 and sw.ref.latest_step.get(2, 0) > 0
                        and any(e == "airborne" or e == "resumed" for e in sw.events(2)[before:]), 90)  # fmt: skip
    log = sw.log(2)
    assert len(log) > before  # the new process appended; nothing the first wrote is gone
    _finish(sw, "robot restarted with the same id", records_before_kill=before)


def test_a_flooding_member_does_not_slow_the_others_control_loop(swarm_factory, tmp_path):
    # At speed-up 5, not the suite's 10: a step is then 200 ms of wall time, so a stall of the 2-core CI
    # machine itself (a clean-clone run saw one decision take 75 ms, and one sample missed, at 10x) is
    # not taken for the flood's effect; the flood is still ten times a robot's rate.
    sw = swarm_factory(speedup=5.0)
    wait_deciding(sw)
    # an authenticated member (robot 3's own login) gone wrong: ten times its rate, on its own key
    login = credentials.login(sw.tmp / f"{access.robot_user(3)}.toml", access.robot_user(3))
    rogue = zenoh.open(session_config("client", [sw.endpoint], login=login))
    rate_hz = 10 * sw.speedup  # ten messages per (vehicle) step: ten times a robot's rate
    duration_s, sent = 10.0, 0
    try:
        t0 = time.monotonic()
        while (elapsed := time.monotonic() - t0) < duration_s:
            for _ in range(int(elapsed * rate_hz) - sent):  # on schedule, whatever the referee costs
                rec = StateRecord(3, sw.ref.latest_step.get(0, 0), (480.0, 480.0), (0.0, 0.0), SearchMode.ROAMING,
                                  None, (None,), (None,), (None,), (None,), (0,), (False,))  # fmt: skip
                rogue.put(keys.state_key(sw.swarm, (1, 1), 3), encode(rec))
                sent += 1
            sw.referee()
            time.sleep(0.01)
    finally:
        rogue.close()
    out = _finish(sw, "10x flood from a member", flood_msgs=sent, flood_rate_hz=round(sent / duration_s, 1))
    assert out["missed_samples"] == 0  # every robot kept its control period: no step went undecided


def test_strangers_sending_to_vehicle_and_robot_ports_are_counted_and_dropped(swarm_factory):
    sw = swarm_factory()
    wait_deciding(sw)
    rng = random.Random(5)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    plain = mav.MAVLink(None, srcSystem=1, srcComponent=1)  # pretending to be vehicle 1, unsigned
    robot_addrs = [a for v in sw.host.host.vehicles for a in v.peers]  # where the robots listen
    sent = 0
    try:
        for _ in range(300):
            junk = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 80)))
            hb = mav.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(plain)
            pos = mav.MAVLink_global_position_int_message(1, 0, 0, 0, 0, 0, 0, 0, 0).pack(plain)
            for data in (junk, hb, pos):
                for k in range(sw.n):
                    s.sendto(data, ("127.0.0.1", sw.host.host.base_port + k))
                for addr in robot_addrs:
                    s.sendto(data, addr)
                sent += sw.n + len(robot_addrs)
            sw.referee()
            time.sleep(0.005)
    finally:
        s.close()
    counts = sw.host.host.signing_counts()
    assert counts["unsigned"] > 0
    out = _finish(sw, "strangers on the ports", datagrams=sent, vehicles_refused_unsigned=counts["unsigned"])
    stops = sw.stops()
    refused = sum(st["mavlink"]["signing"]["unsigned"] + st["mavlink"]["bad_data"] for st in stops.values())
    assert refused > 0
    print(f"FAULT strangers: robots refused {refused}; {out}")


def test_dropped_and_duplicated_command_acks_are_retried_and_ignored(swarm_factory):
    # robot 0 loses the first ACK of every command (a retry whatever the timing), then 30 % of the rest
    lossy = Chaos(drop_acks=0.3, drop_first_acks=1, seed=3)
    sw = swarm_factory(chaos={0: lossy, 1: Chaos(duplicate_acks=1.0, seed=4)}, speedup=2.0)
    wait_deciding(sw)
    out = _finish(sw, "ACKs dropped / duplicated", acks_dropped=sw.proxies[0].counts.acks_dropped,
                  acks_duplicated=sw.proxies[1].counts.acks_duplicated)  # fmt: skip
    stops = sw.stops()
    assert sw.proxies[0].counts.acks_dropped > 0 and stops[0]["mavlink"]["commands_retried"] > 0
    assert sw.proxies[1].counts.acks_duplicated > 0
    print(f"FAULT acks: robot 0 retried {stops[0]['mavlink']['commands_retried']}; {out}")


def test_a_take_off_lost_until_the_vehicle_disarmed_itself_is_armed_again_and_flown(swarm_factory):
    """The lossy-radio test's rare failure, made certain. Robot 0's NAV_TAKEOFFs are lost from its
    vehicle's arm until the vehicle disarms itself on the ground (DISARM_DELAY, 10 s), so the next is
    refused; the heartbeats that show the disarm are lost until that refusal has come (1 Hz heartbeats
    on a lossy link: the robot still believes it armed). The robot must arm again and fly; it used to
    wait for a climb that never came, then land and exit 1. The link is called lost only after 6 s
    (3 by default): the heartbeats' gap is 1-2 s here, and a loaded machine must not make it a loss."""
    take_off = mav.MAV_CMD_NAV_TAKEOFF
    sw = swarm_factory(chaos={0: Chaos(drop_until_disarm=take_off, seed=5)}, speedup=2.0, command_tries=20,
                       vehicle_link_lost_after_s=6.0)  # fmt: skip
    wait_deciding(sw)
    px, log = sw.proxies[0].counts, sw.log(0)
    rearms = [e for e in log if e.event == "rearm"]
    assert px.commands_dropped >= 4 and px.heartbeats_dropped > 0
    assert not [e for e in log if e.event == "link_lost"]
    assert len(rearms) == 1 and rearms[0]["armed_s"] >= sw.sc.runtime.auto_disarm_s - 2.5, rearms
    out = _finish(sw, "take-off lost until auto-disarm", armed_s=rearms[0]["armed_s"],
                  takeoffs_dropped=px.commands_dropped, heartbeats_dropped=px.heartbeats_dropped)  # fmt: skip
    print(f"FAULT take-off lost: robot 0 re-armed after {rearms[0]['armed_s']} s armed; {out}")


def test_a_log_line_torn_by_sigkill_loses_no_earlier_record_and_the_next_writer_starts_clean(tmp_path):
    """The writer fsyncs every record; a process killed mid-line leaves half a line, which readers
    skip, and a robot restarted with the same id ends it before appending (else its first record
    would be glued to the torn one and lost)."""
    path = tmp_path / "robot_0.jsonl"
    pid = os.fork()
    if pid == 0:  # a writer killed in the middle of a line
        log = MissionLog(path)
        for k in range(50):
            log.write(LogRecord(float(k), "neighbours", k, {"ids": [k]}))
        fh = log._fh  # noqa: SLF001 (the writer's own handle: half a record, then death)
        assert fh is not None
        fh.write('{"t_wall": 50.0, "event": "neigh')
        fh.flush()
        os.kill(os.getpid(), signal.SIGKILL)
    os.waitpid(pid, 0)
    assert [r.step for r in read_log(path)] == list(range(50))  # all 50 survived; the torn one skipped
    again = MissionLog(path)
    again.write(LogRecord(60.0, "start", None, {"v": 1, "robot": 0}))
    again.close()
    recs = read_log(path)
    assert len(recs) == 51 and recs[-1].event == "start"
