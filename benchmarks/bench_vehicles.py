"""Vehicle host figures (issue targets in brackets).

    python benchmarks/bench_vehicles.py

1. CPU of one host flying 100 vehicles at speed-up 1, each fed by a controller (heartbeat 1 Hz,
   velocity setpoints 4 Hz) and copying its stream to a GCS socket  [<= 25 % of one core].
2. Late ticks of 12 vehicles at speed-up 20 under the same load  [none], where the time behind schedule
   went (the host's own work, a wait for a CPU, or neither: simulated_vehicles/lateness.py), beside the
   machine's own floor: the host's schedule (a wake-up every 2.5 ms, late when more than a period late) run with no
   work at all. On a VM whose virtual CPUs stall for a few ms now and then, that floor is not 0.
3. Setpoint-to-motion latency: wall time from sending a velocity setpoint to a hovering vehicle to
   the first LOCAL_POSITION_NED (streamed every tick) that shows it moving  [<= one 50 ms tick].
"""

from __future__ import annotations

import json
import os
import select
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from swarmctl.netutil import free_udp_base
from swarmctl.protocol.mavlink import VELOCITY_ONLY
from swarmctl.runtime.mavlink_frames import parse_datagram


def cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as fh:
        f = fh.read().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def start_host(count: int, speedup: float, sink_port: int, stats: str) -> tuple[subprocess.Popen, int]:
    base = free_udp_base(count)
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "simulated_vehicles.cli",
            "--count",
            str(count),
            "--base-port",
            str(base),
            "--speedup",
            str(speedup),
            "--gcs",
            f"udp:127.0.0.1:{sink_port}",
            "--stats",
            stats,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    for _ in range(count + 1):
        p.stdout.readline()
    return p, base


def drive(base: int, count: int, seconds: float, speedup: float, sock: socket.socket) -> None:
    """Controllers for every vehicle: take off, then stream setpoints (rates in simulated time)."""
    enc = mav.MAVLink(None, srcSystem=245, srcComponent=190)

    def send(k: int, m: Any) -> None:
        sock.sendto(m.pack(enc), ("127.0.0.1", base + k))

    for k in range(count):
        send(k, mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
        send(k, mav.MAVLink_command_long_message(k + 1, 1, 176, 0, 1, 4, 0, 0, 0, 0, 0))
        send(k, mav.MAVLink_command_long_message(k + 1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        send(k, mav.MAVLink_command_long_message(k + 1, 1, 22, 0, 0, 0, 0, 0, 0, 0, 10))
    t0 = time.monotonic()
    n = 0
    while time.monotonic() - t0 < seconds:
        for k in range(count):
            if n % 4 == 0:
                send(k, mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
            send(
                k,
                mav.MAVLink_set_position_target_local_ned_message(
                    0, k + 1, 1, 1, VELOCITY_ONLY, 0, 0, 0, 1.0, 1.0, 0, 0, 0, 0, 0, 0
                ),
            )
        n += 1
        try:
            while True:
                sock.recv(65535)
        except BlockingIOError:
            pass
        time.sleep(max(0.0, t0 + n * 0.25 / speedup - time.monotonic()))


def stop(p: subprocess.Popen) -> str:
    p.send_signal(signal.SIGINT)
    out, _ = p.communicate(timeout=10)
    return out


def load_test(count: int, speedup: float, seconds: float) -> tuple[float, str, dict[str, Any]]:
    """(host CPU in cores, its summary line, its --stats: worst tick lag, where late ticks' lag went)."""
    with tempfile.TemporaryDirectory() as d:  # the host's --stats file, gone on every path
        return _load_test(count, speedup, seconds, Path(d) / "stats.json")


def _load_test(count: int, speedup: float, seconds: float, stats: Path) -> tuple[float, str, dict[str, Any]]:
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setblocking(False)
    ctl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ctl.bind(("127.0.0.1", 0))
    ctl.setblocking(False)
    p, base = start_host(count, speedup, sink.getsockname()[1], str(stats))
    time.sleep(max(1.0, 1.5 / speedup))  # the vehicles' GPS has its 3D fix after 1 s: arming waits for it
    drive(base, count, 2.0, speedup, ctl)  # take-off and warm-up
    c0, t0 = cpu_seconds(p.pid), time.monotonic()
    import threading

    def drain() -> None:  # a ground station reading the stream: woken when there is something to read
        while p.poll() is None:
            if not select.select([sink], [], [], 0.2)[0]:
                continue
            try:
                while True:
                    sink.recv(65535)
            except BlockingIOError:
                pass
            except OSError:
                return

    th = threading.Thread(target=drain, daemon=True)
    th.start()
    drive(base, count, seconds, speedup, ctl)
    cpu = (cpu_seconds(p.pid) - c0) / (time.monotonic() - t0)
    summary = stop(p).strip().splitlines()[-1]
    sink.close()
    ctl.close()
    try:
        host_stats: dict[str, Any] = json.loads(stats.read_text())
    except (OSError, ValueError):  # no stats written (a host killed at its end): none, no traceback
        host_stats = {}
    return cpu, summary, host_stats


def latency_test(samples: int = 30) -> list[float]:
    base = free_udp_base(1)
    p = subprocess.Popen(
        [sys.executable, "-m", "simulated_vehicles.cli", "--count", "1", "--base-port", str(base), "--no-gcs"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    p.stdout.readline()
    p.stdout.readline()
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.01)
    enc = mav.MAVLink(None, srcSystem=245, srcComponent=190)
    dest = ("127.0.0.1", base)

    def send(m: Any) -> None:
        s.sendto(m.pack(enc), dest)

    def recv_until(pred, timeout=5.0):
        end = time.monotonic() + timeout
        beat = 0.0
        while time.monotonic() < end:
            if time.monotonic() - beat > 0.5:  # a controller's heartbeat, or the GCS failsafe lands it
                send(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
                beat = time.monotonic()
            try:
                data, _ = s.recvfrom(65535)
            except TimeoutError:
                continue
            for m in parse_datagram(data):
                if pred(m):
                    return m, time.monotonic()
        raise TimeoutError

    send(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
    send(mav.MAVLink_command_long_message(1, 1, 511, 0, 32, 20_000, 0, 0, 0, 0, 0))  # LOCAL_POSITION_NED every tick
    recv_until(lambda m: m.get_type() == "GPS_RAW_INT" and m.fix_type >= 3)  # PreArm wants a 3D fix
    for cmd in ((176, 1, 4), (400, 1, 0), (22, 0, 0, 0, 0, 0, 0, 10)):
        p_ = list(cmd[1:]) + [0] * (7 - len(cmd) + 1)
        send(mav.MAVLink_command_long_message(1, 1, cmd[0], 0, *p_[:7]))
        recv_until(lambda m, c=cmd[0]: m.get_type() == "COMMAND_ACK" and m.command == c)
    recv_until(lambda m: m.get_type() == "EXTENDED_SYS_STATE" and m.landed_state == 2, 10.0)
    out: list[float] = []
    try:
        _latency_samples(samples, send, recv_until, out)
    finally:
        stop(p)
    return out


def _latency_samples(samples: int, send: Any, recv_until: Any, out: list[float]) -> None:
    for i in range(samples):
        send(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
        d = 1.0 if i % 2 == 0 else -1.0  # alternate direction; wait for the vehicle to settle first
        send(
            mav.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, 1, VELOCITY_ONLY, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0
            )
        )
        recv_until(lambda m: m.get_type() == "LOCAL_POSITION_NED" and abs(m.vx) < 1e-6)
        time.sleep(0.05)
        t_send = time.monotonic()
        send(
            mav.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, 1, VELOCITY_ONLY, 0, 0, 0, d, 0, 0, 0, 0, 0, 0, 0
            )
        )
        _, t_seen = recv_until(lambda m, d=d: m.get_type() == "LOCAL_POSITION_NED" and m.vx * d > 1e-3)
        out.append(t_seen - t_send)


def idle_schedule(period_s: float, seconds: float) -> tuple[int, int, float]:
    """The vehicle host's loop (host.VehicleHost.run) with nothing to do: (late, ticks, worst lag s)."""
    next_wall = time.monotonic()
    end = next_wall + seconds
    late = ticks = 0
    worst = 0.0
    while next_wall < end:
        now = time.monotonic()
        if now < next_wall:
            select.select([], [], [], next_wall - now)
            continue
        lag = now - next_wall
        worst = max(worst, lag)
        ticks += 1
        late += lag > period_s
        next_wall += period_s
    return late, ticks, worst


def main() -> int:
    if "--floor-only" in sys.argv:
        late0, ticks0, worst0 = idle_schedule(0.05 / 20.0, float(sys.argv[-1]))
        print(f"{late0} {ticks0} {worst0}")
        return 0
    cpu, summary, _ = load_test(100, 1.0, 20.0)
    print(f"100 vehicles, speed-up 1, 20 s: host CPU {100 * cpu:.1f} % of one core   [target <= 25 %]; {summary}")
    cpu12, _, stats12 = load_test(12, 20.0, 15.0)
    if not stats12:
        raise SystemExit("bench_vehicles: the 12-vehicle host wrote no --stats")
    print(
        f"12 vehicles, speed-up 20, 15 s: host CPU {100 * cpu12:.1f} %; {stats12['late_ticks']} late of "
        f"{stats12['ticks']} ticks, worst {1000 * stats12['max_lag_s']:.1f} ms late   [target: none late]"
    )
    if stats12["late_ticks"] and stats12["lag_split_known"]:
        parts = [float(stats12[k]) for k in ("late_computing_s", "late_waiting_s", "late_other_s")]
        print(
            f"  behind schedule {1000 * sum(parts):.1f} ms in all: the host computing {1000 * parts[0]:.1f} ms, "
            f"waiting for a CPU {1000 * parts[1]:.1f} ms, neither (asleep past the deadline, or a stalled "
            f"virtual CPU) {1000 * parts[2]:.1f} ms"
        )
    # the floor, in a process of its own as the host is, on an otherwise idle machine
    out = subprocess.run([sys.executable, __file__, "--floor-only", "15"], capture_output=True, text=True, check=True)
    late0, ticks0, worst0 = out.stdout.split()
    print(
        f"the same schedule with no work, 15 s: {late0} late of {ticks0} wake-ups, worst {1000 * float(worst0):.1f} ms "
        "late   [this machine's floor for the line above]"
    )
    lat = latency_test()
    print(
        f"setpoint-to-motion latency over {len(lat)} setpoints: median {1000 * statistics.median(lat):.1f} ms, "
        f"max {1000 * max(lat):.1f} ms   [target <= one 50 ms physics tick]"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
