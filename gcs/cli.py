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
import math
import signal
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import swarmctl.credentials as credentials
import swarmctl.sessions as sessions
from swarmctl.cliutil import OneLineErrorParser, parse_udp
from swarmctl.geo import DEFAULT_HOME, Home
from swarmctl.lifeline import die_with_parent, parent_problem
from swarmctl.protocol import session as session_schema
from swarmctl.protocol.access import GCS_USER, BadCredentials
from swarmctl.protocol.mavlink import GCS_UDP_PORT, CommandResult, result_name
from swarmctl.runtime.mavlink_signing import SigningKeyError, load_key_file

from .fleet_command import ACTIONS, NO_ACK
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
    p.add_argument(
        "--parent-pid",
        type=int,
        metavar="PID",
        help="stop (as on SIGTERM) when this process, our parent, exits: launch --gcs passes its own",
    )
    w = p.add_argument_group("the live map in a browser (needs the web extra: pip install 'swarmctl[web]')")
    w.add_argument("--web", action="store_true", help="serve a live map of the swarm beside the dashboard")
    w.add_argument("--port", type=tcp_port_or_free, default=WEB_DEFAULT_PORT, help="its TCP port (default 8080)")
    w.add_argument("--bind", default=WEB_DEFAULT_BIND, metavar="ADDRESS", help="its address (default 127.0.0.1)")
    w.add_argument(
        "--web-remote",
        action="store_true",
        help="allow --bind beyond loopback (anyone who reaches it with the token can land the swarm)",
    )
    w.add_argument("--area-m", type=float, nargs=2, metavar=("W", "H"), help="the search area (default: the session's)")
    w.add_argument(
        "--detect-range-m", type=float, metavar="RMAX", help="robots' detection range (default: the session's)"
    )
    w.add_argument("--comm-range-m", type=float, metavar="RCOM", help="robots' radio range (default: the session's)")
    return p


WEB_DEFAULT_PORT = 8080
WEB_DEFAULT_BIND = "127.0.0.1"


def tcp_port_or_free(text: str) -> int:
    """A TCP port, or 0 for a free one."""
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"port {port} is not in 0..65535 (0: any free port)")
    return port


def _web_problem(args: argparse.Namespace) -> str | None:
    """Why these web options cannot go together, or None."""
    if not args.web:
        web_only = {"--port": args.port != WEB_DEFAULT_PORT, "--bind": args.bind != WEB_DEFAULT_BIND,
                    "--web-remote": args.web_remote, "--area-m": args.area_m is not None,
                    "--detect-range-m": args.detect_range_m is not None,
                    "--comm-range-m": args.comm_range_m is not None}  # fmt: skip
        given = [name for name, set_ in web_only.items() if set_]
        return f"{given[0]} goes with --web" if given else None
    if args.action != "watch" or args.once:
        return "--web serves the live map: it does not go with --once, land-all or hold-all"
    from .web import is_loopback

    if not is_loopback(args.bind) and not args.web_remote:
        return (f"--bind {args.bind} is beyond loopback: add --web-remote to serve the map there (anyone who "
                "reaches it with the printed token can land the swarm)")  # fmt: skip
    for name in ("detect_range_m", "comm_range_m"):
        v = getattr(args, name)
        if v is not None and not (v > 0 and math.isfinite(v)):
            return f"--{name.replace('_', '-')} must be a positive number of metres, not {v}"
    if args.area_m is not None and not all(v > 0 and math.isfinite(v) for v in args.area_m):
        return f"--area-m must be two positive numbers of metres, not {args.area_m}"
    return None


def _session(args: argparse.Namespace) -> session_schema.Session | None:
    """The launch to attach to: --session, else (no --mavlink/--zenoh) the newest running one."""
    if args.session is not None:
        return sessions.load(args.session)
    if args.mavlink is None and args.zenoh is None:
        return sessions.newest_running()
    return None


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.parent_pid is not None:
        # launch's dashboard: not left watching (and holding its ports) after a launch killed before its
        # own cleanup (swarmctl.lifeline). Checked here; the signal is asked for once the dashboard's
        # handler is in place (_live), so that it always stops as on Ctrl-C
        if args.action != "watch" or args.once:
            print("swarm-gcs: error: --parent-pid goes with the live dashboard, not --once, land-all or hold-all",
                  file=sys.stderr)  # fmt: skip
            return 2
        if (problem := parent_problem(args.parent_pid)) is not None:
            print(f"swarm-gcs: error: {problem}", file=sys.stderr)
            return 2
    problem = _web_problem(args)
    if problem is not None:
        print(f"swarm-gcs: error: {problem}", file=sys.stderr)
        return 2
    server = None
    if args.web:  # first, so that the map's address (with its token) is the first line the operator reads
        server = _start_web(args)
        if server is None:
            return 2
    try:
        return _run(args, server)
    finally:
        if server is not None:
            server.close()


def _start_web(args: argparse.Namespace) -> Any:
    try:
        from .web import MapServer, WebError, is_loopback
    except ImportError as exc:
        print(f"swarm-gcs: error: --web needs the web extra ({exc.name} is missing): pip install 'swarmctl[web]'",
              file=sys.stderr)  # fmt: skip
        return None
    server = MapServer(args.bind, args.port)
    try:
        server.start()
    except WebError as exc:
        print(f"swarm-gcs: error: {exc}", file=sys.stderr)
        return None
    where = (
        ""
        if is_loopback(args.bind)
        else (f" (listening on {args.bind}, beyond loopback: anyone who reaches it with this token can land the swarm)")
    )
    print(f"swarm-gcs: live map at {server.url}{where}", file=sys.stderr, flush=True)
    return server


def _frame(args: argparse.Namespace, sess: session_schema.Session | None) -> Any:
    """The map's geometry: flags first, then the session's."""
    from .map_state import MapFrame

    area = args.area_m or (sess.area_m if sess is not None else None)
    return MapFrame(
        area_m=None if area is None else (float(area[0]), float(area[1])),
        detect_range_m=args.detect_range_m or (sess.detect_range_m if sess is not None else 0.0),
        comm_range_m=args.comm_range_m or (sess.comm_range_m if sess is not None else 0.0),
    )


def _run(args: argparse.Namespace, server: Any) -> int:
    from .mavlink_watch import MavlinkWatch

    from_registry = args.session is None and args.mavlink is None and args.zenoh is None and args.action == "watch"
    given = argparse.Namespace(**vars(args))  # before a session fills anything in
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
    # Started without naming a launch: the registry's. With none running yet, listen on 14550 meanwhile and
    # attach to the first that registers; and whenever the one watched ends, move to the next.
    w = _Watchers(mw, zw, late=from_registry and sess is None, follow=from_registry, current=sess, given=given)
    try:
        if args.action in ("land-all", "hold-all"):
            return _command_all(mw, args)
        if args.once:
            _collect(w, args.listen)
            snap = picture.snapshot()
            print(json.dumps(snap) if args.json else _text(snap))
            return 0
        return _live(w, picture, None if server is None else _live_map(server, args, sess, w), args.parent_pid)
    finally:
        if args.plot is not None:
            from .plot import draw_map

            draw_map(picture, args.plot)
        if w.zw is not None:
            w.zw.close()
        mw.close()


class _Watchers:
    """The MAVLink and Zenoh watches. With `follow`, the launch comes from this machine's registry: one
    that registers after we started is attached to, and when the attached one ends and another starts
    (a restarting launch), the ground station moves to it."""

    def __init__(self, mw, zw, late: bool, follow: bool = False, current: session_schema.Session | None = None,
                 given: argparse.Namespace | None = None):  # fmt: skip
        """`given`: the command line, whose --swarm, --signing-key and --zenoh-credentials win over
        any launch's session."""
        self.mw, self.zw, self.late = mw, zw, late
        self.given = given
        self.follow = follow or late
        self.current = current  # the launch attached to, if it came from a session
        self._checked = -1e9
        self.on_attach: Callable[[session_schema.Session], None] | None = None  # told of each (re)attach

    def poll(self) -> None:
        self.mw.poll()
        if self.zw is not None:
            self.zw.poll()
        if self.follow and time.monotonic() - self._checked >= REGISTRY_POLL_S:
            self._checked = time.monotonic()
            self._follow_registry()

    def _follow_registry(self) -> None:
        if self.current is not None and sessions.running(self.current):
            return  # stay with the launch we watch while it runs
        sess = sessions.newest_running()
        if sess is None or (self.current is not None and sess.pid == self.current.pid):
            return
        self._attach(sess)

    def _attach(self, sess: session_schema.Session) -> None:
        from .zenoh_watch import ZenohWatch

        g = self.given
        cred = g.zenoh_credentials if g is not None and g.zenoh_credentials else sess.zenoh_credentials
        swarm = g.swarm if g is not None and g.swarm else sess.swarm
        try:
            login = credentials.login(Path(cred), GCS_USER) if cred else None
            zw = ZenohWatch(self.mw.picture, sess.zenoh, swarm, login=login)
        except BadCredentials as exc:  # not ours to read: MAVLink only
            self.mw.picture.alert(f"launch {sess.pid}: {exc}")
            zw = None
        except Exception as exc:  # its router is not up (yet): try again at the next poll
            self.mw.picture.alert(f"launch {sess.pid}: cannot open Zenoh at {sess.zenoh}: {exc}")
            return
        restart = self.current is not None
        if self.zw is not None:
            try:
                self.zw.close()
            except Exception as exc:  # the old router is gone: nothing left to close there
                self.mw.picture.alert(f"closing the last launch's Zenoh session: {exc}")
        self.zw, self.current, self.late = zw, sess, False
        picture = self.mw.picture
        if restart:  # another launch: what the last one's robots and vehicles said is history
            picture.forget_swarm()
            self.mw.forget()
        if not (g is not None and g.signing_key):  # a key given on the command line stays
            key = None
            if sess.signing_key:
                try:
                    key = load_key_file(Path(sess.signing_key))
                except SigningKeyError as exc:  # not ours to read: watch, but commands will be refused
                    picture.alert(f"launch {sess.pid}: {exc}")
            if key is not None or restart:
                self.mw.set_key(key)
        self.mw.home = Home(*sess.origin)
        picture.first_sysid = sess.first_sysid
        streamed = f"udp:127.0.0.1:{GCS_UDP_PORT}" in sess.streams and self.mw.sock.getsockname()[1] == GCS_UDP_PORT
        self.mw.reattach(None if streamed else sess.mavlink_address)  # not streaming to us: ask its host
        picture.alert(f"{'moved' if restart else 'attached'} to the launch in {sess.run_dir} (pid {sess.pid})")
        if self.on_attach is not None:
            self.on_attach(sess)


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


def _live_map(server: Any, args: argparse.Namespace, sess: session_schema.Session | None, w: _Watchers) -> Any:
    from .live_map import LiveMap

    live = LiveMap(server, _frame(args, sess), w.mw.picture, w.mw)
    w.on_attach = lambda s: live.resync(_frame(args, s))  # a launch found later, or the next one: its geometry
    return live


def _live(w: _Watchers, picture, live_map: Any = None, parent_pid: int | None = None) -> int:
    from rich.live import Live

    from .dashboard import render

    stop = {"now": False}

    def _stop(signum, frame) -> None:
        stop["now"] = True

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    if parent_pid is not None:  # after the handler: the parent's going (even during our start-up) is a stop
        die_with_parent(parent_pid)
    with Live(render(picture), refresh_per_second=4, screen=False) as live:
        last = 0.0
        while not stop["now"]:
            w.poll()
            if live_map is not None:
                live_map.poll()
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
    results = mw.command_all(ACTIONS[args.action])
    ok = True
    for sysid in sorted(results):
        r = results[sysid]
        ok &= r == CommandResult.ACCEPTED
        print(f"vehicle {sysid}: {NO_ACK if r is None else result_name(r)}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
