"""What security costs (issue 11): MAVLink 2 signing and Zenoh authentication + ACL, at 50 robots.

    python benchmarks/bench_security.py            # ~3 min: the per-frame cost, then two 50-robot launches

* per frame: signing one HEARTBEAT and checking one signed frame (FrameGuard: SHA-256 over the frame),
  in microseconds, against packing and parsing it unsigned;
* a 50-robot launch (1500 x 1500 m, 3 targets, 40 steps, speed-up 1) with security on (the default)
  and off (--no-signing --no-zenoh-auth): the vehicle host's late physics ticks, the robots' late
  steps (sensor samples skipped because a robot fell behind), and the CPU time of every process
  (robots, vehicle host, the launch and its embedded router) per robot per simulated second.
  [target: security adds no late ticks, and its CPU cost stays within the run-to-run spread]
"""

from __future__ import annotations

import re
import resource
import sys
import tempfile
import time
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mav

from simulated_vehicles.launch import LaunchOptions, launch
from swarmctl.config import scenario
from swarmctl.runtime.mavlink_signing import FrameGuard, key_from_passphrase, sign_outgoing
from swarmctl.runtime.mission_log import read_log

N, AREA_M, STEPS = 50, 1500.0, 40


def per_frame_us(n: int = 20000) -> dict[str, float]:
    key = key_from_passphrase("benchmark-passphrase-0123456789")
    plain, signed = mav.MAVLink(None, 1, 1), mav.MAVLink(None, 1, 1)
    sign_outgoing(signed, key)
    hb = mav.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3)
    out: dict[str, float] = {}
    for name, enc in (("pack", plain), ("pack signed", signed)):
        t = time.perf_counter()
        for _ in range(n):
            frame = hb.pack(enc)
        out[name] = (time.perf_counter() - t) / n * 1e6
    frames = [hb.pack(signed) for _ in range(n)]
    guard = FrameGuard(key)
    t = time.perf_counter()
    for f in frames:
        guard.check(f)
    out["check signature"] = (time.perf_counter() - t) / n * 1e6
    parser = mav.MAVLink(None, 0, 0)
    t = time.perf_counter()
    for f in frames:
        parser.parse_buffer(f)
    out["parse"] = (time.perf_counter() - t) / n * 1e6
    assert guard.counters.accepted == n and frame
    return out


def cpu_s() -> float:
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def run(secure: bool) -> dict[str, float]:
    cfg = scenario(robots=N, area_width_m=AREA_M, area_height_m=AREA_M, targets_count=3, max_steps=STEPS)
    with tempfile.TemporaryDirectory() as d:
        c0 = cpu_s()
        out = launch(cfg, LaunchOptions(seed=1, speedup=1.0, run_dir=Path(d), progress=False, streams=(),
                                        signing=secure, zenoh_auth=secure))  # fmt: skip
        cpu = cpu_s() - c0
        host = (Path(d) / "world" / "vehicles.out").read_text()
        m = re.search(r"stopped after ([\d.]+) s simulated: (\d+) ticks, (\d+) late", host)
        assert m, host
        sim_s, ticks, late = float(m[1]), int(m[2]), int(m[3])
        stops = [e for f in (Path(d) / "robots").glob("robot_*.jsonl") for e in read_log(f) if e.event == "stop"]
        steps = sum(e["steps"] for e in stops)
        missed = sum(e["missed_samples"] for e in stops)
        refused = sum(v for e in stops for k, v in e["mavlink"].get("signing", {}).items() if k != "accepted")
    return {"ticks": ticks, "late": late, "late_steps_pct": 100.0 * missed / max(steps, 1),
            "cpu_ms_per_robot_s": 1000.0 * cpu / (N * sim_s), "wall_s": out["wall_s"], "refused": refused,
            "completed": out["completed"]}  # fmt: skip


def main() -> int:
    f = per_frame_us()
    print("per frame (us): " + ", ".join(f"{k} {v:.1f}" for k, v in f.items()))
    print(f"signing adds {f['pack signed'] - f['pack']:.1f} us to a send and {f['check signature']:.1f} us to a "
          f"receive   [report]")  # fmt: skip
    print(f"{N} robots, {STEPS} steps, speed-up 1:")
    print(f"{'security':>9} {'host late ticks':>16} {'robot late steps %':>19} {'CPU ms/robot/s':>15} "
          f"{'frames refused':>15} {'wall s':>7}")  # fmt: skip
    rows = {}
    for secure in (True, False, True, False):
        r = run(secure)
        rows.setdefault(secure, []).append(r)
        print(f"{'on' if secure else 'off':>9} {r['late']:>7} / {r['ticks']:<7} {r['late_steps_pct']:>19.2f} "
              f"{r['cpu_ms_per_robot_s']:>15.1f} {r['refused']:>15} {r['wall_s']:>7.1f}", flush=True)  # fmt: skip
    on = sum(r["cpu_ms_per_robot_s"] for r in rows[True]) / 2
    off = sum(r["cpu_ms_per_robot_s"] for r in rows[False]) / 2
    pct = 100 * (on - off) / off
    print(f"security on vs off: CPU {on:.1f} vs {off:.1f} ms per robot per simulated s ({pct:+.1f} %); "
          f"late ticks {sum(r['late'] for r in rows[True])} vs {sum(r['late'] for r in rows[False])}   "
          f"[target: no added late ticks; CPU within the spread]")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
