"""The simulator's ground-truth file: schema v1, JSON lines. Only the simulator writes it and only the
referee (and tests) read it: no robot is ever handed this file or its contents.

    {"kind": "header", "v": 1, "targets_m": [[x, y], ...], "start_m": [[x, y], ...], "seed": S,
     "area_m": [w, h], "detect_range_m": R, "signal_power": P, "home": [lat_deg, lon_deg, alt_m]}
    {"kind": "sample", "t_s": 12.0, "seq": 12, "pos_m": [[x, y, alt], ...],
     "target_distance_m": [[d_0, ...], ...], "sensed": [[[k, I], ...], ...],
     "robot_contacts": 0, "target_contacts": 0, "modes": [4, ...], "armed": [true, ...]}

One sample line per sensor sample (`seq` is the SIGSEQ number the robots decide on): true positions
(world metres and altitude), the true distance of every vehicle to every target, what each vehicle's
sensor reported, the contact counters so far, and each vehicle's Copter mode and armed state.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from typing import Any

SCHEMA_VERSION = 1


class BadTruthRecord(ValueError):
    """A line of a truth file that is not a v1 record."""


@dataclass(frozen=True)
class TruthHeader:
    targets_m: list[list[float]]
    start_m: list[list[float]]
    seed: int
    area_m: list[float]
    detect_range_m: float
    signal_power: float
    home: list[float]

    def to_line(self) -> str:
        return json.dumps({"kind": "header", "v": SCHEMA_VERSION, **asdict(self)})


@dataclass(frozen=True)
class TruthSample:
    t_s: float
    seq: int
    pos_m: list[list[float]]  # per vehicle [x, y, alt]
    target_distance_m: list[list[float]]  # per vehicle, per target
    sensed: list[list[tuple[int, float]]]  # per vehicle: (frequency, intensity) it reported
    robot_contacts: int
    target_contacts: int
    modes: list[int]
    armed: list[bool]

    def to_line(self) -> str:
        return json.dumps({"kind": "sample", **asdict(self)})

    def detected_by_anyone(self) -> bool:
        return any(self.sensed)


def _fields(names: list[str], obj: dict[str, Any]) -> dict[str, Any]:
    missing = [n for n in names if n not in obj]
    if missing:
        raise BadTruthRecord(f"{obj.get('kind')} record lacks {', '.join(missing)}")
    return {n: obj[n] for n in names}


def decode_line(line: str) -> TruthHeader | TruthSample:
    try:
        obj = json.loads(line)
    except ValueError as exc:
        raise BadTruthRecord(f"not JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise BadTruthRecord("not a JSON object")
    kind = obj.get("kind")
    if kind == "header":
        if obj.get("v") != SCHEMA_VERSION:
            raise BadTruthRecord(f"truth schema {obj.get('v')!r}, expected {SCHEMA_VERSION}")
        return TruthHeader(**_fields([f.name for f in fields(TruthHeader)], obj))
    if kind == "sample":
        rec = _fields([f.name for f in fields(TruthSample)], obj)
        rec["sensed"] = [[(int(k), float(v)) for k, v in hits] for hits in rec["sensed"]]
        return TruthSample(**rec)
    raise BadTruthRecord(f"unknown record kind {kind!r}")
