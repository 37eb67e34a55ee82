"""Who may do what on a swarm's Zenoh: user names, the credentials file, and the router's ACL.

Users (Zenoh's user/password authentication, `transport/auth/usrpwd`):

    robot-<id>    one per robot: publishes only its own state and liveliness token
    sensor-<id>   a sensor on robot <id>'s companion computer: publishes only that robot's readings
    gcs           the ground station: reads only (its commands go over signed MAVLink, never Zenoh)
    router-<name> a router meshing with the others: forwards anything of the swarm, and the
                  referees' ground truth between hosts (swarmctl-referee/<swarm>/**), which no
                  robot or ground station may read

A credentials file is TOML, mode 0600, one table of users:

    [users]
    "robot-0" = "kM3...43 characters..."
    "gcs" = "..."

`swarmctl launch` writes one per robot (its own entry only), one for the ground station and the
router's full one; a deployment writes its own. The router's ACL (Zenoh 1.x `access_control`) denies
by default and allows, per subject (user name), exactly the flows above; it is built here as plain
data so it can be tested without a router.
"""

from __future__ import annotations

import re
import tomllib
from typing import Any

from . import keys

GCS_USER = "gcs"
USER_RE = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")  # no ':' (Zenoh's dictionary is user:password lines)
PASSWORD_RE = re.compile(r"^[A-Za-z0-9_.~+/=-]{16,256}$")


class BadCredentials(ValueError):
    """A credentials file that cannot be used: one line saying why."""


def robot_user(robot_id: int) -> str:
    return f"robot-{robot_id}"


def sensor_user(robot_id: int) -> str:
    return f"sensor-{robot_id}"


def router_user(name: str) -> str:
    return f"router-{name}"


def parse_credentials(text: str, where: str) -> dict[str, str]:
    """user -> password from a credentials file's text."""
    try:
        obj = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise BadCredentials(f"{where} is not TOML: {exc}") from None
    users = obj.get("users")
    if not isinstance(users, dict) or not users:
        raise BadCredentials(f"{where} has no [users] table")
    unknown = set(obj) - {"users"}
    if unknown:
        raise BadCredentials(f"{where}: unknown table {sorted(unknown)[0]!r} (only [users])")
    for user, pw in users.items():
        if not USER_RE.match(user):
            raise BadCredentials(f"{where}: user name {user!r} must be 1-64 of A-Z a-z 0-9 _ . -")
        if not isinstance(pw, str) or not PASSWORD_RE.match(pw):
            raise BadCredentials(f"{where}: the password of {user!r} must be 16-256 characters of A-Z a-z 0-9 _.~+/=-")
    return dict(users)


def credentials_text(users: dict[str, str]) -> str:
    lines = ["# Zenoh users of one swarm (mode 0600): user = password", "[users]"]
    lines += [f'"{u}" = "{p}"' for u, p in users.items()]
    return "\n".join(lines) + "\n"


def dictionary_text(users: dict[str, str]) -> str:
    """Zenoh's usrpwd dictionary file: one `user:password` line each."""
    return "".join(f"{u}:{p}\n" for u, p in users.items())


def _rule(rule_id: str, flows: list[str], messages: list[str], key_exprs: list[str]) -> dict[str, Any]:
    return {"id": rule_id, "permission": "allow", "flows": flows, "messages": messages, "key_exprs": key_exprs}


def swarm_acl(swarm: str, users: list[str]) -> dict[str, Any]:
    """The router's `access_control` section for one swarm and these users (names as above; others
    get nothing). Deny by default; what each kind may do is listed in the module's docstring."""
    root = f"{keys.ROOT}/{swarm}"
    everything = f"{root}/**"
    rules = [
        # every member may listen to the swarm, and be sent what it listens to
        _rule("listen", ["ingress", "egress"],
              ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"], [everything]),
        _rule("be-sent", ["egress"], ["put", "delete", "liveliness_token", "reply"], [everything]),
        # routers forward the whole swarm both ways
        _rule("forward", ["ingress", "egress"],
              ["put", "delete", "declare_subscriber", "declare_liveliness_subscriber", "liveliness_token",
               "liveliness_query", "reply", "query", "declare_queryable"],
              [everything, f"{keys.REFEREE_ROOT}/{swarm}/**"]),  # and the referees' truth between hosts
    ]  # fmt: skip
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for user in users:
        own: list[str] = []
        if user.startswith("robot-") and user[6:].isdigit():
            rid = int(user[6:])
            rules.append(_rule(f"publish-{user}", ["ingress"], ["put"], [f"{root}/state/*/*/{rid}"]))
            rules.append(_rule(f"alive-{user}", ["ingress"], ["liveliness_token"], [keys.alive_key(swarm, rid)]))
            own = [f"publish-{user}", f"alive-{user}", "listen", "be-sent"]
        elif user.startswith("sensor-") and user[7:].isdigit():
            rid = int(user[7:])
            rules.append(_rule(f"publish-{user}", ["ingress"], ["put"], [keys.sensor_key(swarm, rid)]))
            own = [f"publish-{user}"]
        elif user == GCS_USER:
            own = ["listen", "be-sent"]
        elif user.startswith("router-"):
            own = ["forward"]
        else:
            continue
        subjects.append({"id": user, "usernames": [user]})
        policies.append({"rules": own, "subjects": [user]})
        if user.startswith("router-"):  # a router we connected to presents its certificate, not a password
            subjects.append({"id": f"{user}-tls", "cert_common_names": [user]})
            policies.append({"rules": own, "subjects": [f"{user}-tls"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}
