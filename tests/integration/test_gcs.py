"""The ground station against live vehicles and a live launch."""

from __future__ import annotations

import json
import select
import socket
import subprocess
import sys
import time

from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs.mavlink_watch import MavlinkWatch
from gcs.model import SwarmPicture
from simulated_vehicles.launch import LaunchOptions
from swarmctl.netutil import free_tcp_port
from swarmctl.protocol.ardupilot import CopterMode
from swarmctl.protocol.mavlink import CommandResult, LandedState
from tests.fixtures import (
    LAUNCH_SPEEDUP_WITH_GCS,
    SMALL_LAUNCH,
    free_udp_port,
    launch_in_thread,
    robot_logs,
    start_host,
    stop_host,
    wait_for,
)


def _gcs(*args: str, timeout: float = 30) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gcs.cli", *args], capture_output=True, text=True, timeout=timeout)


def test_the_snapshot_of_a_running_launch_lists_every_robot_with_the_right_modes(tmp_path):
    gport, zport = free_udp_port(), free_tcp_port()
    cfg = SMALL_LAUNCH.replace(targets=((480.0, 480.0),), max_steps=400)  # far: still searching when we look
    opt = LaunchOptions(seed=3, speedup=LAUNCH_SPEEDUP_WITH_GCS, run_dir=tmp_path, progress=False,
                        streams=(("127.0.0.1", gport),), zenoh_port=zport)  # fmt: skip
    with launch_in_thread(cfg, opt, join_s=120):

        def searching() -> bool:  # every robot airborne and past its first few decisions
            logs = robot_logs(tmp_path) if (tmp_path / "robots").exists() else {}
            return len(logs) == 6 and all(sum(e.event == "airborne" for e in ev) == 1 for ev in logs.values())

        assert wait_for(searching, 90)
        plot = tmp_path / "map.png"
        r = _gcs(
            "--once",
            "--json",
            "--mavlink",
            f"udp:127.0.0.1:{gport}",
            "--zenoh",
            f"tcp/127.0.0.1:{zport}",
            "--zenoh-credentials",  # the launch's router admits only its users: the ground station's login
            str(tmp_path / "zenoh" / "gcs.toml"),
            "--swarm",  # and lets it read only that swarm
            json.loads((tmp_path / "session.json").read_text())["swarm"],
            "--listen",
            "3",
            "--plot",
            str(plot),
        )
        assert r.returncode == 0, r.stderr
        snap = json.loads(r.stdout)
        assert [row["robot_id"] for row in snap["robots"]] == list(range(6))
        for row in snap["robots"]:
            assert row["flight_mode"] == "GUIDED" and row["armed"] is True and row["link"] == "OK"
            assert row["search_mode"] in ("roaming", "search")
            assert row["heartbeat_age_s"] < 1.5 and row["position_m"] is not None
        assert snap["step"] > 0 and snap["targets_total"] == 1 and snap["mavlink_msgs_per_s"] > 0
        assert snap["zenoh_msgs_per_s"] > 0
        assert plot.exists() and plot.stat().st_size > 10_000


def test_a_vehicle_that_dies_shows_link_lost_within_five_seconds_and_the_others_stay_ok():
    gport = free_udp_port()
    picture = SwarmPicture()
    watch = MavlinkWatch(picture, ("127.0.0.1", gport))
    a = start_host(count=1, speedup=1.0, gcs_port=gport, first_sysid=1)
    b = start_host(count=1, speedup=1.0, gcs_port=gport, first_sysid=2)
    try:
        end = time.monotonic() + 5
        while time.monotonic() < end and len(picture.vehicles) < 2:
            watch.poll()
            time.sleep(0.02)
        assert sorted(picture.vehicles) == [1, 2]
        stop_host(b)  # vehicle 2 goes silent
        t0 = time.monotonic()
        lost_after = None
        while time.monotonic() - t0 < 12:
            watch.poll()
            now = picture.clock()
            if picture.vehicles[2].link(now) == "LOST" and lost_after is None:
                lost_after = time.monotonic() - t0
                assert picture.vehicles[1].link(now) == "OK"
                break
            time.sleep(0.05)
        # 5 s of silence, counted from the last heartbeat (up to 1 s before the host stopped)
        assert lost_after is not None and 4.0 <= lost_after <= 6.0, lost_after
        watch.check_links()
        assert any("vehicle 2: link LOST" in a for _, a in picture.alerts)
    finally:
        stop_host(a)
        watch.close()


def test_bad_mavlink_is_counted_in_the_snapshot_and_a_datagrams_good_frames_still_heard():
    """A datagram may hold many vehicles' frames (the vehicle host packs them): a broken frame in it is
    counted, and the others are used."""
    gport = free_udp_port()
    picture = SwarmPicture()
    watch = MavlinkWatch(picture, ("127.0.0.1", gport))
    enc = mav.MAVLink(None, srcSystem=3, srcComponent=mav.MAV_COMP_ID_AUTOPILOT1)
    hb = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 4, 3).pack(enc)
    broken = bytearray(hb)
    broken[-1] ^= 0xFF  # a bad CRC
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        tx.sendto(bytes(broken) + hb, ("127.0.0.1", gport))
        assert select.select([watch.sock], [], [], 5.0)[0], "the datagram never came"  # an event wait
        watch.poll()
        assert 3 in picture.vehicles, "the datagram's good frame was lost with the broken one"
        assert picture.snapshot()["bad_mavlink_frames"] == 1
    finally:
        tx.close()
        watch.close()


def test_land_all_lands_every_vehicle_it_hears_and_reports_each_ack():
    gport = free_udp_port()
    rh = start_host(count=3, speedup=10.0, gcs_port=gport)
    clients = [rh.client(k) for k in range(3)]
    try:
        for k, c in enumerate(clients):
            s = k + 1
            assert c.set_mode(CopterMode.GUIDED, target=s) == CommandResult.ACCEPTED
            assert c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=s) == CommandResult.ACCEPTED
            assert c.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10, target=s) == CommandResult.ACCEPTED
        end = time.monotonic() + 20
        while time.monotonic() < end and not all(rh.vehicle(k).landed_state == LandedState.IN_AIR for k in range(3)):
            for c in clients:
                c.pump(0.01)
        assert all(rh.vehicle(k).landed_state == mav.MAV_LANDED_STATE_IN_AIR for k in range(3))
        r = _gcs("land-all", "--mavlink", f"udp:127.0.0.1:{gport}", "--listen", "1.0")
        assert r.returncode == 0, r.stderr
        assert r.stdout.strip().splitlines() == [f"vehicle {k}: ACCEPTED" for k in (1, 2, 3)]
        end = time.monotonic() + 20
        while time.monotonic() < end and not all(rh.vehicle(k).landed_state == LandedState.ON_GROUND for k in range(3)):
            for c in clients:
                c.pump(0.01)
        assert all(rh.vehicle(k).landed_state == mav.MAV_LANDED_STATE_ON_GROUND for k in range(3))
        assert all(not rh.vehicle(k).armed for k in range(3))
    finally:
        stop_host(rh)


def test_hold_all_brakes_every_vehicle_and_no_vehicle_is_an_error(tmp_path):
    gport = free_udp_port()
    rh = start_host(count=2, speedup=10.0, gcs_port=gport)
    try:
        r = _gcs("hold-all", "--mavlink", f"udp:127.0.0.1:{gport}", "--listen", "1.0")
        assert r.returncode == 0 and r.stdout.strip().splitlines() == ["vehicle 1: ACCEPTED", "vehicle 2: ACCEPTED"]
        assert rh.vehicle(0).mode == CopterMode.BRAKE and rh.vehicle(1).mode == CopterMode.BRAKE
    finally:
        stop_host(rh)
    r = _gcs("land-all", "--mavlink", f"udp:127.0.0.1:{free_udp_port()}", "--listen", "0.5")
    assert r.returncode == 1 and r.stderr.strip() == "swarm-gcs: error: no vehicle heard within the listening time"
