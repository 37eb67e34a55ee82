"""Zenoh authentication and access control, against a real router: a wrong password cannot open a
session, the router's ACL drops a robot's put on another robot's key and its token for another
robot's liveliness, the ground station can read but not publish, and a receiver drops (and counts)
a state message whose robot id is not its key's."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import zenoh

import swarmctl.credentials as credentials
from swarmctl.credentials import Login
from swarmctl.netutil import free_tcp_port
from swarmctl.private_files import write_private
from swarmctl.protocol import access, keys
from swarmctl.protocol.state import SearchMode, StateRecord, encode
from swarmctl.runtime.events import PeerBad, PeerState
from swarmctl.runtime.zenoh_link import RouterSecurity, RouterUnreachable, ZenohLink, open_router, session_config
from tests.fixtures import wait_for

SWARM = "sec"


def _record(robot_id: int, step: int = 1) -> StateRecord:
    return StateRecord(robot_id, step, (50.0, 50.0), (0.0, 0.0), SearchMode.ROAMING, None, (None,), (None,), (None,),
                       (None,), (0,), (False,))  # fmt: skip


@pytest.fixture
def secured(tmp_path: Path):
    users = {access.robot_user(1): credentials.new_password(), access.robot_user(2): credentials.new_password(),
             access.GCS_USER: credentials.new_password()}  # fmt: skip
    dictionary = tmp_path / "dictionary.txt"
    write_private(dictionary, access.dictionary_text(users))
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = open_router(endpoint, security=RouterSecurity(dictionary, access.swarm_acl(SWARM, list(users))))
    yield endpoint, users
    router.close()


def _session(endpoint: str, user: str, password: str) -> zenoh.Session:
    return zenoh.open(session_config("client", [endpoint], login=Login(user, password)))


def test_a_wrong_password_or_an_unknown_user_cannot_open_a_session(secured):
    endpoint, users = secured
    for user, pw in ((access.robot_user(1), "not-the-password-at-all"), ("robot-9", users["robot-1"]), (None, None)):
        with pytest.raises(RouterUnreachable):
            ZenohLink(SWARM, 1, endpoint, cell_m=100.0, radius_m=100.0, n_targets=1,
                      login=None if user is None else Login(user, pw))  # fmt: skip
    ok = ZenohLink(SWARM, 1, endpoint, cell_m=100.0, radius_m=100.0, n_targets=1,
                   login=Login("robot-1", users["robot-1"]))  # fmt: skip
    try:
        assert wait_for(ok.router_connected, 10)
    finally:
        ok.close()


def test_the_acl_drops_a_robots_put_on_another_robots_key_and_lets_its_own_through(secured):
    endpoint, users = secured
    r1 = _session(endpoint, "robot-1", users["robot-1"])
    gcs = _session(endpoint, access.GCS_USER, users[access.GCS_USER])
    r2 = ZenohLink(SWARM, 2, endpoint, cell_m=100.0, radius_m=100.0, n_targets=1,
                   login=Login("robot-2", users["robot-2"]))  # fmt: skip
    seen: list[str] = []
    sub = gcs.declare_subscriber(keys.all_states(SWARM), lambda s: seen.append(str(s.key_expr)))
    try:
        r2.follow(50.0, 50.0)
        own, spoof = keys.state_key(SWARM, (0, 0), 1), keys.state_key(SWARM, (0, 0), 2)
        got: list = []

        def r2_heard_robot_1() -> bool:
            r1.put(own, encode(_record(1)))
            r1.put(spoof, encode(_record(2)))  # robot 1 speaking as robot 2: the router drops it
            gcs.put(own, encode(_record(1, step=555)))  # the ground station may not publish at all
            got.extend(e for e in r2.events() if isinstance(e, PeerState | PeerBad))
            return any(isinstance(e, PeerState) and e.record.robot_id == 1 for e in got)

        assert wait_for(r2_heard_robot_1, 10)
        for _ in range(20):
            r1.put(spoof, encode(_record(2)))
        r1.put(own, encode(_record(1, step=99)))  # a marker after the spoofs
        assert wait_for(lambda: bool(got.extend(r2.events())) or any(
            isinstance(e, PeerState) and e.record.step == 99 for e in got), 10)  # fmt: skip
        ids = {e.record.robot_id for e in got if isinstance(e, PeerState)}
        assert ids == {1} and spoof not in seen and own in seen
        assert not any(isinstance(e, PeerState) and e.record.step == 555 for e in got)  # nothing from the gcs
    finally:
        sub.undeclare()
        r2.close()
        gcs.close()
        r1.close()


def test_the_acl_drops_a_liveliness_token_for_another_robot(secured):
    endpoint, users = secured
    r1 = _session(endpoint, "robot-1", users["robot-1"])
    gcs = _session(endpoint, access.GCS_USER, users[access.GCS_USER])
    tokens = [r1.liveliness().declare_token(keys.alive_key(SWARM, 1)),
              r1.liveliness().declare_token(keys.alive_key(SWARM, 2))]  # fmt: skip
    try:

        def alive() -> set[str]:
            return {str(r.ok.key_expr) for r in gcs.liveliness().get(keys.all_alive(SWARM), timeout=1.0) if r.ok}

        assert wait_for(lambda: keys.alive_key(SWARM, 1) in alive(), 10)
        assert keys.alive_key(SWARM, 2) not in alive()
    finally:
        for t in tokens:
            t.undeclare()
        gcs.close()
        r1.close()


def test_a_receiver_drops_and_counts_a_message_whose_id_is_not_its_keys():
    """Without an ACL (an open router, or a compromised member's router), the receiver's own check."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = open_router(endpoint)
    rogue = zenoh.open(session_config("client", [endpoint]))
    link = ZenohLink(SWARM, 2, endpoint, cell_m=100.0, radius_m=100.0, n_targets=1)
    try:
        link.follow(50.0, 50.0)
        got: list = []

        def arrived() -> bool:
            rogue.put(keys.state_key(SWARM, (0, 0), 1), encode(_record(3)))  # says robot 3 under robot 1's key
            got.extend(link.events())
            return any(isinstance(e, PeerBad) for e in got)

        assert wait_for(arrived, 10)
        bad = next(e for e in got if isinstance(e, PeerBad))
        assert "robot_id 3 under another robot's key" in bad.error
        assert not any(isinstance(e, PeerState) for e in got) and link.counters.impersonations >= 1
    finally:
        link.close()
        rogue.close()
        router.close()


@pytest.mark.parametrize("problem", ["missing", "loose", "no-user", "not-toml"])
def test_a_bad_credentials_file_is_one_line_and_the_robot_does_not_start(tmp_path, problem):
    path = tmp_path / "creds.toml"
    if problem == "loose":
        path.write_text(access.credentials_text({"robot-0": credentials.new_password()}))
        path.chmod(0o644)
    elif problem == "no-user":
        credentials.write(path, {"robot-7": credentials.new_password()})
    elif problem == "not-toml":
        write_private(path, "[users\n")
    r = subprocess.run([sys.executable, "-m", "swarmctl.cli", "robot", "--id", "0", "--vehicle", "udpout:127.0.0.1:9",
                        "--zenoh-credentials", str(path)], capture_output=True, text=True, timeout=60)  # fmt: skip
    err = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(err) == 1 and "Traceback" not in r.stderr, r.stderr
    assert {"missing": "does not exist", "loose": "chmod 600", "no-user": "has no user 'robot-0'",
            "not-toml": "is not TOML"}[problem] in err[0]  # fmt: skip
