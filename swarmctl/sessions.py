"""The per-user registry of running launches: how `swarm-gcs` with no arguments finds the newest one.

A launch registers a copy of its session file (swarmctl.protocol.session) named by its pid in
`$XDG_RUNTIME_DIR/swarmctl/sessions/`, or `/tmp/swarmctl-<uid>/sessions/`, and removes it when it ends;
an entry whose process is gone (a launch that was killed) is removed by the next reader.
"""

from __future__ import annotations

import os
import tempfile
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
