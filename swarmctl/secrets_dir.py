"""A swarm's secrets directory: everything its hosts share to run one secured swarm.

`swarmctl secrets DIR --robots N --swarm NAME --router NAME=HOST[,HOST]...` writes, once, and copies
are carried to each host (private files 0600):

    DIR/swarm.json            the manifest: swarm name, robot count, routers and their hosts
    DIR/signing.key           the MAVLink 2 signing passphrase (swarmctl.runtime.mavlink_signing)
    DIR/zenoh/users.toml      every Zenoh user (a router's dictionary)
    DIR/zenoh/<user>.toml     one user each: robot-<i>, gcs, router-<name> (hand each only its own)
    DIR/tls/ca.pem, ca.key    the swarm's CA; keep ca.key off the aircraft
    DIR/tls/router-<name>.pem/.key  each router's certificate for its hosts

`swarmctl router --secrets DIR --name NAME` then needs nothing else, and robots take
`--signing-key DIR/signing.key --zenoh-credentials DIR/zenoh/robot-<i>.toml --zenoh-ca DIR/tls/ca.pem`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import swarmctl.credentials as credentials
from swarmctl.private_files import write_private
from swarmctl.protocol import access

MANIFEST = "swarm.json"


class BadSecrets(ValueError):
    """A secrets directory that cannot be used (or made): one line."""


@dataclass(frozen=True)
class SwarmSecrets:
    root: Path
    swarm: str
    robots: int
    routers: dict[str, list[str]]  # name -> host names / addresses its certificate is valid for

    @property
    def signing_key(self) -> Path:
        return self.root / "signing.key"

    @property
    def users_file(self) -> Path:
        return self.root / "zenoh" / "users.toml"

    def credentials(self, user: str) -> Path:
        return self.root / "zenoh" / f"{user}.toml"

    @property
    def ca(self) -> Path:
        return self.root / "tls" / "ca.pem"

    def router_cert(self, name: str) -> tuple[Path, Path]:
        return (
            self.root / "tls" / f"{access.router_user(name)}.pem",
            self.root / "tls" / f"{access.router_user(name)}.key",
        )


def create(root: Path, swarm: str, robots: int, routers: dict[str, list[str]]) -> SwarmSecrets:
    """Write a new secrets directory (refuses to overwrite one)."""
    from swarmctl.runtime.mavlink_signing import write_key_file

    if (root / MANIFEST).exists() or (root / "signing.key").exists() or (root / "zenoh").exists():
        raise BadSecrets(f"{root} already holds a swarm's secrets (or part of them): refusing to overwrite them")
    import swarmctl.tls as tls

    try:
        tls.require()  # fail before writing anything when cryptography is missing
    except tls.TlsUnavailable as exc:
        raise BadSecrets(str(exc)) from None
    if not access.USER_RE.match(swarm) or not robots >= 1:
        raise BadSecrets("a swarm needs a name of A-Z a-z 0-9 _ . - and at least one robot")
    s = SwarmSecrets(root, swarm, robots, routers)
    root.mkdir(parents=True, exist_ok=True)
    write_key_file(s.signing_key)
    users = {access.robot_user(i): credentials.new_password() for i in range(robots)}
    users[access.GCS_USER] = credentials.new_password()
    users |= {access.router_user(n): credentials.new_password() for n in routers}
    credentials.write(s.users_file, users)
    for user, pw in users.items():
        credentials.write(s.credentials(user), {user: pw})
    ca = tls.make_ca(root / "tls", swarm)
    for name, hosts in routers.items():
        tls.issue(ca, root / "tls", access.router_user(name), hosts)
    write_private(root / MANIFEST, json.dumps({"v": 1, "swarm": swarm, "robots": robots, "routers": routers}) + "\n")
    return s


def load(root: Path) -> SwarmSecrets:
    try:
        obj = json.loads((root / MANIFEST).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BadSecrets(f"{root} is not a secrets directory (no {MANIFEST}; make one with swarmctl secrets)") from None
    except (OSError, ValueError) as exc:
        raise BadSecrets(f"{root / MANIFEST}: {exc}") from None
    try:
        return SwarmSecrets(
            root, str(obj["swarm"]), int(obj["robots"]), {str(k): list(v) for k, v in obj["routers"].items()}
        )
    except (KeyError, TypeError, ValueError, AttributeError):
        raise BadSecrets(f"{root / MANIFEST} is not a swarm manifest") from None
