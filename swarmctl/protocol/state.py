"""The state message robots exchange over Zenoh: schema v1, one JSON object per message.

    {"v": 1, "id": 3, "step": 120, "pos": [x_m, y_m], "vel": [vx_mps, vy_mps], "mode": 1, "target": 0,
     "I": [I_0 | null, ...], "best_pos": [[x_m, y_m] | null, ...], "best_I": [I | null, ...],
     "est": [[x_m, y_m] | null, ...], "est_step": [step, ...], "captured": [bool, ...],
     "next": [x_m, y_m], "swept": "<base64>"}

One entry per target frequency in every list (M of them); null stands for "none" (not detected, no
best yet, no estimate). `step` is the sensor sample the sender decided on; `mode` a `SearchMode`;
`target` a frequency index or -1. `hello` (optional, true) marks the message a robot sends before its first step: its
intensities are not readings. `swept` (optional, sector sweep only) is
the sender's swept-ground grid, one bit per cell (row-major, least significant bit first), base64.
`next` (optional; readers predict pos + vel x step without it) is
where the sender's setpoint takes it by its next step, under its acceleration limit: the separation
layer keeps clear of that point. Positions are metres in the swarm frame (x east, y north), rounded to
0.1 mm; intensities to 1e-6. `decode` checks everything: a payload that does not fit raises
`BadMessage` (the receiver counts, logs and drops it). Decoded values are plain Python, so a ground
station or a test reads them without numpy.
"""

from __future__ import annotations

import base64
import binascii
import json
import math
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import orjson

SCHEMA_VERSION = 1
MAX_ROBOT_ID = 10_000
MAX_COORD_M = 1e7
MAX_STEP = 2**40
NO_TARGET = -1  # the wire's "no target"

XY = tuple[float, float]


class SearchMode(IntEnum):
    """A robot's search mode (paper §2.2); the core's mode machine moves between them."""

    ROAMING = 0
    SEARCH = 1  # particle swarm (alliance) search for `target`
    CAPTURE = 2  # reached the standard this step; announces and then moves on
    DONE = 3  # every target is known captured: hold position

    @property
    def label(self) -> str:
        """'roaming', 'search', 'capture', 'done': as logs and the ground station show it."""
        return self.name.lower()


class BadMessage(ValueError):
    """A peer sent something that is not a valid v1 state message."""


@dataclass(frozen=True)
class StateRecord:
    """One robot's state message. Tuples hold one entry per target frequency; None = none."""

    robot_id: int
    step: int
    pos_m: XY
    vel_mps: XY
    mode: SearchMode
    target: int | None
    intensity: tuple[float | None, ...]
    best_pos_m: tuple[XY | None, ...]
    best_intensity: tuple[float | None, ...]
    estimate_m: tuple[XY | None, ...]
    estimate_step: tuple[int, ...]
    captured: tuple[bool, ...]
    pos_next_m: XY | None = None  # where the sender expects to be at step + 1
    swept: bytes = b""  # its swept-ground grid (sector sweep only)
    sensed: bool = True  # False for a hello: sent before its first step, it has read nothing yet

    @property
    def n_targets(self) -> int:
        return len(self.captured)

    def estimate_for_target(self) -> XY | None:
        """The estimate of the target this robot is on, if it has one."""
        return None if self.target is None else self.estimate_m[self.target]


def _num(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else round(float(x), 6)


def _xy(p: XY | None) -> list[float] | None:
    if p is None or not (math.isfinite(p[0]) and math.isfinite(p[1])):
        return None
    return [round(float(p[0]), 4), round(float(p[1]), 4)]


def encode(r: StateRecord) -> bytes:
    obj: dict[str, Any] = {
        "v": SCHEMA_VERSION,
        "id": r.robot_id,
        "step": r.step,
        "pos": _xy(r.pos_m),
        "vel": _xy(r.vel_mps),
        "mode": int(r.mode),
        "target": NO_TARGET if r.target is None else r.target,
        "I": [_num(x) for x in r.intensity],
        "best_pos": [_xy(p) for p in r.best_pos_m],
        "best_I": [_num(x) for x in r.best_intensity],
        "est": [_xy(p) for p in r.estimate_m],
        "est_step": list(r.estimate_step),
        "captured": list(r.captured),
    }
    if r.pos_next_m is not None:
        obj["next"] = _xy(r.pos_next_m)
    if r.swept:
        obj["swept"] = base64.b64encode(r.swept).decode()
    if not r.sensed:
        obj["hello"] = True
    return json.dumps(obj, separators=(",", ":")).encode()


def _read_num(x: Any, what: str) -> float | None:
    if x is None:
        return None
    t = type(x)  # exact types: the parser makes no subclasses, and bool (an int) is no number here
    if (t is not float and t is not int) or not -MAX_COORD_M <= x <= MAX_COORD_M:  # NaN fails the range too
        raise BadMessage(f"{what} is not a finite number")
    return float(x)


def _read_nums(xs: list[Any], what: str) -> tuple[float | None, ...]:
    """_read_num over a list, in one loop (a robot decodes every neighbour's lists every step)."""
    out: list[float | None] = []
    for x in xs:
        if x is None:
            out.append(None)
            continue
        t = type(x)
        if (t is not float and t is not int) or not -MAX_COORD_M <= x <= MAX_COORD_M:
            raise BadMessage(f"{what} is not a finite number")
        out.append(float(x))
    return tuple(out)


def _read_xy(x: Any, what: str) -> XY | None:
    if x is None:
        return None
    if type(x) is not list or len(x) != 2:
        raise BadMessage(f"{what} is not [x, y]")
    a, b = x
    ta, tb = type(a), type(b)
    if (
        (ta is not float and ta is not int)
        or (tb is not float and tb is not int)
        or not -MAX_COORD_M <= a <= MAX_COORD_M
        or not -MAX_COORD_M <= b <= MAX_COORD_M
    ):
        _read_num(a, what), _read_num(b, what)  # the error of the first bad coordinate, if any is
        raise BadMessage(f"{what} is not [x, y]")  # ... else one of them is null
    return float(a), float(b)


def _read_xys(xs: list[Any], what: str) -> tuple[XY | None, ...]:
    return tuple([None if x is None else _read_xy(x, what) for x in xs])


def _read_int(x: Any, what: str, lo: int, hi: int) -> int:
    if type(x) is not int or not lo <= x <= hi:  # exact: bool is an int subclass and no integer here
        raise BadMessage(f"{what} must be an integer in {lo}..{hi}")
    return x


def _read_ints(xs: list[Any], what: str, lo: int, hi: int) -> tuple[int, ...]:
    for x in xs:
        if type(x) is not int or not lo <= x <= hi:
            raise BadMessage(f"{what} must be an integer in {lo}..{hi}")
    return tuple(xs)


MAX_SWEPT_BYTES = 1 << 16


def _read_bits(x: Any) -> bytes:
    if x is None:
        return b""
    if not isinstance(x, str) or len(x) > MAX_SWEPT_BYTES * 4 // 3 + 4:
        raise BadMessage("swept must be a base64 string")
    try:
        return base64.b64decode(x, validate=True)
    except (ValueError, binascii.Error):
        raise BadMessage("swept is not base64") from None


_LISTS = ("I", "best_pos", "best_I", "est", "est_step", "captured")


def decode(data: bytes, n_targets: int | None = None) -> StateRecord:
    """bytes -> StateRecord. With `n_targets` every list must have that many entries; without it,
    they must all have the same length. Raises BadMessage."""
    try:
        obj = orjson.loads(data)  # ~4x json.loads; strict RFC 8259 (no NaN literals, 64-bit integers)
    except (ValueError, UnicodeDecodeError) as exc:  # orjson.JSONDecodeError is a ValueError
        raise BadMessage(f"not JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise BadMessage("not a JSON object")
    if obj.get("v") != SCHEMA_VERSION:
        raise BadMessage(f"schema version {obj.get('v')!r}, expected {SCHEMA_VERSION}")
    if n_targets is None:
        first = obj.get("I")
        n_targets = len(first) if isinstance(first, list) else -1
    m = n_targets
    for key in _LISTS:
        v = obj.get(key)
        if type(v) is not list or len(v) != m:
            raise BadMessage(f"{key} must list {m} targets")
    rid = _read_int(obj.get("id"), "id", 0, MAX_ROBOT_ID)
    step = _read_int(obj.get("step"), "step", -MAX_STEP, MAX_STEP)
    pos = _read_xy(obj.get("pos"), "pos")
    if pos is None:
        raise BadMessage("pos is required")
    vel = _read_xy(obj.get("vel"), "vel") or (0.0, 0.0)
    mode = SearchMode(_read_int(obj.get("mode"), "mode", 0, len(SearchMode) - 1))
    target = _read_int(obj.get("target"), "target", NO_TARGET, m - 1)
    captured = obj["captured"]
    for c in captured:
        if c is not True and c is not False:
            raise BadMessage("captured must be booleans")
    return StateRecord(
        robot_id=rid,
        step=step,
        pos_m=pos,
        vel_mps=vel,
        mode=mode,
        target=None if target == NO_TARGET else target,
        intensity=_read_nums(obj["I"], "I"),
        best_pos_m=_read_xys(obj["best_pos"], "best_pos"),
        best_intensity=_read_nums(obj["best_I"], "best_I"),
        estimate_m=_read_xys(obj["est"], "est"),
        estimate_step=_read_ints(obj["est_step"], "est_step", -MAX_STEP, MAX_STEP),
        captured=tuple(captured),
        pos_next_m=_read_xy(obj.get("next"), "next"),
        swept=_read_bits(obj.get("swept")),
        sensed=obj.get("hello") is not True,
    )
