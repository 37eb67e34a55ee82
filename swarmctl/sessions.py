"""The per-user registry of running launches: how `swarm-gcs` with no arguments finds the newest one.

A launch registers a copy of its session file (swarmctl.protocol.session) named by its pid in
`$XDG_RUNTIME_DIR/swarmctl/sessions/`, or `/tmp/swarmctl-<uid>/sessions/`, and removes it when it ends;
an entry whose process is gone (a launch that was killed) is removed by the next reader.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from swarmctl.protocol.session import BadSession, Session, parse


def load(path: Path) -> Session:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise BadSession(f"cannot read session file {path}: {exc.strerror}") from None
    return parse(text, str(path))


def registry_dir() -> Path:
    base = os.environ.get("XDG_RUNTIME_DIR")
    root = Path(base) / "swarmctl" if base else Path(tempfile.gettempdir()) / f"swarmctl-{os.getuid()}"
    return root / "sessions"


def register(session: Session) -> Path:
    """Write the registry's copy (atomically: a reader never sees half a file); returns its path."""
    d = registry_dir()
    d.mkdir(parents=True, exist_ok=True, mode=0o700)
    path = d / f"{session.pid}.json"
    tmp = path.with_suffix(".tmp")
    tmp.write_text(session.to_json(), encoding="utf-8")
    tmp.replace(path)
    return path


def register_new(count: int, build: Callable[[int], Session], max_sysid: int) -> tuple[Session, Path]:
    """Choose the first range of `count` system ids no running launch uses and register the session
    `build(first_sysid)` with it, under a lock: two launches starting at once get different ranges
    (a ground station listening on 14550 hears every launch). No room left: ids from 1, overlapping."""
    d = registry_dir()
    d.mkdir(parents=True, exist_ok=True, mode=0o700)
    with open(d / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        taken = sorted((s.first_sysid, s.first_sysid + s.robots) for s in running_sessions())
        first = 1
        for lo, hi in taken:
            if first + count <= lo:
                break
            first = max(first, hi)
        if first + count - 1 > max_sysid:
            first = 1
        session = build(first)
        return session, register(session)


def newest_running() -> Session | None:
    """The most recently started registered launch that still runs (stale entries are removed)."""
    return max(running_sessions(), key=lambda s: s.started_unix, default=None)


def running_sessions() -> list[Session]:
    """Every registered launch that still runs (stale entries are removed)."""
    d = registry_dir()
    found: list[Session] = []
    for f in d.glob("*.json") if d.is_dir() else []:
        try:
            s = load(f)
        except BadSession:
            continue  # not ours to judge: a half-written or foreign file is skipped
        if running(s):
            found.append(s)
        else:
            f.unlink(missing_ok=True)
    return found


def running(session: Session) -> bool:
    """Whether the launch's process still runs (a pid of another user's process does not count)."""
    try:
        os.kill(session.pid, 0)
    except (ProcessLookupError, PermissionError):
        return False
    return True
