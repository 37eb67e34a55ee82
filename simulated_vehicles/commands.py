"""The `swarmctl` subcommands that need the simulator: simulate, experiment, launch.

They plug into `swarmctl` through the `swarmctl.commands` entry point group (pyproject.toml), so the
robot's package never imports the simulator. Importing this module is cheap: each command imports
what it runs (numpy, numba, scipy, matplotlib, tqdm: the `sim` extra) only when it runs, and says in
one line which extra to install if one is missing.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path
from types import FrameType
from typing import Any, TypeVar

from swarmctl.cli import CommandFailed
from swarmctl.cliutil import add_scenario_arguments, parse_udp, positive_int, scenario_from_args, seed, tcp_port
from swarmctl.config import ConfigError, Scenario, SensorSource, load_scenario

from .fleet import add_fleet_arguments

EXIT_INCOMPLETE = 1
EXIT_INTERRUPTED = 130
T = TypeVar("T")


def _needs_sim(what: str, load: Callable[[], T]) -> T:
    try:
        return load()
    except ImportError as exc:
        raise ConfigError(f"{what} needs the simulator: pip install 'swarmctl[sim]' ({exc})") from None


class Simulate:
    name = "simulate"
    help = "run one episode in the batch engine"

    def add_arguments(self, p: argparse.ArgumentParser) -> None:
        add_scenario_arguments(p)
        p.add_argument("--seed", type=seed, default=1)
        p.add_argument("--json", action="store_true", help="print one JSON object")
        p.add_argument("--plot", type=Path, metavar="FILE.png", help="draw the robots' trajectories")

    def run(self, args: argparse.Namespace) -> int:
        def load() -> Any:
            from . import world
            from .batch import engine

            return world, engine

        world, engine = _needs_sim("swarmctl simulate", load)
        sc = scenario_from_args(args)
        try:
            ic = world.initial_conditions(sc.world, args.seed)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        (res,) = engine.run_episodes(sc, [args.seed], record=args.plot is not None, inits=[ic])
        out = res.to_json()
        out["roaming"], out["search"] = str(sc.model.roaming), str(sc.model.search)
        if args.plot is not None:
            from .batch.plots import episode_map

            assert res.trajectory_m is not None
            title = (
                f"{sc.world.robots} robots, {sc.model.roaming} + {sc.model.search}, seed {args.seed}: "
                f"{res.targets_captured}/{res.targets_total} in {res.steps} steps"
            )
            episode_map(res.trajectory_m, ic.target_pos_m.tolist(), (sc.world.area_width_m, sc.world.area_height_m),
                        args.plot, title)  # fmt: skip
        if args.json:
            print(json.dumps(out))
        else:
            print(summary_line(out, f"{sc.world.robots} robots, {sc.model.roaming} + {sc.model.search}, "
                                    f"seed {args.seed}; {res.wall_s:.2f} s"))  # fmt: skip
        return 0 if res.completed else EXIT_INCOMPLETE


class Experiment:
    name = "experiment"
    help = "reproduce the paper's experiments (§5)"

    def add_arguments(self, p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "which",
            choices=("exp1", "exp2", "paper", "ablation", "bound"),
            help="the paper's experiments, the ablation of M1 and M2, or every stack against the travel bound",
        )
        p.add_argument("--reps", type=positive_int, default=120)
        p.add_argument("--seed", type=seed, default=1)
        p.add_argument("--jobs", type=positive_int, default=None, help="worker processes (default: 2)")
        p.add_argument(
            "--scheduler",
            metavar="ADDRESS",
            help="run the batches on a Dask cluster, e.g. tcp://host:8786 (swarmctl[cluster]; --jobs then unused)",
        )
        p.add_argument("--out", type=Path, default=Path("results"))
        p.add_argument("--scenario", type=Path, help="TOML file changing the model's defaults")
        p.add_argument("--no-progress", action="store_true")

    def run(self, args: argparse.Namespace) -> int:
        def load() -> Any:
            from .batch import experiment

            return experiment

        ex = _needs_sim("swarmctl experiment", load)
        base = load_scenario(args.scenario) if args.scenario else Scenario()
        base = base.replace(targets=(), targets_count=1)
        try:
            args.out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"cannot create output folder {args.out}: {exc.strerror}") from None
        jobs = args.jobs or ex.default_jobs()
        from .batch.workers import SchedulerError

        try:
            return self._run(args, ex, base, jobs)
        except SchedulerError as exc:
            raise CommandFailed(str(exc)) from None

    def _run(self, args: argparse.Namespace, ex: Any, base: Scenario, jobs: int) -> int:
        if args.which in ("ablation", "bound"):
            from .batch import studies

            if args.which == "ablation":
                effs, wall = studies.run_ablation(reps=args.reps, seed=args.seed, jobs=jobs, out_dir=args.out,
                                                  base=base, progress=not args.no_progress,
                                                  scheduler=args.scheduler)  # fmt: skip
                print(studies.format_effects(effs))
                print(f"\n{len(effs)} variants in {wall:.1f} s; wrote {args.out / 'ablation.csv'}, "
                      f"{args.out / 'ablation_points.csv'} and {args.out / 'ablation.png'}")  # fmt: skip
            else:
                brows, wall = studies.run_bound(reps=args.reps, seed=args.seed, jobs=jobs, out_dir=args.out, base=base,
                                                progress=not args.no_progress, scheduler=args.scheduler)  # fmt: skip
                print(studies.format_bound(brows))
                print(f"\n{len(brows)} points in {wall:.1f} s; wrote {args.out / 'bound.csv'} and "
                      f"{args.out / 'bound.png'}")  # fmt: skip
            return 0
        run = ex.run_experiment(
            args.which, reps=args.reps, seed=args.seed, jobs=jobs, out_dir=args.out,
            base=base, progress=not args.no_progress, scheduler=args.scheduler,
        )  # fmt: skip
        print(ex.format_table(run.rows))
        print()
        print(ex.format_comparison(run.comparisons))
        # over the batches' wall time (a clock too coarse to see them would give 0 s: no rate, no crash)
        rate = run.robot_steps / run.wall_s if run.wall_s > 0 else math.nan
        print(
            f"\n{len(run.rows)} points, {len(run.rows) * args.reps} episodes ({run.robot_steps:,} robot-steps) in "
            f"{run.wall_s:.1f} s ({rate:,.0f} robot-steps/s); wrote {args.out / 'results.csv'}, "
            f"{args.out / 'comparison.csv'} and figures in {args.out}/"
        )
        return 0


class Launch:
    name = "launch"
    help = "a swarm of robot processes against simulated vehicles, refereed by the ground truth"

    def add_arguments(self, p: argparse.ArgumentParser) -> None:
        add_scenario_arguments(p)
        p.add_argument("--seed", type=seed, default=1)
        p.add_argument("--speedup", type=float, default=10.0, help="simulation time / wall time (default 10)")
        p.add_argument("--gcs", action="store_true", help="open the swarm-gcs dashboard beside the run")
        p.add_argument("--web", action="store_true", help="with --gcs: its live map in a browser (swarm-gcs --web)")
        p.add_argument("--web-port", type=tcp_port, help="with --web: the map's port (default 8080)")
        p.add_argument("--json", action="store_true")
        p.add_argument("--log-dir", type=Path, help="the run folder (default runs/launch-<time>)")
        p.add_argument("--no-progress", action="store_true")
        p.add_argument(
            "--zenoh-port",
            type=tcp_port,
            help="TCP port of the embedded Zenoh router (default: 7447 if free, else a free one)",
        )
        p.add_argument(
            "--base-port",
            type=tcp_port,
            help="UDP port of vehicle 0, then +1 each, then the ground-station port (default: free ones)",
        )
        p.add_argument(
            "--stream",
            type=parse_udp,
            action="append",
            metavar="udp:HOST:PORT",
            help="stream every vehicle here (repeat for more; default udp:127.0.0.1:14550, as SITL)",
        )
        p.add_argument("--no-stream", action="store_true", help="stream to no ground station until one attaches")
        add_fleet_arguments(p)
        p.add_argument(
            "--signing-key",
            type=Path,
            metavar="FILE",
            help="the swarm's MAVLink 2 signing passphrase file, mode 0600 (default: a new one in the run folder)",
        )
        p.add_argument("--no-signing", action="store_true", help="unsigned MAVLink (vehicles take any frame)")
        p.add_argument(
            "--no-zenoh-auth", action="store_true", help="an open Zenoh router (no users, no access control)"
        )
        g = p.add_argument_group("one part of a swarm spread over several hosts (docs/security.md)")
        g.add_argument("--part", metavar="I/P", help="run this host's share: part I of P (robots in blocks)")
        g.add_argument("--secrets", type=Path, metavar="DIR", help="the swarm's secrets directory (swarmctl secrets)")
        g.add_argument("--router-name", metavar="NAME", help="this host's router in the secrets directory")
        g.add_argument("--router-listen", action="append", default=[], metavar="ENDPOINT",
                       help="where the other hosts' routers connect, e.g. tls/10.0.0.1:7447 (repeat)")  # fmt: skip
        g.add_argument("--router-connect", action="append", default=[], metavar="ENDPOINT",
                       help="another host's router (repeat)")  # fmt: skip
        p.add_argument(
            "--robot-sensor",
            choices=("sim", "mavlink"),
            help="how robots read it (default: sim for autopilot, mavlink for component)",
        )
        p.add_argument(
            "--robot-start",
            choices=("fork", "exec"),
            default="fork",
            help="fork robots from one preloaded server (default), or start an interpreter per robot",
        )

    def run(self, args: argparse.Namespace) -> int:
        def _terminate(signum: int, frame: FrameType | None) -> None:
            raise KeyboardInterrupt  # SIGTERM stops the swarm like Ctrl-C

        # Explicit, also for SIGINT: a process started with SIGINT ignored (a background job of a
        # script) would otherwise never hear Ctrl-C, and Python keeps an inherited SIG_IGN.
        signal.signal(signal.SIGTERM, _terminate)
        signal.signal(signal.SIGINT, _terminate)

        def load() -> Any:
            from . import launch, world

            return launch, world

        launch, world = _needs_sim("swarmctl launch", load)
        sc = scenario_from_args(args)
        run_dir = args.log_dir or Path("runs") / time.strftime("launch-%Y%m%d-%H%M%S")
        try:
            world.initial_conditions(sc.world, args.seed)  # fail here, in one line, if targets cannot be placed
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        part = None
        if args.part is not None:
            from .parts import BadPart, PartSpec

            try:
                part = PartSpec.parse(args.part, sc.world.robots)
            except BadPart as exc:
                raise ConfigError(str(exc)) from None
        elif args.secrets or args.router_name or args.router_listen or args.router_connect:
            raise ConfigError("--secrets, --router-name, --router-listen and --router-connect go with --part")
        if args.web and not args.gcs:
            raise ConfigError("--web goes with --gcs (the map is the ground station's)")
        if args.web_port and not args.web:
            raise ConfigError("--web-port goes with --web")
        web_map = None if not args.web else (("--port", str(args.web_port)) if args.web_port else ())
        opt = launch.LaunchOptions(
            seed=args.seed, speedup=args.speedup, run_dir=run_dir, dashboard=args.gcs, progress=not args.no_progress,
            web_map=web_map,
            zenoh_port=args.zenoh_port, base_port=args.base_port,
            streams=() if args.no_stream else tuple(args.stream or launch.DEFAULT_STREAMS),
            homes=args.homes, sensor=args.sensor,
            robot_sensor=None if args.robot_sensor is None else SensorSource(args.robot_sensor),
            announce=not args.json, signing=not args.no_signing, signing_key=args.signing_key,
            zenoh_auth=not args.no_zenoh_auth, part=part, secrets=args.secrets, router_name=args.router_name,
            router_listen=tuple(args.router_listen), router_connect=tuple(args.router_connect),
            fork_robots=args.robot_start == "fork",
        )  # fmt: skip
        try:
            out = launch.launch(sc, opt)
        except launch.LaunchError as exc:
            raise CommandFailed(str(exc)) from None
        if args.json:
            print(json.dumps(out))
        else:
            print(summary_line(out, f"{out['robots']} robot processes, seed {out['seed']}; {out['wall_s']:.1f} s wall; "
                                    f"logs in {run_dir}"))  # fmt: skip
        behind = behind_note(out)
        if out.get("robots_missed_samples") or out.get("robots_late_holds"):
            # the separation guarantee assumes a decision every step: they stopped instead (docs/model.md)
            print(f"warning: the robots fell behind the vehicles ({behind}): this machine cannot run "
                  f"{out['robots']} robots at speed-up {opt.speedup:g}; lower --speedup", file=sys.stderr)  # fmt: skip
        elif behind:
            print(f"note: {behind}, waiting for setpoints that came late in their step (robots sharing "
                  f"this machine's cores at speed-up {opt.speedup:g}); a lower --speedup avoids it",
                  file=sys.stderr)  # fmt: skip
        if out["interrupted"]:
            return EXIT_INTERRUPTED
        return 0 if out["completed"] else EXIT_INCOMPLETE


def behind_note(out: dict[str, Any]) -> str:
    """What a launch's robots did when they fell behind: samples missed, steps held because decided too
    late, vehicles stopped by their GUID_TIMEOUT ('' when they kept up)."""
    parts = [
        f"{n} {what}"
        for n, what in (
            (out.get("robots_missed_samples"), "sensor samples missed"),
            (out.get("robots_late_holds"), "steps decided too late and held"),
            (out.get("vehicle_guided_timeouts"), "brakes on GUID_TIMEOUT"),
        )
        if n
    ]
    return ", ".join(parts)


def summary_line(out: dict[str, Any], tail: str) -> str:
    """The one line `simulate` and `launch` end with."""
    caps = ", ".join("-" if c is None else str(c) for c in out["capture_steps"])
    return (
        f"{'completed' if out['completed'] else 'NOT completed'}: {out['targets_captured']}/{out['targets_total']} "
        f"targets in {out['steps']} steps (first detection at step {out['first_detection_step']}; captures at "
        f"{caps}); mean path {out['path_length_mean']:.0f} m per robot; {out['collisions']} contacts; {tail}"
    )


SIMULATE, EXPERIMENT, LAUNCH = Simulate(), Experiment(), Launch()
