"""`swarmctl`: a thin command line over SwarmConfig and the engines.

Every misuse ends in one line `swarmctl: error: ...` and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from swarmctl.cliutil import OneLineErrorParser
from swarmctl.config import ROAMING_CHOICES, SEARCH_CHOICES, ConfigError, SwarmConfig, load_scenario

EXIT_USAGE = 2
EXIT_INCOMPLETE = 1


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {v}")
    return v


def _seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer seed, got {text!r}") from None
    if not 0 <= v < 2**63:
        raise argparse.ArgumentTypeError(f"seed must be in 0 .. 2^63-1, got {v}")
    return v


def _robot_id(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a robot id 0..249, got {text!r}") from None
    if not 0 <= v <= 249:
        raise argparse.ArgumentTypeError(f"expected a robot id 0..249, got {v}")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = OneLineErrorParser(prog="swarmctl", description="Cooperative multi-target search with a drone swarm.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=OneLineErrorParser)

    s = sub.add_parser("simulate", help="run one episode in the batch engine")
    s.add_argument("--scenario", type=Path, help="TOML scenario file (any SwarmConfig field)")
    s.add_argument("--robots", type=_positive_int)
    s.add_argument("--targets", type=_positive_int, help="number of targets placed at random")
    s.add_argument("--roaming", choices=ROAMING_CHOICES)
    s.add_argument("--search", choices=SEARCH_CHOICES)
    s.add_argument("--seed", type=_seed, default=1)
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.add_argument("--plot", type=Path, metavar="FILE.png", help="draw the robots' trajectories")

    r = sub.add_parser("robot", help="one robot's controller process (started by launch)")
    r.add_argument("--id", type=_robot_id, required=True)
    r.add_argument("--vehicle", required=True, help="MAVLink connection string, e.g. udpout:127.0.0.1:14560")
    r.add_argument("--zenoh", default="tcp/127.0.0.1:7447", help="Zenoh router endpoint")
    r.add_argument("--scenario", type=Path)
    r.add_argument("--swarm", default="default", help="swarm name (Zenoh key prefix) shared by one launch")
    r.add_argument("--log-dir", type=Path, default=Path("runs/robots"))
    r.add_argument("--seed", type=_seed, default=1)
    r.add_argument("--sysid", type=int, help="the vehicle's MAVLink system id (default: id + 1)")

    la = sub.add_parser("launch", help="a swarm of robot processes against simulated vehicles")
    la.add_argument("--robots", type=_positive_int)
    la.add_argument("--targets", type=_positive_int)
    la.add_argument("--scenario", type=Path)
    la.add_argument("--roaming", choices=ROAMING_CHOICES)
    la.add_argument("--search", choices=SEARCH_CHOICES)
    la.add_argument("--seed", type=_seed, default=1)
    la.add_argument("--speedup", type=float, default=20.0, help="simulation time / wall time (default 20)")
    la.add_argument(
        "--gcs",
        action="store_true",
        help="open the swarm-gcs dashboard beside the run (vehicle streams copied to udp:127.0.0.1:14550)",
    )
    la.add_argument("--json", action="store_true")
    la.add_argument("--log-dir", type=Path, help="mission logs and ground truth (default runs/launch-<time>)")
    la.add_argument("--no-progress", action="store_true")
    la.add_argument("--zenoh-port", type=int, help="TCP port of the embedded Zenoh router (default: a free one)")
    la.add_argument("--base-port", type=int, help="UDP port of vehicle 0, then +1 each (default: free ones)")

    e = sub.add_parser("experiment", help="reproduce the paper's experiments (§5)")
    e.add_argument("which", choices=("exp1", "exp2", "paper"))
    e.add_argument("--reps", type=_positive_int, default=120)
    e.add_argument("--seed", type=_seed, default=1)
    e.add_argument("--jobs", type=_positive_int, default=None, help="worker processes (default: 2)")
    e.add_argument("--out", type=Path, default=Path("results"))
    e.add_argument("--scenario", type=Path, help="TOML file changing the model's defaults")
    e.add_argument("--no-progress", action="store_true")
    return p


def _config(args: argparse.Namespace) -> SwarmConfig:
    cfg = load_scenario(args.scenario) if getattr(args, "scenario", None) else SwarmConfig()
    changes: dict[str, Any] = {}
    if getattr(args, "robots", None) is not None:
        changes["robots"] = args.robots
    if getattr(args, "targets", None) is not None:
        changes["targets"] = ()
        changes["targets_count"] = args.targets
    if getattr(args, "roaming", None) is not None:
        changes["roaming"] = args.roaming
    if getattr(args, "search", None) is not None:
        changes["search"] = args.search
    return cfg.replace(**changes) if changes else cfg


def cmd_simulate(args: argparse.Namespace) -> int:
    from simulated_vehicles.world import initial_conditions
    from swarmctl.batch.engine import run_episodes

    cfg = _config(args)
    try:
        ic = initial_conditions(cfg, args.seed)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    (res,) = run_episodes(cfg, [args.seed], stop="all", record=args.plot is not None, inits=[ic])
    out = res.to_json()
    out.pop("trajectory_m", None)
    out["roaming"], out["search"] = cfg.roaming, cfg.search
    if args.plot is not None:
        from swarmctl.plots import episode_map

        assert res.trajectory_m is not None
        episode_map(
            res.trajectory_m,
            ic.target_pos_m.tolist(),
            (cfg.area_width_m, cfg.area_height_m),
            args.plot,
            f"{cfg.robots} robots, {cfg.roaming} + {cfg.search}, seed {args.seed}: "
            f"{res.targets_captured}/{res.targets_total} in {res.steps} steps",
        )
    if args.json:
        print(json.dumps(out))
    else:
        caps = ", ".join("-" if c is None else str(c) for c in res.capture_steps)
        print(
            f"{'completed' if res.completed else 'NOT completed'}: {res.targets_captured}/{res.targets_total} "
            f"targets in {res.steps} steps (first detection at step {res.first_detection_step}; captures at "
            f"{caps}); mean path {res.path_length_mean:.0f} m per robot; {res.collisions} contacts; "
            f"{cfg.robots} robots, {cfg.roaming} + {cfg.search}, seed {args.seed}; {res.wall_s:.2f} s"
        )
    return 0 if res.completed else EXIT_INCOMPLETE


def cmd_experiment(args: argparse.Namespace) -> int:
    from swarmctl.experiment import default_jobs, format_comparison, format_table, run_experiment

    base = load_scenario(args.scenario) if args.scenario else SwarmConfig()
    base = base.replace(targets=(), targets_count=1)
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot create output folder {args.out}: {exc.strerror}") from None
    rows, comps, wall = run_experiment(
        args.which, args.reps, args.seed, args.jobs or default_jobs(), args.out, base, progress=not args.no_progress
    )
    print(format_table(rows))
    print()
    print(format_comparison(comps))
    print(
        f"\n{len(rows)} points, {len(rows) * args.reps} episodes in {wall:.1f} s; wrote {args.out / 'results.csv'}, "
        f"{args.out / 'comparison.csv'} and figures in {args.out}/"
    )
    return 0


def cmd_robot(args: argparse.Namespace) -> int:
    import logging

    from swarmctl.runtime.mavlink_link import LinkError
    from swarmctl.runtime.robot import run_robot

    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    cfg = load_scenario(args.scenario) if args.scenario else SwarmConfig()
    try:
        return run_robot(cfg, args.id, args.vehicle, args.zenoh, args.swarm, args.log_dir, args.seed, args.sysid)
    except LinkError as exc:
        print(f"swarmctl robot {args.id}: error: {exc}", file=sys.stderr)
        return 1


def cmd_launch(args: argparse.Namespace) -> int:
    import signal
    import time

    def _terminate(signum: int, frame: object) -> None:
        raise KeyboardInterrupt  # SIGTERM stops the swarm like Ctrl-C

    signal.signal(signal.SIGTERM, _terminate)

    from swarmctl.runtime.launch import launch

    cfg = _config(args)
    log_dir = args.log_dir or Path("runs") / time.strftime("launch-%Y%m%d-%H%M%S")
    from simulated_vehicles.world import initial_conditions

    try:
        initial_conditions(cfg, args.seed)  # fail here, in one line, if the targets cannot be placed
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    out = launch(
        cfg,
        args.seed,
        args.speedup,
        log_dir,
        gcs=args.gcs,
        progress=not args.no_progress,
        zenoh_port=args.zenoh_port,
        base_port=args.base_port,
        dashboard=args.gcs,
    )
    if args.json:
        print(json.dumps(out))
    else:
        caps = ", ".join("-" if c is None else str(c) for c in out["capture_steps"])
        print(
            f"{'completed' if out['completed'] else 'NOT completed'}: {out['targets_captured']}/"
            f"{out['targets_total']} targets in {out['steps']} steps (first detection at step "
            f"{out['first_detection_step']}; captures at {caps}); mean path {out['path_length_mean']:.0f} m per "
            f"robot; {out['collisions']} contacts; {out['robots']} robot processes, seed {out['seed']}; "
            f"{out['wall_s']:.1f} s wall; logs in {log_dir}"
        )
    if out["interrupted"]:
        return 130
    return 0 if out["completed"] else EXIT_INCOMPLETE


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "robot":
            return cmd_robot(args)
        if args.command == "launch":
            return cmd_launch(args)
        if args.command == "simulate":
            return cmd_simulate(args)
        if args.command == "experiment":
            return cmd_experiment(args)
    except ConfigError as exc:
        print(f"swarmctl: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("swarmctl: interrupted", file=sys.stderr)
        return 130
    return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
