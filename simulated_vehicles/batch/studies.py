"""Studies beyond the paper's own figures (docs/results.md):

* ablation: the paper's points with each ingredient of M1 and M2 switched off one at a time, and
  algorithm 1 with a random spiral phase per robot (a sensitivity check), each paired with its
  reference on the same seeds;
* bound: every stack side by side against the physical travel bound, at the paper's 80 points and
  in Table 1's larger environments (1500^2 and 2000^2, 12 robots, 3 random targets, whole missions).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarmctl.config import Eq6Reading, Roaming, Scenario, Search, SpiralHeading, Stack

from .engine import EpisodeResult, StopRule, run_episodes
from .experiment import (
    TARGET_POSITIONS,
    Experiment,
    Group,
    import_reporting,
    longest_first,
    paper_groups,
    run_group,
    run_groups,
    summarise,
    write_csv,
)
from .workers import completed

# ------------------------------------------------------------------------------------------ ablation
M1_VARIANTS: tuple[tuple[str, Roaming, tuple[tuple[str, Any], ...]], ...] = (
    ("M1", Roaming.APF_SPIRAL, ()),
    ("M1 without the APF field", Roaming.SPIRAL, ()),
    ("M1 with literal Eq. 6", Roaming.APF_SPIRAL, (("apf_eq6", Eq6Reading.VELOCITY),)),
)
M2_VARIANTS: tuple[tuple[str, Search, tuple[tuple[str, Any], ...]], ...] = (
    ("M2", Search.AO_PSO, ()),
    ("M2 without Eq. 10", Search.AO_PSO, (("ao_eq10", False),)),
    ("M2 without §4.3", Search.AO_PSO, (("ao_history", False),)),
    ("M2 without the orbit", Search.AO_PSO, (("lone_detector_orbit", False),)),
    ("M2 without negative information", Search.AO_PSO, (("negative_information", False),)),
    ("M2 without AO (= algorithm 2)", Search.PSO, ()),
    ("algorithm 2 without the orbit", Search.PSO, (("lone_detector_orbit", False),)),
)
SENSITIVITY = ("algorithm 1 with random spiral phase", "algorithm 1")
REFERENCE = {label: "M1" for label, _, _ in M1_VARIANTS} | {label: "M2" for label, _, _ in M2_VARIANTS}
REFERENCE |= {"algorithm 2 without the orbit": "M2 without AO (= algorithm 2)", SENSITIVITY[0]: SENSITIVITY[1]}


def ablation_groups() -> list[Group]:
    out: list[Group] = []
    for g in paper_groups("paper"):
        if g.experiment == Experiment.EXP1 and g.roaming == Roaming.APF_SPIRAL:
            for label, roaming, ov in M1_VARIANTS:
                out.append(Group(g.experiment, g.figure, roaming, g.search, g.robots, g.detect_range_m, label, ov))
            out.append(Group(g.experiment, g.figure, Roaming.SPIRAL, g.search, g.robots, g.detect_range_m,
                             SENSITIVITY[1]))  # fmt: skip
            out.append(Group(g.experiment, g.figure, Roaming.SPIRAL, g.search, g.robots, g.detect_range_m,
                             SENSITIVITY[0], (("spiral_heading", SpiralHeading.RANDOM),)))  # fmt: skip
        elif g.experiment == Experiment.EXP2 and g.search == Search.AO_PSO:
            for label, search, ov in M2_VARIANTS:
                out.append(Group(g.experiment, g.figure, g.roaming, search, g.robots, g.detect_range_m, label, ov))
    return out


@dataclass
class Effect:
    variant: str
    reference: str
    points: int
    completion: float  # of the variant's episodes
    reference_completion: float
    steps_change_pct: float  # mean over points of (variant - reference) / reference, paired episodes
    worse_points: int  # points where the variant needs significantly more steps (paired t, p < 0.05)
    better_points: int
    pooled_p: float  # paired t-test over every episode pair of every point


def _paired(a: list[EpisodeResult], b: list[EpisodeResult]) -> tuple[np.ndarray, np.ndarray]:
    pairs = [(x.steps, y.steps) for x, y in zip(a, b, strict=True) if x.completed and y.completed]
    arr = np.array(pairs, float).reshape(-1, 2)
    return arr[:, 0], arr[:, 1]


def effects(raw: dict[tuple[Group, int], list[EpisodeResult]]) -> list[Effect]:
    from scipy import stats

    by_label: dict[str, dict[tuple[int, int], list[EpisodeResult]]] = {}
    for (g, p), eps in raw.items():
        by_label.setdefault(g.algorithm, {})[(g.figure, p)] = eps
    out = []
    for label, points in by_label.items():
        ref = REFERENCE.get(label)
        if ref is None or ref == label or ref not in by_label:
            continue
        changes, worse, better, diffs = [], 0, 0, []
        n_ok = n_all = r_ok = 0
        for key, eps in points.items():
            ref_eps = by_label[ref][key]
            v, r = _paired(eps, ref_eps)
            n_ok += sum(e.completed for e in eps)
            r_ok += sum(e.completed for e in ref_eps)
            n_all += len(eps)
            if v.size < 2:
                continue
            changes.append(float((v.mean() - r.mean()) / r.mean()))
            pv = float(stats.ttest_rel(v, r).pvalue) if np.any(v != r) else 1.0
            worse += int(pv < 0.05 and v.mean() > r.mean())
            better += int(pv < 0.05 and v.mean() < r.mean())
            diffs.append(v - r)
        d = np.concatenate(diffs) if diffs else np.zeros(0)
        pooled = float(stats.ttest_1samp(d, 0.0).pvalue) if d.size > 1 and np.any(d != 0) else 1.0
        out.append(
            Effect(label, ref, len(points), n_ok / max(n_all, 1), r_ok / max(n_all, 1),
                   100.0 * float(np.mean(changes)) if changes else math.nan, worse, better, pooled)
        )  # fmt: skip
    return out


EFFECT_COLUMNS = [
    "variant", "reference", "points", "completion", "reference_completion", "steps_change_pct", "worse_points",
    "better_points", "pooled_p",
]  # fmt: skip


def format_effects(effs: Sequence[Effect]) -> str:
    head = f"{'variant':40} {'vs':30} {'ok%':>6} {'ref ok%':>7} {'steps Δ%':>9} {'worse':>5} {'better':>6} {'p':>8}"
    lines = [head, "-" * len(head)]
    for e in effs:
        lines.append(
            f"{e.variant:40} {e.reference:30} {100 * e.completion:6.1f} {100 * e.reference_completion:7.1f} "
            f"{e.steps_change_pct:+9.1f} {e.worse_points:>5} {e.better_points:>6} {e.pooled_p:8.1e}"
        )
    return "\n".join(lines)


def run_ablation(
    *,
    reps: int,
    seed: int,
    jobs: int,
    out_dir: Path,
    base: Scenario,
    progress: bool = True,
    scheduler: str | None = None,
) -> tuple[list[Effect], float]:
    groups = ablation_groups()
    t0 = time.perf_counter()
    raw = run_groups(groups, reps=reps, seed=seed, jobs=jobs, base=base, progress=progress, desc="ablation",
                     scheduler=scheduler, meanwhile=import_reporting)  # fmt: skip
    wall = time.perf_counter() - t0
    rows = [summarise(base, g, TARGET_POSITIONS[p], raw[(g, p)]) for g in groups for p in range(len(TARGET_POSITIONS))]
    effs = effects(raw)
    out_dir.mkdir(parents=True, exist_ok=True)
    from .experiment import RESULT_COLUMNS

    write_csv(out_dir / "ablation_points.csv", rows, RESULT_COLUMNS)
    write_csv(out_dir / "ablation.csv", [e.__dict__ for e in effs], EFFECT_COLUMNS)
    from .plots import ablation_figure

    ablation_figure(effs, out_dir / "ablation.png")
    return effs, wall


# --------------------------------------------------------------------------------------------- bound
ENVIRONMENTS: tuple[float, ...] = (1500.0, 2000.0)
ENV_ROBOTS, ENV_TARGETS = 12, 3


def bound_groups() -> list[Group]:
    """The paper's 16 groups and the sweep stack on each figure's settings."""
    out = paper_groups("paper")
    roam, search = Stack.SWEEP.parts
    figs = {(g.experiment, g.figure): g for g in out}
    for (exp, fig), g in sorted(figs.items(), key=lambda kv: kv[0][1]):
        out.append(Group(exp, fig, roam, search, g.robots, g.detect_range_m))
    return out


def _bound_batch(kind: str, args: tuple[Any, ...]) -> Any:
    """One batch of the bound study: a group at the paper's points (run_group) or an environment."""
    return _environment(*args) if kind == "environment" else run_group(*args)


def _environment(base: Scenario, side_m: float, stack: Stack, reps: int, seed: int) -> tuple[str, float, list[Any]]:
    roam, search = stack.parts
    sc = base.replace(area_width_m=side_m, area_height_m=side_m, robots=ENV_ROBOTS, targets=(),
                      targets_count=ENV_TARGETS, roaming=roam, search=search)  # fmt: skip
    seeds = [(seed * 1_000_003 + int(side_m) * 1000 + r) & 0x7FFFFFFF for r in range(reps)]
    return str(stack), side_m, run_episodes(sc, seeds, stop=StopRule.ALL)


BOUND_COLUMNS = [
    "stack", "experiment", "figure", "robots", "detect_range_m", "where", "reps", "success_rate", "steps_mean",
    "travel_bound_steps", "steps_ratio", "robot_contacts", "target_contacts",
]  # fmt: skip


def _stack_of(g: Group) -> str:
    if g.roaming == Roaming.SECTOR:
        return str(Stack.SWEEP)
    return g.algorithm


def run_bound(
    *,
    reps: int,
    seed: int,
    jobs: int,
    out_dir: Path,
    base: Scenario,
    progress: bool = True,
    scheduler: str | None = None,
) -> tuple[list[dict[str, Any]], float]:
    from tqdm import tqdm

    groups = bound_groups()
    jobs_env = [(side, st) for side in ENVIRONMENTS for st in Stack]
    t0 = time.perf_counter()
    # One pool for both parts, the environments (whole missions, the longest batches) first, so that
    # neither part ends with a worker idle while the other finishes its last batch.
    calls: list[tuple[Any, ...]] = [("environment", (base, side, st, reps, seed)) for side, st in jobs_env]
    calls += [("group", (base, g, reps, seed)) for g in longest_first(groups)]
    total = len(jobs_env) * reps + len(groups) * len(TARGET_POSITIONS) * reps
    bar = tqdm(total=total, unit="ep", desc="bound", disable=not progress, dynamic_ncols=True)
    raw: dict[tuple[Group, int], list[EpisodeResult]] = {}
    results: dict[tuple[str, float], list[EpisodeResult]] = {}
    for i, out in completed(_bound_batch, calls, jobs=jobs, scheduler=scheduler, meanwhile=import_reporting):
        if calls[i][0] == "environment":
            name, side, eps = out
            results[(name, side)] = eps
            bar.update(reps)
        else:
            g, per_pos = out
            for p, pos_eps in enumerate(per_pos):
                raw[(g, p)] = pos_eps
            bar.update(len(TARGET_POSITIONS) * reps)
    bar.close()
    rows: list[dict[str, Any]] = []
    for g in groups:
        for p, tgt in enumerate(TARGET_POSITIONS):
            r = summarise(base, g, tgt, raw[(g, p)])
            rows.append({
                "stack": _stack_of(g), "experiment": str(g.experiment), "figure": g.figure, "robots": g.robots,
                "detect_range_m": g.detect_range_m, "where": f"({tgt[0]:.0f},{tgt[1]:.0f})", "reps": r["reps"],
                "success_rate": r["success_rate"], "steps_mean": r["steps_mean"],
                "travel_bound_steps": r["travel_bound_steps"], "steps_ratio": r["steps_ratio"],
                "robot_contacts": r["robot_contacts"], "target_contacts": r["target_contacts"],
            })  # fmt: skip
    for side, st in jobs_env:
        eps = results[(str(st), side)]
        ok = [e for e in eps if e.completed]
        bound = float(np.mean([e.travel_bound_steps for e in ok])) if ok else math.nan
        steps = float(np.mean([e.steps for e in ok])) if ok else math.nan
        rows.append({
            "stack": str(st), "experiment": "mission", "figure": 0, "robots": ENV_ROBOTS,
            "detect_range_m": base.world.detect_range_m, "where": f"{side:.0f}x{side:.0f}, {ENV_TARGETS} targets",
            "reps": len(eps), "success_rate": len(ok) / len(eps), "steps_mean": steps, "travel_bound_steps": bound,
            "steps_ratio": steps / bound, "robot_contacts": sum(e.robot_contacts for e in eps),
            "target_contacts": sum(e.target_contacts for e in eps),
        })  # fmt: skip
    wall = time.perf_counter() - t0
    out_dir.mkdir(parents=True, exist_ok=True)
    write_csv(out_dir / "bound.csv", rows, BOUND_COLUMNS)
    from .plots import bound_figure

    bound_figure(rows, out_dir / "bound.png")
    return rows, wall


def format_bound(rows: Sequence[dict[str, Any]]) -> str:
    """Per stack and experiment: the ratio to the bound (min / mean / max over points), completion, contacts."""
    head = (
        f"{'stack':16} {'experiment':10} {'points':>6} {'ratio min':>9} {'mean':>6} {'max':>6} "
        f"{'ok% min':>7} {'contacts':>8}"
    )
    lines = [head, "-" * len(head)]
    keys = sorted({(r["stack"], r["experiment"]) for r in rows}, key=lambda k: (k[1], k[0]))
    for stack, exp in keys:
        sel = [r for r in rows if r["stack"] == stack and r["experiment"] == exp]
        ratio = np.array([r["steps_ratio"] for r in sel], float)
        ok = min(float(r["success_rate"]) for r in sel)
        contacts = sum(int(r["robot_contacts"]) + int(r["target_contacts"]) for r in sel)
        lines.append(
            f"{stack:16} {exp:10} {len(sel):>6} {np.nanmin(ratio):9.2f} {np.nanmean(ratio):6.2f} "
            f"{np.nanmax(ratio):6.2f} {100 * ok:7.1f} {contacts:>8}"
        )
    for r in rows:
        if r["experiment"] == "mission":
            lines.append(f"  {r['stack']:14} {r['where']:26} ok {100 * float(r['success_rate']):5.1f}% "
                         f"steps {r['steps_mean']:7.1f} bound {r['travel_bound_steps']:6.1f} "
                         f"ratio {r['steps_ratio']:5.2f}")  # fmt: skip
    return "\n".join(lines)
