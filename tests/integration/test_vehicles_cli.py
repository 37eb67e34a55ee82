"""`swarm-vehicles` as a user runs it: a real process, real ports, Ctrl-C."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time

from pymavlink.dialects.v20 import ardupilotmega as mav

from swarmctl.netutil import free_udp_base
from tests.mavclient import MavClient


def _start(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "simulated_vehicles.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_it_prints_where_each_vehicle_listens_flies_and_exits_cleanly_on_ctrl_c(tmp_path):
    base = free_udp_base(3)
    truth = tmp_path / "truth.jsonl"
    p = _start("--count", "3", "--base-port", str(base), "--speedup", "5", "--no-gcs", "--truth", str(truth))
    try:
        lines = [p.stdout.readline().strip() for _ in range(4)]
        assert lines[:3] == [f"vehicle {k} (sysid {k + 1}): udp:127.0.0.1:{base + k}" for k in range(3)]
        c = MavClient(base + 2)
        hb = c.wait("HEARTBEAT", 5.0)
        assert hb.get_srcSystem() == 3
        assert c.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, target=3) == 0
        c.close()
        t0 = time.monotonic()
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=5)
        assert time.monotonic() - t0 < 5.0
        assert p.returncode == 0, err
        assert "stopped after" in out and "Traceback" not in err
    finally:
        if p.poll() is None:
            p.kill()
    rows = truth.read_text().splitlines()
    assert rows[0].startswith('{"kind": "header"') and len(rows) > 2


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
