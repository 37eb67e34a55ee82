"""`swarmctl launch`: a whole swarm on one machine against simulated vehicles, refereed by the truth.

The launcher is a supervisor and a referee, not robot code. It opens an embedded Zenoh router,
starts the vehicle host (which alone knows the world) and one `swarmctl robot` process per vehicle,
watches every state message (a Zenoh monitor) and the host's ground truth, and scores: a target
counts as captured when a robot announces it (mode CAPTURE in its state message) and the truth puts
that robot within lambda of it at that sample (`CaptureBook`, the batch engine's referee). Steps are
counted from the first sample any robot decided on (all are airborne by then, give or take a step),
so they compare with the batch engine's.

A run folder keeps what each side may know apart:

    <run>/robots/   robot.toml (what a robot may know), robot_<i>.jsonl mission logs, robot_<i>.out
    <run>/world/    scenario.toml (the ground truth), truth.jsonl, vehicles.out
"""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from swarmctl.config import ConfigError, Scenario, robot_file_text, scenario_text
from swarmctl.core.rng import derive_seed
from swarmctl.netutil import free_tcp_port, free_udp_base
from swarmctl.protocol import truth as truth_schema
from swarmctl.protocol.state import BadMessage, SearchMode, decode
from swarmctl.runtime.zenoh_link import Monitor, open_router

from .referee import CaptureBook

STOP_GRACE_S = 4.0  # children get this long after SIGINT before SIGKILL (Ctrl-C: all gone in < 5 s)
# Start-up (imports, take-off) of 100 robot processes takes ~65 s on two cores; beyond this, give up.
START_TIMEOUT_S = 240.0
DEFAULT_GCS_PORT = 14550  # where QGroundControl, MAVProxy and swarm-gcs listen by default
ROBOT_SEED_PURPOSE = 0x524F424F54  # "ROBOT": robots' random streams are keyed apart from the world's seed


class LaunchError(RuntimeError):
    """The swarm could not run (a child died, nobody started): one line for the user."""


@dataclass(frozen=True)
class LaunchOptions:
    seed: int = 1
    speedup: float = 20.0
    run_dir: Path = Path("runs/launch")
    gcs: bool = False  # copy every vehicle's stream to udp:127.0.0.1:gcs_port
    gcs_port: int = DEFAULT_GCS_PORT
    dashboard: bool = False  # open swarm-gcs beside the run (implies gcs)
    progress: bool = True
    zenoh_port: int | None = None  # None: a free one
    base_port: int | None = None  # UDP port of vehicle 0; None: free ones


@dataclass(frozen=True)
class RunLayout:
    root: Path

    @property
    def robots(self) -> Path:
        return self.root / "robots"

    @property
    def world(self) -> Path:
        return self.root / "world"

    @property
    def robot_file(self) -> Path:
        return self.robots / "robot.toml"

    @property
    def scenario_file(self) -> Path:
        return self.world / "scenario.toml"

    @property
    def truth_file(self) -> Path:
        return self.world / "truth.jsonl"

    def robot_log(self, robot_id: int) -> Path:
        return self.robots / f"robot_{robot_id}.jsonl"


class TruthFollower:
    """Follows the vehicle host's ground-truth file as it grows."""

    def __init__(self, path: Path):
        self.path = path
        self._fh: IO[str] | None = None
        self._buf = ""
        self.header: truth_schema.TruthHeader | None = None
        self.samples: dict[int, truth_schema.TruthSample] = {}
        self.last_seq = -1

    def poll(self) -> None:
        if self._fh is None:
            if not self.path.exists():
                return
            self._fh = open(self.path, encoding="utf-8")
        self._buf += self._fh.read()
        *lines, self._buf = self._buf.split("\n")
        for line in lines:
            if not line:
                continue
            rec = truth_schema.decode_line(line)
            if isinstance(rec, truth_schema.TruthHeader):
                self.header = rec
            else:
                self.samples[rec.seq] = rec
                self.last_seq = max(self.last_seq, rec.seq)

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()


class Referee:
    """Watches the swarm's state messages and scores capture claims against the truth."""

    def __init__(self, n_targets: int, capture_m: float):
        self.n_targets = n_targets
        self.book = CaptureBook.empty(1, n_targets, capture_m)
        self.start_seq: int | None = None
        self.pending: list[tuple[int, int, int]] = []  # (seq, robot, target) claims awaiting their truth sample
        self.latest_step: dict[int, int] = {}
        self.messages = 0
        self.bad_messages = 0

    def on_message(self, payload: bytes) -> None:
        try:
            rec = decode(payload, self.n_targets)
        except BadMessage:
            self.bad_messages += 1
            return
        self.messages += 1
        self.latest_step[rec.robot_id] = max(rec.step, self.latest_step.get(rec.robot_id, rec.step))
        self.start_seq = rec.step if self.start_seq is None else min(self.start_seq, rec.step)
        if rec.mode == SearchMode.CAPTURE and rec.target is not None:
            self.pending.append((rec.step, rec.robot_id, rec.target))

    def check(self, truth: TruthFollower) -> None:
        waiting = []
        for seq, rid, tgt in self.pending:
            sample = truth.samples.get(seq)
            if sample is None:
                waiting.append((seq, rid, tgt))
            else:
                self.book.judge(0, tgt, seq, sample.target_distance_m[rid][tgt])
        self.pending = waiting

    @property
    def captured(self) -> int:
        return int(self.book.captured[0].sum())


def _child_env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def _check_tcp_free(port: int) -> None:
    s = socket.socket()
    try:
        s.bind(("127.0.0.1", port))
    except OSError as exc:
        raise ConfigError(f"TCP port {port} for the Zenoh router is not available: {exc.strerror}") from None
    finally:
        s.close()


def _check_udp_free(base: int, count: int) -> None:
    for k in range(count):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind(("127.0.0.1", base + k))
        except OSError as exc:
            raise ConfigError(f"UDP port {base + k} for vehicle {k} is not available: {exc.strerror}") from None
        finally:
            s.close()


def _spawn(argv: list[str], out: Path | None) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, "-m", *argv],
        stdout=open(out, "w") if out is not None else None,  # the child writes it
        stderr=subprocess.STDOUT if out is not None else None,
        env=_child_env(),
        start_new_session=True,
    )


def launch(sc: Scenario, opt: LaunchOptions) -> dict[str, Any]:
    from tqdm import tqdm

    if not (opt.speedup > 0 and math.isfinite(opt.speedup)):
        raise ConfigError(f"--speedup must be a positive number, got {opt.speedup}")
    run = RunLayout(opt.run_dir)
    run.robots.mkdir(parents=True, exist_ok=True)
    run.world.mkdir(parents=True, exist_ok=True)
    run.scenario_file.write_text(scenario_text(sc), encoding="utf-8")
    run.robot_file.write_text(robot_file_text(sc.robot_config(), sc.runtime), encoding="utf-8")
    run.truth_file.unlink(missing_ok=True)
    n = sc.world.robots
    swarm = f"s{os.getpid()}"
    if opt.zenoh_port is not None:
        _check_tcp_free(opt.zenoh_port)
    if opt.base_port is not None:
        _check_udp_free(opt.base_port, n)
    zport = opt.zenoh_port if opt.zenoh_port is not None else free_tcp_port()
    endpoint = f"tcp/127.0.0.1:{zport}"
    try:
        base = opt.base_port if opt.base_port is not None else free_udp_base(n)
    except OSError as exc:
        raise ConfigError(str(exc)) from None
    gcs = opt.gcs or opt.dashboard
    t0 = time.monotonic()
    router = open_router(endpoint)
    monitor = Monitor(swarm, router)
    children: list[subprocess.Popen[bytes]] = []
    truth = TruthFollower(run.truth_file)
    ref = Referee(sc.world.n_targets, sc.world.capture_gain)
    interrupted = False
    bar = None
    startup_s: float | None = None
    try:
        gcs_args = ["--gcs", f"udp:127.0.0.1:{opt.gcs_port}"] if gcs else ["--no-gcs"]
        host = _spawn(
            ["simulated_vehicles.cli", "--count", str(n), "--base-port", str(base), "--world", str(run.scenario_file),
             "--seed", str(opt.seed), "--speedup", str(opt.speedup), "--truth", str(run.truth_file), *gcs_args],
            run.world / "vehicles.out",
        )  # fmt: skip
        children.append(host)
        _wait_for(lambda: run.truth_file.exists() and run.truth_file.stat().st_size > 0, 30.0, host, "vehicle host")
        robot_seed = derive_seed(opt.seed, ROBOT_SEED_PURPOSE)
        robots = [
            _spawn(
                [
                    "swarmctl.cli",
                    "robot",
                    "--id",
                    str(i),
                    "--vehicle",
                    f"udpout:127.0.0.1:{base + i}",
                    "--zenoh",
                    endpoint,
                    "--config",
                    str(run.robot_file),
                    "--swarm",
                    swarm,
                    "--log-dir",
                    str(run.robots),
                    "--seed",
                    str(robot_seed),
                ],
                run.robots / f"robot_{i}.out",
            )  # fmt: skip
            for i in range(n)
        ]
        children.extend(robots)
        progress = opt.progress
        if opt.dashboard:  # the ground station takes the terminal; the progress bar steps aside
            children.append(
                _spawn(
                    [
                        "gcs.cli",
                        "--mavlink",
                        f"udp:127.0.0.1:{opt.gcs_port}",
                        "--zenoh",
                        endpoint,
                        "--swarm",
                        swarm,
                        "--plot",
                        str(run.root / "gcs_map.png"),
                    ],
                    None,
                )  # fmt: skip
            )
            progress = False
        bar = tqdm(total=sc.world.n_targets, unit="target", desc="launch", disable=not progress, dynamic_ncols=True)
        last_bar = 0.0
        while True:
            for _key, payload in monitor.drain():
                ref.on_message(payload)
            truth.poll()
            ref.check(truth)
            if ref.start_seq is not None and startup_s is None:
                startup_s = time.monotonic() - t0
            if time.monotonic() - last_bar > 0.5:
                bar.n = ref.captured
                step = (truth.last_seq - ref.start_seq) if ref.start_seq is not None else 0
                bar.set_postfix_str(f"step {max(step, 0)}, {len(ref.latest_step)}/{n} robots deciding", refresh=False)
                bar.refresh()
                last_bar = time.monotonic()
            if ref.captured == sc.world.n_targets:
                break
            if ref.start_seq is not None and truth.last_seq - ref.start_seq >= sc.world.max_steps:
                break
            if host.poll() is not None:
                raise LaunchError(f"the vehicle host exited early (see {run.world / 'vehicles.out'})")
            if all(c.poll() is not None for c in robots):
                if ref.start_seq is None:
                    raise LaunchError(f"every robot exited before the search started (see {run.robots}/robot_0.out)")
                break  # nobody left to search: report what was achieved
            if ref.start_seq is None and time.monotonic() - t0 > START_TIMEOUT_S:
                raise LaunchError(f"no robot started searching within {START_TIMEOUT_S:.0f} s (see {run.root})")
            time.sleep(0.02)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if bar is not None:
            bar.close()
        _stop_all(children)
        truth.poll()
        ref.check(truth)
        monitor.close()
        router.close()
        truth.close()
    wall = time.monotonic() - t0
    return summarise(sc, opt.seed, ref, truth, wall, interrupted, startup_s)


def _wait_for(cond: Callable[[], bool], timeout_s: float, proc: subprocess.Popen[bytes], what: str) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return
        if proc.poll() is not None:
            raise LaunchError(f"the {what} exited with status {proc.returncode} before it was ready")
        time.sleep(0.02)
    raise LaunchError(f"the {what} was not ready within {timeout_s:.0f} s")


def _stop_all(children: list[subprocess.Popen[bytes]]) -> None:
    """SIGINT robots first (they command a landing), then the vehicles; SIGKILL what lingers."""
    robots, host = children[1:], children[:1]
    for group in (robots, host):
        for c in group:
            if c.poll() is None:
                try:
                    os.killpg(c.pid, signal.SIGINT)
                except (ProcessLookupError, PermissionError):
                    pass
        end = time.monotonic() + STOP_GRACE_S / 2
        for c in group:
            try:
                c.wait(timeout=max(0.0, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(c.pid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass
                c.wait()


def summarise(
    sc: Scenario, seed: int, ref: Referee, truth: TruthFollower, wall: float, interrupted: bool, startup_s: float | None
) -> dict[str, Any]:
    """The same summary `simulate --json` prints, from the referee and the truth file."""
    start = ref.start_seq
    caps = [None if (c is None or start is None) else c - start for c in ref.book.capture_steps(0)]
    done = all(c is not None for c in caps)
    seqs = sorted(s for s in truth.samples if start is not None and s >= start)
    confirmed = [c for c in ref.book.capture_steps(0) if c is not None]
    end_seq = max(confirmed) if done else (seqs[-1] if seqs else 0)
    seqs = [s for s in seqs if s <= end_seq]
    first = next((s - start for s in seqs if start is not None and truth.samples[s].detected_by_anyone()), None)
    n = sc.world.robots
    path = np.zeros(n)
    for a, b in zip(seqs, seqs[1:], strict=False):
        pa = np.array(truth.samples[a].pos_m)[:, :2]
        pb = np.array(truth.samples[b].pos_m)[:, :2]
        path += np.hypot(*(pb - pa).T)
    last = truth.samples[seqs[-1]] if seqs else None
    return {
        "completed": bool(done),
        "steps": int(end_seq - start) if start is not None else 0,
        "first_detection_step": first,
        "capture_steps": caps,
        "targets_total": sc.world.n_targets,
        "targets_captured": sum(c is not None for c in caps),
        "path_length_mean": float(path.mean()),
        "collisions": 0 if last is None else last.robot_contacts + last.target_contacts,
        "robots": n,
        "seed": seed,
        "wall_s": round(wall, 2),
        "false_captures": int(ref.book.false_captures[0]),
        "interrupted": interrupted,
        "startup_s": None if startup_s is None else round(startup_s, 2),
        "messages_seen": ref.messages,
        "bad_messages": ref.bad_messages,
        "roaming": str(sc.model.roaming),
        "search": str(sc.model.search),
    }
