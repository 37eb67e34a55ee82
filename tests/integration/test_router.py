"""`swarmctl secrets` and `swarmctl router`: two routers, meshed over TLS with the swarm's
users and ACL, carry robot 0's state (on router a) to robot 1 (on router b), and still drop a put
that speaks for another robot."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest

import swarmctl.credentials as credentials
import swarmctl.secrets_dir as secrets_dir
from swarmctl.netutil import free_tcp_port
from swarmctl.protocol import access, keys
from swarmctl.protocol.state import SearchMode, StateRecord, encode
from swarmctl.runtime.events import PeerState
from swarmctl.runtime.zenoh_link import RouterUnreachable, TlsFiles, ZenohLink
from tests.fixtures import wait_for

SWARM = "mesh"


def _record(robot_id: int, step: int) -> StateRecord:
    return StateRecord(robot_id, step, (50.0, 50.0), (0.0, 0.0), SearchMode.ROAMING, None, (None,), (None,), (None,),
                       (None,), (0,), (False,))  # fmt: skip


def _router(secrets: Path, name: str, listen: str, *connect: str) -> subprocess.Popen[str]:
    argv = [sys.executable, "-m", "swarmctl.cli", "router", "--secrets", str(secrets), "--name", name,
            "--listen", listen, *[a for c in connect for a in ("--connect", c)]]  # fmt: skip
    p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert p.stdout is not None
    line = p.stdout.readline()  # the router's first line says it is up (or why not)
    assert line.startswith("router: listening on " + listen), line
    return p


def _link(sec: secrets_dir.SwarmSecrets, robot_id: int, endpoint: str) -> ZenohLink:
    login = credentials.login(sec.credentials(access.robot_user(robot_id)), access.robot_user(robot_id))
    for _ in range(50):  # the router may still be starting its listener
        try:
            return ZenohLink(SWARM, robot_id, endpoint, cell_m=100.0, radius_m=100.0, n_targets=1, login=login,
                             tls=TlsFiles(sec.ca))  # fmt: skip
        except RouterUnreachable:
            wait_for(lambda: False, 0.1)
    raise AssertionError(f"cannot reach {endpoint}")


def test_two_routers_mesh_over_tls_and_keep_the_acl(tmp_path):
    sec = secrets_dir.create(tmp_path / "secrets", SWARM, 2, {"a": ["127.0.0.1"], "b": ["127.0.0.1"]})
    assert (tmp_path / "secrets" / "tls" / "ca.key").stat().st_mode & 0o777 == 0o600
    a_ep, b_ep = f"tls/127.0.0.1:{free_tcp_port()}", f"tls/127.0.0.1:{free_tcp_port()}"
    ra = _router(sec.root, "a", a_ep)
    rb = _router(sec.root, "b", b_ep, a_ep)
    r0, r1 = _link(sec, 0, a_ep), _link(sec, 1, b_ep)
    try:
        r1.follow(50.0, 50.0)
        got: list = []

        def heard(step: int) -> bool:
            got.extend(e for e in r1.events() if isinstance(e, PeerState))
            return any(e.record.step == step for e in got)

        # robot 0 publishes on router a; robot 1 hears it through router b
        assert wait_for(lambda: bool(r0.publish(50.0, 50.0, _record(0, 1))) or heard(1), 20)
        r0.session.put(keys.state_key(SWARM, (0, 0), 1), encode(_record(1, 7)))  # as robot 1: dropped at router a
        r0.publish(50.0, 50.0, _record(0, 8))
        assert wait_for(lambda: heard(8), 10)
        assert not any(e.record.robot_id == 1 for e in got)  # dropped at router a
    finally:
        r1.close()
        r0.close()
        outs = []
        for p in (rb, ra):
            p.send_signal(signal.SIGINT)
            try:
                outs.append(p.communicate(timeout=10)[0])
            except subprocess.TimeoutExpired:  # never leave a router behind, whatever failed above
                p.kill()
                outs.append(p.communicate()[0] + "\n(killed: it did not stop on SIGINT)")
        assert all(p.returncode == 0 for p in (rb, ra)) and all("router: stopped" in o for o in outs), outs


@pytest.mark.parametrize(
    "args, message",
    [
        (["--secrets", "{d}"], "--secrets needs --name"),
        (["--secrets", "{d}", "--name", "zz"], "has no router 'zz'"),
        (["--secrets", "{missing}", "--name", "a"], "is not a secrets directory"),
        (["--listen", "tls/127.0.0.1:7999"], "a tls/ endpoint needs the router's certificate"),
        (["--credentials", "{d}/zenoh/users.toml"], "--credentials needs --swarm"),
        (["--acl", "{d}/swarm.json"], "--acl needs --credentials or --secrets"),
        (
            ["--credentials", "{d}/zenoh/users.toml", "--swarm", "mesh", "--connect", "tls/127.0.0.1:7998"],
            "--connect with --credentials needs --name",
        ),
        (
            [
                "--credentials",
                "{d}/zenoh/users.toml",
                "--swarm",
                "mesh",
                "--name",
                "a",
                "--connect",
                "tcp/127.0.0.1:7998",
            ],
            "connects to others over tls/ only",
        ),
    ],
)
def test_bad_router_arguments_are_one_line(tmp_path, args, message):
    d = tmp_path / "s"
    secrets_dir.create(d, SWARM, 1, {"a": ["127.0.0.1"]})
    argv = [a.format(d=d, missing=tmp_path / "nope") for a in args]
    r = subprocess.run([sys.executable, "-m", "swarmctl.cli", "router", *argv], capture_output=True, text=True,
                       timeout=60)  # fmt: skip
    err = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(err) == 1 and message in err[0] and "Traceback" not in r.stderr, r.stderr


def test_secrets_refuse_to_overwrite_a_swarms_secrets(tmp_path):
    secrets_dir.create(tmp_path, SWARM, 1, {})
    r = subprocess.run([sys.executable, "-m", "swarmctl.cli", "secrets", str(tmp_path), "--robots", "1", "--swarm",
                        SWARM], capture_output=True, text=True, timeout=60)  # fmt: skip
    assert r.returncode == 2 and "refusing to overwrite" in r.stderr and "Traceback" not in r.stderr
