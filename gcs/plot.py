"""The map a ground station draws on exit: tracks (MAVLink), alliance points, estimates, captures
(what the swarm said)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .model import SwarmPicture  # noqa: E402


def draw_map(p: SwarmPicture, path: Path) -> Path:
    f, ax = plt.subplots(figsize=(7, 7))
    for v in p.vehicles.values():
        if v.track:
            xs, ys = zip(*v.track, strict=True)
            ax.plot(xs, ys, lw=0.8, color="0.55")
            ax.plot(xs[-1], ys[-1], "k.", ms=4)
    cmap = plt.get_cmap("tab10")
    for r in p.robots.values():
        for x, y, t in r.search_points[::2]:
            ax.plot(x, y, ".", ms=2, color=cmap(t % 10))
        for x, y, t in r.estimates:
            ax.plot(x, y, "x", ms=5, color=cmap(t % 10))
        for x, y, t in r.captures:
            ax.plot(x, y, "*", ms=14, color=cmap(t % 10), markeredgecolor="k")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, east)")
    ax.set_ylabel("y (m, north)")
    ax.set_title(
        f"swarm-gcs: tracks (grey), alliance points by target (.), estimates (x), captures (*)\n"
        f"step {p.step()}, {sum(p.captured())}/{p.n_targets} captured",
        fontsize=9,
    )
    f.tight_layout()
    f.savefig(path, dpi=110)
    plt.close(f)
    return path
