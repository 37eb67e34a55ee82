"""The paper's experiments (§5), reproduced as docs/model.md describes them.

* exp1: roaming only, stop at the first detection; algorithm 1 = plain spiral, M1 = APF-spiral;
  6 and 12 robots, Rmax 100 and 150 (Fig. 2-5).
* exp2: PSO stage with plain-spiral roaming, stop at the capture; algorithm 2 = standard PSO,
  M2 = AO-PSO; 12 and 18 robots, Rmax 150 and 250 (Fig. 6-9).
Both: one target at (500,500) ... (900,900) in a 1000 x 1000 area, 120 repetitions per point.

Each (algorithm, robots, Rmax) group runs as one batch of 5 positions x reps episodes (large batches
amortise numpy's per-call cost). Baseline and proposal share seeds per (position, repetition): the
same release, the same noise, so differences are the algorithms' (common random numbers), and the
comparison uses a paired t-test.
"""

from __future__ import annotations

import csv
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from swarmctl.config import Roaming, Scenario, Search, scenario

from ..world import initial_conditions
from .engine import EpisodeResult, StopRule, run_episodes
from .workers import completed

TARGET_POSITIONS: tuple[tuple[float, float], ...] = tuple((float(c), float(c)) for c in (500, 600, 700, 800, 900))


class Experiment(StrEnum):
    EXP1 = "exp1"  # roaming stage only: stop at the first detection
    EXP2 = "exp2"  # PSO stage with plain-spiral roaming: stop at the capture


@dataclass(frozen=True)
class Group:
    experiment: Experiment
    figure: int  # the paper's figure number
    roaming: Roaming
    search: Search
    robots: int
    detect_range_m: float
    label: str = ""  # a variant's name (ablations); the paper's algorithm name when empty
    overrides: tuple[tuple[str, Any], ...] = ()  # model keys the variant changes

    @property
    def stop(self) -> StopRule:
        return StopRule.DETECT if self.experiment == Experiment.EXP1 else StopRule.CAPTURE

    @property
    def algorithm(self) -> str:
        """The paper's name for what this group runs: exp1 compares roaming, exp2 search."""
        if self.label:
            return self.label
        if self.roaming == Roaming.SECTOR:
            return "sweep"
        if self.experiment == Experiment.EXP1:
            return "algorithm 1" if self.roaming == Roaming.SPIRAL else "M1"
        return "algorithm 2" if self.search == Search.PSO else "M2"


def paper_groups(which: str) -> list[Group]:
    out: list[Group] = []
    if which in ("exp1", "paper"):
        fig = {(6, 100.0): 2, (12, 100.0): 3, (6, 150.0): 4, (12, 150.0): 5}
        for (n, r), f in fig.items():
            for roaming in (Roaming.SPIRAL, Roaming.APF_SPIRAL):
                out.append(Group(Experiment.EXP1, f, roaming, Search.PSO, n, r))
    if which in ("exp2", "paper"):
        fig = {(12, 150.0): 6, (18, 150.0): 7, (12, 250.0): 8, (18, 250.0): 9}
        for (n, r), f in fig.items():
            for search in (Search.PSO, Search.AO_PSO):
                out.append(Group(Experiment.EXP2, f, Roaming.SPIRAL, search, n, r))
    return out


def episode_seed(base: int, group: Group, position: int, rep: int) -> int:
    """Independent of the algorithm, so baseline and proposal see the same episodes."""
    return (base * 1_000_003 + group.figure * 100_000 + position * 10_000 + rep) & 0x7FFFFFFF


def run_group(base: Scenario, group: Group, reps: int, seed: int) -> tuple[Group, list[list[EpisodeResult]]]:
    """One batch: every target position x `reps` repetitions of one (algorithm, robots, Rmax) group."""
    cfg = base.replace(
        roaming=group.roaming,
        search=group.search,
        robots=group.robots,
        detect_range_m=group.detect_range_m,
        targets=(TARGET_POSITIONS[0],),
        **dict(group.overrides),
    )
    seeds, inits = [], []
    for p, tgt in enumerate(TARGET_POSITIONS):
        pcfg = cfg.replace(targets=(tgt,))
        for r in range(reps):
            s = episode_seed(seed, group, p, r)
            seeds.append(s)
            inits.append(initial_conditions(pcfg.world, s))
    res = run_episodes(cfg, seeds, stop=group.stop, inits=inits)
    return group, [res[p * reps : (p + 1) * reps] for p in range(len(TARGET_POSITIONS))]


def import_reporting() -> None:
    """Import what the report of an experiment needs (scipy's statistics, matplotlib: ~2 s here) now,
    while the workers run its batches, rather than after the last one."""
    import scipy.stats  # noqa: F401

    from . import plots  # noqa: F401


def mean_ci95(x: Sequence[float]) -> tuple[float, float]:
    """Mean and the half-width of its 95 % Student-t confidence interval (NaN if n < 2)."""
    from scipy import stats

    a = np.asarray(x, dtype=float)
    if a.size == 0:
        return math.nan, math.nan
    if a.size < 2:
        return float(a.mean()), math.nan
    half = float(stats.t.ppf(0.975, a.size - 1) * a.std(ddof=1) / math.sqrt(a.size))
    return float(a.mean()), half


RESULT_COLUMNS = [
    "experiment",
    "figure",
    "algorithm",
    "roaming",
    "search",
    "robots",
    "detect_range_m",
    "target_x",
    "target_y",
    "reps",
    "success_rate",
    "steps_mean",
    "steps_ci95",
    "path_mean",
    "path_ci95",
    "pso_steps_mean",
    "pso_steps_ci95",
    "travel_bound_steps",
    "steps_ratio",
    "collisions_mean",
    "robot_contacts",
    "target_contacts",
    "false_captures",
]


def summarise(base: Scenario, group: Group, pos: tuple[float, float], eps: list[EpisodeResult]) -> dict[str, Any]:
    ok = [e for e in eps if e.completed]
    steps_m, steps_h = mean_ci95([e.steps for e in ok])
    path_m, path_h = mean_ci95([e.path_length_mean for e in ok])
    pso = [e.steps - e.first_detection_step for e in ok if e.first_detection_step is not None]
    pso_m, pso_h = mean_ci95(pso) if group.experiment == Experiment.EXP2 else (math.nan, math.nan)
    # The bound of what this experiment stops on, from each episode's own releases (engine.travel_bound_steps).
    bound = float(np.mean([e.travel_bound_steps for e in ok])) if ok else math.nan  # the same episodes as steps
    return {
        "experiment": group.experiment,
        "figure": group.figure,
        "algorithm": group.algorithm,
        "roaming": group.roaming,
        "search": group.search,
        "robots": group.robots,
        "detect_range_m": group.detect_range_m,
        "target_x": pos[0],
        "target_y": pos[1],
        "reps": len(eps),
        "success_rate": len(ok) / len(eps),
        "steps_mean": steps_m,
        "steps_ci95": steps_h,
        "path_mean": path_m,
        "path_ci95": path_h,
        "pso_steps_mean": pso_m,
        "pso_steps_ci95": pso_h,
        "travel_bound_steps": bound,
        "steps_ratio": steps_m / bound,
        "collisions_mean": float(np.mean([e.collisions for e in eps])),
        "robot_contacts": sum(e.robot_contacts for e in eps),
        "target_contacts": sum(e.target_contacts for e in eps),
        "false_captures": sum(e.false_captures for e in eps),
    }


@dataclass
class Comparison:
    experiment: str
    figure: int
    robots: int
    detect_range_m: float
    target: tuple[float, float]
    baseline: str
    proposal: str
    steps: tuple[float, float]  # (baseline, proposal) means
    path: tuple[float, float]
    steps_p: float  # paired t-test p-value
    path_p: float

    @property
    def steps_better(self) -> bool:
        return self.steps[1] < self.steps[0] and self.steps_p < 0.05

    @property
    def path_better(self) -> bool:
        return self.path[1] < self.path[0] and self.path_p < 0.05


def compare(raw: dict[tuple[Group, int], list[EpisodeResult]]) -> list[Comparison]:
    """Pair each baseline point with its proposal on the same seeds (paired t-test on episodes both
    completed)."""
    from scipy import stats

    out = []
    for (g, p), base_eps in raw.items():
        if g.algorithm not in ("algorithm 1", "algorithm 2"):
            continue
        other = next(
            (
                (h, q)
                for (h, q) in raw
                if q == p
                and h.experiment == g.experiment
                and h.robots == g.robots
                and h.detect_range_m == g.detect_range_m
                and h.algorithm != g.algorithm
            ),
            None,
        )
        if other is None:
            continue
        prop_eps = raw[other]
        both = zip(base_eps, prop_eps, strict=True)
        pairs = [(a, b) for a, b in both if a.completed and b.completed and a.seed == b.seed]
        sa = np.array([a.steps for a, _ in pairs], float)
        sb = np.array([b.steps for _, b in pairs], float)
        pa = np.array([a.path_length_mean for a, _ in pairs])
        pb = np.array([b.path_length_mean for _, b in pairs])
        sp = float(stats.ttest_rel(sa, sb).pvalue) if len(pairs) > 1 else math.nan
        pp = float(stats.ttest_rel(pa, pb).pvalue) if len(pairs) > 1 else math.nan

        def mean(a: np.ndarray) -> float:  # no episode completed on both sides: nothing to compare
            return float(a.mean()) if a.size else math.nan

        out.append(
            Comparison(
                g.experiment,
                g.figure,
                g.robots,
                g.detect_range_m,
                TARGET_POSITIONS[p],
                g.algorithm,
                other[0].algorithm,
                (mean(sa), mean(sb)),
                (mean(pa), mean(pb)),
                sp,
                pp,
            )
        )
    out.sort(key=lambda c: (c.figure, c.target))
    return out


def longest_first(groups: Sequence[Group]) -> list[Group]:
    """The groups, longest batches first (by a rule of thumb), so that the workers finish together."""
    return sorted(groups, key=lambda g: (g.roaming != Roaming.SPIRAL or g.experiment == Experiment.EXP2, -g.robots))


def run_groups(
    groups: Sequence[Group],
    *,
    reps: int,
    seed: int,
    jobs: int,
    base: Scenario,
    progress: bool,
    desc: str,
    scheduler: str | None = None,
    meanwhile: Callable[[], object] | None = None,
) -> dict[tuple[Group, int], list[EpisodeResult]]:
    """Every group at every target position, `reps` episodes each, over `jobs` worker processes (or the
    Dask cluster at `scheduler`), with a progress bar: {(group, position index): episodes}.
    `meanwhile()`: run while the workers work (workers.completed)."""
    from tqdm import tqdm

    raw: dict[tuple[Group, int], list[EpisodeResult]] = {}
    total = len(groups) * len(TARGET_POSITIONS) * reps
    bar = tqdm(total=total, unit="ep", desc=desc, disable=not progress, dynamic_ncols=True)
    calls = [(base, g, reps, seed) for g in longest_first(groups)]
    for _, (g, per_pos) in completed(run_group, calls, jobs=jobs, scheduler=scheduler, meanwhile=meanwhile):
        for p, eps in enumerate(per_pos):
            raw[(g, p)] = eps
        bar.update(len(TARGET_POSITIONS) * reps)
    bar.close()
    return raw


class ExperimentRun(NamedTuple):
    """What `run_experiment` gives back: the CSV's rows, the paired comparisons, and what the episodes
    cost: the batches' wall time (not the report's) and their robot-steps, each episode's steps x its
    robots (the batch engine's measure of work, as in benchmarks/bench_batch.py)."""

    rows: list[dict[str, Any]]
    comparisons: list[Comparison]
    wall_s: float
    robot_steps: int


def run_experiment(
    which: str,
    *,
    reps: int,
    seed: int,
    jobs: int,
    out_dir: Path,
    base: Scenario | None = None,
    progress: bool = True,
    scheduler: str | None = None,
) -> ExperimentRun:
    base = base or scenario(targets_count=1)
    groups = paper_groups(which)
    t0 = time.perf_counter()
    raw = run_groups(groups, reps=reps, seed=seed, jobs=jobs, base=base, progress=progress, desc=f"experiment {which}",
                     scheduler=scheduler, meanwhile=import_reporting)  # fmt: skip
    wall = time.perf_counter() - t0
    robot_steps = sum(e.steps * e.robots for eps in raw.values() for e in eps)
    rows = [summarise(base, g, TARGET_POSITIONS[p], raw[(g, p)]) for g in groups for p in range(len(TARGET_POSITIONS))]
    comps = compare(raw)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_csv(out_dir / "results.csv", rows, RESULT_COLUMNS)
    write_csv(out_dir / "comparison.csv", [comparison_row(c) for c in comps], COMPARISON_COLUMNS)
    from .plots import experiment_figures

    experiment_figures(rows, out_dir, jobs=jobs if scheduler is None else 1)
    return ExperimentRun(rows, comps, wall, robot_steps)


COMPARISON_COLUMNS = [
    "experiment",
    "figure",
    "robots",
    "detect_range_m",
    "target_x",
    "target_y",
    "baseline",
    "proposal",
    "steps_baseline",
    "steps_proposal",
    "steps_p",
    "steps_better",
    "path_baseline",
    "path_proposal",
    "path_p",
    "path_better",
]


def comparison_row(c: Comparison) -> dict[str, Any]:
    return {
        "experiment": c.experiment,
        "figure": c.figure,
        "robots": c.robots,
        "detect_range_m": c.detect_range_m,
        "target_x": c.target[0],
        "target_y": c.target[1],
        "baseline": c.baseline,
        "proposal": c.proposal,
        "steps_baseline": c.steps[0],
        "steps_proposal": c.steps[1],
        "steps_p": c.steps_p,
        "steps_better": c.steps_better,
        "path_baseline": c.path[0],
        "path_proposal": c.path[1],
        "path_p": c.path_p,
        "path_better": c.path_better,
    }


def write_csv(path: Path, rows: list[dict[str, Any]], columns: list[str]) -> None:
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=columns)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in r.items()})


def format_table(rows: list[dict[str, Any]]) -> str:
    head = (
        f"{'exp':4} {'fig':>3} {'algorithm':12} {'N':>3} {'Rmax':>5} {'target':>10} {'ok%':>5} "
        f"{'steps':>14} {'xD/V':>5} {'path/robot':>16} {'pso steps':>9}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        pso = "" if math.isnan(float(r["pso_steps_mean"])) else f"{r['pso_steps_mean']:.0f}"
        lines.append(
            f"{r['experiment']:4} {r['figure']:>3} {r['algorithm']:12} {r['robots']:>3} {r['detect_range_m']:>5.0f} "
            f"({r['target_x']:.0f},{r['target_y']:.0f}) {100 * float(r['success_rate']):>5.1f} "
            f"{r['steps_mean']:>7.1f}±{r['steps_ci95']:<6.1f} {r['steps_ratio']:>5.2f} "
            f"{r['path_mean']:>8.1f}±{r['path_ci95']:<7.1f} {pso:>9}"
        )
    return "\n".join(lines)


def format_comparison(comps: list[Comparison]) -> str:
    lines = [f"{'fig':>3} {'target':>10} {'baseline→proposal':24} {'steps':>17} {'p':>8} {'path':>17} {'p':>8}"]
    for c in comps:
        lines.append(
            f"{c.figure:>3} ({c.target[0]:.0f},{c.target[1]:.0f}) {c.baseline + ' → ' + c.proposal:24} "
            f"{c.steps[0]:7.1f}→{c.steps[1]:<7.1f}{'✓' if c.steps_better else '✗'} {c.steps_p:8.1e} "
            f"{c.path[0]:7.1f}→{c.path[1]:<7.1f}{'✓' if c.path_better else '✗'} {c.path_p:8.1e}"
        )
    n = len(comps)
    lines.append(
        f"proposal better (p<0.05) in steps at {sum(c.steps_better for c in comps)}/{n} points, "
        f"in path at {sum(c.path_better for c in comps)}/{n} points"
    )
    return "\n".join(lines)


def default_jobs() -> int:
    return max(1, min(2, os.cpu_count() or 1))
