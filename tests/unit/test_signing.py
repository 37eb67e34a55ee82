"""MAVLink 2 signing, checked signature first: every kind of bad frame is refused and counted, and
no frame without the key can disturb the state genuine frames are checked against."""

from __future__ import annotations

import os

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from swarmctl.runtime.mavlink_signing import (
    FrameGuard,
    Rejection,
    SigningKeyError,
    guard_parser,
    key_from_passphrase,
    load_key_file,
    sign_outgoing,
    timestamp_now,
    write_key_file,
)

KEY = key_from_passphrase("correct-horse-battery-staple-42")
OTHER = key_from_passphrase("another-passphrase-entirely-0")


def _encoder(key: bytes | None, sysid: int = 3, comp: int = 191) -> mav.MAVLink:
    enc = mav.MAVLink(None, srcSystem=sysid, srcComponent=comp)
    if key is not None:
        sign_outgoing(enc, key)
    return enc


def _heartbeat(enc: mav.MAVLink, force_mavlink1: bool = False) -> bytes:
    return mav.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3).pack(enc, force_mavlink1=force_mavlink1)


def test_the_key_is_the_passphrase_sha256_as_mavproxy_derives_it():
    import hashlib

    assert KEY == hashlib.sha256(b"correct-horse-battery-staple-42").digest()


def test_genuine_frames_pass_and_every_bad_kind_is_refused_and_counted():
    g = FrameGuard(KEY)
    ours = _encoder(KEY)
    first = _heartbeat(ours)
    assert g.check(first) is None
    assert g.check(_heartbeat(ours)) is None
    assert g.check(first) is Rejection.REPLAYED
    assert g.check(_heartbeat(_encoder(None))) is Rejection.UNSIGNED
    assert g.check(_heartbeat(_encoder(None), force_mavlink1=True)) is Rejection.MAVLINK1
    assert g.check(_heartbeat(_encoder(OTHER))) is Rejection.BAD_SIGNATURE
    tampered = bytearray(_heartbeat(ours))
    tampered[12] ^= 0x01  # a payload byte
    assert g.check(tampered) is Rejection.BAD_SIGNATURE
    assert g.check(b"") is Rejection.MALFORMED
    assert g.counters.accepted == 2
    assert g.counters.rejected == {
        "mavlink1": 1, "unsigned": 1, "bad_signature": 2, "replayed": 1, "time_reversed": 0,
        "too_many_streams": 0, "malformed": 1,
    }  # fmt: skip


def test_a_correctly_signed_frame_older_than_its_stream_is_time_reversed():
    g = FrameGuard(KEY)
    ours = _encoder(KEY)
    assert g.check(_heartbeat(ours)) is None
    ours.signing.timestamp -= 500  # a sender whose clock went back
    assert g.check(_heartbeat(ours)) is Rejection.TIME_REVERSED
    stale = _encoder(KEY, sysid=4)
    stale.signing.timestamp = timestamp_now() - 120 * 100_000  # a new stream two minutes behind us
    assert g.check(_heartbeat(stale)) is Rejection.TIME_REVERSED


def test_a_forged_far_future_frame_does_not_lock_out_genuine_traffic():
    """Stock pymavlink stores the forged frame's timestamp before checking its signature; after
    that every genuine frame is 'old'. Show the stock behaviour, then that the guard is immune."""
    forger = _encoder(OTHER)  # same stream (link 0, system 3, component 191), wrong key
    forger.signing.timestamp = timestamp_now() + 10**12  # ~4 months ahead
    forged = _heartbeat(forger)
    ours = _encoder(KEY)

    stock = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    stock.signing.secret_key = KEY
    assert stock.parse_buffer(_heartbeat(ours))[0].get_type() == "HEARTBEAT"
    with pytest.raises(mav.MAVError):
        stock.parse_buffer(forged)
    with pytest.raises(mav.MAVError):  # the genuine frame is now refused: the stock weakness
        stock.parse_buffer(_heartbeat(ours))

    guarded = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    guarded.robust_parsing = True
    sign_outgoing(guarded, KEY)
    g = FrameGuard(KEY)
    guard_parser(guarded, g)
    kinds = [m.get_type() for f in (_heartbeat(ours), forged, _heartbeat(ours), _heartbeat(ours))
             for m in guarded.parse_buffer(f) or []]  # fmt: skip
    assert kinds == ["HEARTBEAT", "BAD_DATA", "HEARTBEAT", "HEARTBEAT"]
    assert g.counters.rejected["bad_signature"] == 1 and g.counters.accepted == 3


def test_a_guarded_parser_reports_rejections_as_bad_data_and_takes_unsigned_radio_status():
    p = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    p.robust_parsing = True
    sign_outgoing(p, KEY)
    g = FrameGuard(KEY)
    guard_parser(p, g)
    unsigned = _encoder(None)
    (bad,) = p.parse_buffer(_heartbeat(unsigned))
    assert bad.get_type() == "BAD_DATA" and "signing: unsigned" in bad.reason
    radio = mav.MAVLink_radio_status_message(200, 190, 100, 90, 80, 0, 0).pack(unsigned)
    (ok,) = p.parse_buffer(radio)
    assert ok.get_type() == "RADIO_STATUS"


def test_streams_are_bounded_and_only_signed_frames_make_one():
    g = FrameGuard(KEY)
    for sysid in range(1, 70):
        g.check(_heartbeat(_encoder(KEY, sysid=sysid)))
    assert g.counters.accepted == 64 and g.counters.rejected["too_many_streams"] == 5


def test_key_files_are_created_private_and_checked(tmp_path):
    path = tmp_path / "run" / "signing.key"
    key = write_key_file(path)
    assert os.stat(path).st_mode & 0o777 == 0o600
    assert load_key_file(path) == key
    with pytest.raises(FileExistsError):
        write_key_file(path)  # never overwrite a swarm's key
    os.chmod(path, 0o644)
    with pytest.raises(SigningKeyError, match="readable by others .*chmod 600"):
        load_key_file(path)
    with pytest.raises(SigningKeyError, match="does not exist"):
        load_key_file(tmp_path / "missing.key")
    short = tmp_path / "short.key"
    short.write_text("abc\n")
    short.chmod(0o600)
    with pytest.raises(SigningKeyError, match="at least 16"):
        load_key_file(short)
    binary = tmp_path / "binary.key"
    binary.write_bytes(bytes(range(128, 200)))
    binary.chmod(0o600)
    with pytest.raises(SigningKeyError, match="not ASCII"):
        load_key_file(binary)
