"""Constants and small helpers shared by several test modules (tests never import each other)."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

from swarmctl.config import scenario
from swarmctl.protocol.mission_log import LogRecord
from swarmctl.runtime.mission_log import read_log

# A small, quick world for episodes in the batch engine: 8 robots, 2 random targets, 700 x 700.
SMALL_EPISODE = scenario(
    robots=8, targets_count=2, area_width_m=700.0, area_height_m=700.0, detect_range_m=120.0, max_steps=1500
)
# A small world for real robot processes: 6 robots, one target, 500 x 500 (a launch takes ~10 s at 20x).
SMALL_LAUNCH = scenario(
    robots=6, area_width_m=500.0, area_height_m=500.0, detect_range_m=120.0, targets=((260.0, 240.0),)
)
LAUNCH_SPEEDUP = 20.0


def robot_logs(run_dir: Path) -> dict[int, list[LogRecord]]:
    """Every robot's mission log of a launch's run folder, by robot id."""
    return {int(p.stem.split("_")[1]): read_log(p) for p in sorted((run_dir / "robots").glob("robot_*.jsonl"))}


def truth_lines(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "world" / "truth.jsonl").read_text().splitlines() if line]


def wait_for(cond: Callable[[], bool], timeout_s: float, every_s: float = 0.05) -> bool:
    """Poll `cond` until it holds or `timeout_s` passes (wall); True if it held. An event wait, not a sleep:
    the timeout is only a bound for a broken run, generous for a loaded 2-core machine."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(every_s)
    return cond()
