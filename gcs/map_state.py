"""What the live map draws, as one JSON-able message built from the ground station's picture.

Everything here comes from MAVLink (positions, headings, flight modes, link health) and from the
robots' Zenoh state messages (search modes, alliances, estimates, captures, swept ground); nothing
from ground truth, which the ground station never has. The message is whole: a browser that connects
late or reconnects gets everything in its first one ("full", with each vehicle's track tail), and
every later one ("state") carries all of it but the tails, which the page extends itself.
"""

from __future__ import annotations

import base64
import math
from dataclasses import dataclass
from itertools import islice
from typing import Any

from swarmctl.protocol.swept_grid import grid_bytes, grid_shape

from .model import SwarmPicture

TRACK_TAIL_POINTS = 300  # points a track tail keeps (the watcher records one per metre moved)


@dataclass(frozen=True)
class MapFrame:
    """What the ground station knows of the mission's geometry (from the launch's session file, or flags).

    area_m: the search area, whose edges are the vehicles' fence; None: unknown (the page fits the view to
    what it sees). detect_range_m (Rmax) and comm_range_m (Rcom): the discs drawn around a robot; 0: unknown.
    """

    area_m: tuple[float, float] | None = None
    detect_range_m: float = 0.0
    comm_range_m: float = 0.0

    def grid(self) -> tuple[int, int, float] | None:
        """(columns, rows, cell size m) of the swept-ground grid the robots share, if it can be known."""
        if self.area_m is None or self.detect_range_m <= 0:
            return None
        return grid_shape(self.area_m, self.detect_range_m)


def _finite(x: float, nd: int) -> float | None:
    return round(x, nd) if math.isfinite(x) else None


def swept_union(p: SwarmPicture, frame: MapFrame) -> str | None:
    """Every robot's swept grid OR-ed, base64 (row-major bits, least significant first, as on the wire)."""
    if frame.area_m is None or frame.detect_range_m <= 0:  # no grid can be known (MapFrame.grid)
        return None
    size = grid_bytes(frame.area_m, frame.detect_range_m)
    acc = 0
    for r in p.robots.values():
        if len(r.swept) == size:  # a grid of another size is another mission's: not ours to draw
            acc |= int.from_bytes(r.swept, "little")
    return base64.b64encode(acc.to_bytes(size, "little")).decode() if acc else None


def map_message(p: SwarmPicture, frame: MapFrame, *, full: bool, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The map's message: "full" (with track tails) for a new browser, "state" for the rest."""
    snap = p.snapshot()
    robots, tracks = [], {}
    for row in snap["robots"]:
        v = p.vehicles.get(row["sysid"])
        row = dict(row)
        row["heading_deg"] = None if v is None else _finite(v.heading_deg, 1)
        row["critical"] = bool(v.critical) if v is not None else False
        robots.append(row)
        if full and v is not None and v.track:  # the newest points only: the deque holds up to 20,000
            tail = list(islice(reversed(v.track), TRACK_TAIL_POINTS))[::-1]
            tracks[str(row["robot_id"])] = [[round(x, 1), round(y, 1)] for x, y in tail]
    captures = [
        {"robot_id": r.robot_id, "target": t, "position_m": [round(x, 1), round(y, 1)]}
        for r in p.robots.values()
        for x, y, t in r.captures
    ]
    grid = frame.grid()
    msg: dict[str, Any] = {
        "type": "full" if full else "state",
        "area_m": None if frame.area_m is None else list(frame.area_m),
        "detect_range_m": frame.detect_range_m,
        "comm_range_m": frame.comm_range_m,
        "grid": None if grid is None else {"nx": grid[0], "ny": grid[1], "cell_m": grid[2]},
        "swept": swept_union(p, frame),
        "step": snap["step"],
        "mission_step": snap["mission_step"],
        "captured": snap["captured"],
        "targets_total": snap["targets_total"],
        "robots": robots,
        "targets": snap["targets"],
        "captures": captures,
        "alerts": snap["alerts"],
        "mavlink_msgs_per_s": snap["mavlink_msgs_per_s"],
        "zenoh_msgs_per_s": snap["zenoh_msgs_per_s"],
        "bad_zenoh_messages": snap["bad_zenoh_messages"],
        "bad_mavlink_frames": snap["bad_mavlink_frames"],
    }
    if full:
        msg["tracks"] = tracks
        msg["track_tail_points"] = TRACK_TAIL_POINTS
    if extra:
        msg.update(extra)
    return msg
