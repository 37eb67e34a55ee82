"""Search quality against issue 9's targets, each figure printed beside its target.

    python benchmarks/bench_search.py [--reps 24] [--jobs 2]

Runs `swarmctl experiment bound` (every stack at the paper's points and in 1500^2 / 2000^2 m with
3 random targets) at a few repetitions per point and checks:
  sweep stack: 100 % completion everywhere; mean steps <= 1.3 x the travel bound at every paper point
  and <= 1.15 x averaged over them; paper stacks: 100 % completion; every stack: 0 contacts.
The full figures (120 reps) are `swarmctl experiment bound --reps 120`, quoted in docs/results.md.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from simulated_vehicles.batch.studies import run_bound
from swarmctl.config import scenario


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reps", type=int, default=24)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rows, wall = run_bound(reps=args.reps, seed=1, jobs=args.jobs, out_dir=Path(tmp),
                               base=scenario(targets_count=1))  # fmt: skip
    sweep = [r for r in rows if r["stack"] == "sweep" and r["experiment"] != "mission"]
    ratio = np.array([float(r["steps_ratio"]) for r in sweep])
    lines = [
        ("sweep: worst ratio at a paper point", f"{ratio.max():.2f}", "<= 1.30", ratio.max() <= 1.3),
        ("sweep: mean ratio over the paper points", f"{ratio.mean():.3f}", "<= 1.15", ratio.mean() <= 1.15),
    ]
    for r in rows:
        if r["experiment"] == "mission":
            ok = float(r["success_rate"])
            good = ok == 1.0 if r["stack"] == "sweep" else True
            lines.append((f"{r['stack']} {r['where']}: completion", f"{100 * ok:.1f} %",
                          "100 %" if r["stack"] == "sweep" else "(reported)", good))  # fmt: skip
    for stack in ("sweep", "M1", "M2", "algorithm 1", "algorithm 2"):
        sel = [r for r in rows if r["stack"] == stack and r["experiment"] != "mission"]
        worst = min(float(r["success_rate"]) for r in sel)
        lines.append((f"{stack}: worst completion at a paper point", f"{100 * worst:.1f} %", "100 %", worst == 1.0))
    contacts = sum(int(r["robot_contacts"]) + int(r["target_contacts"]) for r in rows)
    lines.append(("contacts, every stack and episode", str(contacts), "0", contacts == 0))
    for name, value, target, ok in lines:
        print(f"{name:52} {value:>9}   [target {target}] {'ok' if ok else 'MISSED'}")
    print(f"({args.reps} reps per point, {wall:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
