"""A robot's mission log: JSON lines, flushed and fsync'd at every event, so a robot killed at any
moment loses nothing it logged (at worst a torn last line, which readers skip)."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import IO, Any


class MissionLog:
    def __init__(self, path: Path):
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._fh: IO[str] | None = open(path, "a", encoding="utf-8")

    def event(self, kind: str, step: int | None = None, **fields: Any) -> None:
        if self._fh is None:
            return
        rec = {"t_wall": round(time.time(), 3), "event": kind}
        if step is not None:
            rec["step"] = step
        rec.update(fields)
        self._fh.write(json.dumps(rec, separators=(",", ":")) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


def read_log(path: Path) -> list[dict[str, Any]]:
    """Every complete record; a torn last line (killed mid-write) is skipped."""
    out = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            out.append(json.loads(line))
        except ValueError:
            continue
    return out
