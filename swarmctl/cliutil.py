"""What every command line here shares: one-line usage errors, argument types, the scenario flags."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any, NoReturn

from swarmctl.config import Roaming, Scenario, Search, Stack, load_scenario


class OneLineErrorParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line `prog: error: ...` and exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def parse_udp(text: str) -> tuple[str, int]:
    """'udp:HOST:PORT' (or 'HOST:PORT') -> (host, port)."""
    body = text[4:] if text.startswith("udp:") else text
    host, sep, port = body.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(f"expected udp:HOST:PORT, got {text!r}")
    return host, int(port)


def origin(text: str) -> tuple[float, float, float | None]:
    """'LAT,LON' or 'LAT,LON,ALT' (degrees, degrees, metres AMSL) -> a swarm origin."""
    parts = text.split(",")
    try:
        vals = [float(v) for v in parts]
    except ValueError:
        vals = []
    if len(vals) not in (2, 3) or not all(math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(f"expected LAT,LON or LAT,LON,ALT, got {text!r}")
    if not (-85.0 <= vals[0] <= 85.0 and -180.0 <= vals[1] <= 180.0):
        raise argparse.ArgumentTypeError(f"latitude must be in -85..85 and longitude in -180..180, got {text!r}")
    return vals[0], vals[1], vals[2] if len(vals) == 3 else None


def positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {v}")
    return v


def seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer seed, got {text!r}") from None
    if not 0 <= v < 2**63:
        raise argparse.ArgumentTypeError(f"seed must be in 0 .. 2^63-1, got {v}")
    return v


def tcp_port(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number, got {text!r}") from None
    if not 0 < v < 65536:
        raise argparse.ArgumentTypeError(f"expected a port number 1..65535, got {v}")
    return v


def add_scenario_arguments(p: argparse.ArgumentParser) -> None:
    """--scenario FILE and the few fields worth a flag; flags override the file."""
    p.add_argument("--scenario", type=Path, help="TOML scenario ([world], [model], [runtime]; docs/configuration.md)")
    p.add_argument("--robots", type=positive_int)
    p.add_argument("--targets", type=positive_int, help="number of targets placed at random")
    p.add_argument("--stack", choices=[s.value for s in Stack], help="a named roaming + search pair")
    p.add_argument("--roaming", choices=[r.value for r in Roaming], help="overrides the stack's roaming")
    p.add_argument("--search", choices=[s.value for s in Search], help="overrides the stack's search")


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    sc = load_scenario(args.scenario) if getattr(args, "scenario", None) else Scenario()
    changes: dict[str, Any] = {}
    if getattr(args, "robots", None) is not None:
        changes["robots"] = args.robots
    if getattr(args, "targets", None) is not None:
        changes["targets"] = ()
        changes["targets_count"] = args.targets
    if getattr(args, "stack", None) is not None:
        changes["roaming"], changes["search"] = Stack(args.stack).parts
    if getattr(args, "roaming", None) is not None:
        changes["roaming"] = args.roaming
    if getattr(args, "search", None) is not None:
        changes["search"] = args.search
    return sc.replace(**changes) if changes else sc
