"""Flying any MAVLink autopilot and attaching at any time, for real: robots on vehicles with their own
homes and a sensor board without a sample counter, `swarm-gcs` started after a plain launch, two
launches side by side, and the bad inputs on that path (a malformed session file, a wrong origin,
a sensor on the wrong system id, a Zenoh sensor)."""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mav

from simulated_vehicles.launch import LaunchOptions, launch
from swarmctl.config import robot_file_text
from swarmctl.netutil import free_tcp_port
from swarmctl.protocol import keys
from swarmctl.protocol.sensor import encode_readings
from swarmctl.protocol.session import SESSION_FILE
from swarmctl.runtime.events import SensorBad, SensorReading
from swarmctl.runtime.mavlink_link import VehicleLink
from swarmctl.runtime.zenoh_link import ZenohLink, open_router, session_config
from tests.fixtures import LAUNCH_SPEEDUP, SMALL_LAUNCH, robot_logs, start_host, stop_host, wait_for

FAR = SMALL_LAUNCH.replace(targets=((480.0, 480.0),), max_steps=400)  # still searching when we look


def test_robots_fly_vehicles_with_own_homes_and_a_sensor_board_and_agree_with_the_truth(tmp_path):
    opt = LaunchOptions(seed=4, speedup=LAUNCH_SPEEDUP, run_dir=tmp_path, progress=False, streams=(),
                        homes="own", sensor="component")  # fmt: skip
    out = launch(SMALL_LAUNCH, opt)
    assert out["completed"] and out["false_captures"] == 0 and out["collisions"] == 0, out
    # every state message's position against the truth at its step: one swarm frame, whatever the homes
    assert out["position_error_max_m"] < 2.0 and out["position_error_mean_m"] < 0.5, out
    for rid, events in robot_logs(tmp_path).items():
        clock = next(e for e in events if e.event == "step_clock")
        assert clock["basis"] == "utc", rid  # steps on the vehicles' UTC, no SIGSEQ to lean on
        stop = events[-1]
        assert stop["mavlink"]["sensor_readings"] > 0 and stop["mavlink"]["sensor_foreign"] == 0, rid
        assert stop["stale_steps"] <= 2 and abs(stop["speedup"] - LAUNCH_SPEEDUP) < 0.1 * LAUNCH_SPEEDUP, rid


def _env(registry: Path) -> dict[str, str]:
    return dict(os.environ, XDG_RUNTIME_DIR=str(registry), PYTHONUNBUFFERED="1")


def _launch(run_dir: Path, registry: Path, robots: int, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "swarmctl.cli", "launch", "--robots", str(robots), "--targets", "1", "--speedup", "5",
         "--no-progress", "--log-dir", str(run_dir), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(registry),
    )  # fmt: skip


def _gcs(registry: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "gcs.cli", *args], capture_output=True, text=True, timeout=60,
                          env=_env(registry))  # fmt: skip


def _deciding(run_dir: Path, robots: int) -> bool:
    logs = robot_logs(run_dir) if (run_dir / "robots").exists() else {}
    return len(logs) == robots and all(sum(e.event == "neighbours" for e in ev) >= 1 for ev in logs.values())


def _stop(p: subprocess.Popen[str]) -> str:
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
    out, _ = p.communicate(timeout=30)
    return out


def test_swarm_gcs_started_after_a_plain_launch_attaches_to_it_and_sees_every_robot(tmp_path):
    run, reg = tmp_path / "run", tmp_path / "registry"
    p = _launch(run, reg, 4)
    try:
        assert wait_for(lambda: _deciding(run, 4), 120)
        r = _gcs(reg, "--once", "--json", "--listen", "3")  # no arguments: the newest running launch
        assert r.returncode == 0, r.stderr
        snap = json.loads(r.stdout)
        assert [row["robot_id"] for row in snap["robots"]] == [0, 1, 2, 3]
        for row in snap["robots"]:
            assert row["flight_mode"] == "GUIDED" and row["link"] == "OK" and row["search_mode"] is not None
            x, y = row["position_m"]
            assert -1.0 <= x <= 1000.0 and -1.0 <= y <= 1000.0  # in the swarm frame, from the session's origin
        assert snap["mission_step"] >= 0 and snap["zenoh_msgs_per_s"] > 0
    finally:
        out = _stop(p)
    first = out.splitlines()[:4]
    assert first[0].startswith("zenoh: tcp/127.0.0.1:") and first[1].startswith("mavlink: vehicles udp:127.0.0.1:")
    assert first[2].startswith("session: ") and (run / SESSION_FILE).exists()
    assert first[3].startswith(f"signing: MAVLink 2, key file {(run / 'signing.key').resolve()}; zenoh auth: a user")
    assert (run / "signing.key").stat().st_mode & 0o777 == 0o600
    assert not list((reg / "swarmctl" / "sessions").glob("*.json"))  # unregistered when it ended


def test_two_launches_run_side_by_side_and_each_ground_station_attaches_to_its_own(tmp_path):
    reg = tmp_path / "registry"
    a = _launch(tmp_path / "a", reg, 3, "--seed", "5")
    b = _launch(tmp_path / "b", reg, 2, "--seed", "6")
    try:
        assert wait_for(lambda: _deciding(tmp_path / "a", 3) and _deciding(tmp_path / "b", 2), 180)
        sa = json.loads((tmp_path / "a" / SESSION_FILE).read_text())
        sb = json.loads((tmp_path / "b" / SESSION_FILE).read_text())
        assert sa["zenoh"] != sb["zenoh"] and sa["mavlink"] != sb["mavlink"] and sa["swarm"] != sb["swarm"]
        ids_a = set(range(sa["first_sysid"], sa["first_sysid"] + 3))
        ids_b = set(range(sb["first_sysid"], sb["first_sysid"] + 2))
        assert not ids_a & ids_b  # both stream to 14550: a ground station there tells the fleets apart
        assert "tcp/127.0.0.1:7447" in (sa["zenoh"], sb["zenoh"]) or _port_busy(7447)  # Zenoh's default if free
        for name, n in (("a", 3), ("b", 2)):
            r = _gcs(reg, "--session", str(tmp_path / name / SESSION_FILE), "--once", "--json", "--listen", "3")
            assert r.returncode == 0, r.stderr
            snap = json.loads(r.stdout)
            assert [row["robot_id"] for row in snap["robots"]] == list(range(n)), (name, snap["robots"])
            assert all(row["link"] == "OK" and row["flight_mode"] == "GUIDED" for row in snap["robots"])
    finally:
        _stop(a)
        _stop(b)


def test_swarm_gcs_started_before_a_launch_attaches_to_it_when_it_registers(tmp_path):
    run, reg = tmp_path / "run", tmp_path / "registry"
    gcs = subprocess.Popen([sys.executable, "-m", "gcs.cli", "--once", "--json", "--listen", "45"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(reg))  # fmt: skip
    p = _launch(run, reg, 3, "--speedup", "10")
    try:
        out, err = gcs.communicate(timeout=90)
        assert gcs.returncode == 0, err
        snap = json.loads(out)
        assert [row["robot_id"] for row in snap["robots"]] == [0, 1, 2], snap
        assert all(row["search_mode"] is not None for row in snap["robots"])  # Zenoh: attached late
        assert any("attached to the launch" in a for a in snap["alerts"])
    finally:
        if gcs.poll() is None:
            gcs.kill()
        _stop(p)


def _port_busy(port: int) -> bool:
    s = socket.socket()
    try:
        s.bind(("127.0.0.1", port))
    except OSError:
        return True
    finally:
        s.close()
    return False


def test_a_malformed_session_file_is_one_line_error(tmp_path):
    bad = tmp_path / "session.json"
    for text in ("{not json", json.dumps({"v": 1, "pid": 1}), json.dumps({"v": 99})):
        bad.write_text(text)
        r = _gcs(tmp_path, "--session", str(bad), "--once", "--json")
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert r.stderr.startswith("swarm-gcs: error: ") and "Traceback" not in r.stderr
    r = _gcs(tmp_path, "--session", str(tmp_path / "missing.json"), "--once")
    assert r.returncode == 2 and "cannot read session file" in r.stderr


def test_a_robot_told_the_wrong_swarm_origin_refuses_to_fly_in_one_line(tmp_path):
    sc = SMALL_LAUNCH.replace(robots=1)
    robot_file = tmp_path / "robot.toml"
    robot_file.write_text(robot_file_text(sc.robot_config(), sc.runtime))
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = open_router(endpoint)
    rh = start_host(sc.world, count=1, speedup=10.0)
    try:
        r = subprocess.run(
            [sys.executable, "-m", "swarmctl.cli", "robot", "--id", "0", "--vehicle",
             f"udpout:127.0.0.1:{rh.host.base_port}", "--zenoh", endpoint, "--config", str(robot_file),
             "--log-dir", str(tmp_path), "--origin=-33.8688,151.2093"],  # Sydney, not Zurich
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        assert r.returncode == 1
        (line,) = r.stderr.strip().splitlines()
        assert line.startswith("swarmctl robot 0: error: vehicle 1 is ") and "km from the swarm's area" in line
        assert not rh.vehicle(0).armed  # it never flew
    finally:
        stop_host(rh)
        router.close()


def test_a_sensor_on_the_wrong_system_id_is_counted_and_dropped(tmp_path):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    link = VehicleLink(f"udpin:127.0.0.1:{port}", sysid=3)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        ours = mav.MAVLink(None, srcSystem=3, srcComponent=158)
        stranger = mav.MAVLink(None, srcSystem=9, srcComponent=158)
        for enc, value in ((stranger, 0.5), (ours, 0.25), (ours, float("nan")), (ours, 0.0)):
            tx.sendto(mav.MAVLink_named_value_float_message(1000, b"SIG1", value).pack(enc), ("127.0.0.1", port))
        events: list = []
        assert wait_for(lambda: bool(events.extend(link.poll()) or len(events) >= 3), 5)
        assert events[:2] == [SensorReading({1: 0.25}), SensorBad("mavlink 3/158", "SIG1 = nan")]
        assert isinstance(events[2], SensorReading) and math.isnan(events[2].readings[1])  # 0: nothing detected
        assert link.counters.sensor_foreign == 1 and link.counters.foreign == 1
    finally:
        tx.close()
        link.close()


def _after_marker(events: list) -> list:
    """The events after the announcing ones (readings of 0.125 on both frequencies)."""
    marks = [i for i, e in enumerate(events) if isinstance(e, SensorReading) and e.readings == {0: 0.125, 1: 0.125}]
    return events[marks[-1] + 1 :] if marks else []


def test_a_companion_computer_sensor_on_zenoh_becomes_readings_and_bad_payloads_are_dropped():
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = open_router(endpoint)
    import zenoh

    net = ZenohLink("sw", 2, endpoint, cell_m=100.0, radius_m=100.0, n_targets=2, sensor=True)
    pub = zenoh.open(session_config("client", [endpoint]))
    try:
        assert wait_for(net.router_connected, 10)
        key = keys.sensor_key("sw", 2)
        got: list = []

        def arrived(n: int) -> bool:
            got.extend(e for e in net.events() if isinstance(e, SensorReading | SensorBad))
            return len(got) >= n

        # the subscription reaches the router asynchronously: announce (with a marker value) until one arrives
        assert wait_for(lambda: bool(pub.put(key, encode_readings([0.125, 0.125]))) or arrived(1), 10)
        pub.put(key, encode_readings([0.3, None]))
        pub.put(key, b'{"readings": [1, 2, 3]}')
        pub.put(keys.sensor_key("sw", 5), encode_readings([0.9, 0.9]))  # another robot's sensor: not ours
        pub.put(key, encode_readings([None, 0.0]))
        assert wait_for(lambda: arrived(3) and len(_after_marker(got)) >= 3, 10)
        got = _after_marker(got)
        assert got[0].readings[0] == 0.3 and math.isnan(got[0].readings[1]) and isinstance(got[1], SensorBad)
        assert all(math.isnan(v) for v in got[2].readings.values()) and set(got[2].readings) == {0, 1}
    finally:
        pub.close()
        net.close()
        router.close()
