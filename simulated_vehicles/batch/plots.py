"""Figures (matplotlib, headless): the paper's Fig. 2-9 from experiment rows, and episode maps."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def experiment_figures(rows: Sequence[dict[str, Any]], out_dir: Path) -> list[Path]:
    """One PNG per paper figure: mean steps and mean path per robot against the target position,
    both algorithms, 95 % confidence bars; the steps panel also shows the travel bound D/Vmax."""
    paths = []
    for fig in sorted({int(r["figure"]) for r in rows}):
        sel = [r for r in rows if int(r["figure"]) == fig]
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
        ax1.plot([r["target_x"] for r in rs], [r["travel_bound_steps"] for r in rs], "k--", lw=1, label="D / Vmax")
        stop = "first detection" if first["experiment"] == "exp1" else "capture"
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
        f.tight_layout()
        p = out_dir / f"fig{fig}_{first['experiment']}_{first['robots']}robots_R{first['detect_range_m']:.0f}.png"
        f.savefig(p, dpi=110)
        plt.close(f)
        paths.append(p)
    return paths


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
