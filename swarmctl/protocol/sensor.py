"""How the signal sensor is reported, over MAVLink or Zenoh, and how control steps are numbered.

Over MAVLink, with standard messages so any tool can graph it: a sensor (the autopilot, or a sensor
board: any component of the vehicle's system) sends one NAMED_VALUE_FLOAT "SIG<k>" per target frequency
k, value = intensity I (Eq. 1), every control step: a value <= 0 means nothing was detected on that
frequency. A step in which the sensor sends nothing at all is a silent one (the robot coasts on its
filters), so a sensor must report its empty frequencies too. Our simulator's autopilot reports only
the detected ones and then NAMED_VALUE_INT "SIGSEQ" = the sample's step number, all with the same
time_boot_ms: SIGSEQ marks the sample, and a robot may decide the moment it arrives; none needs it.

Over Zenoh (a sensor on the companion computer), under keys.sensor_key(swarm, robot): a JSON object
{"readings": [I_0, I_1, ...]} with null (or <= 0) where nothing is detected.

Step numbers are shared by the whole swarm: step k is the control period that starts k * step_s
seconds after STEP_EPOCH_UNIX_S on the vehicles' UTC clock (SYSTEM_TIME.time_unix_usec, GPS time), so
robots on different vehicles agree on them without talking. A vehicle that knows no UTC falls back on
its boot clock (only vehicles booted together, like one simulator's, then agree).
"""

from __future__ import annotations

import json
import math

SIGNAL_PREFIX = "SIG"
SAMPLE_SEQ_NAME = "SIGSEQ"
NAME_MAX_CHARS = 10  # NAMED_VALUE_* name is char[10]
STEP_EPOCH_UNIX_S = 1_767_225_600  # 2026-01-01T00:00:00Z: small step numbers that fit SIGSEQ's int32


def signal_name(frequency: int) -> str:
    name = f"{SIGNAL_PREFIX}{frequency}"
    if len(name) > NAME_MAX_CHARS or frequency < 0:
        raise ValueError(f"frequency {frequency} does not fit a NAMED_VALUE name")
    return name


def frequency_of(name: str) -> int | None:
    """'SIG3' -> 3; anything else (including 'SIGSEQ') -> None."""
    digits = name[len(SIGNAL_PREFIX) :]
    if name.startswith(SIGNAL_PREFIX) and digits.isdigit():
        return int(digits)
    return None


def detected(value: float) -> bool:
    """A reading counts as a detection when it is a positive finite intensity."""
    return math.isfinite(value) and value > 0.0


def step_of(mission_s: float, step_s: float) -> int:
    """The step a moment of mission time (UTC s since STEP_EPOCH_UNIX_S, or boot s) falls in."""
    return math.floor(mission_s / step_s + 1e-9)


class BadSensorPayload(ValueError):
    """A Zenoh sensor payload that is not {"readings": [...]}."""


def encode_readings(readings: list[float | None]) -> bytes:
    return json.dumps({"readings": readings}, separators=(",", ":")).encode()


def decode_readings(payload: bytes, n_frequencies: int) -> dict[int, float]:
    """{frequency: intensity} for every frequency of a Zenoh sensor payload (NaN: nothing detected);
    BadSensorPayload if malformed."""
    try:
        obj = json.loads(payload)
    except (ValueError, UnicodeDecodeError) as exc:
        raise BadSensorPayload(f"not JSON: {exc}") from None
    vals = obj.get("readings") if isinstance(obj, dict) else None
    if not isinstance(vals, list) or len(vals) != n_frequencies:
        raise BadSensorPayload(f'expected {{"readings": [{n_frequencies} numbers or null]}}')
    out: dict[int, float] = {}
    for k, v in enumerate(vals):
        if v is None:
            out[k] = math.nan
            continue
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise BadSensorPayload(f"readings[{k}] is not a finite number: {v!r}")
        out[k] = float(v) if detected(float(v)) else math.nan
    return out
