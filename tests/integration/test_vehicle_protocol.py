"""Protocol-level tests: raw MAVLink 2 over UDP against running simulated vehicles (speed-up 10, so
one simulated second is 0.1 s of wall time)."""

from __future__ import annotations

import math
import os
import random
import socket
import struct
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from swarmctl.config import WorldConfig
from swarmctl.protocol.ardupilot import CopterMode
from swarmctl.protocol.mavlink import FRAME_LOCAL_NED, POSITION_ONLY, VELOCITY_ONLY
from tests.fixtures import start_host, stop_host
from tests.mavclient import MavClient

SPEEDUP = 10.0


def _fly(c: MavClient, alt: float = 10.0, target: int = 1) -> None:
    assert c.set_mode(CopterMode.GUIDED, target) == mav.MAV_RESULT_ACCEPTED
    assert c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=target) == mav.MAV_RESULT_ACCEPTED
    assert c.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt, target=target) == mav.MAV_RESULT_ACCEPTED
    c.wait("EXTENDED_SYS_STATE", 5.0, lambda m: m.landed_state == mav.MAV_LANDED_STATE_IN_AIR, sysid=target)


def _hold_velocity(c: MavClient, north: float, east: float, sim_s: float, target: int = 1) -> list:
    """Stream a velocity setpoint (about 5 Hz of vehicle time) for sim_s of the vehicle's own time;
    returns the LOCAL_POSITION_NED seen meanwhile."""
    seen: list = []
    end = time.monotonic() + 30.0 + sim_s  # a bound for a broken run only
    while time.monotonic() < end and (len(seen) < 2 or (seen[-1].time_boot_ms - seen[0].time_boot_ms) < sim_s * 1000):
        c.velocity(north, east, target=target)
        c.heartbeat()
        seen += [
            m for m in c.pump(0.2 / SPEEDUP) if m.get_type() == "LOCAL_POSITION_NED" and m.get_srcSystem() == target
        ]
    return seen


def test_heartbeat_is_1hz_from_component_1_with_its_own_sysid_as_an_ardupilot_quadrotor(vehicles):
    c = vehicles.client(0)
    clock, hbs = None, []
    for m in c.pump_vehicle_time(8.0, sysid=1):  # stamp each heartbeat with the vehicle's clock just before it
        if m.get_type() == "ATTITUDE" and m.get_srcSystem() == 1:
            clock = m.time_boot_ms / 1000.0
        elif m.get_type() == "HEARTBEAT" and clock is not None:
            hbs.append((clock, m))
    assert 7 <= len(hbs) <= 9
    for _, m in hbs:
        assert m.get_srcSystem() == 1 and m.get_srcComponent() == 1
        assert m.type == mav.MAV_TYPE_QUADROTOR and m.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert m.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
        assert m.custom_mode == CopterMode.STABILIZE
    mean_gap = (hbs[-1][0] - hbs[0][0]) / (len(hbs) - 1)
    assert abs(mean_gap - 1.0) < 0.1  # 1 Hz in the vehicle's time (stamps are 0.25 s apart)


def test_every_stream_a_ground_station_needs_is_there(vehicles):
    c = vehicles.client(1)
    need = {"SYS_STATUS", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE", "GPS_RAW_INT",
            "EXTENDED_SYS_STATE", "HOME_POSITION"}  # fmt: skip
    got: dict = {}
    end = time.monotonic() + 20.0
    while time.monotonic() < end and not need <= set(got):
        got.update({m.get_type(): m for m in c.pump(0.05) if m.get_srcSystem() == 2})
    for kind in (
        "SYS_STATUS",
        "GLOBAL_POSITION_INT",
        "LOCAL_POSITION_NED",
        "ATTITUDE",
        "GPS_RAW_INT",
        "EXTENDED_SYS_STATE",
        "HOME_POSITION",
    ):
        assert kind in got, kind
    st = got["SYS_STATUS"]
    assert st.onboard_control_sensors_present & mav.MAV_SYS_STATUS_PREARM_CHECK
    assert st.onboard_control_sensors_health & mav.MAV_SYS_STATUS_SENSOR_GPS
    assert got["GPS_RAW_INT"].fix_type == mav.GPS_FIX_TYPE_3D_FIX
    assert got["EXTENDED_SYS_STATE"].landed_state == mav.MAV_LANDED_STATE_ON_GROUND
    gp, hp = got["GLOBAL_POSITION_INT"], got["HOME_POSITION"]
    assert abs(gp.lat - hp.latitude) < 20 and abs(gp.lon - hp.longitude) < 20  # on the ground at home


def test_autopilot_version_claims_mavlink2_with_a_stable_uid_per_vehicle(vehicles):
    a, b = vehicles.client(0), vehicles.client(1)
    uids = []
    for c, sysid in ((a, 1), (a, 1), (b, 2)):
        assert (
            c.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION, target=sysid)
            == mav.MAV_RESULT_ACCEPTED
        )
        v = c.wait("AUTOPILOT_VERSION", sysid=sysid)
        assert v.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        uids.append(v.uid)
    assert uids[0] == uids[1] != uids[2]


def test_takeoff_is_refused_outside_guided_and_arming_twice_is_refused(vehicles):
    c = vehicles.client(0)
    assert c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED  # STABILIZE is armable
    assert c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_TEMPORARILY_REJECTED
    assert c.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == mav.MAV_RESULT_FAILED
    assert c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mav.MAV_RESULT_ACCEPTED
    hb = c.wait("HEARTBEAT", where=lambda m: not m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb.custom_mode == CopterMode.STABILIZE


def test_guided_arm_takeoff_climbs_to_the_requested_altitude_and_land_lands_and_disarms(vehicles):
    c = vehicles.client(0)
    _fly(c, alt=12.0)
    hb = c.wait("HEARTBEAT")
    assert hb.custom_mode == CopterMode.GUIDED and hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    gp = c.wait("GLOBAL_POSITION_INT")
    assert abs(gp.relative_alt / 1000 - 12.0) < 0.3
    assert c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mav.MAV_RESULT_FAILED  # not in flight
    assert c.command(mav.MAV_CMD_NAV_LAND) == mav.MAV_RESULT_ACCEPTED
    c.wait("EXTENDED_SYS_STATE", 4.0, lambda m: m.landed_state == mav.MAV_LANDED_STATE_ON_GROUND)
    hb = c.wait("HEARTBEAT", where=lambda m: not m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb.custom_mode == CopterMode.LAND


def test_leaving_land_mode_during_the_descent_stops_the_landing_and_holds(vehicles):
    c = vehicles.client(0)
    _fly(c, alt=12.0)
    assert c.command(mav.MAV_CMD_NAV_LAND) == mav.MAV_RESULT_ACCEPTED
    c.wait("EXTENDED_SYS_STATE", 10.0, lambda m: m.landed_state == mav.MAV_LANDED_STATE_LANDING)
    assert c.set_mode(CopterMode.GUIDED) == mav.MAV_RESULT_ACCEPTED  # as ArduCopter: the new mode holds
    c.wait("EXTENDED_SYS_STATE", 10.0, lambda m: m.landed_state == mav.MAV_LANDED_STATE_IN_AIR)
    alts = [m.relative_alt for m in c.pump_vehicle_time(3.0) if m.get_type() == "GLOBAL_POSITION_INT"]
    assert alts and max(alts) - min(alts) < 50 and min(alts) > 1000  # mm: holding, well above ground
    assert vehicles.vehicle(0).armed


def test_mode_changes_by_command_and_by_legacy_set_mode_are_acknowledged(vehicles):
    c = vehicles.client(0)
    assert c.set_mode(CopterMode.LOITER) == mav.MAV_RESULT_ACCEPTED
    assert c.wait("HEARTBEAT", where=lambda m: m.custom_mode == CopterMode.LOITER)
    assert c.set_mode(99) == mav.MAV_RESULT_DENIED
    assert c.command(mav.MAV_CMD_DO_SET_MODE, 0, CopterMode.GUIDED) == mav.MAV_RESULT_DENIED  # custom mode flag missing
    c.send(mav.MAVLink_set_mode_message(1, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, CopterMode.GUIDED))
    ack = c.wait("COMMAND_ACK", where=lambda m: m.command == mav.MAVLINK_MSG_ID_SET_MODE)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    assert c.wait("HEARTBEAT", where=lambda m: m.custom_mode == CopterMode.GUIDED)


def test_unknown_commands_get_unsupported_not_silence(vehicles):
    c = vehicles.client(0)
    assert c.command(mav.MAV_CMD_DO_DIGICAM_CONTROL) == mav.MAV_RESULT_UNSUPPORTED
    assert c.command(mav.MAV_CMD_REQUEST_MESSAGE, 9999) == mav.MAV_RESULT_DENIED


def test_velocity_setpoints_move_the_vehicle_at_the_commanded_speed(vehicles):
    c = vehicles.client(0)
    _fly(c)
    seen = _hold_velocity(c, north=3.0, east=-1.0, sim_s=6.0)
    late = [m for m in seen[len(seen) // 2 :]]
    assert late
    for m in late:
        assert abs(m.vx - 3.0) < 0.1 and abs(m.vy + 1.0) < 0.1
    t = [(m.time_boot_ms / 1000, m.x, m.y) for m in late]
    vx = (t[-1][1] - t[0][1]) / (t[-1][0] - t[0][0])
    assert abs(vx - 3.0) < 0.15


def test_speed_setpoints_beyond_the_limit_are_clamped_to_wpnav_speed(vehicles):
    c = vehicles.client(0)
    _fly(c)
    seen = _hold_velocity(c, north=30.0, east=40.0, sim_s=5.0)
    top = max(math.hypot(m.vx, m.vy) for m in seen)
    assert 4.9 < top <= 5.0 + 1e-6
    late = seen[-1]
    assert abs(math.atan2(late.vy, late.vx) - math.atan2(40, 30)) < 0.02  # direction kept


def test_position_setpoints_fly_the_vehicle_to_the_local_ned_point_at_the_speed_limit(vehicles):
    c = vehicles.client(0)
    _fly(c)
    mask = POSITION_ONLY
    c.send(
        mav.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, mav.MAV_FRAME_LOCAL_NED, mask, 40.0, -30.0, -15.0, 0, 0, 0, 0, 0, 0, 0, 0
        )
    )
    m = c.wait("LOCAL_POSITION_NED", 4.0, lambda m: math.hypot(m.x - 40.0, m.y + 30.0) < 0.5 and abs(m.z + 15) < 0.5)
    assert math.hypot(m.vx, m.vy) < 1.0
    seen = [mm for _, mm in c.log if mm.get_type() == "LOCAL_POSITION_NED"]
    assert max(math.hypot(mm.vx, mm.vy) for mm in seen) <= 5.0 + 1e-6


def test_stopping_velocity_setpoints_for_three_seconds_brakes_and_holds(vehicles):
    c = vehicles.client(0)
    _fly(c)
    seen = _hold_velocity(c, north=4.0, east=0.0, sim_s=3.0)
    t_last = seen[-1].time_boot_ms / 1000.0  # the vehicle's clock about when the last setpoint went out
    after = [m for m in c.pump_vehicle_time(6.0, clock="LOCAL_POSITION_NED") if m.get_type() == "LOCAL_POSITION_NED"]
    moving = [m.time_boot_ms / 1000.0 - t_last for m in after if abs(m.vx) > 3.5]
    stopped = [m.time_boot_ms / 1000.0 - t_last for m in after if abs(m.vx) < 0.05]
    assert moving and 2.3 < max(moving) < 3.6  # kept going until GUID_TIMEOUT (3 s of vehicle time)
    assert stopped and min(stopped) < 4.6  # then braked (4 m/s at 10 m/s^2) and holds
    assert all(abs(m.vx) < 0.05 for m in after if m.time_boot_ms / 1000.0 - t_last > 4.6)


def test_losing_the_controllers_heartbeat_for_five_seconds_lands_or_holds_as_configured(vehicles):
    for vehicle, fs, expect in ((0, 5, CopterMode.LAND), (1, 7, CopterMode.BRAKE)):
        c = vehicles.client(vehicle)
        sysid = vehicle + 1
        c.send(mav.MAVLink_param_set_message(sysid, 1, b"FS_GCS_ENABLE", fs, mav.MAV_PARAM_TYPE_INT8))
        c.wait("PARAM_VALUE", where=lambda m, fs=fs: m.param_id == "FS_GCS_ENABLE" and m.param_value == fs)
        _fly(c, target=sysid)
        c.heartbeat_every_s = None  # the controller falls silent after one last heartbeat
        c.pump(0.05)
        c.heartbeat()
        silent_from = c.wait("ATTITUDE", sysid=sysid).time_boot_ms / 1000.0  # the vehicle's clock just after it
        hb = c.wait("HEARTBEAT", 30.0, lambda m, expect=expect: m.custom_mode == expect, sysid=sysid)
        acted_at = c.wait("ATTITUDE", sysid=sysid).time_boot_ms / 1000.0
        elapsed = acted_at - silent_from
        # FS_GCS_TIMEOUT = 5 s of the vehicle's time, give or take one ATTITUDE period (0.25 s) each side
        assert 4.7 < elapsed < 5.35, elapsed
        assert hb.system_status == mav.MAV_STATE_CRITICAL
        assert vehicles.vehicle(vehicle).counters.failsafes == 1


def test_the_vehicle_will_not_cross_the_geofence_at_the_area_edge(vehicles):
    c = vehicles.client(0)
    _fly(c)
    edge = WorldConfig().robot_radius_m

    def held() -> bool:
        return abs(vehicles.host.world.pos_m[0, 0, 0] - edge) < 1e-6

    end = time.monotonic() + 30.0
    while time.monotonic() < end and not held():  # fly west, past x = 0, until the fence holds it
        _hold_velocity(c, north=0.0, east=-5.0, sim_s=1.0)
    _hold_velocity(c, north=0.0, east=-5.0, sim_s=2.0)  # and keep pushing
    assert held() and vehicles.host.world.pos_m[0, 0, 0] >= edge - 1e-9
    assert vehicles.vehicle(0).counters.fence_stops >= 1
    texts = [m.text for _, m in c.log if m.get_type() == "STATUSTEXT"]
    assert any("Fence" in t for t in texts)


def test_set_message_interval_changes_and_disables_a_stream(vehicles):
    c = vehicles.client(0)
    gpi = mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
    assert c.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, gpi, 100_000) == mav.MAV_RESULT_ACCEPTED  # 10 Hz
    c.pump_vehicle_time(0.5)
    stamps = [m.time_boot_ms for m in c.pump_vehicle_time(6.0) if m.get_type() == "GLOBAL_POSITION_INT"]
    n = sum(stamps[0] <= t < stamps[0] + 5000 for t in stamps)  # in 5 s of the vehicle's own time
    assert 49 <= n <= 51
    assert c.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, gpi, -1) == mav.MAV_RESULT_ACCEPTED
    assert sum(m.get_type() == "GLOBAL_POSITION_INT" for m in c.pump_vehicle_time(4.0)) == 0
    assert c.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, gpi, 0) == mav.MAV_RESULT_ACCEPTED  # default again
    assert c.wait("GLOBAL_POSITION_INT", 1.0)


def test_parameters_list_read_and_set_with_echo_and_they_take_effect(vehicles):
    c = vehicles.client(0)
    c.send(mav.MAVLink_param_request_list_message(1, 1))
    values = {}
    end = time.monotonic() + 2.0
    while time.monotonic() < end and (not values or len(values) < next(iter(values.values())).param_count):
        for m in c.pump(0.05):
            if m.get_type() == "PARAM_VALUE":
                values[m.param_id] = m
    assert {"WPNAV_SPEED", "GUID_TIMEOUT", "FENCE_ENABLE", "FS_GCS_ENABLE", "FS_GCS_TIMEOUT"} <= set(values)
    assert sorted(v.param_index for v in values.values()) == list(range(len(values)))
    c.send(mav.MAVLink_param_request_read_message(1, 1, b"GUID_TIMEOUT", -1))
    assert c.wait("PARAM_VALUE", where=lambda m: m.param_id == "GUID_TIMEOUT").param_value == 3.0
    c.send(mav.MAVLink_param_set_message(1, 1, b"WPNAV_SPEED", 300.0, mav.MAV_PARAM_TYPE_REAL32))
    assert c.wait("PARAM_VALUE", where=lambda m: m.param_id == "WPNAV_SPEED").param_value == 300.0
    c.send(mav.MAVLink_param_set_message(1, 1, b"WPNAV_SPEED", 1e9, mav.MAV_PARAM_TYPE_REAL32))
    assert c.wait("PARAM_VALUE", where=lambda m: m.param_id == "WPNAV_SPEED").param_value == 300.0  # refused
    _fly(c)
    seen = _hold_velocity(c, north=5.0, east=0.0, sim_s=3.0)
    assert max(m.vx for m in seen) <= 3.0 + 1e-6


def test_mission_download_answers_an_empty_mission_and_timesync_is_answered(vehicles):
    c = vehicles.client(0)
    c.send(mav.MAVLink_mission_request_list_message(1, 1, 0))
    assert c.wait("MISSION_COUNT").count == 1  # ArduPilot's item 0 is home: an empty mission has one item
    c.send(mav.MAVLink_timesync_message(0, 123456789))
    ts = c.wait("TIMESYNC", where=lambda m: m.ts1 == 123456789)
    assert ts.tc1 > 0


def test_bad_setpoints_and_commands_for_another_system_are_dropped_and_counted(vehicles):
    c = vehicles.client(0)
    _fly(c)
    ap = vehicles.vehicle(0)
    before = ap.counters.setpoints_refused
    c.velocity(float("nan"), 0.0)
    c.velocity(float("inf"), 0.0)
    c.velocity(500.0, 0.0)  # absurd, not a wish
    c.send(
        mav.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, mav.MAV_FRAME_BODY_NED, VELOCITY_ONLY, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0
        )
    )
    c.pump(0.2)
    assert ap.counters.setpoints_refused - before == 4
    assert ap.vel_target is None
    foreign = ap.counters.rx_foreign
    c.send(mav.MAVLink_command_long_message(99, 1, mav.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0))
    assert not [m for m in c.pump(0.3) if m.get_type() == "COMMAND_ACK"]
    assert ap.counters.rx_foreign == foreign + 1
    assert c.wait("HEARTBEAT").custom_mode == CopterMode.GUIDED  # the landing was for someone else


def test_fuzzing_with_thousands_of_random_and_mutated_frames_never_stops_the_vehicle(vehicles):
    c = vehicles.client(0)
    rng = random.Random(7)
    good = [
        mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0),
        mav.MAVLink_param_set_message(1, 1, b"WPNAV_SPEED", 400.0, 9),
        mav.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, FRAME_LOCAL_NED, VELOCITY_ONLY, 0, 0, 0, 1, 2, 0, 0, 0, 0, 0, 0
        ),
    ]
    frames = [g.pack(c.mav) for g in good]
    for i in range(3000):
        kind = i % 4
        if kind == 0:
            data = os.urandom(rng.randint(1, 300))
        elif kind == 1:  # a valid frame with flipped bytes (bad CRC, bad lengths)
            f = bytearray(rng.choice(frames))
            for _ in range(rng.randint(1, 4)):
                f[rng.randrange(len(f))] ^= 1 << rng.randrange(8)
            data = bytes(f)
        elif kind == 2:  # truncated
            f = rng.choice(frames)
            data = f[: rng.randrange(1, len(f))]
        else:  # a well-formed frame with an unknown message id
            payload = os.urandom(rng.randint(0, 40))
            hdr = struct.pack(
                "<BBBBBBBHB",
                0xFD,
                len(payload),
                0,
                0,
                rng.randrange(256),
                245,
                190,
                rng.randrange(20000, 60000) & 0xFFFF,
                0x7F,
            )
            data = hdr + payload + b"\x00\x00"
        c.send_raw(data)
        if i % 200 == 0:
            c.pump(0.005)
    c.pump(0.2)
    ap = vehicles.vehicle(0)
    assert ap.counters.rx_bad_data > 1000
    assert vehicles.thread.is_alive()
    assert c.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == mav.MAV_RESULT_ACCEPTED


def test_the_signal_sensor_reports_each_detected_frequency_as_named_value_float():
    cfg = WorldConfig(targets=((60.0, 60.0), (900.0, 900.0)), detect_range_m=150.0, noise_sigma=0.0)
    rh = start_host(cfg, count=1)
    try:
        c = rh.client(0)
        msgs = c.pump(0.5)
        seqs = [m.value for m in msgs if m.get_type() == "NAMED_VALUE_INT" and m.name == "SIGSEQ"]
        sig = [m for m in msgs if m.get_type() == "NAMED_VALUE_FLOAT"]
        assert len(seqs) >= 3 and seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
        assert {m.name for m in sig} == {"SIG0"}  # the far target is beyond Rmax: nothing
        x, y = rh.host.world.pos_m[0, 0]
        d = math.hypot(x - 60.0, y - 60.0)
        assert abs(sig[-1].value - 1000.0 / d**2) < 1e-4
    finally:
        stop_host(rh)


def test_every_vehicles_stream_is_copied_to_the_ground_station_which_can_command_any_of_them():
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.settimeout(0.05)
    port = gcs.getsockname()[1]
    rh = start_host(count=3, gcs_port=port)
    try:
        seen: set[int] = set()
        reply_to = None
        end = time.monotonic() + 1.0
        from swarmctl.runtime.mavlink_frames import parse_datagram

        while time.monotonic() < end and len(seen) < 3:
            try:
                data, reply_to = gcs.recvfrom(65535)
            except TimeoutError:
                continue
            seen |= {m.get_srcSystem() for m in parse_datagram(data) if m.get_type() == "HEARTBEAT"}
        assert seen == {1, 2, 3}
        enc = mav.MAVLink(None, srcSystem=255, srcComponent=190)
        gcs.sendto(
            mav.MAVLink_command_long_message(
                2,
                1,
                mav.MAV_CMD_DO_SET_MODE,
                0,
                mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                CopterMode.LOITER,
                0,
                0,
                0,
                0,
                0,
            ).pack(enc),
            reply_to,
        )
        ack = None
        end = time.monotonic() + 1.0
        while time.monotonic() < end and ack is None:
            try:
                data, _ = gcs.recvfrom(65535)
            except TimeoutError:
                continue
            ack = next((m for m in parse_datagram(data) if m.get_type() == "COMMAND_ACK"), None)
        assert ack is not None and ack.get_srcSystem() == 2 and ack.result == mav.MAV_RESULT_ACCEPTED
        assert rh.vehicle(1).mode == CopterMode.LOITER and rh.vehicle(0).mode == CopterMode.STABILIZE
    finally:
        stop_host(rh)
        gcs.close()


def test_a_loop_pass_sends_one_datagram_per_address_of_whole_frames_under_the_mtu():
    """The ground station's copy of three vehicles' streams: a pass's frames for it share a datagram
    (several frames per datagram, all three vehicles' in one), every frame whole, none over
    MAX_DATAGRAM_BYTES. (The split at that size: tests/unit/test_outbox.py.)"""
    from simulated_vehicles.outbox import MAX_DATAGRAM_BYTES
    from swarmctl.runtime.mavlink_frames import parse_datagram

    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.settimeout(0.05)
    rh = start_host(count=3, gcs_port=gcs.getsockname()[1])
    try:
        sizes, per_datagram, systems = [], [], []
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            try:
                data, _ = gcs.recvfrom(65535)
            except TimeoutError:
                continue
            msgs = parse_datagram(data)
            assert msgs and all(m.get_type() != "BAD_DATA" for m in msgs), "a datagram of broken frames"
            assert sum(len(m.get_msgbuf()) for m in msgs) == len(data), "bytes beyond the datagram's frames"
            sizes.append(len(data))
            per_datagram.append(len(msgs))
            systems.append({m.get_srcSystem() for m in msgs})
        assert len(sizes) > 20 and max(sizes) <= MAX_DATAGRAM_BYTES
        assert sum(per_datagram) > 2 * len(per_datagram), "frames were sent one datagram each"
        assert any(s == {1, 2, 3} for s in systems), "no datagram carried all three vehicles' frames"
    finally:
        stop_host(rh)
        gcs.close()


def test_each_vehicle_numbers_its_frames_one_after_another():
    """MAVLink's sequence number counts a sender's frames (mod 256): what MAVProxy and QGroundControl
    measure link loss by. On the ground station's copy, which mutes nothing, each vehicle's frames
    come numbered without a gap, through the wrap past 255."""
    from swarmctl.runtime.mavlink_frames import parse_datagram

    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)  # room for what comes while the host starts
    gcs.bind(("127.0.0.1", 0))
    gcs.settimeout(0.05)
    rh = start_host(count=2, gcs_port=gcs.getsockname()[1], speedup=10.0)
    try:
        seqs: dict[tuple[int, int], list[int]] = {}
        end = time.monotonic() + 30.0
        while time.monotonic() < end and min((len(v) for v in seqs.values()), default=0) < 300:
            try:
                data, _ = gcs.recvfrom(65535)
            except TimeoutError:
                continue
            for m in parse_datagram(data):
                seqs.setdefault((m.get_srcSystem(), m.get_srcComponent()), []).append(m.get_seq())
        assert {1, 2} <= {sysid for sysid, _ in seqs}, seqs.keys()
        for src, got in seqs.items():
            assert len(got) >= 300, (src, len(got))  # past one wrap of the counter
            gaps = [(a, b) for a, b in zip(got[:-1], got[1:], strict=True) if b != (a + 1) % 256]
            assert not gaps, (src, gaps[:5], rh.host.stats.send_errors)
    finally:
        stop_host(rh)
        gcs.close()


@pytest.mark.parametrize("bad", [["--count", "0"], ["--count", "3", "--speedup", "-1"], ["--count", "2", "--gcs", "x"]])
def test_bad_cli_arguments_give_one_error_line(bad, capsys):
    from simulated_vehicles.cli import main

    with pytest.raises(SystemExit) as e:
        rc = main(bad)
        raise SystemExit(rc)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("swarm-vehicles: error:")


def test_a_vehicle_flown_over_one_parked_on_the_ground_does_not_touch_it_but_over_one_armed_does(vehicles):
    """The host tells the world which vehicles are parked (on the ground, disarmed): flying over one at
    10 m is no contact (its robot may simply not have started); flying over one armed on the ground,
    about to climb, is counted, as any pair in the plane."""
    w = vehicles.host.world
    p0, p1 = w.pos_m[0, 0].copy(), w.pos_m[0, 1].copy()
    c = vehicles.client(0)
    _fly(c, alt=10.0)
    d = float(np.hypot(*(p1 - p0)))
    u = (p1 - p0) / d
    _hold_velocity(c, north=2.0 * u[1], east=2.0 * u[0], sim_s=(d + 3.0) / 2.0)  # over it, and 3 m on
    c.velocity(0.0, 0.0)
    past = w.pos_m[0, 0] - p1
    assert float(past @ u) > 1.0 and abs(float(past[0] * u[1] - past[1] * u[0])) < 0.5  # flew right over it
    assert w.robot_contacts[0] == 0
    other = vehicles.client(1)
    assert other.set_mode(CopterMode.GUIDED, 2) == mav.MAV_RESULT_ACCEPTED
    assert other.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=2) == mav.MAV_RESULT_ACCEPTED
    _hold_velocity(c, north=-4.0 * u[1], east=-4.0 * u[0], sim_s=2.0)  # back over it, well before auto-disarm
    assert vehicles.vehicle(1).armed and w.robot_contacts[0] == 1
