"""The distributed runtime for real: robot processes, real UDP MAVLink to the vehicle host, real
Zenoh on loopback through the embedded router, at speed-up 20."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from simulated_vehicles.launch import LaunchOptions, launch
from swarmctl.config import robot_file_text, scenario_text
from swarmctl.netutil import free_tcp_port
from swarmctl.protocol.ardupilot import CopterMode
from swarmctl.protocol.mavlink import CommandResult
from swarmctl.runtime.mission_log import read_log
from swarmctl.runtime.zenoh_link import open_router
from tests.fixtures import (
    LAUNCH_SPEEDUP,
    SMALL_LAUNCH,
    RunningHost,
    launch_in_thread,
    robot_logs,
    start_host,
    stop_host,
    truth_lines,
    wait_for,
)
from tests.mavclient import MavClient


def _opts(run_dir: Path, seed: int, **kw) -> LaunchOptions:
    return LaunchOptions(seed=seed, speedup=LAUNCH_SPEEDUP, run_dir=run_dir, progress=False, **kw)


def test_a_six_robot_one_target_launch_completes_and_the_truth_confirms_the_capture(tmp_path):
    out = launch(SMALL_LAUNCH, _opts(tmp_path, 2))
    assert out["completed"] and out["targets_captured"] == 1 and out["false_captures"] == 0
    assert out["robots"] == 6 and 0 < out["capture_steps"][0] == out["steps"] < SMALL_LAUNCH.world.max_steps
    assert out["first_detection_step"] is not None and out["first_detection_step"] <= out["steps"]
    assert out["path_length_mean"] <= 5.0 * (out["steps"] + 3)  # within Vmax x steps (+ release slack)
    logs = robot_logs(tmp_path)
    assert sorted(logs) == list(range(6))
    for rid, events in logs.items():
        kinds = [e.event for e in events]
        assert kinds[0] == "start" and "airborne" in kinds and kinds[-1] == "stop", rid
        assert events[0]["v"] == 1 and events[-1]["exit"] == 0
    captures = [e for ev in logs.values() for e in ev if e.event == "capture"]
    assert captures and captures[0]["target"] == 0
    assert any(e.event == "join" for ev in logs.values() for e in ev)
    assert all(e["bad_messages"] == 0 for ev in logs.values() for e in ev if e.event == "stop")
    stops = [ev[-1] for ev in logs.values()]  # each robot's CPU, and the launch's figure made of them
    assert all(e["cpu_s"] > 0 for e in stops)
    per_step = 1000 * sum(e["cpu_s"] for e in stops) / sum(e["steps"] for e in stops)
    assert out["robots_cpu_ms_per_step"] == round(per_step, 2)


def test_a_robot_beyond_rcom_is_never_heard(tmp_path):
    cfg = SMALL_LAUNCH.replace(
        comm_range_m=60.0, apf_r1_m=55.0, apf_r2_m=50.0, apf_r3_m=30.0, targets=((450.0, 450.0),), max_steps=120
    )
    launch(cfg, _opts(tmp_path, 5))
    truth = {r["seq"]: r for r in truth_lines(tmp_path) if r["kind"] == "sample"}
    heard_pairs = checked = beyond = 0
    for rid, events in robot_logs(tmp_path).items():
        heard: set[int] = set()
        hist = {e.step: set(e["ids"]) for e in events if e.event == "neighbours"}
        for seq in sorted(truth):
            heard = hist.get(seq, heard)
            if seq < min(hist, default=10**9):
                continue
            pos = truth[seq]["pos_m"]
            for other in range(cfg.world.robots):
                if other == rid:
                    continue
                d = math.dist(pos[rid][:2], pos[other][:2])
                checked += 1
                if d > cfg.model.comm_range_m + 2 * cfg.world.vmax_mps * 3:  # beyond Rcom even allowing message age
                    beyond += 1
                    assert other not in heard, (rid, other, seq, d)
                if other in heard:
                    heard_pairs += 1
    assert beyond > 100 and heard_pairs > 0 and checked > 0  # the test saw both cases


def _pids(run_dir: Path) -> dict[int, int]:
    return {rid: next(e["pid"] for e in ev if e.event == "start") for rid, ev in robot_logs(run_dir).items() if ev}


@pytest.mark.parametrize("fork", [True, False], ids=["forked", "own-interpreter"])
def test_a_robot_process_is_never_handed_the_worlds_ground_truth(tmp_path, fork):
    sc = SMALL_LAUNCH.replace(targets=((333.125, 222.375),), max_steps=300)
    with launch_in_thread(sc, dataclasses.replace(_opts(tmp_path, 4), fork_robots=fork)):
        assert wait_for(lambda: len(_pids(tmp_path)) == 6, 60)
        secrets = ("333.125", "222.375", str(tmp_path / "world"))
        for rid, pid in _pids(tmp_path).items():
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
            environ = Path(f"/proc/{pid}/environ").read_bytes().decode(errors="replace")
            opened = [os.readlink(f"/proc/{pid}/fd/{fd}") for fd in os.listdir(f"/proc/{pid}/fd")]
            for text in (cmdline, environ, *opened):
                assert not any(s in text for s in secrets), (rid, text)
            if fork:  # a child of the launch's fork server, which was told only where the robots live
                assert "simulated_vehicles.robot_forks" in cmdline and str(tmp_path / "robots") in cmdline
            else:
                assert "--config" in cmdline and str(tmp_path / "robots" / "robot.toml") in cmdline
        robot_file = (tmp_path / "robots" / "robot.toml").read_text()
        assert "[world]" not in robot_file and "333.125" not in robot_file and "targets" not in robot_file


def test_swarmctl_robot_refuses_a_scenario_file_in_one_line(tmp_path):
    f = tmp_path / "scenario.toml"
    f.write_text(scenario_text(SMALL_LAUNCH))
    r = _run_cli("robot", "--id", "0", "--vehicle", "udpout:127.0.0.1:9", "--config", str(f), timeout=60)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "may not be given the world's ground truth" in lines[0]


def test_a_killed_robot_drops_out_of_its_neighbours_tables_and_the_alliance_carries_on(tmp_path):
    result: dict = {}
    th = threading.Thread(target=lambda: result.update(launch(SMALL_LAUNCH, _opts(tmp_path, 2))))
    th.start()
    victim, killed_at = None, None
    end = time.monotonic() + 60
    while time.monotonic() < end and victim is None:
        time.sleep(0.1)
        for rid, events in robot_logs(tmp_path).items() if (tmp_path / "robots").exists() else ():
            if any(e.event == "join" for e in events):
                os.kill(next(e["pid"] for e in events if e.event == "start"), signal.SIGKILL)
                victim, killed_at = rid, time.time()
                break
    th.join(timeout=120)
    assert victim is not None, "no robot ever joined an alliance"
    logs = robot_logs(tmp_path)
    left = [(rid, e) for rid, ev in logs.items() if rid != victim for e in ev
            if e.event == "peer_left" and e["peer"] == victim]  # fmt: skip
    assert len(left) >= 3  # the other robots saw its liveliness token go
    assert all(e.t_wall - killed_at < 2.0 for _, e in left)
    assert result["completed"]  # the rest of the alliance captured the target
    # the killed robot's log is intact up to its last event: every line parses, none after the kill
    raw = (tmp_path / "robots" / f"robot_{victim}.jsonl").read_text().splitlines()
    assert raw and all(json.loads(line) for line in raw)
    events = logs[victim]
    assert events[-1].event != "stop" and events[-1].t_wall <= killed_at + 0.01
    assert any(e.event == "join" for e in events)


def _run_cli(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "swarmctl.cli", *args], capture_output=True, text=True, timeout=timeout
    )


def test_bad_scenario_files_give_one_clear_error_line(tmp_path):
    bad = tmp_path / "bad.toml"
    for text, needle in (
        ("[world]\nrobots = -3\n", "robots must be >= 1"),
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


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_ctrl_c_stops_every_child_within_five_seconds(tmp_path):
    p = subprocess.Popen(
        [sys.executable, "-m", "swarmctl.cli", "launch", "--robots", "4", "--no-progress", "--log-dir", str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert wait_for(lambda: len(_pids(tmp_path)) == 4, 60)
    pids = list(_pids(tmp_path).values())
    t0 = time.monotonic()
    p.send_signal(signal.SIGINT)
    p.communicate(timeout=10)
    assert time.monotonic() - t0 < 5.0
    assert p.returncode == 130
    assert not any(_alive(pid) for pid in pids)  # every child already gone when the launcher exits


@contextlib.contextmanager
def _lone_robot(tmp_path: Path) -> Iterator[tuple[RunningHost, subprocess.Popen]]:
    """One robot process flying one in-process vehicle (speed-up 10) through an embedded router."""
    sc = SMALL_LAUNCH.replace(robots=1, targets=((480.0, 480.0),))
    robot_file = tmp_path / "robot.toml"
    robot_file.write_text(robot_file_text(sc.robot_config(), sc.runtime))
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = open_router(endpoint)
    rh = start_host(sc.world, count=1, speedup=10.0)
    p = subprocess.Popen(
        [sys.executable, "-m", "swarmctl.cli", "robot", "--id", "0", "--vehicle",
         f"udpout:127.0.0.1:{rh.host.base_port}", "--zenoh", endpoint, "--config", str(robot_file),
         "--log-dir", str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        yield rh, p
    finally:
        if p.poll() is None:
            os.kill(p.pid, signal.SIGCONT)
            p.kill()
        stop_host(rh)
        router.close()


def _events(tmp_path: Path) -> list[str]:
    f = tmp_path / "robot_0.jsonl"
    return [e.event for e in read_log(f)] if f.exists() else []


def test_a_robot_holds_through_a_vehicle_link_loss_and_resumes_when_the_vehicle_returns(tmp_path):
    with _lone_robot(tmp_path) as (rh, p):
        ap = rh.vehicle(0)
        assert wait_for(lambda: ap.last_velocity_setpoint_s > 5.0 + ap.armed_at_s, 60)
        assert ap.vel_target is not None  # searching: streaming velocity setpoints
        rh.host.stop()  # the vehicle falls silent (its clock stops with it)
        rh.thread.join(timeout=5)
        paused_at = ap.last_velocity_setpoint_s
        assert wait_for(lambda: "link_lost" in _events(tmp_path), 30)  # the robot noticed, and holds
        rh.thread = threading.Thread(target=rh.host.run, daemon=True)
        rh.thread.start()
        assert wait_for(lambda: ap.last_velocity_setpoint_s > paused_at + 2.0, 30)  # commanding again
        assert ap.mode == CopterMode.GUIDED and ap.armed and not ap.failsafe_active
        p.send_signal(signal.SIGINT)
        p.communicate(timeout=20)
        assert p.returncode == 0
    events = read_log(tmp_path / "robot_0.jsonl")
    kinds = [e.event for e in events]
    assert "link_lost" in kinds and kinds.index("link_lost") > kinds.index("airborne")
    assert kinds.index("link_restored") > kinds.index("link_lost")
    assert events[-1].event == "stop" and events[-1]["mavlink"]["link_losses"] == 1


def test_a_robot_takes_off_again_after_its_vehicles_controller_loss_failsafe_landed_it(tmp_path):
    with _lone_robot(tmp_path) as (rh, p):
        ap = rh.vehicle(0)
        assert wait_for(lambda: ap.vel_target is not None, 60)
        os.kill(p.pid, signal.SIGSTOP)  # the controller freezes: no heartbeat for > 5 s of vehicle time
        assert wait_for(lambda: ap.failsafe_active, 30)
        assert ap.mode == CopterMode.LAND  # FS_GCS_ENABLE = 5: land
        os.kill(p.pid, signal.SIGCONT)
        assert wait_for(lambda: ap.mode == CopterMode.GUIDED and ap.landed_state == 2 and ap.vel_target is not None, 60)
        assert ap.armed
        p.send_signal(signal.SIGINT)
        p.communicate(timeout=20)
    kinds = _events(tmp_path)
    assert "recover" in kinds and "resumed" in kinds


def test_a_frozen_robots_vehicle_stops_on_the_guided_timeout_the_robot_set_long_before_the_failsafe(tmp_path):
    """A robot that stops deciding (here frozen; in practice a machine too slow for its swarm) must not
    leave its vehicle flying its last setpoint: it set GUID_TIMEOUT at take-off (setpoint_life_steps)."""
    rt = SMALL_LAUNCH.runtime
    life_s = rt.setpoint_life_steps * SMALL_LAUNCH.world.step_s
    with _lone_robot(tmp_path) as (rh, p):
        ap = rh.vehicle(0)
        assert wait_for(lambda: ap.vel_target is not None and ap.last_velocity_setpoint_s > ap.armed_at_s + 5, 60)
        assert ap.params["GUID_TIMEOUT"] == pytest.approx(rt.guided_timeout_s(SMALL_LAUNCH.world.step_s))
        os.kill(p.pid, signal.SIGSTOP)
        frozen_vt, before = ap.now_s, ap.counters.guided_timeouts  # (a 10x launch may brake now and then)
        assert wait_for(lambda: ap.counters.guided_timeouts > before and ap.vel_target is None, 30)
        stopped_vt = ap.now_s
        assert not ap.failsafe_active  # braked by the guided timeout, well before the GCS failsafe
        # nothing came after the freeze, and the last setpoint was flown for at most GUID_TIMEOUT (plus a
        # vehicle tick and a tick of the test's poll)
        assert ap.last_velocity_setpoint_s <= frozen_vt + 0.1
        assert stopped_vt - frozen_vt <= ap.params["GUID_TIMEOUT"] + 0.3 < life_s
        os.kill(p.pid, signal.SIGCONT)
        assert wait_for(lambda: ap.vel_target is not None and not ap.braked_by_timeout, 30)  # deciding again
        p.send_signal(signal.SIGINT)
        p.communicate(timeout=20)
    kinds = _events(tmp_path)
    assert "param_set" in kinds and "param_unconfirmed" not in kinds


def test_a_robot_yields_when_an_operator_takes_over_its_vehicle_and_never_overrides_the_hold(tmp_path):
    with _lone_robot(tmp_path) as (rh, p):
        ap = rh.vehicle(0)
        assert wait_for(lambda: ap.vel_target is not None, 60)
        operator = MavClient(rh.host.base_port, sysid=255)
        assert operator.set_mode(CopterMode.BRAKE) == CommandResult.ACCEPTED  # hold-all
        operator.pump_vehicle_time(20.0)  # 20 s of vehicle time, reading the stream as a ground station does
        assert ap.mode == CopterMode.BRAKE and ap.vel_target is None  # still holding: not taken back
        assert operator.set_mode(CopterMode.GUIDED) == CommandResult.ACCEPTED  # handed back to the swarm
        assert wait_for(lambda: ap.vel_target is not None, 30)
        operator.close()
        p.send_signal(signal.SIGINT)
        p.communicate(timeout=20)
    kinds = _events(tmp_path)
    assert "operator_override" in kinds and "handed_back" in kinds and "recover" not in kinds


@pytest.mark.parametrize("endpoint", ["tcp/127.0.0.1:9"])
def test_a_robot_without_a_router_gives_up_in_one_line(tmp_path, endpoint):
    robot_file = tmp_path / "robot.toml"
    sc = SMALL_LAUNCH.replace(router_wait_s=1.0)
    robot_file.write_text(robot_file_text(sc.robot_config(), sc.runtime))
    r = _run_cli("robot", "--id", "0", "--vehicle", "udpout:127.0.0.1:9", "--zenoh", endpoint, "--config",
                 str(robot_file), "--log-dir", str(tmp_path), timeout=60)  # fmt: skip
    assert r.returncode == 1
    assert r.stderr.strip().splitlines()[-1] == (
        f"swarmctl robot 0: error: no Zenoh router at {endpoint} (or it refused this robot's user and password)"
    )
    kinds = _events(tmp_path)
    assert kinds[0] == "start" and "error" in kinds and kinds[-1] == "stop"
