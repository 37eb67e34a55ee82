"""The state message robots exchange over Zenoh: schema v1, JSON, one object per message.

    {"v": 1, "id": 3, "step": 120, "pos": [x_m, y_m], "vel": [vx_mps, vy_mps], "mode": 1, "target": 0,
     "I": [I_0 | null, ...], "best_pos": [[x_m, y_m] | null, ...], "best_I": [I | null, ...],
     "est": [[x_m, y_m] | null, ...], "est_step": [step, ...], "captured": [bool, ...]}

One entry per target frequency in every list (M of them). null stands for NaN (not detected, no
best, no estimate). `step` is the sensor sample the sender decided on. Decoding checks everything:
a message that does not fit raises `BadMessage` (the caller counts, logs and drops it).
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from swarmctl.core.state import StateMessage

SCHEMA_VERSION = 1
MAX_ROBOT_ID = 10_000
MAX_COORD_M = 1e7


class BadMessage(ValueError):
    """A peer sent something that is not a valid v1 state message."""


def _f(x: float) -> float | None:
    return None if not math.isfinite(x) else round(float(x), 6)


def _xy(p: np.ndarray) -> list[float] | None:
    return None if not (math.isfinite(p[0]) and math.isfinite(p[1])) else [round(float(p[0]), 4), round(float(p[1]), 4)]


def encode(msg: StateMessage, step: int) -> bytes:
    """Row 0 of a (1, ...) StateMessage -> bytes."""
    m = msg.intensity.shape[-1]
    obj = {
        "v": SCHEMA_VERSION,
        "id": int(msg.robot_id[0]),
        "step": int(step),
        "pos": _xy(msg.pos_m[0]),
        "vel": _xy(msg.vel_mps[0]),
        "mode": int(msg.mode[0]),
        "target": int(msg.target[0]),
        "I": [_f(msg.intensity[0, k]) for k in range(m)],
        "best_pos": [_xy(msg.best_pos_m[0, k]) for k in range(m)],
        "best_I": [_f(msg.best_intensity[0, k]) for k in range(m)],
        "est": [_xy(msg.estimate_m[0, k]) for k in range(m)],
        "est_step": [int(msg.estimate_step[0, k]) for k in range(m)],
        "captured": [bool(msg.captured[0, k]) for k in range(m)],
    }
    return json.dumps(obj, separators=(",", ":")).encode()


def _num(x: Any, what: str) -> float:
    if x is None:
        return math.nan
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) or abs(x) > MAX_COORD_M:
        raise BadMessage(f"{what} is not a finite number")
    return float(x)


def _pair(x: Any, what: str) -> tuple[float, float]:
    if x is None:
        return math.nan, math.nan
    if not isinstance(x, list) or len(x) != 2:
        raise BadMessage(f"{what} is not [x, y]")
    return _num(x[0], what), _num(x[1], what)


def _int(x: Any, what: str, lo: int, hi: int) -> int:
    if isinstance(x, bool) or not isinstance(x, int) or not lo <= x <= hi:
        raise BadMessage(f"{what} must be an integer in {lo}..{hi}")
    return x


def decode(data: bytes, n_targets: int) -> tuple[int, StateMessage]:
    """bytes -> (step, (1,)-row StateMessage). Raises BadMessage."""
    try:
        obj = json.loads(data)
    except (ValueError, UnicodeDecodeError) as exc:
        raise BadMessage(f"not JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise BadMessage("not a JSON object")
    if obj.get("v") != SCHEMA_VERSION:
        raise BadMessage(f"schema version {obj.get('v')!r}, expected {SCHEMA_VERSION}")
    m = n_targets
    for key in ("I", "best_pos", "best_I", "est", "est_step", "captured"):
        if not isinstance(obj.get(key), list) or len(obj[key]) != m:
            raise BadMessage(f"{key} must list {m} targets")
    rid = _int(obj.get("id"), "id", 0, MAX_ROBOT_ID)
    step = _int(obj.get("step"), "step", -(2**40), 2**40)
    pos = _pair(obj.get("pos"), "pos")
    if not all(math.isfinite(c) for c in pos):
        raise BadMessage("pos is required")
    vel = _pair(obj.get("vel"), "vel")
    mode = _int(obj.get("mode"), "mode", 0, 3)
    target = _int(obj.get("target"), "target", -1, m - 1)
    if not all(isinstance(c, bool) for c in obj["captured"]):
        raise BadMessage("captured must be booleans")
    row = StateMessage(
        robot_id=np.array([rid], np.int64),
        pos_m=np.array([pos]),
        vel_mps=np.nan_to_num(np.array([vel])),
        mode=np.array([mode], np.int64),
        target=np.array([target], np.int64),
        intensity=np.array([[_num(x, "I") for x in obj["I"]]]),
        best_pos_m=np.array([[_pair(x, "best_pos") for x in obj["best_pos"]]]).reshape(1, m, 2),
        best_intensity=np.array([[_num(x, "best_I") for x in obj["best_I"]]]),
        estimate_m=np.array([[_pair(x, "est") for x in obj["est"]]]).reshape(1, m, 2),
        estimate_step=np.array([[_int(x, "est_step", -(2**40), 2**40) for x in obj["est_step"]]], np.int64),
        captured=np.array([obj["captured"]], bool),
    )
    return step, row
