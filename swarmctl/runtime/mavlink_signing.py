"""MAVLink 2 message signing for every link of a swarm, checked signature first.

The MAVLink 2 signing scheme (mavlink.io, "Message signing"): a signed frame carries a 13-byte
block after its checksum: link id (1 byte), a 48-bit timestamp in 10 us units since 2015-01-01 UTC,
and the first 6 bytes of SHA-256(secret key + header + payload + checksum + link id + timestamp).
A receiver keeps the newest timestamp of every stream (link id, system id, component id) and takes a
frame only if it is newer; a stream it has not heard yet may start at most one minute behind the
receiver's own clock.

Why not pymavlink's own check: its `MAVLink.check_signature` stores a stream's timestamp *before*
it compares the signature, so a single forged frame with a far-future timestamp (no key needed)
makes every genuine frame after it look like a replay: a denial of service on the link. `FrameGuard`
checks the signature first and touches no state for a frame that fails it.

The key is a passphrase in a file (one line of ASCII, mode 0600); the 32-byte secret is its
SHA-256, as MAVProxy's `signing key PASSPHRASE` and `signing setup PASSPHRASE` derive it, so an
operator attaches MAVProxy with the same file's contents.
"""

from __future__ import annotations

import base64
import hashlib
import secrets
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from swarmctl.private_files import PrivateFileError, read_private, write_private

SIGNING_EPOCH_UNIX_S = 1_420_070_400  # 2015-01-01 00:00:00 UTC, the signing timestamps' origin
TICKS_PER_S = 100_000  # signing timestamps count 10 us
NEW_STREAM_SLACK = 60 * TICKS_PER_S  # a new stream may start one minute behind our clock
SIGNATURE_BLOCK_LEN = 13  # link id + 6-byte timestamp + 6-byte signature
MAX_STREAMS = 64  # streams remembered (ArduPilot keeps 16); only correctly signed frames make one
REPLAY_MEMORY = 32  # recent timestamps per stream, to tell a replay from a time-reversed frame
# Unsigned messages a signing receiver still takes: a telemetry radio's own status (ArduPilot's
# accept list), which a radio cannot sign.
ALLOWED_UNSIGNED = frozenset({mav.MAVLINK_MSG_ID_RADIO_STATUS})
MIN_PASSPHRASE_CHARS = 16


class SigningKeyError(ValueError):
    """A signing key file that cannot be used (missing, readable by others, empty, not ASCII)."""


class Rejection(StrEnum):
    MAVLINK1 = "mavlink1"  # MAVLink 1 cannot be signed
    UNSIGNED = "unsigned"
    BAD_SIGNATURE = "bad_signature"  # wrong key, forged or corrupted
    REPLAYED = "replayed"  # a copy of a frame already taken
    TIME_REVERSED = "time_reversed"  # correctly signed, but older than its stream (or a stale new stream)
    TOO_MANY_STREAMS = "too_many_streams"
    MALFORMED = "malformed"


def key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte secret for a passphrase, as MAVProxy derives it."""
    return hashlib.sha256(passphrase.encode("ascii")).digest()


def new_passphrase() -> str:
    """256 random bits as URL-safe base64 (43 ASCII characters: one word for MAVProxy's command line)."""
    return base64.urlsafe_b64encode(secrets.token_bytes(32)).decode("ascii").rstrip("=")


def write_key_file(path: Path) -> bytes:
    """A new passphrase in `path`, created with mode 0600 (never readable by others, even briefly)."""
    passphrase = new_passphrase()
    write_private(path, passphrase + "\n")
    return key_from_passphrase(passphrase)


def load_key_file(path: Path) -> bytes:
    """The secret from a key file; SigningKeyError (one line) when it cannot be trusted or read."""
    try:
        text = read_private(path, "signing key file").strip()
    except PrivateFileError as exc:
        raise SigningKeyError(str(exc)) from None
    if "\n" in text or len(text) < MIN_PASSPHRASE_CHARS or any(c.isspace() for c in text):
        raise SigningKeyError(
            f"signing key file {path} must hold one passphrase of at least {MIN_PASSPHRASE_CHARS} "
            "characters without spaces"
        )
    return key_from_passphrase(text)


def timestamp_now(unix_s: float | None = None) -> int:
    """A signing timestamp (10 us units since 2015) for a UTC time (default: now)."""
    t = time.time() if unix_s is None else unix_s
    return int((max(t, SIGNING_EPOCH_UNIX_S) - SIGNING_EPOCH_UNIX_S) * TICKS_PER_S)


@dataclass
class SigningCounters:
    accepted: int = 0
    rejected: dict[str, int] = field(default_factory=lambda: {r.value: 0 for r in Rejection})

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())


class FrameGuard:
    """One receiver's signing state: checks whole frames, signature first, then freshness."""

    def __init__(self, key: bytes, clock: Callable[[], int] = timestamp_now):
        if len(key) != 32:
            raise ValueError("a MAVLink signing key is 32 bytes")
        self.key, self.clock = key, clock
        self.counters = SigningCounters()
        self._newest: dict[tuple[int, int, int], int] = {}
        self._recent: dict[tuple[int, int, int], deque[int]] = {}
        self.timestamp = clock()  # the newest time we know of: our clock or any accepted frame's

    def check(self, frame: bytes | bytearray) -> Rejection | None:
        """None if the frame is correctly signed and fresh (and then remembered), else why not."""
        verdict = self._verdict(bytes(frame))
        if verdict is None:
            self.counters.accepted += 1
        else:
            self.counters.rejected[verdict.value] += 1
        return verdict

    def _verdict(self, frame: bytes) -> Rejection | None:
        if not frame:
            return Rejection.MALFORMED
        if frame[0] == mav.PROTOCOL_MARKER_V1:
            return Rejection.MAVLINK1
        if frame[0] != mav.PROTOCOL_MARKER_V2 or len(frame) < 10:
            return Rejection.MALFORMED
        msg_id = frame[7] | frame[8] << 8 | frame[9] << 16
        if not frame[2] & mav.MAVLINK_IFLAG_SIGNED:
            return None if msg_id in ALLOWED_UNSIGNED else Rejection.UNSIGNED
        if len(frame) < 12 + SIGNATURE_BLOCK_LEN:
            return Rejection.MALFORMED
        # 1. the signature, before anything is believed or stored
        if hashlib.sha256(self.key + frame[:-6]).digest()[:6] != frame[-6:]:
            return Rejection.BAD_SIGNATURE
        # 2. freshness, per stream
        link_id, ts = frame[-13], int.from_bytes(frame[-12:-6], "little")
        stream = (link_id, frame[5], frame[6])
        newest = self._newest.get(stream)
        if newest is not None and ts <= newest:
            return Rejection.REPLAYED if ts in self._recent[stream] else Rejection.TIME_REVERSED
        if newest is None:
            self.timestamp = max(self.timestamp, self.clock())
            if ts + NEW_STREAM_SLACK < self.timestamp:
                return Rejection.TIME_REVERSED
            if len(self._newest) >= MAX_STREAMS:
                return Rejection.TOO_MANY_STREAMS
            self._recent[stream] = deque(maxlen=REPLAY_MEMORY)
        self._newest[stream] = ts
        self._recent[stream].append(ts)
        self.timestamp = max(self.timestamp, ts)
        return None


def sign_outgoing(encoder: Any, key: bytes, link_id: int = 0) -> None:
    """Make a pymavlink encoder sign every frame it packs (its timestamp from our clock)."""
    encoder.signing.secret_key = key
    encoder.signing.sign_outgoing = True
    encoder.signing.link_id = link_id
    encoder.signing.timestamp = max(encoder.signing.timestamp, timestamp_now())


def advance_clock(encoder: Any, guard: FrameGuard | None = None) -> None:
    """Keep an encoder's timestamps at least at our clock (and at the newest accepted, as the
    signing scheme asks): pymavlink only adds one per frame, so a quiet sender would drift behind
    real time and a receiver that first hears it later would take its frames for stale ones."""
    if encoder.signing.secret_key is None:
        return
    now = timestamp_now() if guard is None else max(timestamp_now(), guard.timestamp)
    encoder.signing.timestamp = max(encoder.signing.timestamp, now)


def guard_parser(parser: Any, guard: FrameGuard) -> None:
    """Put `guard` in front of a pymavlink parser (mavutil's `conn.mav`): every frame it decodes is
    checked first, and a rejected one comes out as BAD_DATA ("signing: <reason>"), as pymavlink
    reports its own rejections. pymavlink's own check is then redundant and is bypassed (it would
    store the timestamp of a frame before knowing it is genuine)."""
    decode = parser.decode

    def checked_decode(msgbuf: bytearray) -> Any:
        verdict = guard.check(msgbuf)
        if verdict is not None:
            raise mav.MAVError(f"signing: {verdict.value}")
        return decode(msgbuf)

    parser.decode = checked_decode
    parser.check_signature = lambda msgbuf, src_system, src_component: True  # already verified
    parser.signing.allow_unsigned_callback = lambda _parser, msg_id: msg_id in ALLOWED_UNSIGNED
