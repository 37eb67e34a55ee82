"""MAVLink 2 signing on the wire: vehicles with a key obey only correctly signed, fresh frames, count
every other kind, sign what they send, survive a forged far-future frame, and take a new key only
from a trusted path; robots and swarm-gcs refuse bad keys in one line."""

from __future__ import annotations

import socket
import subprocess
import sys
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from simulated_vehicles.autopilot import CopterMode
from swarmctl.netutil import free_udp_base
from swarmctl.runtime.mavlink_frames import parse_datagram
from swarmctl.runtime.mavlink_signing import FrameGuard, key_from_passphrase, sign_outgoing, timestamp_now
from tests.fixtures import RunningHost, start_host, stop_host

KEY = key_from_passphrase("integration-test-passphrase-0001")
OTHER = key_from_passphrase("somebody-elses-passphrase-00002")


@pytest.fixture
def signed() -> RunningHost:
    rh = start_host(signing_key=KEY)
    yield rh
    stop_host(rh)


def _mode_command(enc: mav.MAVLink, mode: int, target: int = 1) -> bytes:
    return mav.MAVLink_command_long_message(
        target, 1, mav.MAV_CMD_DO_SET_MODE, 0, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode, 0, 0, 0, 0, 0
    ).pack(enc)


def _counts(rh: RunningHost) -> dict[str, int]:
    return rh.host.signing_counts()


def _until(cond, timeout_s: float = 5.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


def test_a_signed_client_commands_the_vehicle_and_its_telemetry_is_signed_with_the_key(signed):
    c = signed.client(signing_key=KEY)
    assert c.set_mode(CopterMode.LOITER) == mav.MAV_RESULT_ACCEPTED
    guard = FrameGuard(KEY)
    hb = c.wait("HEARTBEAT", where=lambda m: m.get_srcSystem() == 1)
    assert hb.get_msgbuf()[2] & mav.MAVLINK_IFLAG_SIGNED
    assert guard.check(hb.get_msgbuf()) is None  # signed with the swarm's key
    assert _counts(signed)["accepted"] > 0


@pytest.mark.parametrize(
    "kind",
    ["unsigned", "mavlink1", "bad_signature"],
)
def test_unsigned_wrong_key_and_mavlink1_commands_are_refused_and_counted(signed, kind):
    c = signed.client(signing_key=KEY)  # a genuine listener, to see that no ACK comes back
    c.pump(0.2)
    enc = mav.MAVLink(None, srcSystem=246, srcComponent=190)
    if kind == "bad_signature":
        sign_outgoing(enc, OTHER)
    before = _counts(signed).get(kind, 0)
    for _ in range(5):
        if kind == "mavlink1":
            msg = mav.MAVLink_command_long_message(
                1, 1, mav.MAV_CMD_DO_SET_MODE, 0, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, CopterMode.LOITER,
                0, 0, 0, 0, 0,
            )  # fmt: skip
            c.send_raw(msg.pack(enc, force_mavlink1=True))
        else:
            c.send_raw(_mode_command(enc, CopterMode.LOITER))
    assert _until(lambda: _counts(signed).get(kind, 0) >= before + 5)
    acks = [m for m in c.pump(0.5) if m.get_type() == "COMMAND_ACK"]
    assert acks == [] and signed.vehicle(0).mode == CopterMode.STABILIZE


def test_a_replayed_command_and_a_time_reversed_one_are_refused(signed):
    c = signed.client(signing_key=KEY)
    frame = _mode_command(c.mav, CopterMode.LOITER)
    c.send_raw(frame)
    c.wait("COMMAND_ACK", where=lambda m: m.command == mav.MAV_CMD_DO_SET_MODE)
    assert signed.vehicle(0).mode == CopterMode.LOITER
    assert c.set_mode(CopterMode.STABILIZE) == mav.MAV_RESULT_ACCEPTED
    c.send_raw(frame)  # an attacker replays the recorded LOITER command
    c.mav.signing.timestamp -= 10_000  # and a key holder whose clock went back 0.1 s
    c.send_raw(_mode_command(c.mav, CopterMode.LOITER))
    assert _until(lambda: _counts(signed)["replayed"] >= 1 and _counts(signed)["time_reversed"] >= 1)
    c.pump(0.3)
    assert signed.vehicle(0).mode == CopterMode.STABILIZE


def test_a_forged_far_future_frame_does_not_lock_genuine_commands_out(signed):
    """Stock pymavlink would store the forged timestamp; the vehicle must keep obeying the key holder."""
    c = signed.client(signing_key=KEY)
    forger = mav.MAVLink(None, srcSystem=245, srcComponent=mav.MAV_COMP_ID_MISSIONPLANNER)  # same stream as c
    sign_outgoing(forger, OTHER)
    forger.signing.timestamp = timestamp_now() + 10**12
    c.send_raw(_mode_command(forger, CopterMode.LAND))
    assert _until(lambda: _counts(signed)["bad_signature"] >= 1)
    assert c.set_mode(CopterMode.LOITER) == mav.MAV_RESULT_ACCEPTED
    assert signed.vehicle(0).mode == CopterMode.LOITER


def test_unsigned_radio_status_is_taken_but_cannot_push_the_controller_off_the_stream(signed):
    """RADIO_STATUS may come unsigned (a radio cannot sign), but a stranger sending it from many ports
    must not take the vehicle's peer places from the signed controller."""
    c = signed.client(signing_key=KEY)
    assert c.set_mode(CopterMode.LOITER) == mav.MAV_RESULT_ACCEPTED
    strangers = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(8)]
    radio = mav.MAVLink_radio_status_message(200, 190, 100, 90, 80, 0, 0).pack(mav.MAVLink(None, 51, 68))
    for s in strangers:
        s.bind(("127.0.0.1", 0))  # so their addresses are the ones the vehicle sees
    try:
        for s in strangers:
            s.sendto(radio, ("127.0.0.1", signed.host.base_port))
        wait = time.monotonic() + 1.0
        while time.monotonic() < wait:
            c.pump(0.1)
        peers = set(signed.host.vehicles[0].peers)
        assert c.sock.getsockname() in peers and not peers & {s.getsockname() for s in strangers}
        assert signed.host.vehicles[0].ap is not None and len(strangers) > 4  # more strangers than places
        assert c.wait("HEARTBEAT", 2.0, sysid=1) is not None  # still streamed to
    finally:
        for s in strangers:
            s.close()


def _setup_signing(enc: mav.MAVLink, key: bytes, target: int = 1) -> bytes:
    return mav.MAVLink_setup_signing_message(target, 1, list(key), timestamp_now()).pack(enc)


def _statustext(c, text: str, timeout: float = 3.0):
    return c.wait("STATUSTEXT", timeout, lambda m: text in (m.text if isinstance(m.text, str) else m.text.decode()))


def test_a_keyless_vehicle_takes_setup_signing_on_its_own_loopback_port_then_refuses_unsigned_frames():
    rh = start_host()
    try:
        c = rh.client()
        c.send_raw(_setup_signing(c.mav, KEY))
        _statustext(c, "Signing key set")
        plain = mav.MAVLink(None, srcSystem=246, srcComponent=190)
        c.send_raw(_mode_command(plain, CopterMode.LOITER))
        assert _until(lambda: _counts(rh).get("unsigned", 0) >= 1)
        assert rh.vehicle(0).mode == CopterMode.STABILIZE
        keyed = rh.client(signing_key=KEY)
        assert keyed.set_mode(CopterMode.LOITER) == mav.MAV_RESULT_ACCEPTED
    finally:
        stop_host(rh)


def test_setup_signing_is_refused_unsigned_over_a_signed_link_from_the_ground_station_port_and_while_armed():
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.settimeout(0.05)
    rh = start_host(gcs_port=0)
    try:
        # a keyless vehicle over the ground-station (radio) port: not a trusted path
        gcs.sendto(_setup_signing(mav.MAVLink(None, srcSystem=255, srcComponent=190), KEY),
                   ("127.0.0.1", rh.host.gcs_port))  # fmt: skip
        texts = []
        end = time.monotonic() + 3.0
        while time.monotonic() < end and not texts:
            try:
                data, _ = gcs.recvfrom(65535)
            except TimeoutError:
                continue
            texts += [m.text for m in parse_datagram(data) if m.get_type() == "STATUSTEXT" and "Signing" in m.text]
        assert texts and "untrusted" in texts[0]
        assert rh.host.vehicles[0].guard is None  # still keyless
    finally:
        stop_host(rh)
        gcs.close()
    rh = start_host(signing_key=KEY)
    try:
        c = rh.client(signing_key=KEY)
        plain = mav.MAVLink(None, srcSystem=246, srcComponent=190)
        c.send_raw(_setup_signing(plain, OTHER))  # unsigned, to a vehicle with a key
        assert _until(lambda: _counts(rh).get("unsigned", 0) >= 1)
        assert c.set_mode(CopterMode.GUIDED) == mav.MAV_RESULT_ACCEPTED
        assert c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
        c.send_raw(_setup_signing(c.mav, OTHER))  # signed, but the vehicle is armed
        _statustext(c, "refused: armed")
        assert c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mav.MAV_RESULT_ACCEPTED
        c.send_raw(_setup_signing(c.mav, OTHER))  # signed with the current key, disarmed: a rotation
        _statustext(c, "Signing key set")
        before = _counts(rh).get("bad_signature", 0)
        c.send_raw(_mode_command(c.mav, CopterMode.LAND))  # the old key no longer commands it
        assert _until(lambda: _counts(rh).get("bad_signature", 0) > before)
        rotated = rh.client(sysid=247, signing_key=OTHER)
        assert rotated.set_mode(CopterMode.LOITER) == mav.MAV_RESULT_ACCEPTED
    finally:
        stop_host(rh)


def _cli(module: str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("program", ["robot", "vehicles", "gcs", "launch"])
def test_a_key_file_readable_by_others_or_missing_is_one_line_and_nothing_starts(tmp_path, program):
    loose = tmp_path / "loose.key"
    loose.write_text("a-passphrase-long-enough-000\n")
    loose.chmod(0o644)
    argv = {
        "robot": ("swarmctl.cli", "robot", "--id", "0", "--vehicle", "udpout:127.0.0.1:9", "--signing-key", str(loose)),
        "vehicles": ("simulated_vehicles.cli", "--count", "1", "--signing-key", str(loose)),
        "gcs": ("gcs.cli", "--mavlink", f"udp:127.0.0.1:{free_udp_base(1)}", "--once", "--signing-key", str(loose)),
        "launch": ("swarmctl.cli", "launch", "--robots", "2", "--log-dir", str(tmp_path / "run"),
                   "--signing-key", str(tmp_path / "missing.key")),
    }[program]  # fmt: skip
    r = _cli(*argv)
    err = r.stderr.strip().splitlines()
    assert r.returncode == 2, r.stderr
    assert len(err) == 1 and "signing key file" in err[0] and "Traceback" not in r.stderr, r.stderr
    assert ("chmod 600" in err[0]) if program != "launch" else ("does not exist" in err[0])
