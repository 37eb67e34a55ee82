"""Lean robot processes and the default launch (issue targets in brackets).

    python benchmarks/bench_robots.py                 # fork server (the default), then one interpreter per robot
    python benchmarks/bench_robots.py --start fork    # only one of the two

1. What `swarmctl robot` imports: wall time and modules of `import swarmctl.cli, swarmctl.runtime.robot`
   in a fresh interpreter, and whether scipy or matplotlib came with it  [neither].
2. 100 robots at speed-up 1: wall s from the start of `launch` to every robot deciding  [<= 20 s],
   PSS of each robot process mid-run (median and max)  [<= 30 MiB], the robots' missed samples
   and the vehicle host's late ticks  [0].
3. The default `swarmctl launch` (12 robots, 3 targets, its default speed-up) run as a command: wall s
   from the command to its summary line  [<= 30 s], the vehicle host's late ticks and the robots'
   missed samples  [0].
Both launch lines end with the robots' CPU per step decided (user and system, all threads, from each
robot's run's start, its imports excluded), summed over robots and divided by their steps. It has no
target. The 100-robot figure is not comparable with the default launch's: each robot hears ~10 times
the neighbours, and take-off and landing are spread over 45 steps instead of ~220.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from simulated_vehicles.commands import behind_note
from simulated_vehicles.launch import LaunchOptions, launch
from swarmctl.config import scenario
from swarmctl.runtime.mission_log import read_log


def pss_mib(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/smaps_rollup") as fh:
            for line in fh:
                if line.startswith("Pss:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return None


def robot_pids(robots: Path) -> list[int]:
    out = []
    for f in robots.glob("robot_*.jsonl"):
        start = next((e for e in read_log(f) if e.event == "start"), None)
        if start is not None:
            out.append(int(start["pid"]))
    return out


def import_cost() -> str:
    code = (
        "import sys, time; t = time.perf_counter(); import swarmctl.cli, swarmctl.runtime.robot; "
        "w = time.perf_counter() - t; heavy = sorted({m.split('.')[0] for m in sys.modules} & {'scipy', 'matplotlib', "
        "'filterpy', 'numba'}); print(f'{w:.2f} s, {len(sys.modules)} modules, heavy: {heavy or \"none\"}')"
    )
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()


def hundred(fork: bool, life: float | None) -> dict:
    cfg = scenario(robots=100, area_width_m=2000.0, area_height_m=2000.0, targets_count=3, max_steps=45)
    if life is not None:
        cfg = cfg.replace(setpoint_life_steps=life)
    with tempfile.TemporaryDirectory() as d:
        robots = Path(d) / "robots"
        seen: dict[int, float] = {}
        done = threading.Event()

        def sample() -> None:  # each robot's PSS, the last reading while it ran
            while not done.wait(2.0):
                for pid in robot_pids(robots) if robots.exists() else []:
                    v = pss_mib(pid)
                    if v is not None:
                        seen[pid] = v

        th = threading.Thread(target=sample, daemon=True)
        th.start()
        out = launch(cfg, LaunchOptions(seed=1, speedup=1.0, run_dir=Path(d), progress=False, fork_robots=fork))
        done.set()
        th.join()
        return {"out": out, "pss": sorted(seen.values()), "missed": out["robots_missed_samples"]}


def default_launch(fork: bool, life: float | None) -> dict:
    with tempfile.TemporaryDirectory() as d:
        argv = [sys.executable, "-m", "swarmctl.cli", "launch", "--no-progress", "--json", "--log-dir", d,
                "--robot-start", "fork" if fork else "exec"]  # fmt: skip
        if life is not None:
            (Path(d) / "life.toml").write_text(f"[runtime]\nsetpoint_life_steps = {life}\n")
            argv += ["--scenario", str(Path(d) / "life.toml")]
        t0 = time.perf_counter()
        r = subprocess.run(argv, capture_output=True, text=True, check=True)
        wall = time.perf_counter() - t0
        out = json.loads(r.stdout)
        return {"wall": wall, "out": out, "missed": out["robots_missed_samples"]}


def _ms(x: float | None) -> str:
    return "n/a" if x is None else f"{x} ms"


NONE_BEHIND = "no holds, no brakes"  # what behind_note leaves out when robots kept up


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--start", choices=("fork", "exec", "both"), default="both")
    ap.add_argument("--setpoint-life", type=float, metavar="STEPS",
                    help="[runtime] setpoint_life_steps for every launch (0: the vehicles' own GUID_TIMEOUT and "
                         "no late holds; the take-off announcement and the 0.25 s re-send period stay); default: "
                         "the scenario default")  # fmt: skip
    args = ap.parse_args()
    print(f"import swarmctl.cli, swarmctl.runtime.robot: {import_cost()}   [scipy, matplotlib: none]", flush=True)
    for mode in ("fork", "exec") if args.start == "both" else (args.start,):
        fork = mode == "fork"
        r = hundred(fork, args.setpoint_life)
        o, pss = r["out"], r["pss"]
        print(
            f"[{mode}] 100 robots, speed-up 1: every robot deciding {o['all_deciding_s']} s after the start "
            f"[<= 20 s]; PSS per robot median {statistics.median(pss):.1f} MiB, max {max(pss):.1f} MiB "
            f"({len(pss)} sampled) [<= 30 MiB]; missed samples {r['missed']}, vehicle late ticks "
            f"{o['vehicle_late_ticks']} of {o['vehicle_ticks']} [0]; {behind_note(o) or NONE_BEHIND}; "
            f"contacts {o['collisions']} [0]; robot CPU {_ms(o['robots_cpu_ms_per_step'])} a step",
            flush=True,
        )
        d = default_launch(fork, args.setpoint_life)
        o = d["out"]
        print(
            f"[{mode}] default launch: {d['wall']:.1f} s wall from the command to its summary [<= 30 s] "
            f"({'completed' if o['completed'] else 'NOT completed'} in {o['steps']} steps, start-up "
            f"{o['all_deciding_s']} s); vehicle late ticks {o['vehicle_late_ticks']} of {o['vehicle_ticks']}, "
            f"missed samples {d['missed']} [0]; {behind_note(o) or NONE_BEHIND}; contacts {o['collisions']} [0]; "
            f"robot CPU {_ms(o['robots_cpu_ms_per_step'])} a step",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
