"""A small secured swarm the fault tests can break: a `swarmctl router` process (killable), an
in-process vehicle host (signing on, truth kept), robot processes (each optionally behind a chaos
proxy), and a referee on its own Zenoh session, as `launch` referees: captures count only when the
truth puts the claiming robot within capture distance."""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import zenoh

import swarmctl.credentials as credentials
from simulated_vehicles.launch import Referee, TruthFollower
from swarmctl.config import robot_file_text
from swarmctl.netutil import free_tcp_port
from swarmctl.protocol import access
from swarmctl.runtime.mavlink_signing import load_key_file, write_key_file
from swarmctl.runtime.mission_log import read_log
from swarmctl.runtime.zenoh_link import Monitor, session_config
from tests.faults.chaos import Chaos, ChaosProxy
from tests.fixtures import SMALL_LAUNCH, RunningHost, start_host, stop_host, wait_for

SPEEDUP = 10.0


class MiniSwarm:
    def __init__(self, tmp: Path, robots: int = 4, chaos: dict[int, Chaos] | None = None, speedup: float = SPEEDUP,
                 **runtime: Any):  # fmt: skip
        """`runtime`: [runtime] settings of the robots' file that differ from the defaults."""
        self.tmp, self.n, self.speedup = tmp, robots, speedup
        tmp.mkdir(parents=True, exist_ok=True)
        self.sc = SMALL_LAUNCH.replace(robots=robots)
        self.swarm = f"f{os.getpid()}"
        self.key_file = tmp / "signing.key"
        write_key_file(self.key_file)
        self.users = {access.robot_user(i): credentials.new_password() for i in range(robots)}
        self.users[access.GCS_USER] = credentials.new_password()
        credentials.write(tmp / "users.toml", self.users)
        for u, pw in self.users.items():
            credentials.write(tmp / f"{u}.toml", {u: pw})
        self.robot_file = tmp / "robot.toml"
        rt = dataclasses.replace(self.sc.runtime, **runtime)
        self.robot_file.write_text(robot_file_text(self.sc.robot_config(), rt))
        self.endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
        self.router = self.start_router()
        self.host: RunningHost = start_host(self.sc.world, count=robots, speedup=speedup, seed=4,
                                            truth_path=tmp / "truth.jsonl",
                                            signing_key=load_key_file(self.key_file))  # fmt: skip
        self.proxies = {i: ChaosProxy(("127.0.0.1", self.host.host.base_port + i), c) for i, c in (chaos or {}).items()}
        self.robots: dict[int, subprocess.Popen[str]] = {i: self.start_robot(i) for i in range(robots)}
        login = credentials.login(tmp / "gcs.toml", access.GCS_USER)  # the referee reads as the ground station
        self.session = zenoh.open(session_config("client", [self.endpoint], login=login))
        self.monitor = Monitor(self.swarm, self.session)
        self.truth = TruthFollower(tmp / "truth.jsonl")
        self.ref = Referee(self.sc.world.n_targets, self.sc.world.capture_gain)

    def start_router(self) -> subprocess.Popen[str]:
        p = subprocess.Popen([sys.executable, "-m", "swarmctl.cli", "router", "--listen", self.endpoint,
                              "--credentials", str(self.tmp / "users.toml"), "--swarm", self.swarm],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # fmt: skip
        assert p.stdout is not None
        line = p.stdout.readline()
        assert line.startswith("router: listening"), line
        return p

    def start_robot(self, i: int) -> subprocess.Popen[str]:
        port = self.proxies[i].port if i in self.proxies else self.host.host.base_port + i
        return subprocess.Popen(
            [sys.executable, "-m", "swarmctl.cli", "robot", "--id", str(i), "--vehicle", f"udpout:127.0.0.1:{port}",
             "--zenoh", self.endpoint, "--config", str(self.robot_file), "--swarm", self.swarm, "--log-dir",
             str(self.tmp), "--signing-key", str(self.key_file), "--zenoh-credentials",
             str(self.tmp / f"{access.robot_user(i)}.toml")],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip

    def log(self, i: int) -> list[Any]:
        f = self.tmp / f"robot_{i}.jsonl"
        return read_log(f) if f.exists() else []

    def events(self, i: int) -> list[str]:
        return [e.event for e in self.log(i)]

    def referee(self) -> None:
        for key, payload in self.monitor.drain():
            self.ref.on_message(key, payload)
        self.truth.poll()
        self.ref.check(self.truth)

    def run_until(self, cond: Any, timeout_s: float) -> bool:
        def polled() -> bool:
            self.referee()
            return bool(cond())

        return wait_for(polled, timeout_s, every_s=0.05)

    def deciding(self, ids: range | list[int] | None = None) -> bool:
        return all(i in self.ref.latest_step for i in (ids if ids is not None else range(self.n)))

    @property
    def completed(self) -> bool:
        return self.ref.captured == self.sc.world.n_targets

    @property
    def contacts(self) -> int:
        w = self.host.host.world
        return int(w.robot_contacts[0]) + int(w.target_contacts[0])

    def stop_robots(self) -> dict[int, int | None]:
        for p in self.robots.values():
            if p.poll() is None:
                try:
                    os.kill(p.pid, signal.SIGCONT)
                    p.send_signal(signal.SIGINT)
                except ProcessLookupError:
                    pass
        codes = {}
        for i, p in self.robots.items():
            try:
                p.communicate(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.communicate()
            codes[i] = p.returncode
        return codes

    def close(self) -> None:
        self.stop_robots()
        for px in self.proxies.values():
            px.close()
        self.monitor.close()
        self.session.close()
        self.truth.close()
        stop_host(self.host)
        if self.router.poll() is None:
            self.router.send_signal(signal.SIGINT)
            try:
                self.router.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                self.router.kill()
                self.router.communicate()

    def stops(self) -> dict[int, Any]:
        out = {}
        for i in range(self.n):
            s = [e for e in self.log(i) if e.event == "stop"]
            if s:
                out[i] = s[-1]
        return out


def wait_deciding(sw: MiniSwarm, timeout_s: float = 120.0) -> None:
    assert sw.run_until(sw.deciding, timeout_s), "the robots never started deciding"
