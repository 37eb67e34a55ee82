"""`swarm-vehicles`: start N simulated ArduCopter vehicles over one world and run until Ctrl-C."""

from __future__ import annotations

import argparse
import dataclasses
import json
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

from swarmctl.cliutil import OneLineErrorParser, parse_udp
from swarmctl.config import ConfigError, Scenario, load_scenario
from swarmctl.lifeline import die_with_parent, parent_problem
from swarmctl.runtime.mavlink_signing import SigningKeyError, load_key_file

from .fleet import add_fleet_arguments
from .host import DEFAULT_BASE_PORT, DEFAULT_GCS, HostError, VehicleHost


def build_parser() -> argparse.ArgumentParser:
    p = OneLineErrorParser(
        prog="swarm-vehicles", description="Simulated MAVLink 2 (ArduCopter) vehicles over one world."
    )
    p.add_argument("--count", type=int, required=True, help="number of vehicles (system ids 1..N)")
    p.add_argument("--base-port", type=int, default=DEFAULT_BASE_PORT, help="vehicle k listens on base+k")
    p.add_argument("--world", type=Path, help="TOML scenario (area, targets, signal, ...)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--speedup", type=float, default=1.0, help="simulation time / wall time")
    p.add_argument(
        "--gcs",
        type=parse_udp,
        action="append",
        metavar="udp:HOST:PORT",
        help="stream every vehicle here (repeat for more listeners; default udp:127.0.0.1:14550)",
    )
    p.add_argument("--no-gcs", action="store_true", help="stream to no ground station until one attaches")
    p.add_argument(
        "--gcs-port",
        type=int,
        default=0,
        help="UDP port a ground station can attach to (udpout:HOST:PORT; default: a free one)",
    )
    add_fleet_arguments(p)
    p.add_argument("--truth", type=Path, help="write ground truth as JSON lines here")
    p.add_argument("--stats", type=Path, metavar="FILE.json", help="on exit, write the host's counters here")
    p.add_argument("--first-sysid", type=int, default=1, help="system id of vehicle 0 (then +1 each)")
    p.add_argument("--fleet-size", type=int, help="these vehicles are a share of a swarm this large (several hosts)")
    p.add_argument("--first-index", type=int, default=0, help="with --fleet-size: the swarm index of vehicle 0")
    p.add_argument(
        "--signing-key",
        type=Path,
        metavar="FILE",
        help="MAVLink 2 signing passphrase file (mode 0600), as if provisioned into every autopilot",
    )
    p.add_argument(
        "--parent-pid",
        type=int,
        metavar="PID",
        help="stop (as on SIGTERM) when this process, our parent, exits: launch passes its own",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if (problem := parent_problem(args.parent_pid)) is not None:
        print(f"swarm-vehicles: error: {problem}", file=sys.stderr)
        return 2
    try:
        key = None if args.signing_key is None else load_key_file(args.signing_key)
        world = (load_scenario(args.world) if args.world else Scenario()).world
        host = VehicleHost(
            world,
            args.count,
            base_port=args.base_port,
            seed=args.seed,
            speedup=args.speedup,
            gcs=[] if args.no_gcs else (args.gcs or [DEFAULT_GCS]),
            truth_path=args.truth,
            first_sysid=args.first_sysid,
            gcs_port=args.gcs_port,
            homes=args.homes,
            sensor=args.sensor,
            signing_key=key,
            fleet_size=args.fleet_size,
            first_index=args.first_index,
        )
        host.open()
    except (ConfigError, HostError, SigningKeyError, ValueError) as exc:
        print(f"swarm-vehicles: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"swarm-vehicles: error: {exc.strerror or exc}", file=sys.stderr)
        return 2
    for line in host.endpoints():
        print(line)
    gcs = ", ".join(f"udp:{h}:{p}" for h, p in host.gcs) or "none"
    print(f"ground-station port: udp:{host.bind_host}:{host.gcs_port} (attach with udpout:); streaming to: {gcs}")
    targets = host.ic.target_pos_m.tolist()
    signing = "off" if key is None else f"on ({args.signing_key})"
    print(f"speed-up {args.speedup:g}; homes {args.homes}; sensor {args.sensor}; signing {signing}; targets {targets}",
          flush=True)  # fmt: skip

    def _stop(signum: int, frame: object) -> None:
        host.stop()

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    if args.parent_pid is not None:
        die_with_parent(args.parent_pid)
    try:
        host.run()
    finally:
        counts = host.signing_counts()  # before close() lets the vehicles go
        timeouts = host.guided_timeouts()
        host.close()
    s = host.stats
    if args.stats is not None:
        args.stats.write_text(
            json.dumps(dataclasses.asdict(s) | {"sim_s": round(host.sim_s, 3), "guided_timeouts": timeouts}) + "\n"
        )
    where = ""
    if s.late_ticks and s.lag_split_known:
        total = s.late_computing_s + s.late_waiting_s + s.late_other_s
        where = (f" ({1000 * total:.1f} ms behind schedule: {1000 * s.late_computing_s:.1f} computing, "
                 f"{1000 * s.late_waiting_s:.1f} waiting for a CPU, {1000 * s.late_other_s:.1f} neither)")  # fmt: skip
    print(
        f"stopped after {host.sim_s:.1f} s simulated: {s.ticks} ticks, {s.late_ticks} late{where}, "
        f"{s.sent} datagrams sent{f' ({s.send_errors} send errors)' if s.send_errors else ''}, {s.received} received",
        flush=True,
    )
    if key is not None:
        refused = ", ".join(f"{n} {k}" for k, n in counts.items() if k != "accepted" and n) or "none"
        print(f"signing: {counts.get('accepted', 0)} frames accepted; refused: {refused}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
