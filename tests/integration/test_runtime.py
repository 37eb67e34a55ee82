"""The distributed runtime for real: robot processes, real UDP MAVLink to the vehicle host, real
Zenoh on loopback through the embedded router, at speed-up 20."""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from swarmctl.config import SwarmConfig
from swarmctl.runtime.launch import launch
from swarmctl.runtime.mission_log import read_log

SMALL = SwarmConfig(robots=6, area_width_m=500.0, area_height_m=500.0, detect_range_m=120.0, targets=((260.0, 240.0),))


def _logs(d: Path) -> dict[int, list[dict]]:
    return {int(p.stem.split("_")[1]): read_log(p) for p in sorted(d.glob("robot_*.jsonl"))}


def _truth(d: Path) -> list[dict]:
    return [json.loads(line) for line in (d / "truth.jsonl").read_text().splitlines() if line]


def test_a_six_robot_one_target_launch_completes_and_the_truth_confirms_the_capture(tmp_path):
    out = launch(SMALL, 2, 20.0, tmp_path, progress=False)
    assert out["completed"] and out["targets_captured"] == 1 and out["false_captures"] == 0
    assert out["robots"] == 6 and 0 < out["capture_steps"][0] == out["steps"] < SMALL.max_steps
    assert out["first_detection_step"] is not None and out["first_detection_step"] <= out["steps"]
    assert out["path_length_mean"] <= 5.0 * (out["steps"] + 3)  # within Vmax x steps (+ release slack)
    logs = _logs(tmp_path)
    assert sorted(logs) == list(range(6))
    for rid, events in logs.items():
        kinds = [e["event"] for e in events]
        assert kinds[0] == "start" and "airborne" in kinds and kinds[-1] == "stop", rid
    captures = [e for ev in logs.values() for e in ev if e["event"] == "capture"]
    assert captures and captures[0]["target"] == 0
    assert any(e["event"] == "join" for ev in logs.values() for e in ev)
    assert all(e.get("bad_messages", 0) == 0 for ev in logs.values() for e in ev if e["event"] == "stop")


def test_a_robot_beyond_rcom_is_never_heard(tmp_path):
    cfg = SMALL.replace(
        comm_range_m=60.0, apf_r1_m=55.0, apf_r2_m=50.0, apf_r3_m=30.0, targets=((450.0, 450.0),), max_steps=120
    )
    launch(cfg, 5, 20.0, tmp_path, progress=False)
    truth = {r["seq"]: r for r in _truth(tmp_path) if r["kind"] == "sample"}
    heard_pairs = checked = beyond = 0
    for rid, events in _logs(tmp_path).items():
        heard: set[int] = set()
        steps = sorted(truth)
        hist = {e["step"]: set(e["ids"]) for e in events if e["event"] == "neighbours"}
        for seq in steps:
            heard = hist.get(seq, heard)
            if seq < min(hist, default=10**9):
                continue
            pos = truth[seq]["pos_m"]
            for other in range(cfg.robots):
                if other == rid:
                    continue
                d = math.dist(pos[rid][:2], pos[other][:2])
                checked += 1
                if d > cfg.comm_range_m + 2 * cfg.vmax_mps * 3:  # beyond Rcom even allowing message age
                    beyond += 1
                    assert other not in heard, (rid, other, seq, d)
                if other in heard:
                    heard_pairs += 1
    assert beyond > 100 and heard_pairs > 0 and checked > 0  # the test saw both cases


def test_a_killed_robot_drops_out_of_its_neighbours_tables_and_the_alliance_carries_on(tmp_path):
    result: dict = {}
    th = threading.Thread(target=lambda: result.update(launch(SMALL, 2, 20.0, tmp_path, progress=False)))
    th.start()
    victim, killed_at = None, None
    end = time.monotonic() + 60
    while time.monotonic() < end and victim is None:
        time.sleep(0.1)
        for rid, events in _logs(tmp_path).items() if tmp_path.exists() else ():
            if any(e["event"] == "join" for e in events):
                pid = next(e["pid"] for e in events if e["event"] == "start")
                os.kill(pid, signal.SIGKILL)
                victim, killed_at = rid, time.time()
                break
    th.join(timeout=120)
    assert victim is not None, "no robot ever joined an alliance"
    logs = _logs(tmp_path)
    left = [
        (rid, e)
        for rid, ev in logs.items()
        if rid != victim
        for e in ev
        if e["event"] == "peer_left" and e["peer"] == victim
    ]
    assert len(left) >= 3  # the other robots saw its liveliness token go
    assert all(e["t_wall"] - killed_at < 2.0 for _, e in left)
    assert result["completed"]  # the rest of the alliance captured the target
    # the killed robot's log is intact up to its last event: every line parses, none after the kill
    raw = (tmp_path / f"robot_{victim}.jsonl").read_text().splitlines()
    assert raw and all(json.loads(line) for line in raw)
    events = logs[victim]
    assert events[-1]["event"] != "stop" and events[-1]["t_wall"] <= killed_at + 0.01
    assert any(e["event"] == "join" for e in events)


def _run_cli(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "swarmctl.cli", *args], capture_output=True, text=True, timeout=timeout
    )


def test_bad_scenario_files_give_one_clear_error_line(tmp_path):
    bad = tmp_path / "bad.toml"
    for text, needle in (
        ("robots = -3\n", "robots must be >= 1"),
        ("nonsense = 1\n", "unknown scenario key"),
        ("robots = [\n", "not valid TOML"),
    ):
        bad.write_text(text)
        r = _run_cli("launch", "--scenario", str(bad), "--no-progress")
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and needle in lines[0], r.stderr


def test_busy_ports_give_one_clear_error_line(tmp_path):
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    busy = s.getsockname()[1]
    u = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    u.bind(("127.0.0.1", 0))
    ubusy = u.getsockname()[1]
    try:
        r = _run_cli("launch", "--zenoh-port", str(busy), "--no-progress", "--log-dir", str(tmp_path))
        assert r.returncode == 2 and r.stderr.strip().splitlines() == [
            f"swarmctl: error: TCP port {busy} for the Zenoh router is not available: Address already in use"
        ]
        r = _run_cli(
            "launch", "--robots", "2", "--base-port", str(ubusy - 1), "--no-progress", "--log-dir", str(tmp_path)
        )
        assert r.returncode == 2 and r.stderr.strip().splitlines() == [
            f"swarmctl: error: UDP port {ubusy} for vehicle 1 is not available: Address already in use"
        ]
    finally:
        s.close()
        u.close()


def test_ctrl_c_stops_every_child_within_five_seconds(tmp_path):
    p = subprocess.Popen(
        [sys.executable, "-m", "swarmctl.cli", "launch", "--robots", "4", "--no-progress", "--log-dir", str(tmp_path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    end = time.monotonic() + 60
    while time.monotonic() < end and len(list(tmp_path.glob("robot_*.jsonl"))) < 4:
        time.sleep(0.2)
    time.sleep(1.0)
    pids = [next(e["pid"] for e in read_log(f) if e["event"] == "start") for f in tmp_path.glob("robot_*.jsonl")]
    t0 = time.monotonic()
    p.send_signal(signal.SIGINT)
    p.communicate(timeout=10)
    assert time.monotonic() - t0 < 5.0
    assert p.returncode == 130
    time.sleep(0.2)
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


@contextlib.contextmanager
def _lone_robot(tmp_path: Path):
    """One robot process flying one in-process vehicle (speed-up 10) through an embedded router."""
    from swarmctl.netutil import free_tcp_port
    from swarmctl.runtime.launch import write_scenario
    from swarmctl.runtime.zenoh_link import open_router
    from tests.integration.conftest import start_host, stop_host

    cfg = SMALL.replace(robots=1, targets=((480.0, 480.0),))
    scenario = tmp_path / "scenario.toml"
    write_scenario(cfg, scenario)
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = open_router(endpoint)
    rh = start_host(cfg, count=1, speedup=10.0)
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "swarmctl.cli",
            "robot",
            "--id",
            "0",
            "--vehicle",
            f"udpout:127.0.0.1:{rh.host.base_port}",
            "--zenoh",
            endpoint,
            "--scenario",
            str(scenario),
            "--log-dir",
            str(tmp_path),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        yield rh, p
    finally:
        if p.poll() is None:
            os.kill(p.pid, signal.SIGCONT)
            p.kill()
        stop_host(rh)
        router.close()


def _wait(cond, timeout_s: float) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and not cond():
        time.sleep(0.05)


def test_a_robot_holds_through_a_vehicle_link_loss_and_resumes_when_the_vehicle_returns(tmp_path):
    with _lone_robot(tmp_path) as (rh, p):
        ap = rh.vehicle(0)
        _wait(lambda: ap.last_velocity_setpoint_s > 5.0 + ap.armed_at_s, 30)
        assert ap.vel_target is not None  # searching: streaming velocity setpoints
        rh.host.stop()  # the vehicle falls silent (its clock stops with it)
        rh.thread.join(timeout=5)
        paused_at = ap.last_velocity_setpoint_s
        time.sleep(4.0)  # > 3 s: the robot must notice
        rh.thread = threading.Thread(target=rh.host.run, daemon=True)
        rh.thread.start()
        _wait(lambda: ap.last_velocity_setpoint_s > paused_at + 2.0, 10)
        assert ap.last_velocity_setpoint_s > paused_at + 2.0  # commanding again after the outage
        assert ap.mode == 4 and ap.armed and not ap.failsafe_active
        p.send_signal(signal.SIGINT)
        p.communicate(timeout=10)
        assert p.returncode == 0
    events = read_log(tmp_path / "robot_0.jsonl")
    kinds = [e["event"] for e in events]
    assert "link_lost" in kinds and kinds.index("link_lost") > kinds.index("airborne")
    assert events[-1]["event"] == "stop" and events[-1]["mavlink"]["link_losses"] == 1


def test_a_robot_takes_off_again_after_its_vehicles_controller_loss_failsafe_landed_it(tmp_path):
    with _lone_robot(tmp_path) as (rh, p):
        ap = rh.vehicle(0)
        _wait(lambda: ap.vel_target is not None, 30)
        os.kill(p.pid, signal.SIGSTOP)  # the controller freezes: no heartbeat for > 5 s of vehicle time
        _wait(lambda: ap.failsafe_active, 5)
        assert ap.failsafe_active and ap.mode == 9  # FS_GCS_ENABLE = 5: land
        os.kill(p.pid, signal.SIGCONT)
        _wait(lambda: ap.mode == 4 and ap.landed_state == 2 and ap.vel_target is not None, 30)
        assert ap.mode == 4 and ap.armed and ap.landed_state == 2 and ap.vel_target is not None
        p.send_signal(signal.SIGINT)
        p.communicate(timeout=10)
    kinds = [e["event"] for e in read_log(tmp_path / "robot_0.jsonl")]
    assert "recover" in kinds and "resumed" in kinds


def test_a_robot_yields_when_an_operator_takes_over_its_vehicle_and_never_overrides_the_hold(tmp_path):
    from pymavlink.dialects.v20 import ardupilotmega as mav

    from tests.mavclient import MavClient

    with _lone_robot(tmp_path) as (rh, p):
        ap = rh.vehicle(0)
        _wait(lambda: ap.vel_target is not None, 30)
        operator = MavClient(rh.host.base_port, sysid=255)
        assert operator.set_mode(17) == mav.MAV_RESULT_ACCEPTED  # hold-all: BRAKE
        operator.pump(2.0)  # 20 s of vehicle time, reading the stream as a ground station does
        assert ap.mode == 17 and ap.vel_target is None  # still holding: the robot did not take it back
        assert operator.set_mode(4) == mav.MAV_RESULT_ACCEPTED  # handed back to the swarm
        _wait(lambda: ap.vel_target is not None, 10)
        assert ap.vel_target is not None
        operator.close()
        p.send_signal(signal.SIGINT)
        p.communicate(timeout=10)
    kinds = [e["event"] for e in read_log(tmp_path / "robot_0.jsonl")]
    assert "operator_override" in kinds and "recover" not in kinds
