"""`swarm-vehicles` as a user runs it: a real process, real ports, Ctrl-C; and the host's stop, which
its Ctrl-C handler calls, asked before the loop runs."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from simulated_vehicles.host import VehicleHost
from simulated_vehicles.lateness import SchedStat
from swarmctl.config import WorldConfig
from swarmctl.netutil import free_udp_base
from swarmctl.protocol.ardupilot import CopterMode
from swarmctl.protocol.mavlink import CommandResult
from swarmctl.protocol.truth import TruthHeader, TruthSample, decode_line
from tests.fixtures import wait_for
from tests.mavclient import MavClient


def schedstat_available() -> bool:
    stat = SchedStat.open()
    if stat is not None:
        stat.close()
    return stat is not None


def _start(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "simulated_vehicles.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_it_prints_where_each_vehicle_listens_flies_and_exits_cleanly_on_ctrl_c(tmp_path):
    base = free_udp_base(3)
    truth, stats = tmp_path / "truth.jsonl", tmp_path / "stats.json"
    p = _start("--count", "3", "--base-port", str(base), "--speedup", "5", "--no-gcs", "--truth", str(truth),
               "--stats", str(stats))  # fmt: skip
    try:
        lines = [p.stdout.readline().strip() for _ in range(4)]
        assert lines[:3] == [f"vehicle {k} (sysid {k + 1}): udp:127.0.0.1:{base + k}" for k in range(3)]
        c = MavClient(base + 2)
        hb = c.wait("HEARTBEAT", 20.0)
        assert hb.get_srcSystem() == 3
        assert c.set_mode(CopterMode.GUIDED, target=3) == CommandResult.ACCEPTED
        c.close()
        assert wait_for(lambda: len(truth.read_text().splitlines()) > 2, 30)  # a few sensor samples written
        maps = Path(f"/proc/{p.pid}/maps")
        if maps.exists():  # Linux: the running host never loaded numba (flight_numpy flies its world)
            mapped = maps.read_text()
            assert "llvmlite" not in mapped and "numba" not in mapped
        t0 = time.monotonic()
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=5)
        assert time.monotonic() - t0 < 5.0
        assert p.returncode == 0, err
        assert "stopped after" in out and "Traceback" not in err
    finally:
        if p.poll() is None:
            p.kill()
    rows = [decode_line(line) for line in truth.read_text().splitlines()]
    assert isinstance(rows[0], TruthHeader) and len(rows) > 2 and all(isinstance(r, TruthSample) for r in rows[1:])
    # the host's counters: ticks kept, and where any time behind schedule went (docs/vehicles.md)
    s = json.loads(stats.read_text())
    assert s["ticks"] > 0 and 0 <= s["late_ticks"] <= s["ticks"] and s["max_lag_s"] >= 0.0
    assert s["lag_split_known"] == schedstat_available()
    split = [s["late_computing_s"], s["late_waiting_s"], s["late_other_s"]]
    assert all(x >= 0.0 for x in split)
    if s["late_ticks"] == 0:
        assert sum(split) == 0.0
    elif s["lag_split_known"]:
        assert f"{s['late_ticks']} late ({1000 * sum(split):.1f} ms behind schedule" in out


def test_a_busy_port_gives_one_clear_error_line():
    base = free_udp_base(2)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", base + 1))
    try:
        p = _start("--count", "2", "--base-port", str(base), "--no-gcs")
        out, err = p.communicate(timeout=20)
    finally:
        s.close()
    assert p.returncode == 2
    assert err.strip().splitlines() == [
        f"swarm-vehicles: error: UDP port {base + 1} on 127.0.0.1 is not available: Address already in use"
    ]


def test_a_stop_asked_before_the_loop_starts_is_kept_and_a_later_run_runs():
    """A Ctrl-C after its handler is installed but before the loop runs must stop the host. run() used
    to set its running flag on entry, so a SIGINT sent to `swarm-vehicles` as it wrote its truth file
    was lost, and the host ran on (3 times in 3)."""
    host = VehicleHost(WorldConfig(), 1, base_port=free_udp_base(1), speedup=10.0, gcs=[])
    host.open()
    try:
        host.stop()
        th = threading.Thread(target=host.run, daemon=True)
        th.start()
        th.join(timeout=10)
        assert not th.is_alive(), "the host ran on after a stop asked before its loop"
        assert host.sim_s == 0.0
        host.run(duration_sim_s=0.5)  # the stop was taken: the next run goes on
        assert host.sim_s >= 0.5 - 1e-9
    finally:
        host.close()


def test_the_vehicle_hosts_world_flies_ranges_and_draws_its_noise_without_numba():
    """What the host's world does at run time (flight, ranges, a detection's noise), in a fresh
    interpreter: numba is never imported, so a host starts ~0.9 s sooner (docs/architecture.md)."""
    code = (
        "import sys, numpy as np\n"
        "import simulated_vehicles.cli\n"
        "from simulated_vehicles.world import World\n"
        "from swarmctl.config import scenario\n"
        "cfg = scenario(robots=4, targets=((50.0, 50.0),), detect_range_m=200.0).world\n"
        "w = World(cfg, [1], compiled=False)\n"
        "for step in range(5):\n"
        "    w.advance(np.ones(w.pos_m.shape), dt_s=0.05, segments=1)\n"
        "    readings = w.sense(step)\n"
        "assert np.isfinite(readings).any(), 'no detection: the noise path was not taken'\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('numba', 'llvmlite')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
