"""`swarmctl`: a thin command line over the configuration and the runtimes.

    swarmctl robot --id I --vehicle URL [--zenoh ENDPOINT] [--config robot.toml] ...   one robot process
    swarmctl scenario show|robot FILE                                                 inspect a scenario
    swarmctl simulate | experiment | launch ...                                       from the simulator

The robot's own commands live here; commands that need the simulator (which owns the world and its
ground truth) plug in through the `swarmctl.commands` entry point group, so this package never
imports the simulator. Every misuse ends in one line `swarmctl: error: ...` and exit status 2, never
a traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, Protocol

from swarmctl.cliutil import OneLineErrorParser, origin, seed
from swarmctl.config import (
    ConfigError,
    SensorSource,
    load_robot_file,
    load_scenario,
    robot_file_text,
    scenario_text,
)
from swarmctl.lifeline import parent_problem
from swarmctl.protocol.mavlink import MAX_VEHICLE_SYSTEM_ID

EXIT_USAGE = 2
EXIT_FAILED = 1
EXIT_INTERRUPTED = 130
COMMANDS_GROUP = "swarmctl.commands"
DEFAULT_ZENOH = "tcp/127.0.0.1:7447"  # Zenoh's own default port


class Command(Protocol):
    """A subcommand another package contributes (an object named by a `swarmctl.commands` entry point)."""

    name: str
    help: str

    def add_arguments(self, p: argparse.ArgumentParser) -> None: ...

    def run(self, args: argparse.Namespace) -> int: ...


class CommandFailed(RuntimeError):
    """A command could not do its job for a reason outside the user's arguments: one line, exit 1."""


def _robot_id(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a robot id 0..{MAX_VEHICLE_SYSTEM_ID - 1}, got {text!r}") from None
    if not 0 <= v < MAX_VEHICLE_SYSTEM_ID:
        raise argparse.ArgumentTypeError(f"expected a robot id 0..{MAX_VEHICLE_SYSTEM_ID - 1}, got {v}")
    return v


OWN_COMMANDS = ("robot", "scenario", "router", "secrets")


def plugins(argv: Sequence[str]) -> list[Command]:
    """The contributed commands to build the parser with: only the one invoked, none for the robot's
    own commands (so `swarmctl robot` never imports the simulator), all of them for help."""
    wanted = next((a for a in argv if not a.startswith("-")), None)
    if wanted in OWN_COMMANDS:
        return []
    found = sorted(entry_points(group=COMMANDS_GROUP), key=lambda e: e.name)
    chosen = [ep for ep in found if ep.name == wanted] or found
    return [ep.load() for ep in chosen]


def build_parser(extra: Sequence[Command] = ()) -> argparse.ArgumentParser:
    p = OneLineErrorParser(prog="swarmctl", description="Cooperative multi-target search with a drone swarm.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=OneLineErrorParser)

    r = sub.add_parser("robot", help="one robot's controller process (launch starts one per vehicle)")
    r.add_argument("--id", type=_robot_id, required=True)
    r.add_argument("--vehicle", required=True, help="MAVLink connection string, e.g. udpout:127.0.0.1:14560")
    r.add_argument("--zenoh", default=DEFAULT_ZENOH, help=f"Zenoh router endpoint (default {DEFAULT_ZENOH})")
    r.add_argument("--config", type=Path, help="robot file: [mission], [model], [runtime] (never the world)")
    r.add_argument("--swarm", default="default", help="swarm name (Zenoh key prefix) shared by one mission")
    r.add_argument("--log-dir", type=Path, default=Path("runs/robots"))
    r.add_argument("--seed", type=seed, default=1, help="key of the robot's random stream")
    r.add_argument("--sysid", type=int, help="the vehicle's MAVLink system id (default: id + 1)")
    r.add_argument(
        "--origin",
        type=origin,
        metavar="LAT,LON[,ALT]",
        help="the swarm origin (the area's corner) every robot measures from (default: the robot file's)",
    )
    r.add_argument(
        "--sensor",
        choices=[v.value for v in SensorSource],
        help="where readings come from: mavlink (NAMED_VALUE_FLOAT SIG<k>, any component), zenoh, sim",
    )
    r.add_argument(
        "--sensor-component",
        type=int,
        metavar="ID",
        help="only this MAVLink component's readings count (default: any of the vehicle's)",
    )

    r.add_argument(
        "--signing-key",
        type=Path,
        metavar="FILE",
        help="the swarm's MAVLink 2 signing passphrase (mode 0600): sign every frame, take only signed ones",
    )
    r.add_argument(
        "--parent-pid",
        type=int,
        metavar="PID",
        help="land and stop (as on SIGTERM) when this process, our parent, exits: launch passes its own",
    )

    r.add_argument(
        "--zenoh-credentials",
        type=Path,
        metavar="FILE",
        help="Zenoh credentials file (mode 0600) holding this robot's user, robot-<id>",
    )
    r.add_argument("--zenoh-ca", type=Path, metavar="PEM", help="CA certificate for tls/ Zenoh endpoints")

    sc = sub.add_parser("scenario", help="print a scenario in full, or the robot file derived from it")
    sc.add_argument(
        "what", choices=("show", "robot"), help="show: every field by section; robot: what a robot may know"
    )
    sc.add_argument("file", type=Path, nargs="?", help="scenario TOML (default: the built-in defaults)")

    ro = sub.add_parser("router", help="a Zenoh router for the swarm on this host (routers mesh across hosts)")
    ro.add_argument("--listen", action="append", metavar="ENDPOINT",
                    help=f"where robots and other routers connect (repeat; default {DEFAULT_ZENOH})")  # fmt: skip
    ro.add_argument("--connect", action="append", default=[], metavar="ENDPOINT", help="another host's router (repeat)")
    ro.add_argument("--secrets", type=Path, metavar="DIR", help="the swarm's secrets directory (swarmctl secrets)")
    ro.add_argument("--name", help="this router's name in the secrets directory (its user and certificate)")
    ro.add_argument("--credentials", type=Path, metavar="FILE", help="Zenoh users file (without --secrets)")
    ro.add_argument("--swarm", help="the swarm whose keys the ACL covers (without --secrets)")
    ro.add_argument("--acl", type=Path, metavar="FILE.json", help="an access_control section of your own (JSON)")
    ro.add_argument("--tls-ca", type=Path, metavar="PEM")
    ro.add_argument("--tls-cert", type=Path, metavar="PEM")
    ro.add_argument("--tls-key", type=Path, metavar="PEM")

    se = sub.add_parser("secrets", help="make a swarm's secrets directory (signing key, Zenoh users, TLS CA)")
    se.add_argument("dir", type=Path)
    se.add_argument("--robots", type=int, required=True)
    se.add_argument("--swarm", required=True, help="the swarm's name (its Zenoh keys)")
    se.add_argument("--router", action="append", default=[], metavar="NAME=HOST[,HOST]",
                    help="a router and the host names / addresses its certificate is for (repeat)")  # fmt: skip

    for cmd in extra:
        cmd.add_arguments(sub.add_parser(cmd.name, help=cmd.help))
    return p


def cmd_robot(args: argparse.Namespace) -> int:
    import dataclasses
    import logging

    from swarmctl.config import RobotConfig, RuntimeSettings
    from swarmctl.runtime.robot import RobotIdentity, run_robot

    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    if (problem := parent_problem(args.parent_pid)) is not None:
        raise ConfigError(problem)
    cfg, runtime = load_robot_file(args.config) if args.config else (RobotConfig(), RuntimeSettings())
    if args.origin is not None:
        lat, lon, alt = args.origin
        o = {"origin_lat_deg": lat, "origin_lon_deg": lon} | ({} if alt is None else {"origin_alt_m": alt})
        cfg = dataclasses.replace(cfg, mission=dataclasses.replace(cfg.mission, **o))
    if args.sensor is not None:
        runtime = dataclasses.replace(runtime, sensor=SensorSource(args.sensor))
    if args.sensor_component is not None:
        runtime = dataclasses.replace(runtime, sensor_component=args.sensor_component)  # validated: 0..255
    who = RobotIdentity(args.id, args.vehicle, args.zenoh, args.swarm, args.log_dir, args.seed, args.sysid)
    # It prints its own one-line error when it gives up. --parent-pid: a launch's robot, which must not
    # fly on after the launch is gone (swarmctl.lifeline).
    return run_robot(cfg, runtime, who, _robot_secrets(args), parent_pid=args.parent_pid)


def _robot_secrets(args: argparse.Namespace) -> Any:
    """The robot's signing key and Zenoh login, read and checked before anything starts."""
    import swarmctl.credentials as credentials
    from swarmctl.protocol.access import BadCredentials, robot_user
    from swarmctl.runtime.mavlink_signing import SigningKeyError, load_key_file
    from swarmctl.runtime.robot import RobotSecrets
    from swarmctl.runtime.zenoh_link import TlsFiles

    try:
        key = None if args.signing_key is None else load_key_file(args.signing_key)
        login = (
            None if args.zenoh_credentials is None else credentials.login(args.zenoh_credentials, robot_user(args.id))
        )
    except (SigningKeyError, BadCredentials) as exc:
        raise ConfigError(str(exc)) from None
    if args.zenoh_ca is not None and not args.zenoh_ca.is_file():
        raise ConfigError(f"--zenoh-ca {args.zenoh_ca} is not a file")
    return RobotSecrets(key, login, None if args.zenoh_ca is None else TlsFiles(args.zenoh_ca))


def cmd_router(args: argparse.Namespace) -> int:
    import json

    import swarmctl.credentials as credentials
    import swarmctl.secrets_dir as secrets_dir
    from swarmctl.protocol import access
    from swarmctl.runtime.router import run_router
    from swarmctl.runtime.zenoh_link import TlsFiles

    listen = args.listen or [DEFAULT_ZENOH]
    users, own, swarm, tls = None, None, args.swarm or "", None
    try:
        if args.secrets is not None:
            if args.name is None:
                raise ConfigError("--secrets needs --name (which of its routers this is)")
            sec = secrets_dir.load(args.secrets)
            if args.name not in sec.routers:
                raise ConfigError(f"{args.secrets} has no router {args.name!r} (it has {', '.join(sec.routers)})")
            users, own, swarm = credentials.load(sec.users_file), access.router_user(args.name), sec.swarm
            cert, key = sec.router_cert(args.name)
            tls = TlsFiles(sec.ca, cert, key)
        elif args.credentials is not None:
            if not args.swarm:
                raise ConfigError("--credentials needs --swarm (the swarm its ACL covers)")
            users = credentials.load(args.credentials)
            if args.name is not None:
                own = access.router_user(args.name)
                if own not in users:
                    raise ConfigError(f"{args.credentials} has no user {own!r} (this router's, for --connect)")
            elif args.connect:
                raise ConfigError("--connect with --credentials needs --name (this router's user router-NAME, "
                                  "to log in to the others)")  # fmt: skip
        if args.acl is not None and users is None:
            raise ConfigError("--acl needs --credentials or --secrets (an ACL names users; an open router has none)")
        acl = None
        if args.acl is not None:
            try:
                acl = json.loads(args.acl.read_text(encoding="utf-8"))
            except (OSError, ValueError) as exc:
                raise ConfigError(f"--acl {args.acl}: {exc}") from None
            if not isinstance(acl, dict):
                raise ConfigError(f"--acl {args.acl}: expected a JSON object (an access_control section)")
        if args.tls_ca is not None:
            for p in (args.tls_ca, args.tls_cert, args.tls_key):
                if p is not None and not p.is_file():
                    raise ConfigError(f"TLS file {p} does not exist")
            tls = TlsFiles(args.tls_ca, args.tls_cert, args.tls_key)
        if any(e.startswith("tls/") for e in listen) and (tls is None or tls.cert is None):
            raise ConfigError("a tls/ endpoint needs the router's certificate: --secrets/--name or --tls-*")
        if users is not None and any(not e.startswith("tls/") for e in args.connect):
            raise ConfigError("a secured router connects to others over tls/ only (over tcp/ it cannot tell who it "
                              "reached, and its ACL would drop what that router forwards)")  # fmt: skip
    except (secrets_dir.BadSecrets, access.BadCredentials) as exc:
        raise ConfigError(str(exc)) from None
    return run_router(listen, args.connect, swarm, users, acl, own, tls)


def cmd_secrets(args: argparse.Namespace) -> int:
    import swarmctl.secrets_dir as secrets_dir

    routers: dict[str, list[str]] = {}
    for spec in args.router:
        name, _, hosts = spec.partition("=")
        if not name or not hosts:
            raise ConfigError(f"--router expects NAME=HOST[,HOST], got {spec!r}")
        routers[name] = [h for h in hosts.split(",") if h]
    try:
        s = secrets_dir.create(args.dir, args.swarm, args.robots, routers)
    except secrets_dir.BadSecrets as exc:
        raise ConfigError(str(exc)) from None
    except OSError as exc:
        raise ConfigError(f"cannot write the secrets in {args.dir}: {exc.strerror or exc}") from None
    print(f"secrets for swarm {s.swarm} ({s.robots} robots, routers {', '.join(routers) or 'none'}) in {s.root}")
    return 0


def cmd_scenario(args: argparse.Namespace) -> int:
    from swarmctl.config import Scenario

    sc = load_scenario(args.file) if args.file else Scenario()
    print(scenario_text(sc) if args.what == "show" else robot_file_text(sc.robot_config(), sc.runtime), end="")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra = plugins(argv)
    args = build_parser(extra).parse_args(argv)
    own = dict(zip(OWN_COMMANDS, (cmd_robot, cmd_scenario, cmd_router, cmd_secrets), strict=True))
    try:
        if args.command in own:
            return own[args.command](args)
        return next(c for c in extra if c.name == args.command).run(args)
    except ConfigError as exc:
        print(f"swarmctl: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except CommandFailed as exc:
        print(f"swarmctl {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print("swarmctl: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def robot_in_fork(argv: list[str], out: str) -> None:
    """`swarmctl robot ARGV` in a child of a launch's fork server (simulated_vehicles.robot_forks), its
    output to `out`."""
    import os

    null = os.open(os.devnull, os.O_RDONLY)  # the server's stdin is its request pipe, closed in the child
    os.dup2(null, 0)
    os.close(null)
    fd = os.open(out, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    sys.stdout = open(1, "w", buffering=1, closefd=False)  # noqa: SIM115 - fd 1 outlives this frame
    sys.stderr = open(2, "w", buffering=1, closefd=False)  # noqa: SIM115
    sys.exit(main(["robot", *argv]))


if __name__ == "__main__":
    # `python -m swarmctl.cli` runs this file as __main__, a second copy of the module: the plugged-in
    # commands raise swarmctl.cli's CommandFailed, which only the real module's main() catches.
    import swarmctl.cli

    sys.exit(swarmctl.cli.main())
