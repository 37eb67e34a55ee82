"""Raw MAVLink against the vehicles for what ground-station software reads at connect (DroneKit's
is_armable and version, QGroundControl's and MAVProxy's readiness): GPS fix and EKF status, UTC,
VFR_HUD, BATTERY_STATUS, AUTOPILOT_VERSION, STATUSTEXT, the mission protocol, the full parameter
list; and the two vehicle options that make a fleet realistic: own homes and a separate sensor board."""

from __future__ import annotations

import math
import time

from pymavlink.dialects.v20 import ardupilotmega as mav

from simulated_vehicles.autopilot import PARAMS, Autopilot
from simulated_vehicles.host import SENSOR_COMPONENT
from swarmctl.config import WorldConfig
from swarmctl.geo import Home
from swarmctl.protocol.ardupilot import CopterMode
from swarmctl.protocol.sensor import STEP_EPOCH_UNIX_S
from tests.fixtures import start_host, stop_host


def test_ekf_status_and_gps_report_healthy_position_flags_once_the_fix_is_in(vehicles):
    c = vehicles.client(0)
    ekf = c.wait("EKF_STATUS_REPORT")
    good = mav.EKF_POS_HORIZ_ABS | mav.EKF_PRED_POS_HORIZ_ABS | mav.EKF_ATTITUDE | mav.EKF_VELOCITY_HORIZ
    assert ekf.flags & good == good and not ekf.flags & mav.EKF_CONST_POS_MODE
    gps = c.wait("GPS_RAW_INT")
    assert gps.fix_type == mav.GPS_FIX_TYPE_3D_FIX and gps.satellites_visible >= 6


def test_before_its_gps_fix_a_vehicle_refuses_to_arm_with_arduPilots_prearm_text():
    ap = Autopilot(sysid=1, home=Home(), home_x_m=0.0, home_y_m=0.0)
    ap.handle(mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0), 0.1)
    ack = next(m for m in ap.outbox if m.get_type() == "COMMAND_ACK")
    text = next(m for m in ap.outbox if m.get_type() == "STATUSTEXT")
    assert ack.result == mav.MAV_RESULT_FAILED and "PreArm" in text.text and not ap.armed


def test_system_time_is_utc_on_the_swarms_step_boundaries(vehicles):
    c = vehicles.client(0)
    st = c.wait("SYSTEM_TIME")
    utc_s = st.time_unix_usec * 1e-6
    start = utc_s - st.time_boot_ms / 1000.0  # the UTC of the vehicle's boot
    assert abs(start - vehicles.host.utc_start_s) < 0.002
    assert abs(time.time() - utc_s) < 60.0  # at speed-up 10, a few seconds ahead of the wall clock
    k = (vehicles.host.utc_start_s - STEP_EPOCH_UNIX_S) / vehicles.host.cfg.step_s
    assert abs(k - round(k)) < 1e-9  # time 0 is a step boundary: samples fall on the swarm's steps


def test_vfr_hud_and_battery_status_describe_the_vehicle(vehicles):
    c = vehicles.client(0)
    hud, bat = c.wait("VFR_HUD"), c.wait("BATTERY_STATUS")
    assert hud.groundspeed == 0.0 and hud.throttle == 0 and abs(hud.alt - 488.0) < 0.5
    assert bat.battery_remaining == 100 and bat.voltages[:3] == [4200] * 3 and bat.voltages[3] == 65535


def test_autopilot_version_names_arducopter_4_5_and_its_capabilities(vehicles):
    c = vehicles.client(0)
    assert c.command(mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == mav.MAV_RESULT_ACCEPTED
    v = c.wait("AUTOPILOT_VERSION")
    major, minor, patch = (
        v.flight_sw_version >> 24 & 0xFF,
        v.flight_sw_version >> 16 & 0xFF,
        v.flight_sw_version >> 8 & 0xFF,
    )
    assert (major, minor) == (4, 5) and patch >= 0 and v.flight_sw_version & 0xFF == 255  # an official release
    for cap in (
        mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
        mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
        mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
        mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
    ):
        assert v.capabilities & cap  # fmt: skip


def test_statustext_reports_mode_changes_and_refusals(vehicles):
    c = vehicles.client(0)
    assert c.set_mode(CopterMode.LOITER) == mav.MAV_RESULT_ACCEPTED
    assert "Mode LOITER" in c.wait("STATUSTEXT").text
    assert c.set_mode(CopterMode.AUTO) == mav.MAV_RESULT_FAILED  # no mission loaded
    assert "no mission" in c.wait("STATUSTEXT").text
    assert c.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == mav.MAV_RESULT_FAILED
    assert "Takeoff" in c.wait("STATUSTEXT").text


def _item(seq: int, lat: float, lon: float, alt: float) -> object:
    return mav.MAVLink_mission_item_int_message(1, 1, seq, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                                mav.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, int(lat * 1e7),
                                                int(lon * 1e7), alt, 0)  # fmt: skip


def test_the_mission_protocol_uploads_downloads_and_clears_and_auto_then_holds(vehicles):
    c = vehicles.client(0)
    wps = [(47.3980, 8.5460, 20.0), (47.3990, 8.5470, 25.0)]
    c.send(mav.MAVLink_mission_count_message(1, 1, 1 + len(wps), 0))  # item 0: home's place, as tools send it
    for seq in range(1 + len(wps)):
        req = c.wait("MISSION_REQUEST_INT", where=lambda m, s=seq: m.seq == s)
        assert req.target_system == 245
        lat, lon, alt = (0.0, 0.0, 0.0) if seq == 0 else wps[seq - 1]
        c.send(_item(seq, lat, lon, alt))
    assert c.wait("MISSION_ACK").type == mav.MAV_MISSION_ACCEPTED
    assert vehicles.vehicle(0).mission and len(vehicles.vehicle(0).mission) == 2

    c.send(mav.MAVLink_mission_request_list_message(1, 1, 0))
    assert c.wait("MISSION_COUNT").count == 3
    c.send(mav.MAVLink_mission_request_int_message(1, 1, 0, 0))
    home = c.wait("MISSION_ITEM_INT", where=lambda m: m.seq == 0)
    assert abs(home.x * 1e-7 - 47.3977) < 0.01  # item 0 is the vehicle's home
    c.send(mav.MAVLink_mission_request_int_message(1, 1, 2, 0))
    second = c.wait("MISSION_ITEM_INT", where=lambda m: m.seq == 2)
    assert (second.x, second.y, second.z) == (int(47.3990 * 1e7), int(8.5470 * 1e7), 25.0)
    c.send(mav.MAVLink_mission_request_message(1, 1, 1, 0))  # the float form gets the float item
    first = c.wait("MISSION_ITEM", where=lambda m: m.seq == 1)
    assert math.isclose(first.x, 47.3980, abs_tol=1e-5) and first.z == 20.0  # float32: about 4e-6 degrees

    assert c.set_mode(CopterMode.AUTO) == mav.MAV_RESULT_ACCEPTED  # a mission is loaded: AUTO holds
    c.send(mav.MAVLink_mission_clear_all_message(1, 1, 0))
    assert c.wait("MISSION_ACK").type == mav.MAV_MISSION_ACCEPTED
    assert vehicles.vehicle(0).mission == [] and vehicles.vehicle(0).mode == CopterMode.LOITER
    c.send(mav.MAVLink_mission_count_message(1, 1, 3, mav.MAV_MISSION_TYPE_FENCE))  # no fences simulated
    assert c.wait("MISSION_ACK").type == mav.MAV_MISSION_UNSUPPORTED


def test_the_whole_parameter_list_comes_on_request(vehicles):
    c = vehicles.client(0)
    c.send(mav.MAVLink_param_request_list_message(1, 1))
    got = {}
    end = time.monotonic() + 3.0
    while len(got) < len(PARAMS) and time.monotonic() < end:
        m = c.wait("PARAM_VALUE")
        got[m.param_id] = m
    assert set(got) == set(PARAMS) and {m.param_count for m in got.values()} == {len(PARAMS)}
    assert sorted(m.param_index for m in got.values()) == list(range(len(PARAMS)))


def test_own_homes_put_each_vehicles_local_origin_hundreds_of_metres_from_where_it_stands():
    rh = start_host(count=3, homes="own")
    try:
        homes = []
        for k in range(3):
            c = rh.client(k)
            pos = c.wait("GLOBAL_POSITION_INT", sysid=k + 1)
            ned = c.wait("LOCAL_POSITION_NED", sysid=k + 1)
            hp = c.wait("HOME_POSITION", sysid=k + 1, timeout=8.0)
            origin = rh.host.home  # the swarm frame: GLOBAL_POSITION_INT around it gives the world position
            x, y = origin.to_local(pos.lat * 1e-7, pos.lon * 1e-7)
            wx, wy = rh.host.world.pos_m[0, k]
            assert math.hypot(x - wx, y - wy) < 0.05  # the global position is the truth
            hx, hy = origin.to_local(hp.latitude * 1e-7, hp.longitude * 1e-7)
            assert 199.0 <= math.hypot(hx - wx, hy - wy) <= 401.0  # home is elsewhere (degE7 rounding)...
            assert math.hypot(ned.y - (wx - hx), ned.x - (wy - hy)) < 0.5  # ...and local NED counts from it
            homes.append((hx, hy))
        assert min(math.dist(a, b) for i, a in enumerate(homes) for b in homes[i + 1 :]) > 20.0
    finally:
        stop_host(rh)


def test_a_sensor_board_reports_every_frequency_from_its_own_component_and_no_sigseq():
    cfg = WorldConfig(targets=((60.0, 60.0), (900.0, 900.0)), detect_range_m=150.0, noise_sigma=0.0)
    rh = start_host(cfg, count=1, sensor="component")
    try:
        c = rh.client(0)
        msgs = c.pump(0.6)
        assert not [m for m in msgs if m.get_type() == "NAMED_VALUE_INT"]  # no sample counter
        sig = [m for m in msgs if m.get_type() == "NAMED_VALUE_FLOAT"]
        assert sig and {m.get_srcComponent() for m in sig} == {SENSOR_COMPONENT}
        assert {m.name for m in sig} == {"SIG0", "SIG1"}
        assert all(m.value == 0.0 for m in sig if m.name == "SIG1")  # beyond Rmax: reported as nothing
        assert any(m.get_type() == "HEARTBEAT" and m.get_srcComponent() == SENSOR_COMPONENT for m in msgs)
    finally:
        stop_host(rh)
