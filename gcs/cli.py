"""`swarm-gcs`: watch the swarm (live dashboard, one JSON snapshot, a map) or stop it (land-all, hold-all).

swarm-gcs [--session FILE | --mavlink udp:0.0.0.0:14550 [--zenoh ENDPOINT] [--swarm NAME]] [--once --json] ...
swarm-gcs land-all | hold-all [...]

With neither --session nor --mavlink/--zenoh it attaches to the newest running `swarmctl launch` on
this machine (its registered session file: MAVLink through the vehicle host's ground-station port,
Zenoh at the launch's router), and otherwise listens on udp:0.0.0.0:14550 as other ground stations do.
"""

from __future__ import annotations

import argparse
import importlib
import json
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mav

import swarmctl.credentials as credentials
import swarmctl.sessions as sessions
from swarmctl.cliutil import OneLineErrorParser, parse_udp
from swarmctl.geo import DEFAULT_HOME, Home
from swarmctl.protocol import session as session_schema
from swarmctl.protocol.access import GCS_USER, BadCredentials
from swarmctl.protocol.ardupilot import HOLD_MODE
from swarmctl.protocol.mavlink import GCS_UDP_PORT, CommandResult, ModeFlag, result_name
from swarmctl.runtime.mavlink_signing import SigningKeyError, load_key_file

from .model import SwarmPicture


def build_parser() -> argparse.ArgumentParser:
    p = OneLineErrorParser(prog="swarm-gcs", description="Ground station for a swarmctl swarm.")
    p.add_argument("action", nargs="?", choices=("watch", "land-all", "hold-all"), default="watch")
    p.add_argument("--session", type=Path, metavar="FILE", help="a launch's session.json to attach to")
    p.add_argument("--mavlink", type=parse_udp, help="listen where vehicles send their GCS copy (udp:0.0.0.0:14550)")
    p.add_argument("--zenoh", help="Zenoh router endpoint, e.g. tcp/127.0.0.1:7447 (omit: MAVLink only)")
    p.add_argument("--swarm", help="swarm name to watch (default: the session's, else all)")
    p.add_argument("--once", action="store_true", help="collect for --listen seconds, print one snapshot, exit")
    p.add_argument("--json", action="store_true", help="with --once: the snapshot as JSON")
    p.add_argument("--listen", type=float, default=3.0, help="seconds to listen for --once and land/hold-all")
    p.add_argument("--plot", type=Path, metavar="FILE.png", help="draw the map when the dashboard exits")
    p.add_argument(
        "--signing-key",
        type=Path,
        metavar="FILE",
        help="MAVLink 2 signing passphrase file (default: the session's): sign commands, check telemetry",
    )
    p.add_argument(
        "--zenoh-credentials",
        type=Path,
        metavar="FILE",
        help="Zenoh credentials file holding the user gcs (default: the session's)",
    )
    return p


def _session(args: argparse.Namespace) -> session_schema.Session | None:
    """The launch to attach to: --session, else (no --mavlink/--zenoh) the newest running one."""
    if args.session is not None:
        return sessions.load(args.session)
    if args.mavlink is None and args.zenoh is None:
        return sessions.newest_running()
    return None


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from .mavlink_watch import MavlinkWatch

    try:
        sess = _session(args)
    except session_schema.BadSession as exc:
        print(f"swarm-gcs: error: {exc}", file=sys.stderr)
        return 2
    origin: Home = DEFAULT_HOME
    attach = None
    if sess is not None:
        origin, attach = Home(*sess.origin), sess.mavlink_address
        args.zenoh = args.zenoh or sess.zenoh
        args.swarm = args.swarm or sess.swarm
        if not args.json:
            print(f"swarm-gcs: attached to the launch in {sess.run_dir} (pid {sess.pid}): {sess.mavlink}, "
                  f"zenoh {sess.zenoh}", file=sys.stderr)  # fmt: skip
    args.swarm = args.swarm or "*"
    key_file = args.signing_key or (Path(sess.signing_key) if sess is not None and sess.signing_key else None)
    cred_file = args.zenoh_credentials or (
        Path(sess.zenoh_credentials) if sess is not None and sess.zenoh_credentials else None
    )
    try:
        key = None if key_file is None else load_key_file(key_file)
        login = None if cred_file is None else credentials.login(cred_file, GCS_USER)
    except (SigningKeyError, BadCredentials) as exc:
        print(f"swarm-gcs: error: {exc}", file=sys.stderr)
        return 2
    if login is not None and args.swarm == "*":
        print("swarm-gcs: error: --zenoh-credentials needs --swarm NAME (a secured router lets the ground station "
              "read only its own swarm)", file=sys.stderr)  # fmt: skip
        return 2
    bind = args.mavlink or ("0.0.0.0", GCS_UDP_PORT)
    if args.plot is not None:
        importlib.import_module("gcs.plot")  # load matplotlib now: on exit there is only drawing left to do

    picture = SwarmPicture()
    if sess is not None:
        picture.first_sysid = sess.first_sysid
    try:
        mw = MavlinkWatch(picture, bind, home=origin, attach=attach, signing_key=key)
    except OSError as exc:
        print(f"swarm-gcs: error: cannot listen on udp:{bind[0]}:{bind[1]}: {exc.strerror}", file=sys.stderr)
        return 2
    zw = None
    if args.zenoh and args.action == "watch":
        from .zenoh_watch import ZenohWatch

        try:
            zw = ZenohWatch(picture, args.zenoh, args.swarm, login=login)
        except Exception as exc:  # zenoh raises ZError with a message
            print(f"swarm-gcs: error: cannot open Zenoh session to {args.zenoh}: {exc}", file=sys.stderr)
            mw.close()
            return 2
    # Started before any launch (no arguments, nothing registered): listen on 14550 meanwhile, and attach
    # to the first launch that registers (its Zenoh, its origin) while we run.
    w = _Watchers(mw, zw, late=sess is None and args.mavlink is None and args.zenoh is None and args.action == "watch")
    try:
        if args.action in ("land-all", "hold-all"):
            return _command_all(mw, args)
        if args.once:
            _collect(w, args.listen)
            snap = picture.snapshot()
            print(json.dumps(snap) if args.json else _text(snap))
            return 0
        return _live(w, picture)
    finally:
        if args.plot is not None:
            from .plot import draw_map

            draw_map(picture, args.plot)
        if w.zw is not None:
            w.zw.close()
        mw.close()


class _Watchers:
    """The MAVLink and Zenoh watches; with `late`, attaches to a launch that registers after we started."""

    def __init__(self, mw, zw, late: bool):
        self.mw, self.zw, self.late = mw, zw, late
        self._checked = -1e9

    def poll(self) -> None:
        self.mw.poll()
        if self.zw is not None:
            self.zw.poll()
        if self.late and time.monotonic() - self._checked >= REGISTRY_POLL_S:
            self._checked = time.monotonic()
            self._attach_late()

    def _attach_late(self) -> None:
        sess = sessions.newest_running()
        if sess is None:
            return
        from .zenoh_watch import ZenohWatch

        try:
            login = credentials.login(Path(sess.zenoh_credentials), GCS_USER) if sess.zenoh_credentials else None
            self.zw = ZenohWatch(self.mw.picture, sess.zenoh, sess.swarm, login=login)
        except BadCredentials as exc:  # not ours to read: MAVLink only
            self.mw.picture.alert(f"launch {sess.pid}: {exc}")
            self.late = False
            return
        except Exception as exc:  # its router is not up (yet): try again at the next poll
            self.mw.picture.alert(f"launch {sess.pid}: cannot open Zenoh at {sess.zenoh}: {exc}")
            return
        if sess.signing_key and self.mw.key is None:
            try:
                self.mw.set_key(load_key_file(Path(sess.signing_key)))
            except SigningKeyError as exc:  # not ours to read: watch, but commands will be refused
                self.mw.picture.alert(f"launch {sess.pid}: {exc}")
        self.late = False
        self.mw.home = Home(*sess.origin)
        self.mw.picture.first_sysid = sess.first_sysid
        if f"udp:127.0.0.1:{GCS_UDP_PORT}" not in sess.streams:  # not streaming to us: ask its host
            self.mw.attach = sess.mavlink_address
        self.mw.picture.alert(f"attached to the launch in {sess.run_dir} (pid {sess.pid})")


REGISTRY_POLL_S = 2.0


def _collect(w: _Watchers, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        w.poll()
        w.mw.picture.tick_rates()
        time.sleep(0.02)
    w.mw.check_links()


def _text(snap: dict) -> str:
    lines = [f"step {snap['mission_step']}, captured {snap['captured']}/{snap['targets_total']}"]
    for r in snap["robots"]:
        lines.append(
            f"robot {r['robot_id']} sysid {r['sysid']}: {r['flight_mode']} armed={r['armed']} "
            f"{r['search_mode']} at {r['position_m']} link {r['link']}"
        )
    return "\n".join(lines)


def _live(w: _Watchers, picture) -> int:
    from rich.live import Live

    from .dashboard import render

    stop = {"now": False}

    def _stop(signum, frame) -> None:
        stop["now"] = True

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    with Live(render(picture), refresh_per_second=4, screen=False) as live:
        last = 0.0
        while not stop["now"]:
            w.poll()
            now = time.monotonic()
            if now - last >= 0.25:
                picture.tick_rates()
                w.mw.check_links()
                live.update(render(picture))
                last = now
            time.sleep(0.01)
    return 0


def _command_all(mw, args) -> int:
    _collect(_Watchers(mw, None, late=False), args.listen)
    if not mw.addr:
        print("swarm-gcs: error: no vehicle heard within the listening time", file=sys.stderr)
        return 1
    if args.action == "land-all":
        results = mw.command_all(mav.MAV_CMD_NAV_LAND, [])
    else:
        results = mw.command_all(mav.MAV_CMD_DO_SET_MODE, [float(ModeFlag.CUSTOM_MODE_ENABLED), float(HOLD_MODE)])
    ok = True
    for sysid in sorted(results):
        r = results[sysid]
        ok &= r == CommandResult.ACCEPTED
        print(f"vehicle {sysid}: {'no COMMAND_ACK' if r is None else result_name(r)}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
