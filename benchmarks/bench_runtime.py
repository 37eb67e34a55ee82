"""Distributed-runtime figures (issue targets in brackets).

    python benchmarks/bench_runtime.py            # 12, 50 and 100 robots at speed-up 1, then the default launch

* per swarm size: start-up time (launch start -> every robot deciding), late ticks (sensor samples a
  robot skipped because it fell behind, as % of its steps)  [< 1 %], total memory (PSS of all
  processes)  [report], messages each robot receives per step (should follow the neighbour count,
  not the swarm size);
* the default `swarmctl launch` (12 robots, 3 targets, 1000 x 1000, speed-up 20): simulated steps per
  wall second  [>= 10x real time].
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading
import time
from pathlib import Path

from simulated_vehicles.launch import LaunchOptions, launch
from swarmctl.config import scenario
from swarmctl.runtime.mission_log import read_log


def pss_kib(pid: int) -> int:
    try:
        for line in open(f"/proc/{pid}/smaps_rollup"):
            if line.startswith("Pss:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def children_of(pid: int) -> list[int]:
    out = []
    for p in os.listdir("/proc"):
        if p.isdigit():
            try:
                with open(f"/proc/{p}/stat") as fh:
                    ppid = int(fh.read().rsplit(")", 1)[1].split()[1])
            except OSError:
                continue
            if ppid == pid:
                out.append(int(p))
    return out


def run(n: int, area_m: float, steps: int, speedup: float, spread: bool = False) -> dict:
    cfg = scenario(robots=n, area_width_m=area_m, area_height_m=area_m, targets_count=3, max_steps=steps)
    if spread:  # released over the whole area at equal density: neighbours per robot stay ~constant
        cfg = cfg.replace(start_radius_min_m=0.0, start_radius_max_m=area_m * 1.41)
    with tempfile.TemporaryDirectory() as d:
        peak = {"pss": 0}
        done = threading.Event()

        def sample() -> None:
            while not done.is_set():
                pids = [os.getpid()] + children_of(os.getpid())
                peak["pss"] = max(peak["pss"], sum(pss_kib(p) for p in pids))
                time.sleep(2.0)

        th = threading.Thread(target=sample, daemon=True)
        th.start()
        out = launch(cfg, LaunchOptions(seed=1, speedup=speedup, run_dir=Path(d), progress=False))
        done.set()
        stops = [e for f in (Path(d) / "robots").glob("robot_*.jsonl") for e in read_log(f) if e.event == "stop"]
        steps_total = sum(e["steps"] for e in stops)
        missed = sum(e["missed_samples"] for e in stops)
        recv = sum(e["zenoh"]["received"] for e in stops)
        heard = []
        for f in (Path(d) / "robots").glob("robot_*.jsonl"):
            heard += [len(e["ids"]) for e in read_log(f) if e.event == "neighbours"]
    return {
        "n": n,
        "startup_s": out["startup_s"],
        "wall_s": out["wall_s"],
        "steps": out["steps"],
        "late_pct": 100.0 * missed / max(steps_total, 1),
        "pss_mib": peak["pss"] / 1024,
        "msgs_per_step": recv / max(steps_total, 1),
        "neighbours_mean": sum(heard) / max(len(heard), 1),
    }


def main() -> int:
    print(
        f"{'robots':>6} {'start-up s':>10} {'late %':>7} {'PSS MiB':>8} {'msgs/robot/step':>16} "
        f"{'neighbours heard':>16}"
    )
    for n, area in ((12, 1000.0), (50, 1500.0), (100, 2000.0)):
        r = run(n, area, 40 if n < 100 else 60, 1.0)
        print(
            f"{n:>6} {r['startup_s']:>10.1f} {r['late_pct']:>7.2f} {r['pss_mib']:>8.0f} {r['msgs_per_step']:>16.1f} "
            f"{r['neighbours_mean']:>16.1f}",
            flush=True,
        )
    print("released over the whole area at equal density (side 2000 m x sqrt(N/100)):")
    for n in (12, 50, 100):
        r = run(n, 2000.0 * (n / 100) ** 0.5, 20, 1.0, spread=True)
        print(
            f"{n:>6} {r['startup_s']:>10.1f} {r['late_pct']:>7.2f} {r['pss_mib']:>8.0f} {r['msgs_per_step']:>16.1f} "
            f"{r['neighbours_mean']:>16.1f}",
            flush=True,
        )
    cfg = scenario()
    with tempfile.TemporaryDirectory() as d:
        out = launch(cfg, LaunchOptions(seed=1, speedup=20.0, run_dir=Path(d), progress=False))
    search_wall = out["wall_s"] - (out["startup_s"] or 0)
    print(
        f"default launch (12 robots, 3 targets, speed-up 20): {'completed' if out['completed'] else 'NOT completed'} "
        f"in {out['steps']} steps, {out['wall_s']:.1f} s wall ({out['startup_s']:.1f} s start-up): "
        f"{out['steps'] / out['wall_s']:.1f}x real time overall, {out['steps'] / search_wall:.1f}x during the "
        f"search   [target >= 10x]"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
