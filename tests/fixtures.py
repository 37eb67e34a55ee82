"""Constants and small helpers shared by several test modules (tests never import each other)."""

from __future__ import annotations

import contextlib
import json
import random
import socket
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from simulated_vehicles.autopilot import GPS_FIX_DELAY_S
from simulated_vehicles.host import HostError, VehicleHost
from swarmctl.config import WorldConfig, scenario
from swarmctl.protocol.mission_log import LogRecord
from swarmctl.runtime.mission_log import read_log
from tests.mavclient import MavClient

# A small, quick world for episodes in the batch engine: 8 robots, 2 random targets, 700 x 700.
SMALL_EPISODE = scenario(
    robots=8, targets_count=2, area_width_m=700.0, area_height_m=700.0, detect_range_m=120.0, max_steps=1500
)
# A small world for real robot processes: 6 robots, one target, 500 x 500 (a launch takes ~10 s at 20x).
SMALL_LAUNCH = scenario(
    robots=6, area_width_m=500.0, area_height_m=500.0, detect_range_m=120.0, targets=((260.0, 240.0),)
)
LAUNCH_SPEEDUP = 20.0
# A launch that a ground station process starts beside: its start-up (imports, Zenoh) takes a core for
# a moment from the robots, which run niced (launch.ROBOT_NICE), and at 20x the vehicles' GCS failsafe
# (5 s of vehicle time) is 0.25 s of wall time; a clean-clone CI run saw a vehicle land so. At 10x (the
# default launch's speed-up) the failsafe allows 0.5 s.
LAUNCH_SPEEDUP_WITH_GCS = 10.0


def robot_logs(run_dir: Path) -> dict[int, list[LogRecord]]:
    """Every robot's mission log of a launch's run folder, by robot id."""
    return {int(p.stem.split("_")[1]): read_log(p) for p in sorted((run_dir / "robots").glob("robot_*.jsonl"))}


def truth_lines(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "world" / "truth.jsonl").read_text().splitlines() if line]


def free_udp_port() -> int:
    """A UDP port on loopback nobody holds right now (for a ground station to listen on)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
    return port


def wait_for(cond: Callable[[], bool], timeout_s: float, every_s: float = 0.05) -> bool:
    """Poll `cond` until it holds or `timeout_s` passes (wall); True if it held. An event wait, not a sleep:
    the timeout is only a bound for a broken run, generous for a loaded 2-core machine."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(every_s)
    return cond()


def alive(pid: int) -> bool:
    """Whether process `pid` runs: it exists and is no zombie (exited, not yet reaped by its parent)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def processes_of(run_dir: Path) -> list[int]:
    """Every process but this one whose command line names `run_dir` (a launch's children: the vehicle
    host's --world, the fork server's label and so its robots, the robots' --config)."""
    import os

    mark, found = str(run_dir).encode(), []
    for pid in (int(p) for p in os.listdir("/proc") if p.isdigit()):
        try:
            if mark in Path(f"/proc/{pid}/cmdline").read_bytes() and pid != os.getpid():
                found.append(pid)
        except OSError:
            continue
    return found


def catches_signal(pid: int, signum: int) -> bool:
    """Whether process `pid` has a handler of its own for signal `signum` (the SigCgt mask of
    /proc/<pid>/status): a sign a program has reached the point where it installs it."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("SigCgt:"):
                return bool(int(line.split()[1], 16) >> (signum - 1) & 1)
    except OSError:
        pass
    return False


def kill_processes_of(run_dir: Path) -> int:
    """SIGKILL every process whose command line names `run_dir`: a launch run in a thread cannot be
    Ctrl-C'd, and its children live in their own sessions, so a failing test must not leave them running."""
    import os
    import signal

    killed = 0
    for pid in processes_of(run_dir):
        try:
            os.kill(pid, signal.SIGKILL)
            killed += 1
        except OSError:
            continue
    return killed


@contextlib.contextmanager
def launch_in_thread(sc: Any, opt: Any, join_s: float = 180.0) -> Iterator[threading.Thread]:
    """`launch` in a thread for the test to watch; whatever happens, nothing it started outlives the test."""
    from simulated_vehicles.launch import launch

    th = threading.Thread(target=launch, args=(sc, opt), daemon=True)
    th.start()
    try:
        yield th
        th.join(timeout=join_s)
    finally:
        if th.is_alive():
            kill_processes_of(opt.run_dir)


# ------------------------------------------------------------ vehicle hosts in this process
class RunningHost:
    def __init__(self, host: VehicleHost):
        self.host = host
        self.thread = threading.Thread(target=host.run, daemon=True)
        self.clients: list[MavClient] = []

    def client(
        self, vehicle: int = 0, sysid: int = 245, heartbeat_every_s: float | None = 0.05,
        signing_key: bytes | None = None,
    ) -> MavClient:  # fmt: skip
        c = MavClient(self.host.base_port + vehicle, sysid, heartbeat_every_s=heartbeat_every_s,
                      signing_key=signing_key)  # fmt: skip
        c.heartbeat()  # the vehicle streams to whoever has spoken to it
        self.clients.append(c)
        return c

    def vehicle(self, k: int = 0) -> Any:
        return self.host.vehicles[k].ap


def start_host(
    world: WorldConfig | None = None,
    count: int = 2,
    speedup: float = 10.0,
    gcs_port: int | None = None,
    seed: int = 1,
    first_sysid: int = 1,
    **options: Any,
) -> RunningHost:
    """A vehicle host on free ports, running in a thread; `options` go to VehicleHost (homes, sensor, ...)."""
    for _ in range(50):
        base = random.randint(20000, 60000)
        gcs = [("127.0.0.1", gcs_port)] if gcs_port else []
        h = VehicleHost(world or WorldConfig(), count, base_port=base, seed=seed, speedup=speedup, gcs=gcs,
                        first_sysid=first_sysid, **options)  # fmt: skip
        try:
            h.open()
        except HostError:
            continue
        rh = RunningHost(h)
        rh.thread.start()
        # The vehicles' GPS gets its fix GPS_FIX_DELAY_S after boot; tests start from armable vehicles.
        deadline = time.monotonic() + 10.0
        while h.sim_s < GPS_FIX_DELAY_S and time.monotonic() < deadline:
            time.sleep(0.01)
        return rh
    raise RuntimeError("no free UDP ports")


def stop_host(rh: RunningHost) -> None:
    rh.host.stop()
    rh.thread.join(timeout=5)
    for c in rh.clients:
        c.close()
    rh.host.close()
