"""`swarm-vehicles` as a user runs it: a real process, real ports, Ctrl-C."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time

from swarmctl.netutil import free_udp_base
from swarmctl.protocol.ardupilot import CopterMode
from swarmctl.protocol.mavlink import CommandResult
from swarmctl.protocol.truth import TruthHeader, TruthSample, decode_line
from tests.fixtures import wait_for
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
        hb = c.wait("HEARTBEAT", 20.0)
        assert hb.get_srcSystem() == 3
        assert c.set_mode(CopterMode.GUIDED, target=3) == CommandResult.ACCEPTED
        c.close()
        assert wait_for(lambda: len(truth.read_text().splitlines()) > 2, 30)  # a few sensor samples written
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
