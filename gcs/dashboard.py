"""The live terminal dashboard (rich): robots, targets, swarm line and alerts, refreshed 4x a second."""

from __future__ import annotations

import math

from rich.console import Group
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from .model import SEARCHING, SwarmPicture


def _fmt(x, nd=0, dash="-"):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return dash
    return f"{x:.{nd}f}"


def render(p: SwarmPicture) -> Group:
    snap = p.snapshot()
    head = Text.assemble(
        ("swarm ", "bold"),
        f"step {snap['mission_step']}   ",
        ("captured ", "bold"),
        f"{snap['captured']}/{snap['targets_total']}   ",
        ("MAVLink ", "bold"),
        f"{snap['mavlink_msgs_per_s']:.0f}/s   ",
        ("Zenoh ", "bold"),
        f"{snap['zenoh_msgs_per_s']:.0f}/s   ",
        ("robots ", "bold"),
        f"{len(snap['robots'])}",
    )
    rt = Table(expand=True, pad_edge=False)
    for col in (
        "id",
        "sys",
        "flight",
        "armed",
        "search",
        "x m",
        "y m",
        "alt",
        "m/s",
        "hb age",
        "link",
        "target",
        "estimate",
    ):
        rt.add_column(col, justify="right" if col not in ("flight", "search", "link") else "left")
    for r in snap["robots"]:
        pos = r["position_m"] or [None, None]
        link = r["link"]
        style = "red" if link != "OK" else ("green" if r["search_mode"] == SEARCHING else None)
        est = r["estimate_m"]
        rt.add_row(
            str(r["robot_id"]),
            str(r["sysid"]),
            r["flight_mode"] or "-",
            "yes" if r["armed"] else "no",
            r["search_mode"] or "-",
            _fmt(pos[0]),
            _fmt(pos[1]),
            _fmt(r["alt_m"], 1),
            _fmt(r["speed_mps"], 1),
            _fmt(r["heartbeat_age_s"], 1),
            link,
            "-" if r["target"] is None else str(r["target"]),
            "-" if est is None else f"({est[0]:.0f},{est[1]:.0f})",
            style=style,
        )
    tt = Table(expand=True, pad_edge=False)
    for col in ("frequency", "found", "alliance", "estimate (m)"):
        tt.add_column(col)
    for t in snap["targets"]:
        est = t["estimate_m"]
        tt.add_row(
            str(t["frequency"]),
            "FOUND" if t["found"] else "searching",
            ", ".join(map(str, t["alliance"])) or "-",
            "-" if est is None else f"({est[0]:.0f}, {est[1]:.0f})",
            style="green" if t["found"] else None,
        )
    alerts = Text("\n".join(snap["alerts"][-6:]) or "no alerts", style="yellow" if snap["alerts"] else "dim")
    return Group(
        Panel(head, title="swarm-gcs"),
        Panel(rt, title="robots (MAVLink health + Zenoh search state)"),
        Panel(tt, title="targets (as the swarm reports them)"),
        Panel(alerts, title="alerts"),
    )
