"""The live map (swarm-gcs --web) against a running launch and live vehicles: its websocket feed, its
operator actions with their confirmation, its access control, and a real browser drawing it."""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import select
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import aiohttp
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from simulated_vehicles.launch import LaunchOptions
from swarmctl.protocol.ardupilot import CopterMode
from swarmctl.protocol.mavlink import CommandResult, LandedState
from tests.browser import chromium, headless_page, map_feed, ws_url
from tests.fixtures import (
    LAUNCH_SPEEDUP_WITH_GCS,
    SMALL_LAUNCH,
    free_udp_port,
    launch_in_thread,
    start_host,
    stop_host,
    wait_for,
)

FAR = SMALL_LAUNCH.replace(targets=((480.0, 480.0),), max_steps=400)  # still searching while we look
MODES = {"roaming", "search"}


class Gcs:
    """`swarm-gcs --web ...` as a process; its first line is the map's address."""

    def __init__(self, *args: str, env: dict[str, str] | None = None):
        self.proc = subprocess.Popen([sys.executable, "-m", "gcs.cli", "--web", "--port", "0", *args],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)  # fmt: skip
        assert self.proc.stderr is not None
        ready, _, _ = select.select([self.proc.stderr], [], [], 60)
        if not ready:
            self.proc.kill()
            raise AssertionError("swarm-gcs --web printed nothing within 60 s")
        self.first_line = self.proc.stderr.readline().strip()
        self.lines: list[str] = [self.first_line]
        threading.Thread(target=self._drain, daemon=True).start()
        assert self.first_line.startswith("swarm-gcs: live map at http://127.0.0.1:"), self.first_line
        self.url = self.first_line.split(" at ", 1)[1].split()[0]

    def _drain(self) -> None:
        assert self.proc.stderr is not None
        self.lines.extend(line.rstrip("\n") for line in self.proc.stderr)

    def close(self) -> int:
        self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(timeout=20)


@contextlib.contextmanager
def map_beside_launch(opt: LaunchOptions) -> Iterator[Gcs]:
    """A launch of FAR in a thread, and `swarm-gcs --web --session` on it; both stopped after the block
    (the ground station must exit cleanly)."""
    with launch_in_thread(FAR, opt, join_s=120):
        session = opt.run_dir / "session.json"
        assert wait_for(session.exists, 60)
        gcs = Gcs("--session", str(session))
        try:
            yield gcs
        finally:
            assert gcs.close() == 0, gcs.lines


def _robot_pid(run_dir: Path, rid: int) -> int:
    """The pid of robot `rid` of the launch in `run_dir` (started with --robot-start exec)."""
    mark, want = str(run_dir).encode(), f"\0--id\0{rid}\0".encode()
    for pid in (int(p) for p in os.listdir("/proc") if p.isdigit()):
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
        except OSError:
            continue
        if mark in cmd and b"\0robot\0" in cmd and want in cmd:
            return pid
    raise LookupError(f"robot {rid} is not running")


def _rows(msg: dict[str, Any]) -> dict[int, dict[str, Any]]:
    return {r["robot_id"]: r for r in msg["robots"]}


def _all_flying(msg: dict[str, Any], n: int) -> bool:
    rows = _rows(msg)
    return sorted(rows) == list(range(n)) and all(
        r["flight_mode"] == "GUIDED" and r["armed"] and r["search_mode"] in MODES and r["link"] == "OK"
        and r["robot_link"] == "OK" and r["position_m"] is not None
        for r in rows.values()
    )  # fmt: skip


def test_the_feed_shows_every_robot_with_its_modes_a_killed_robot_turns_lost_and_a_new_browser_gets_it_all(
    tmp_path,
):
    opt = LaunchOptions(seed=3, speedup=LAUNCH_SPEEDUP_WITH_GCS, run_dir=tmp_path, progress=False, streams=(),
                        fork_robots=False)  # fmt: skip
    with map_beside_launch(opt) as gcs:

        async def watch() -> None:
            async with map_feed(gcs.url) as a:
                first = await a.next(30)
                assert first["type"] == "full" and first["area_m"] == [500.0, 500.0]
                assert first["detect_range_m"] == 120.0 and first["comm_range_m"] > 0
                live = await a.until(lambda m: _all_flying(m, 6), 90)
                assert live is not None, a.received[-1]
                assert live["type"] == "state" and live["signed"] is True and live["targets_total"] == 1
                assert all(r["heading_deg"] is not None for r in live["robots"])
                start = {rid: r["position_m"] for rid, r in _rows(live).items()}
                moved = await a.until(  # everyone on its way: a track to show
                    lambda m: all(math.dist(r["position_m"], start[rid]) > 5 for rid, r in _rows(m).items()), 30
                )
                assert moved is not None

                os.kill(_robot_pid(tmp_path, 2), signal.SIGKILL)
                lost = await a.until(lambda m: _rows(m)[2]["robot_link"] == "LOST", 15)
                assert lost is not None
                others = [r for rid, r in _rows(lost).items() if rid != 2]
                assert all(r["robot_link"] == "OK" and r["link"] == "OK" for r in others)
                assert any("robot 2 left the swarm" in line for line in lost["alerts"])

                # a second browser meanwhile: the whole picture first (tracks too), then the same feed
                async with map_feed(gcs.url) as b:
                    whole = await b.next(10)
                    assert whole["type"] == "full" and sorted(whole["tracks"]) == [str(i) for i in range(6)]
                    assert all(len(t) >= 2 for t in whole["tracks"].values())
                    assert _rows(whole)[2]["robot_link"] == "LOST"
                    both = await b.until(lambda m: m["type"] == "state" and m["browsers"] == 2, 5)
                    assert both is not None
                    assert await a.until(lambda m: m["type"] == "state", 5) is not None
                    later = await b.until(lambda m: (_rows(m)[2]["robot_heard_age_s"] or 0) > 3.0, 10)
                    assert later is not None  # the seconds since it was last heard keep counting

                # hold-all from the page on a signed swarm: signed like the CLI's, obeyed by every vehicle
                await a.send({"type": "request", "action": "hold-all"})
                ask = await a.until(lambda m: m["type"] == "confirm_needed", 5)
                assert ask is not None and ask["signed"] is True and ask["vehicles"] == [1, 2, 3, 4, 5, 6]
                await a.send({"type": "confirm", "id": ask["id"]})
                done = await a.until(lambda m: m["type"] == "state" and (m["command"] or {}).get("done"), 15)
                assert done is not None and done["command"]["ok"] is True, done and done["command"]
                braked = await a.until(lambda m: all(r["flight_mode"] == "BRAKE" for r in m["robots"]), 15)
                assert braked is not None
                # and the robots leave them so: an operator's mode change stands (2 s of states)
                overridden = await a.until(lambda m: any(r["flight_mode"] != "BRAKE" for r in m["robots"]), 2)
                assert overridden is None

        asyncio.run(watch())


def _flying_host(count: int, gport: int) -> Any:
    rh = start_host(count=count, speedup=10.0, gcs_port=gport)
    clients = [rh.client(k) for k in range(count)]
    for k, c in enumerate(clients):
        s = k + 1
        assert c.set_mode(CopterMode.GUIDED, target=s) == CommandResult.ACCEPTED
        assert c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=s) == CommandResult.ACCEPTED
        assert c.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10, target=s) == CommandResult.ACCEPTED

    stop = threading.Event()

    def pump() -> None:  # the pilots' ground station stays on the link (or the GCS failsafe lands them)
        while not stop.is_set():
            for c in clients:
                c.pump(0.01)

    th = threading.Thread(target=pump, daemon=True)
    th.start()

    def stop_pumping() -> None:
        stop.set()
        th.join(timeout=5)

    in_air = lambda: all(rh.vehicle(k).landed_state == LandedState.IN_AIR for k in range(count))  # noqa: E731
    assert wait_for(in_air, 20)
    return rh, stop_pumping


def test_land_all_from_the_page_needs_its_confirmation_and_shows_each_ack():
    gport = free_udp_port()
    rh, stop_pumping = _flying_host(3, gport)
    gcs = Gcs("--mavlink", f"udp:127.0.0.1:{gport}")
    try:

        async def operate() -> None:
            async with map_feed(gcs.url) as page, map_feed(gcs.url) as other:
                assert await page.until(lambda m: m.get("type") == "state" and len(m["robots"]) == 3, 10)
                await page.send({"type": "request", "action": "land-all"})
                ask = await page.until(lambda m: m["type"] == "confirm_needed", 5)
                assert ask is not None and ask["action"] == "land-all" and ask["vehicles"] == [1, 2, 3]
                assert ask["signed"] is False
                # nothing has been sent yet: a request alone lands nobody
                await asyncio.sleep(1.5)  # a negative: nothing may happen in this time
                assert all(rh.vehicle(k).landed_state == LandedState.IN_AIR for k in range(3))
                # another browser cannot confirm it, and a made-up id confirms nothing
                await other.send({"type": "confirm", "id": ask["id"]})
                assert (await other.until(lambda m: m["type"] == "refused", 5)) is not None
                await page.send({"type": "confirm", "id": "made-up"})
                assert (await page.until(lambda m: m["type"] == "refused", 5)) is not None
                # bad input: counted, dropped, and the feed goes on
                await page.send("this is not JSON")
                await page.send({"type": "launch-missiles"})
                bad = await page.until(lambda m: m["type"] == "state" and m["bad_web_messages"] >= 2, 5)
                assert bad is not None
                # the refusals used up nothing: the page's own request still stands
                await page.send({"type": "confirm", "id": ask["id"]})
                started = await page.until(lambda m: m["type"] == "started", 5)
                assert started is not None and started["vehicles"] == [1, 2, 3]
                done = await page.until(lambda m: m["type"] == "state" and (m["command"] or {}).get("done"), 10)
                assert done is not None, page.received[-1]
                assert done["command"]["vehicles"] == {"1": "ACCEPTED", "2": "ACCEPTED", "3": "ACCEPTED"}
                assert done["command"]["ok"] is True and done["command"]["action"] == "land-all"
                assert any("operator land-all: vehicle 1 ACCEPTED" in a for a in done["alerts"])
                # (each ACK shown as it arrives, before the last: tests/unit/test_live_map.py, on a fake clock)

        asyncio.run(operate())
        landed = lambda: all(rh.vehicle(k).landed_state == LandedState.ON_GROUND for k in range(3))  # noqa: E731
        assert wait_for(landed, 20)
    finally:
        assert gcs.close() == 0, gcs.lines
        stop_pumping()
        stop_host(rh)


def test_the_map_refuses_a_wrong_token_a_foreign_origin_and_a_bind_beyond_loopback_without_its_flag():
    gcs = Gcs("--mavlink", f"udp:127.0.0.1:{free_udp_port()}")
    try:

        async def knock() -> None:
            async with aiohttp.ClientSession() as http:
                bad = ws_url(gcs.url).split("token=")[0] + "token=wrong"
                with pytest.raises(aiohttp.WSServerHandshakeError) as e:
                    await http.ws_connect(bad)
                assert e.value.status == 403
                with pytest.raises(aiohttp.WSServerHandshakeError) as e:
                    await http.ws_connect(ws_url(gcs.url), headers={"Origin": "http://evil.example"})
                assert e.value.status == 403
                async with http.get(gcs.url.split("#")[0]) as r:  # the page itself is public: it holds no data
                    assert r.status == 200 and "swarm-gcs" in await r.text()
                async with http.get(gcs.url.split("#")[0] + "static/../cli.py") as r:
                    assert r.status == 404
            async with map_feed(gcs.url, Origin=gcs.url.split("/#")[0]) as ok:  # its own page's origin
                assert (await ok.next(10))["type"] == "full"

        asyncio.run(knock())
    finally:
        assert gcs.close() == 0
    r = subprocess.run([sys.executable, "-m", "gcs.cli", "--web", "--bind", "0.0.0.0"],
                       capture_output=True, text=True, timeout=30)  # fmt: skip
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "--web-remote" in r.stderr
    r = subprocess.run([sys.executable, "-m", "gcs.cli", "--port", "9000"], capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and r.stderr.strip() == "swarm-gcs: error: --port goes with --web"
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        argv = ["--web", "--port", str(port), "--mavlink", f"udp:127.0.0.1:{free_udp_port()}"]
        r = subprocess.run([sys.executable, "-m", "gcs.cli", *argv], capture_output=True, text=True, timeout=30)
    assert r.returncode == 2
    assert r.stderr.strip() == f"swarm-gcs: error: cannot serve the map on 127.0.0.1:{port}: Address already in use"


@pytest.mark.skipif(chromium() is None, reason="no Chromium here (.ci/run installs Debian's chromium when it can)")
def test_a_real_browser_draws_one_marker_per_robot_with_its_modes_and_asks_before_landing(tmp_path):
    opt = LaunchOptions(seed=5, speedup=LAUNCH_SPEEDUP_WITH_GCS, run_dir=tmp_path, progress=False, streams=())
    with map_beside_launch(opt) as gcs:

        async def look() -> None:
            async with headless_page(gcs.url) as page:
                markers = "document.querySelectorAll('#layer-robots g.robot')"
                ready = (f"[...{markers}].length === 6 && [...{markers}].every(g => g.dataset.link === 'OK' "
                         f"&& ['roaming', 'search'].includes(g.dataset.searchMode) "
                         f"&& g.dataset.flightMode === 'GUIDED')")  # fmt: skip
                assert await page.wait_for(ready, 90), await page.evaluate(f"{markers}.length")
                ids = await page.evaluate(f"[...{markers}].map(g => +g.dataset.robot).sort()")
                assert ids == [0, 1, 2, 3, 4, 5]
                assert await page.evaluate("document.getElementById('feed').textContent") == "live"
                assert await page.evaluate("document.querySelectorAll('#layer-fence rect').length") == 1
                # a robot's details on click
                await page.evaluate("document.querySelector('g.robot[data-robot=\"3\"]')"
                                    ".dispatchEvent(new MouseEvent('click', {bubbles: true}))")  # fmt: skip
                details = await page.evaluate("document.getElementById('details').textContent")
                assert "systemid4" in details.replace(" ", "") and "GUIDED" in details
                # Land all asks first; cancelling sends nothing
                await page.evaluate("document.getElementById('land-all').click()")
                assert await page.wait_for("!document.getElementById('confirm').hidden", 10)
                text = await page.evaluate("document.getElementById('confirm-text').textContent")
                assert "6 vehicle(s)" in text and "signed with the swarm's key" in text
                await page.evaluate("document.getElementById('confirm-no').click()")
                assert await page.evaluate("document.getElementById('confirm').hidden")
                await page.screenshot(tmp_path / "map.png")
                # the feed keeps coming (5 states a second): waited for, since a launch whose robots are
                # up by the time the browser is may pass the checks above within its first second
                updates = "window.swarmMap.updates"
                assert await page.wait_for(f"{updates} >= 5", 10), await page.evaluate(updates)
                assert await page.evaluate(
                    f"[...{markers}].every(g => g.dataset.flightMode === 'GUIDED')"
                )  # still flying: nobody landed

        asyncio.run(look())
        assert (tmp_path / "map.png").stat().st_size > 20_000


def _launch(run_dir: Path, robots: int, env: dict[str, str]) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "swarmctl.cli", "launch", "--robots", str(robots), "--targets", "1", "--speedup", "5",
         "--no-progress", "--no-stream", "--log-dir", str(run_dir)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, text=True, env=env,
    )  # fmt: skip


def test_a_ground_station_on_the_registry_follows_a_restarting_launch_and_its_pages_get_the_new_picture(tmp_path):
    registry = tmp_path / "registry"
    registry.mkdir(mode=0o700)
    env = dict(os.environ, XDG_RUNTIME_DIR=str(registry), PYTHONUNBUFFERED="1")
    first = _launch(tmp_path / "one", 3, env)
    gcs = second = None
    try:
        assert wait_for(lambda: (tmp_path / "one" / "session.json").exists(), 60)
        gcs = Gcs(env=env)  # no arguments: the newest launch of this machine's registry

        async def follow() -> None:
            assert second is None
            async with map_feed(gcs.url) as page:
                assert await page.until(lambda m: m["type"] != "full" and _all_flying(m, 3), 90) is not None
                first.send_signal(signal.SIGTERM)  # the launch ends (its vehicles land) ...
                assert await asyncio.to_thread(first.wait, 30) is not None
                nonlocal_second.append(_launch(tmp_path / "two", 2, env))  # ... and a new one starts
                moved = await page.until(lambda m: m["type"] == "full" and any("moved to the launch" in a
                                                                              for a in m["alerts"]), 90)  # fmt: skip
                assert moved is not None
                assert await page.until(lambda m: _all_flying(m, 2), 90) is not None, page.received[-1]
                await page.send({"type": "request", "action": "hold-all"})  # asks about the new launch's only
                ask = await page.until(lambda m: m["type"] == "confirm_needed", 10)
                assert ask is not None and ask["vehicles"] == [1, 2]
                await page.send({"type": "cancel", "id": ask["id"]})

        nonlocal_second: list[subprocess.Popen[str]] = []
        try:
            asyncio.run(follow())
        finally:
            second = nonlocal_second[0] if nonlocal_second else None
    finally:
        for p in (first, second):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGTERM)
                p.wait(timeout=30)
        if gcs is not None:
            assert gcs.close() == 0, gcs.lines
