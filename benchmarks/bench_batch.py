"""Batch-engine throughput on the paper's configurations.

    python benchmarks/bench_batch.py            # per-configuration episodes/s and robot-steps/s
    python benchmarks/bench_batch.py --full     # also `experiment paper --reps 120 --jobs 2`: wall time, robot-steps/s

Prints one line per configuration. Episodes of a configuration run as one batch (5 target
positions x reps), exactly as `swarmctl experiment` runs them, on one core.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from simulated_vehicles.batch.experiment import paper_groups, run_group
from swarmctl.config import scenario


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reps", type=int, default=24, help="repetitions per target position (default 24)")
    ap.add_argument("--full", action="store_true", help="also time the whole paper reproduction (120 reps, 2 jobs)")
    args = ap.parse_args()
    base = scenario(targets_count=1)
    run_group(base, paper_groups("exp1")[0], 1, 0)  # warm-up: numba compile / cache load
    print(f"{'group':44} {'episodes':>8} {'wall s':>7} {'ep/s':>7} {'robot-steps/s':>14}")
    tot_eps = tot_rs = tot_wall = 0.0
    for g in paper_groups("paper"):
        t0 = time.perf_counter()
        _, per_pos = run_group(base, g, args.reps, 1)
        wall = time.perf_counter() - t0
        eps = [e for pos in per_pos for e in pos]
        rs = sum(e.steps * e.robots for e in eps)
        name = f"{g.experiment} fig{g.figure} {g.algorithm} N={g.robots} R={g.detect_range_m:.0f}"
        print(f"{name:44} {len(eps):>8} {wall:>7.2f} {len(eps) / wall:>7.1f} {rs / wall:>14,.0f}", flush=True)
        tot_eps += len(eps)
        tot_rs += rs
        tot_wall += wall
    print(
        f"{'all 16 configurations (one core)':44} {tot_eps:>8.0f} {tot_wall:>7.2f} {tot_eps / tot_wall:>7.1f} "
        f"{tot_rs / tot_wall:>14,.0f}   [target >= 1,000,000 robot-steps/s per core, issue 12]"
    )
    if args.full:
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            cmd = ["experiment", "paper", "--reps", "120", "--jobs", "2", "--out", str(Path(d)), "--no-progress"]
            out = subprocess.run(
                [sys.executable, "-m", "swarmctl.cli", *cmd], check=True, stdout=subprocess.PIPE, text=True
            ).stdout
            wall = time.perf_counter() - t0
        # the command's own count of what it decided (its summary line), over the command's whole wall time
        found = re.search(r"episodes \(([\d,]+) robot-steps\)", out)
        if found is None:
            raise SystemExit("bench_batch: the experiment's summary line gave no robot-steps count")
        steps = int(found.group(1).replace(",", ""))
        name = "swarmctl " + " ".join(cmd[:-3])
        print(f"{name}: {wall:.1f} s wall, command to exit (9,600 episodes; target <= 40 s, issue 12)")
        print(f"  {steps:,} robot-steps: {steps / wall:,.0f} robot-steps/s on two cores (target >= 2 M, issue 12)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
