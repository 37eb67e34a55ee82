"""One swarm on two hosts: two Linux network namespaces joined by a veth pair, each with its own
router, vehicle host and half the robots (`launch --part`), routers meshed over TLS with the swarm's
users and ACL. Robots in range across the link hear each other; then the link goes down for 20 s
(real time: parts run at speed-up 1) and comes back. Both halves keep flying without a contact, hear
each other again, complete the mission, and agree on one capture per target.

Only addresses inside the namespaces the test creates are used; skipped (with the reason) where
namespaces cannot be made (not root, no `ip`, no kernel support).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import swarmctl.secrets_dir as secrets_dir
from swarmctl.config import scenario_text
from swarmctl.runtime.mission_log import read_log
from tests.fixtures import SMALL_LAUNCH, kill_processes_of, wait_for

SUBNET = "10.231.77"
PARTITION_S = 20.0


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check, timeout=30)


@pytest.fixture
def two_hosts():
    if shutil.which("ip") is None:
        pytest.skip("no `ip` command (iproute2): cannot make network namespaces")
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root")
    tag = f"{os.getpid() % 100000}"
    a, b, va, vb = f"swa{tag}", f"swb{tag}", f"swva{tag}", f"swvb{tag}"
    r = _ip("netns", "add", a, check=False)
    if r.returncode != 0:
        pytest.skip(f"cannot make a network namespace: {r.stderr.strip()}")
    try:
        _ip("netns", "add", b)
        _ip("link", "add", va, "type", "veth", "peer", "name", vb)
        _ip("link", "set", va, "netns", a)
        _ip("link", "set", vb, "netns", b)
        for ns, dev, host in ((a, va, 1), (b, vb, 2)):
            _ip("-n", ns, "addr", "add", f"{SUBNET}.{host}/24", "dev", dev)
            _ip("-n", ns, "link", "set", dev, "up")
            _ip("-n", ns, "link", "set", "lo", "up")
        yield {"a": (a, va, f"{SUBNET}.1"), "b": (b, vb, f"{SUBNET}.2")}
    finally:
        for ns in (a, b):
            _ip("netns", "del", ns, check=False)  # takes its end of the veth pair with it


def _part_log_ids(run: Path) -> dict[int, list[tuple[float, list[int]]]]:
    """robot id -> [(wall time, neighbour ids heard)] from its mission log."""
    out: dict[int, list[tuple[float, list[int]]]] = {}
    for f in (run / "robots").glob("robot_*.jsonl"):
        rid = int(f.stem.split("_")[1])
        out[rid] = [(e.t_wall, list(e["ids"])) for e in read_log(f) if e.event == "neighbours"]
    return out


def _heard_across(run: Path, others: set[int], after: float = 0.0) -> bool:
    return any(any(set(ids) & others for t, ids in rows if t >= after) for rows in _part_log_ids(run).values())


def test_a_swarm_on_two_hosts_hears_across_the_link_survives_a_partition_and_completes(two_hosts, tmp_path):
    sc = SMALL_LAUNCH  # 6 robots, one target, 500 x 500 m
    scen = tmp_path / "scenario.toml"
    scen.write_text(scenario_text(sc))
    sec = secrets_dir.create(tmp_path / "secrets", "mh", sc.world.robots,
                             {"a": [two_hosts["a"][2]], "b": [two_hosts["b"][2]]})  # fmt: skip
    env = dict(os.environ, XDG_RUNTIME_DIR=str(tmp_path / "xdg"), PYTHONUNBUFFERED="1")
    procs, runs = {}, {}
    for name, part, connect in (("a", "1/2", []), ("b", "2/2", [f"tls/{two_hosts['a'][2]}:7447"])):
        ns, _, addr = two_hosts[name]
        runs[name] = tmp_path / name
        argv = ["ip", "netns", "exec", ns, sys.executable, "-m", "swarmctl.cli", "launch", "--scenario", str(scen),
                "--seed", "3", "--speedup", "1", "--part", part, "--secrets", str(sec.root), "--router-name", name,
                "--router-listen", f"tls/{addr}:7447", *[a for c in connect for a in ("--router-connect", c)],
                "--log-dir", str(runs[name]), "--json", "--no-progress", "--no-stream"]  # fmt: skip
        procs[name] = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    ids = {"a": {0, 1, 2}, "b": {3, 4, 5}}
    try:
        # robots in range across the link hear each other (through both routers)
        assert wait_for(lambda: _heard_across(runs["a"], ids["b"]) and _heard_across(runs["b"], ids["a"]), 120), (
            "no robot heard across the link"
        )
        ns_a, veth_a, _ = two_hosts["a"]
        _ip("-n", ns_a, "link", "set", veth_a, "down")  # the partition
        cut = time.time()
        time.sleep(PARTITION_S)
        _ip("-n", ns_a, "link", "set", veth_a, "up")  # healed
        healed = time.time()
        # state re-converges: robots hear across the link again
        assert wait_for(lambda: _heard_across(runs["a"], ids["b"], after=healed)
                        and _heard_across(runs["b"], ids["a"], after=healed), 120), (
            "the two halves did not hear each other again after the heal")  # fmt: skip
        outs = {}
        for name, p in procs.items():
            out, err = p.communicate(timeout=600)
            assert p.returncode == 0, f"part {name} exit {p.returncode}: {err[-2000:]}"
            outs[name] = json.loads(out.strip().splitlines()[-1])
    finally:  # nothing outlives the test: each launch lands its swarm on SIGINT; what lingers is killed
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for name, p in procs.items():
            try:
                p.communicate(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.communicate()
            kill_processes_of(runs[name])
    for name, out in outs.items():
        assert out["completed"] and out["collisions"] == 0 and out["false_captures"] == 0, (name, out)
        assert out["bad_truth_relays"] == 0 and out["cross_host_min_distance_m"] is not None, (name, out)
    assert outs["a"]["capture_steps"] == outs["b"]["capture_steps"]  # one capture per target, seen alike
    # both halves kept flying through the partition: every robot decided (nearly) every step of the mission
    for name in ("a", "b"):
        for f in (runs[name] / "robots").glob("robot_*.jsonl"):
            stop = [e for e in read_log(f) if e.event == "stop"]
            assert stop and stop[0]["steps"] >= 0.8 * outs[name]["steps"] and stop[0]["missed_samples"] <= 2, (f, stop)
    # robots that held for a neighbour they stopped hearing were released when they heard it again
    holds = 0
    for name in ("a", "b"):
        for f in (runs[name] / "robots").glob("robot_*.jsonl"):
            log = read_log(f)
            lost = {e["peer"] for e in log if e.event == "neighbour_lost" and e.t_wall >= cut}
            back = {e["peer"] for e in log if e.event == "neighbour_back" and e.t_wall >= healed}
            assert lost <= back, (f, lost, back)
            holds += len(lost)
    print(f"partition: {holds} neighbour holds, all released after the heal; summaries {outs}")
