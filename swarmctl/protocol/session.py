"""A running launch's session file: where a ground station attaches to it (MAVLink and Zenoh).

`swarmctl launch` writes `runs/<launch>/session.json` and registers it (swarmctl.sessions: a copy
named by the launch's pid in a per-user folder) while it runs. `swarm-gcs` with no arguments
attaches to the newest registered launch whose process still runs; `--session FILE` picks one. Two
launches on one machine have different ports, so each ground station attaches to its own.

    {"v": 1, "pid": 1234, "started_unix": 1.79e9, "swarm": "s1234", "zenoh": "tcp/127.0.0.1:7447",
     "mavlink": "udpout:127.0.0.1:40123", "vehicles": ["udp:127.0.0.1:40124", ...],
     "streams": ["udp:127.0.0.1:14550"], "origin": [47.397742, 8.545594, 488.0],
     "area_m": [1000.0, 1000.0], "robots": 12, "run_dir": "runs/launch-...", "first_sysid": 1,
     "signing_key": "/abs/runs/launch-.../signing.key",
     "zenoh_credentials": "/abs/runs/launch-.../zenoh/gcs.toml", "detect_range_m": 100.0,
     "comm_range_m": 300.0}

`mavlink` is the vehicle host's ground-station port: a tool that sends it any MAVLink frame (a
heartbeat) is streamed every vehicle's messages from then on.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from typing import Any

SESSION_VERSION = 1
SESSION_FILE = "session.json"


class BadSession(ValueError):
    """A session file that cannot be used: one line saying why."""


@dataclass(frozen=True)
class Session:
    pid: int
    started_unix: float
    swarm: str
    zenoh: str
    mavlink: str
    vehicles: list[str]
    streams: list[str]
    origin: list[float]  # lat_deg, lon_deg, alt_m of the swarm frame's origin
    area_m: list[float]
    robots: int
    run_dir: str
    first_sysid: int = 1  # robot i flies the vehicle with system id first_sysid + i
    signing_key: str = ""  # the MAVLink 2 signing key file (a passphrase, mode 0600); "": unsigned
    zenoh_credentials: str = ""  # the ground station's Zenoh credentials file (user gcs); "": no authentication
    detect_range_m: float = 0.0  # the robots' detection range Rmax (a map's discs and swept grid); 0: unknown
    comm_range_m: float = 0.0  # the robots' radio range Rcom; 0: unknown
    v: int = SESSION_VERSION

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=1) + "\n"

    @property
    def mavlink_address(self) -> tuple[str, int]:
        """(host, port) of the ground-station port."""
        body = self.mavlink.split(":", 1)[1] if self.mavlink.startswith("udpout:") else self.mavlink
        host, _, port = body.rpartition(":")
        return host, int(port)


_FIELDS: dict[str, tuple[type, ...]] = {
    "pid": (int,), "started_unix": (int, float), "swarm": (str,), "zenoh": (str,), "mavlink": (str,),
    "vehicles": (list,), "streams": (list,), "origin": (list,), "area_m": (list,), "robots": (int,),
    "run_dir": (str,), "first_sysid": (int,), "v": (int,),
}  # fmt: skip
_OPTIONAL: dict[str, tuple[type, ...]] = {
    "signing_key": (str,), "zenoh_credentials": (str,), "detect_range_m": (int, float), "comm_range_m": (int, float),
}  # absent: default  # fmt: skip


def _positive(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v > 0


def parse(text: str, where: str) -> Session:
    try:
        obj: Any = json.loads(text)
    except ValueError as exc:
        raise BadSession(f"{where} is not a session file (not JSON: {exc})") from None
    if not isinstance(obj, dict):
        raise BadSession(f"{where} is not a session file (not a JSON object)")
    if obj.get("v") != SESSION_VERSION:
        raise BadSession(f"{where}: session version {obj.get('v')!r}, expected {SESSION_VERSION}")
    for name, types in _FIELDS.items():
        if name not in obj:
            raise BadSession(f"{where}: session file has no {name!r}")
        if isinstance(obj[name], bool) or not isinstance(obj[name], types):
            raise BadSession(f"{where}: session field {name!r} has the wrong type")
    o = obj["origin"]
    if (
        len(o) != 3
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in o)
        or not (-90 <= o[0] <= 90 and -180 <= o[1] <= 180)
    ):
        raise BadSession(f"{where}: session field 'origin' must be [lat, lon, alt]")
    for name in ("vehicles", "streams"):
        if not all(isinstance(v, str) for v in obj[name]):
            raise BadSession(f"{where}: session field {name!r} must be a list of strings")
    a = obj["area_m"]
    if len(a) != 2 or not all(_positive(v) for v in a):
        raise BadSession(f"{where}: session field 'area_m' must be [width, height], positive metres")
    for name, types in _OPTIONAL.items():
        if name in obj and (isinstance(obj[name], bool) or not isinstance(obj[name], types)):
            raise BadSession(f"{where}: session field {name!r} has the wrong type")
    for name in ("detect_range_m", "comm_range_m"):
        if name in obj and not (obj[name] == 0 or _positive(obj[name])):
            raise BadSession(f"{where}: session field {name!r} must be metres (0: unknown)")
    s = Session(**{k: obj[k] for k in _FIELDS}, **{k: obj[k] for k in _OPTIONAL if k in obj})
    try:
        host, port = s.mavlink_address
        if not host or not 0 < port < 65536:
            raise ValueError
    except ValueError:
        raise BadSession(f"{where}: session field 'mavlink' is not udpout:HOST:PORT") from None
    return s
