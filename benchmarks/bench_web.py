"""The live map's update rate and CPU cost (issue 13; targets in brackets).

    python benchmarks/bench_web.py                          # 12 and 50 robots
    python benchmarks/bench_web.py --robots 12 --window 30
    python benchmarks/bench_web.py --screenshot docs/img/live_map.png   # also keep a mid-search picture

For each swarm size: `swarmctl launch` (its default scenario with that many robots, at --speedup),
then `swarm-gcs --web --session` beside it, then over --window seconds:
1. one websocket client: map states per second [>= 4], their size, the longest gap between two, and the
   ground station's CPU (its process, % of one core, from /proc/<pid>/stat), beside the same ground
   station without --web (dashboard only) attached to the same launch over the same window;
2. a headless Chromium showing the page: the states the page drew per second [>= 4], the ground
   station's CPU again, and Chromium's (all its processes) — what the page costs the operator's machine.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.browser import chromium, headless_page, map_feed  # noqa: E402

TICK = os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float:
    """utime + stime of one process, in seconds."""
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


def tree(pid: int) -> list[int]:
    """`pid` and every process under it."""
    kids: dict[int, list[int]] = {}
    for p in (int(d) for d in os.listdir("/proc") if d.isdigit()):
        try:
            with open(f"/proc/{p}/stat") as fh:
                ppid = int(fh.read().rsplit(")", 1)[1].split()[1])
        except OSError:
            continue
        kids.setdefault(ppid, []).append(p)
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo.extend(kids.get(p, []))
    return out


def tree_cpu_s(pid: int) -> float:
    total = 0.0
    for p in tree(pid):
        try:
            total += cpu_s(p)
        except OSError:
            pass
    return total


def chromium_root() -> int | None:
    """The newest headless Chromium started by us (the browser process, parent of its renderers)."""
    exe = chromium()
    best = None
    for p in (int(d) for d in os.listdir("/proc") if d.isdigit()):
        try:
            cmd = Path(f"/proc/{p}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if cmd and exe and os.path.basename(cmd[0].decode(errors="replace")) in ("chromium", os.path.basename(exe)):
            if not any(a.startswith(b"--type=") for a in cmd) and b"--headless=new" in cmd:
                best = p if best is None or p > best else best
    return best


def _flying(msg: dict[str, Any], n: int) -> bool:
    rows = msg.get("robots", [])
    return len(rows) == n and all(
        r["flight_mode"] == "GUIDED" and r["robot_link"] == "OK" and r["search_mode"] not in (None, "?") for r in rows
    )


async def measure(url: str, gcs_pid: int, n: int, window_s: float, plain_pid: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    async with map_feed(url) as feed:
        if await feed.until(lambda m: _flying(m, n), 180) is None:
            raise RuntimeError(f"not every one of the {n} robots was flying within 180 s")
        count, size, gaps = 0, 0, []
        c0, p0, t0 = cpu_s(gcs_pid), cpu_s(plain_pid), time.monotonic()
        last = t0
        while (now := time.monotonic()) - t0 < window_s:
            m = await feed.next(10)
            if m["type"] == "state":
                now = time.monotonic()
                count, gaps, last = count + 1, gaps + [now - last], now
                size += len(json.dumps(m, separators=(",", ":")))
        wall = time.monotonic() - t0
        out["feed_rate"] = count / wall
        out["msg_kb"] = size / max(1, count) / 1000
        out["max_gap_s"] = max(gaps[1:], default=math.nan)
        out["gcs_cpu_feed"] = 100 * (cpu_s(gcs_pid) - c0) / wall
        out["gcs_cpu_plain"] = 100 * (cpu_s(plain_pid) - p0) / wall
    if chromium() is None:
        return out
    async with headless_page(url) as page:
        ready = f"document.querySelectorAll('#layer-robots g.robot').length === {n}"
        if not await page.wait_for(ready, 60):
            raise RuntimeError("the page did not draw every robot within 60 s")
        root = chromium_root()
        u0 = await page.evaluate("window.swarmMap.updates")
        c0, b0, t0 = cpu_s(gcs_pid), tree_cpu_s(root) if root else math.nan, time.monotonic()
        await asyncio.sleep(window_s)
        wall = time.monotonic() - t0
        out["page_rate"] = (await page.evaluate("window.swarmMap.updates") - u0) / wall
        out["gcs_cpu_page"] = 100 * (cpu_s(gcs_pid) - c0) / wall
        out["browser_cpu"] = 100 * ((tree_cpu_s(root) if root else math.nan) - b0) / wall
    return out


async def screenshot(url: str, n: int, shot: Path, wait_s: float) -> str:
    """A mid-search picture: an alliance of two or more at work and a capture made (or whatever is there
    after `wait_s`), with the detection discs on."""
    async with headless_page(url) as page:
        scene = ("(s => s && s.captured >= 1 && s.targets.some(t => !t.found && t.alliance.length >= 2 "
                 "&& t.estimate_m))(window.swarmMap.state)")  # fmt: skip
        got = await page.wait_for(scene, wait_s)
        await page.evaluate("document.getElementById('show-detect').click()")
        await asyncio.sleep(0.5)
        await page.screenshot(shot)
        step = await page.evaluate("window.swarmMap.state.mission_step")
        return f"{shot} at step {step}" + ("" if got else " (no alliance with a capture made by then)")


def run(n: int, speedup: float, window_s: float, shot: Path | None = None) -> Any:
    """Measure (or, with `shot`, take the screenshot) beside a launch of `n` robots."""
    with tempfile.TemporaryDirectory() as d:
        launch = subprocess.Popen(
            [sys.executable, "-m", "swarmctl.cli", "launch", "--robots", str(n), "--targets", "3", "--speedup",
             str(speedup), "--no-progress", "--no-stream", "--log-dir", d, "--seed", "2"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        gcs = plain = None
        try:
            session = Path(d) / "session.json"
            end = time.monotonic() + 60
            while not session.exists() and time.monotonic() < end and launch.poll() is None:
                time.sleep(0.1)
            gcs = subprocess.Popen(
                [sys.executable, "-m", "gcs.cli", "--web", "--port", "0", "--session", str(session)],
                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
            )  # fmt: skip
            assert gcs.stderr is not None
            url = gcs.stderr.readline().split(" at ", 1)[1].split()[0]
            threading.Thread(target=gcs.stderr.read, daemon=True).start()  # keep its pipe from filling
            if shot is not None:
                return asyncio.run(screenshot(url, n, shot, window_s))
            plain = subprocess.Popen(  # the same ground station without the map, measured side by side
                [sys.executable, "-m", "gcs.cli", "--session", str(session)],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            )  # fmt: skip
            return asyncio.run(measure(url, gcs.pid, n, window_s, plain.pid))
        finally:
            for p in (plain, gcs, launch):
                if p is not None and p.poll() is None:
                    p.send_signal(signal.SIGTERM)
            for p in (plain, gcs, launch):
                if p is not None:
                    try:
                        p.wait(timeout=60)
                    except subprocess.TimeoutExpired:
                        p.kill()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", type=int, action="append", help="swarm size (repeat; default 12 and 50)")
    ap.add_argument("--speedup", type=float, default=2.0, help="the launches' speed-up (default 2)")
    ap.add_argument("--window", type=float, default=20.0, help="seconds measured per phase (default 20)")
    ap.add_argument("--screenshot", type=Path, metavar="FILE.png",
                    help="first keep a mid-search screenshot (12 robots at speed-up 10)")  # fmt: skip
    args = ap.parse_args()
    sizes = args.robots or [12, 50]
    if chromium() is None:
        print("no Chromium here: only the websocket feed is measured (apt-get install chromium)", flush=True)
    if args.screenshot is not None and chromium() is not None:
        print(f"screenshot: {run(12, 10.0, 150.0, args.screenshot)}", flush=True)
    for n in sizes:
        r = run(n, args.speedup, args.window)
        print(
            f"{n} robots (speed-up {args.speedup:g}): feed {r['feed_rate']:.2f} states/s [>= 4], "
            f"{r['msg_kb']:.1f} kB each, longest gap {r['max_gap_s']:.2f} s; swarm-gcs CPU "
            f"{r['gcs_cpu_feed']:.1f} % of a core with one feed (without --web, side by side: "
            f"{r['gcs_cpu_plain']:.1f} %)",
            flush=True,
        )
        if "page_rate" in r:
            print(
                f"{n} robots, headless Chromium on the page: {r['page_rate']:.2f} states drawn/s [>= 4]; "
                f"swarm-gcs CPU {r['gcs_cpu_page']:.1f} %, Chromium (all processes) {r['browser_cpu']:.1f} % "
                f"of a core",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
