"""A robot's mission log on disk (schema: swarmctl.protocol.mission_log): every record flushed and
fsync'd as it is written, so a robot killed at any moment loses nothing it logged (at worst a torn
last line, which readers skip). A robot restarted with the same id appends to the same log, after
ending a torn line first."""

from __future__ import annotations

import os
from pathlib import Path
from typing import IO

from swarmctl.protocol.mission_log import LogRecord, decode_lines, encode_record


class MissionLog:
    def __init__(self, path: Path):
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        torn = _ends_mid_line(path)
        self._fh: IO[str] | None = open(path, "a", encoding="utf-8")  # open for the whole run
        if torn:  # a robot killed mid-write left half a line: end it, or our first record would join it
            self._fh.write("\n")
            self._fh.flush()

    def write(self, rec: LogRecord) -> None:
        if self._fh is None:
            return
        self._fh.write(encode_record(rec) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


def _ends_mid_line(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            if f.tell() == 0:
                return False
            f.seek(-1, os.SEEK_END)
            return f.read(1) != b"\n"
    except FileNotFoundError:
        return False


def read_log(path: Path) -> list[LogRecord]:
    """Every complete record of a mission log; a torn last line (killed mid-write) is skipped."""
    return decode_lines(path.read_text(encoding="utf-8").splitlines())
