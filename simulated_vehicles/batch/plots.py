"""Figures (matplotlib, headless): the paper's Fig. 2-9 from experiment rows, and episode maps."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def experiment_figures(rows: Sequence[dict[str, Any]], out_dir: Path, *, jobs: int = 1) -> list[Path]:
    """One PNG per paper figure: mean steps and mean path per robot against the target position,
    both algorithms, 95 % confidence bars; the steps panel also shows the travel bound of what the
    experiment stops on ((D - Rmax) / Vmax to a first detection, (D - lambda) / Vmax to a capture).
    Drawn over `jobs` processes (forked: matplotlib takes ~0.4 s a figure here, eight for the paper)."""
    per_fig = [[r for r in rows if int(r["figure"]) == fig] for fig in sorted({int(r["figure"]) for r in rows})]
    if jobs <= 1 or len(per_fig) <= 1:
        return [experiment_figure(sel, out_dir) for sel in per_fig]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(min(jobs, len(per_fig)), mp_context=multiprocessing.get_context("fork")) as pool:
        return list(pool.map(experiment_figure, per_fig, [out_dir] * len(per_fig)))


def experiment_figure(sel: Sequence[dict[str, Any]], out_dir: Path) -> Path:
    """One paper figure from its rows (experiment_figures)."""
    fig = int(sel[0]["figure"])
    first = sel[0]
    f, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for alg in sorted({r["algorithm"] for r in sel}, key=lambda a: (a.startswith("M"), a)):
        rs = sorted((r for r in sel if r["algorithm"] == alg), key=lambda r: r["target_x"])
        xs = [r["target_x"] for r in rs]
        ax1.errorbar(
            xs, [r["steps_mean"] for r in rs], yerr=[r["steps_ci95"] for r in rs], marker="o", capsize=3, label=alg
        )
        ax2.errorbar(
            xs, [r["path_mean"] for r in rs], yerr=[r["path_ci95"] for r in rs], marker="o", capsize=3, label=alg
        )
    rs = sorted(sel, key=lambda r: r["target_x"])
    stop = "first detection" if first["experiment"] == "exp1" else "capture"
    bound_label = "(D - Rmax) / Vmax" if first["experiment"] == "exp1" else "(D - lambda) / Vmax"
    bounds: dict[float, list[float]] = {}
    for r in rs:
        bounds.setdefault(r["target_x"], []).append(r["travel_bound_steps"])
    xs_b = sorted(bounds)
    ax1.plot(xs_b, [sum(bounds[x]) / len(bounds[x]) for x in xs_b], "k--", lw=1, label=bound_label)
    ax1.set_ylabel(f"mean steps to {stop}")
    ax2.set_ylabel("mean path length per robot (m)")
    for ax in (ax1, ax2):
        ax.set_xlabel("target position (x = y, m)")
        ax.grid(alpha=0.3)
        ax.legend()
    f.suptitle(
        f"Fig. {fig}: {first['experiment']}, {first['robots']} robots, detect range "
        f"{first['detect_range_m']:.0f} m ({first['reps']} reps per point)"
    )
    # fixed margins for this fixed layout: tight_layout measured every label again, ~40 % of a figure
    f.subplots_adjust(left=0.07, right=0.985, bottom=0.12, top=0.87, wspace=0.2)
    p = out_dir / f"fig{fig}_{first['experiment']}_{first['robots']}robots_R{first['detect_range_m']:.0f}.png"
    f.savefig(p, dpi=110)
    plt.close(f)
    return p


def episode_map(
    trajectory: Sequence[Sequence[Sequence[float]]],
    targets: Sequence[Sequence[float]],
    area: tuple[float, float],
    path: Path,
    title: str = "",
) -> Path:
    """Trajectories of every robot of one episode, start (o) and end (x), targets (*)."""
    f, ax = plt.subplots(figsize=(6.5, 6.5))
    n = len(trajectory[0])
    for i in range(n):
        xs = [p[i][0] for p in trajectory]
        ys = [p[i][1] for p in trajectory]
        ax.plot(xs, ys, lw=0.8)
        ax.plot(xs[0], ys[0], "o", ms=3, color="k")
        ax.plot(xs[-1], ys[-1], "x", ms=5, color="k")
    for t in targets:
        ax.plot(t[0], t[1], "*", ms=14, color="red")
    ax.set_xlim(0, area[0])
    ax.set_ylim(0, area[1])
    ax.set_aspect("equal")
    ax.set_title(title)
    f.tight_layout()
    f.savefig(path, dpi=110)
    plt.close(f)
    return path


def ablation_figure(effects: Sequence[Any], path: Path) -> Path:
    """Mean change in steps against each variant's reference (negative: the variant is faster)."""
    f, ax = plt.subplots(figsize=(9, 0.45 * len(effects) + 1.5))
    names = [f"{e.variant}  (vs {e.reference})" for e in effects]
    vals = [e.steps_change_pct for e in effects]
    ax.barh(names, vals, color=["tab:red" if v > 0 else "tab:green" for v in vals])
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_xlabel("mean change in steps vs reference (%), paired episodes; red = the ingredient helps")
    ax.invert_yaxis()
    ax.grid(axis="x", alpha=0.3)
    f.tight_layout()
    f.savefig(path, dpi=110)
    plt.close(f)
    return path


def bound_figure(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    """Steps over the travel bound at every point, one marker style per stack; 1 is the physical limit."""
    f, ax = plt.subplots(figsize=(12, 4.5))
    points = []
    for r in rows:
        key = (r["experiment"], int(r["figure"]), r["where"])
        if key not in points:
            points.append(key)
    for stack in sorted({r["stack"] for r in rows}):
        xs, ys = [], []
        for r in rows:
            if r["stack"] == stack:
                xs.append(points.index((r["experiment"], int(r["figure"]), r["where"])))
                ys.append(r["steps_ratio"])
        ax.plot(xs, ys, "o", ms=4, label=stack)
    ax.axhline(1.0, color="k", lw=1, ls="--", label="travel bound")
    ax.axhline(1.3, color="grey", lw=0.8, ls=":", label="1.3 x bound")
    ax.set_yscale("log")
    ax.set_ylabel("mean steps / travel bound")
    ax.set_xticks(range(len(points)))
    ax.set_xticklabels([f"{e} f{fig} {w}" if fig else f"{w}" for e, fig, w in points], rotation=90, fontsize=6)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    f.tight_layout()
    f.savefig(path, dpi=110)
    plt.close(f)
    return path
