"""`swarmctl launch`: an embedded Zenoh router, the vehicle host and N robot processes; progress;
a summary scored against the world's ground truth.

The launcher is also the referee: it watches every state message (a Zenoh monitor) and the
vehicle host's ground truth (JSON lines). A target counts as captured when a robot announces it
(mode CAPTURE in its state message) and the truth says that robot was within lambda of it at that
sample. Steps are counted from the first sample any robot decided on (all are airborne by then,
give or take a step), so they compare with the batch engine's.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from swarmctl.config import ConfigError, SwarmConfig, config_to_mapping
from swarmctl.netutil import free_tcp_port
from swarmctl.netutil import free_udp_base as _free_udp_base
from swarmctl.protocol.state import BadMessage, SearchMode, decode

from .zenoh_link import Monitor, open_router

CAPTURE_TRUTH_SLACK = 1.05  # as the batch engine's
STOP_GRACE_S = 4.0
# Start-up (imports, take-off) of 100 robot processes takes ~65 s on two cores; beyond this, give up.
START_TIMEOUT_S = 240.0  # children get this long after SIGINT before SIGKILL (Ctrl-C: all gone in < 5 s)


def free_udp_base(count: int) -> int:
    try:
        return _free_udp_base(count)
    except OSError as exc:
        raise ConfigError(str(exc)) from None


def write_scenario(cfg: SwarmConfig, path: Path) -> None:
    lines = []
    for k, v in config_to_mapping(cfg).items():
        if isinstance(v, str):
            lines.append(f"{k} = {json.dumps(v)}")
        elif isinstance(v, bool):
            lines.append(f"{k} = {'true' if v else 'false'}")
        elif isinstance(v, list):
            lines.append(f"{k} = {json.dumps(v)}")
        else:
            lines.append(f"{k} = {v!r}")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


class TruthReader:
    """Follows the vehicle host's ground-truth file as it grows."""

    def __init__(self, path: Path):
        self.path = path
        self._fh: IO[str] | None = None
        self._buf = ""
        self.header: dict[str, Any] | None = None
        self.samples: dict[int, dict[str, Any]] = {}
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
            rec = json.loads(line)
            if rec["kind"] == "header":
                self.header = rec
            else:
                self.samples[rec["seq"]] = rec
                self.last_seq = max(self.last_seq, rec["seq"])

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()


@dataclass
class Referee:
    n_targets: int
    capture_m: float
    start_seq: int | None = None
    capture_seq: list[int | None] = field(default_factory=list)
    claims: list[tuple[int, int, int]] = field(default_factory=list)  # (seq, robot, target) not yet checked
    false_captures: int = 0
    latest_step: dict[int, int] = field(default_factory=dict)
    bad_messages: int = 0
    messages: int = 0

    def __post_init__(self) -> None:
        self.capture_seq = [None] * self.n_targets

    def on_message(self, payload: bytes) -> None:
        try:
            rec = decode(payload, self.n_targets)
        except BadMessage:
            self.bad_messages += 1
            return
        self.messages += 1
        step, rid = rec.step, rec.robot_id
        self.latest_step[rid] = max(step, self.latest_step.get(rid, step))
        if self.start_seq is None or step < self.start_seq:
            self.start_seq = step if self.start_seq is None else min(self.start_seq, step)
        if rec.mode == SearchMode.CAPTURE and rec.target is not None:
            self.claims.append((step, rid, rec.target))

    def check(self, truth: TruthReader) -> None:
        keep = []
        for seq, rid, tgt in self.claims:
            rec = truth.samples.get(seq)
            if rec is None:
                keep.append((seq, rid, tgt))
                continue
            if self.capture_seq[tgt] is not None:
                continue
            if rec["target_distance_m"][rid][tgt] <= self.capture_m * CAPTURE_TRUTH_SLACK:
                self.capture_seq[tgt] = seq
            else:
                self.false_captures += 1
        self.claims = keep

    @property
    def captured(self) -> int:
        return sum(c is not None for c in self.capture_seq)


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


def launch(
    cfg: SwarmConfig,
    seed: int,
    speedup: float,
    log_dir: Path,
    gcs: bool = False,
    progress: bool = True,
    zenoh_port: int | None = None,
    base_port: int | None = None,
    gcs_port: int = 14550,
    dashboard: bool = False,
) -> dict[str, Any]:
    from tqdm import tqdm

    if not (speedup > 0 and math.isfinite(speedup)):
        raise ConfigError(f"--speedup must be a positive number, got {speedup}")
    log_dir.mkdir(parents=True, exist_ok=True)
    scenario = log_dir / "scenario.toml"
    write_scenario(cfg, scenario)
    truth_path = log_dir / "truth.jsonl"
    if truth_path.exists():
        truth_path.unlink()
    n = cfg.robots
    swarm = f"s{os.getpid()}"
    if zenoh_port is not None:
        _check_tcp_free(zenoh_port)
    if base_port is not None:
        _check_udp_free(base_port, n)
    zport = zenoh_port if zenoh_port is not None else free_tcp_port()
    endpoint = f"tcp/127.0.0.1:{zport}"
    base = base_port if base_port is not None else free_udp_base(n)
    t0 = time.monotonic()
    router = open_router(endpoint)
    monitor = Monitor(swarm, router)
    children: list[subprocess.Popen] = []
    truth = TruthReader(truth_path)
    ref = Referee(cfg.n_targets, cfg.capture_gain)
    interrupted = False
    bar = None
    startup_s: float | None = None
    try:
        gcs_args = ["--gcs", f"udp:127.0.0.1:{gcs_port}"] if gcs else ["--no-gcs"]
        host = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "simulated_vehicles.cli",
                "--count",
                str(n),
                "--base-port",
                str(base),
                "--world",
                str(scenario),
                "--seed",
                str(seed),
                "--speedup",
                str(speedup),
                "--truth",
                str(truth_path),
                *gcs_args,
            ],
            stdout=open(log_dir / "vehicles.out", "w"),
            stderr=subprocess.STDOUT,
            env=_child_env(),
            start_new_session=True,
        )
        children.append(host)
        _wait_for(lambda: truth_path.exists() and truth_path.stat().st_size > 0, 30.0, host, "vehicle host")
        robots: list[subprocess.Popen] = []
        for i in range(n):
            robots.append(
                subprocess.Popen(
                    [
                        sys.executable,
                        "-m",
                        "swarmctl.cli",
                        "robot",
                        "--id",
                        str(i),
                        "--vehicle",
                        f"udpout:127.0.0.1:{base + i}",
                        "--zenoh",
                        endpoint,
                        "--scenario",
                        str(scenario),
                        "--swarm",
                        swarm,
                        "--log-dir",
                        str(log_dir),
                        "--seed",
                        str(seed),
                    ],
                    stdout=open(log_dir / f"robot_{i}.out", "w"),
                    stderr=subprocess.STDOUT,
                    env=_child_env(),
                    start_new_session=True,
                )
            )
        children.extend(robots)
        if dashboard:  # the ground station takes the terminal; the progress bar steps aside
            children.append(
                subprocess.Popen(
                    [
                        sys.executable,
                        "-m",
                        "gcs.cli",
                        "--mavlink",
                        f"udp:127.0.0.1:{gcs_port}",
                        "--zenoh",
                        endpoint,
                        "--swarm",
                        swarm,
                        "--plot",
                        str(log_dir / "gcs_map.png"),
                    ],
                    env=_child_env(),
                    start_new_session=True,
                )
            )
            progress = False
        bar = tqdm(total=cfg.n_targets, unit="target", desc="launch", disable=not progress, dynamic_ncols=True)
        last_bar = 0.0
        while True:
            for _key, payload in monitor.drain():
                ref.on_message(payload)
            truth.poll()
            ref.check(truth)
            if ref.start_seq is not None and startup_s is None:
                startup_s = time.monotonic() - t0
            if bar is not None and time.monotonic() - last_bar > 0.5:
                bar.n = ref.captured
                step = (truth.last_seq - ref.start_seq) if ref.start_seq is not None else 0
                bar.set_postfix_str(f"step {max(step, 0)}, {len(ref.latest_step)}/{n} robots deciding", refresh=False)
                bar.refresh()
                last_bar = time.monotonic()
            if ref.captured == cfg.n_targets:
                break
            if ref.start_seq is not None and truth.last_seq - ref.start_seq >= cfg.max_steps:
                break
            if host.poll() is not None:
                raise ConfigError(f"the vehicle host exited early (see {log_dir / 'vehicles.out'})")
            if all(c.poll() is not None for c in robots):
                if ref.start_seq is None:
                    raise ConfigError(f"every robot exited before the search started (see {log_dir}/robot_0.out)")
                break  # nobody left to search: report what was achieved
            if ref.start_seq is None and time.monotonic() - t0 > START_TIMEOUT_S:
                raise ConfigError(f"no robot started searching within {START_TIMEOUT_S:.0f} s (see {log_dir})")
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
    return summarise(cfg, seed, ref, truth, wall, interrupted, startup_s)


def _wait_for(cond, timeout_s: float, proc: subprocess.Popen, what: str) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return
        if proc.poll() is not None:
            raise ConfigError(f"the {what} exited with status {proc.returncode} before it was ready")
        time.sleep(0.02)
    raise ConfigError(f"the {what} was not ready within {timeout_s:.0f} s")


def _stop_all(children: list[subprocess.Popen]) -> None:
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
    cfg: SwarmConfig,
    seed: int,
    ref: Referee,
    truth: TruthReader,
    wall: float,
    interrupted: bool,
    startup_s: float | None,
) -> dict[str, Any]:
    start = ref.start_seq
    caps = [None if (c is None or start is None) else c - start for c in ref.capture_seq]
    done = all(c is not None for c in caps)
    seqs = sorted(s for s in truth.samples if start is not None and s >= start)
    end_seq = max(c for c in ref.capture_seq if c is not None) if done else (seqs[-1] if seqs else 0)
    seqs = [s for s in seqs if s <= end_seq]
    first = next((s - start for s in seqs if any(truth.samples[s]["sensed"][i] for i in range(cfg.robots))), None)
    path = np.zeros(cfg.robots)
    for a, b in zip(seqs, seqs[1:]):
        pa = np.array(truth.samples[a]["pos_m"])[:, :2]
        pb = np.array(truth.samples[b]["pos_m"])[:, :2]
        path += np.hypot(*(pb - pa).T)
    last = truth.samples[seqs[-1]] if seqs else {"robot_contacts": 0, "target_contacts": 0}
    return {
        "completed": bool(done),
        "steps": int(end_seq - start) if start is not None else 0,
        "first_detection_step": first,
        "capture_steps": caps,
        "targets_total": cfg.n_targets,
        "targets_captured": sum(c is not None for c in caps),
        "path_length_mean": float(path.mean()),
        "collisions": int(last["robot_contacts"] + last["target_contacts"]),
        "robots": cfg.robots,
        "seed": seed,
        "wall_s": round(wall, 2),
        "false_captures": ref.false_captures,
        "interrupted": interrupted,
        "startup_s": None if startup_s is None else round(startup_s, 2),
        "messages_seen": ref.messages,
        "bad_messages": ref.bad_messages,
        "roaming": cfg.roaming,
        "search": cfg.search,
    }
