"""Zenoh credentials files on disk (format and users: swarmctl.protocol.access)."""

from __future__ import annotations

import secrets
from dataclasses import dataclass
from pathlib import Path

from swarmctl.private_files import PrivateFileError, read_private, write_private
from swarmctl.protocol.access import BadCredentials, credentials_text, parse_credentials


@dataclass(frozen=True)
class Login:
    """One Zenoh user's name and password (never printed: repr hides the password)."""

    user: str
    password: str

    def __repr__(self) -> str:
        return f"Login({self.user!r}, <password>)"


def new_password() -> str:
    return secrets.token_urlsafe(32)  # 43 characters, 256 random bits


def load(path: Path) -> dict[str, str]:
    try:
        return parse_credentials(read_private(path, "credentials file"), str(path))
    except PrivateFileError as exc:
        raise BadCredentials(str(exc)) from None


def login(path: Path, user: str) -> Login:
    """`user`'s login from a credentials file (a robot's own file, or a deployment's shared one)."""
    users = load(path)
    if user not in users:
        raise BadCredentials(f"credentials file {path} has no user {user!r}")
    return Login(user, users[user])


def write(path: Path, users: dict[str, str]) -> None:
    write_private(path, credentials_text(users))
