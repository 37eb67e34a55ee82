"""Files that hold secrets (a signing passphrase, Zenoh passwords): created 0600, refused if others can read them.

A secret readable by every user of the machine is not a secret: like ssh with a private key, we
refuse such a file in one line rather than use it.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path


class PrivateFileError(ValueError):
    """A secret file that cannot be trusted or read: one line saying why."""


def write_private(path: Path, text: str) -> None:
    """Create `path` with mode 0600 from the start (never briefly readable); never overwrite one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w", encoding="ascii") as f:
        f.write(text)


def read_private(path: Path, what: str) -> str:
    """The text of a secret file; `what` names it in the error ("signing key file")."""
    try:
        st = path.stat()
    except FileNotFoundError:
        raise PrivateFileError(f"{what} {path} does not exist") from None
    except OSError as exc:
        raise PrivateFileError(f"{what} {path}: {exc.strerror}") from None
    if not stat.S_ISREG(st.st_mode):
        raise PrivateFileError(f"{what} {path} is not a regular file")
    if st.st_mode & 0o077:
        raise PrivateFileError(
            f"{what} {path} is readable by others (mode {stat.S_IMODE(st.st_mode):04o}): chmod 600 it"
        )
    try:
        return path.read_text(encoding="ascii")
    except UnicodeDecodeError:
        raise PrivateFileError(f"{what} {path} is not ASCII text") from None
    except OSError as exc:
        raise PrivateFileError(f"{what} {path}: {exc.strerror}") from None
