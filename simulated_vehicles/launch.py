"""`swarmctl launch`: a whole swarm on one machine against simulated vehicles, refereed by the truth.

The launcher is a supervisor and a referee, not robot code. It opens an embedded Zenoh router,
starts the vehicle host (which alone knows the world) and one `swarmctl robot` process per vehicle,
watches every state message (a Zenoh monitor) and the host's ground truth, and scores: a target
counts as captured when a robot announces it (mode CAPTURE in its state message) and the truth puts
that robot within lambda of it at that sample (`CaptureBook`, the batch engine's referee). Steps are
counted from the first sample any robot decided on (all are airborne by then, give or take a step),
so they compare with the batch engine's.

A ground station can attach at any time: the vehicle host streams every vehicle to udp
127.0.0.1:14550 (as SITL does) and to any tool that sends a frame to its ground-station port, and the
embedded Zenoh router listens on Zenoh's default port 7447 when it is free. Where everything is goes
on the first lines printed and into `<run>/session.json` (swarmctl.protocol.session), registered
while the launch runs so that `swarm-gcs` with no arguments finds it.

A run folder keeps what each side may know apart:

    <run>/session.json  where to attach (ports, swarm name, origin)
    <run>/robots/   robot.toml (what a robot may know), robot_<i>.jsonl mission logs, robot_<i>.out
    <run>/world/    scenario.toml (the ground truth), truth.jsonl, vehicles.out, seeds.json
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

import swarmctl.credentials as credentials
import swarmctl.secrets_dir as secrets_dir
import swarmctl.sessions as sessions
from swarmctl.config import ConfigError, Scenario, SensorSource, robot_file_text, scenario_text
from swarmctl.netutil import free_tcp_port, free_udp_base
from swarmctl.private_files import write_private
from swarmctl.protocol import access, keys
from swarmctl.protocol import session as session_schema
from swarmctl.protocol import truth as truth_schema
from swarmctl.protocol.keys import robot_id_in
from swarmctl.protocol.mavlink import GCS_UDP_PORT, MAX_VEHICLE_SYSTEM_ID
from swarmctl.protocol.mission_log import LogEvent, LogRecord
from swarmctl.protocol.state import BadMessage, SearchMode, decode
from swarmctl.runtime.mavlink_signing import SigningKeyError, load_key_file, write_key_file
from swarmctl.runtime.mission_log import read_log
from swarmctl.runtime.router import security_for
from swarmctl.runtime.zenoh_link import Monitor, Relay, RouterSecurity, TlsFiles, open_router

from .parts import MergedTruth, PartSpec
from .referee import CaptureBook
from .robot_forks import Child, ForkServerError, RobotForks

# The vehicle host is the world: it must start a tick every 50 ms of wall time at speed-up 1 (2.5 ms at
# 20), whatever the robots are doing, while a robot has a whole step to decide. On a machine that runs
# both, the scheduler should serve the tighter deadline first: the robots (one fork server, one
# session, so one scheduling group under Linux's autogroup) run this many nice levels below it.
ROBOT_NICE = 10
STOP_GRACE_S = 4.0  # children get this long after SIGINT before SIGKILL (Ctrl-C: all gone in < 5 s)
# Start-up (imports, take-off) of 100 robot processes takes ~65 s on two cores; beyond this, give up.
START_TIMEOUT_S = 240.0
WEB_DEFAULT_PORT = 8080  # swarm-gcs --web's default (gcs.cli): not imported, the packages stay apart
ZENOH_DEFAULT_PORT = 7447  # Zenoh's own default: where users (and swarm-gcs) look first
DEFAULT_STREAMS = (("127.0.0.1", GCS_UDP_PORT),)  # as ArduPilot SITL streams


class LaunchError(RuntimeError):
    """The swarm could not run (a child died, nobody started): one line for the user."""


@dataclass(frozen=True)
class LaunchOptions:
    seed: int = 1
    speedup: float = 10.0  # 12 robots keep up on two cores (at 20 they fall behind: docs/results.md)
    run_dir: Path = Path("runs/launch")
    streams: tuple[tuple[str, int], ...] = DEFAULT_STREAMS  # where every vehicle's messages are sent
    dashboard: bool = False  # open swarm-gcs beside the run, attached through the session file
    web_map: tuple[str, ...] | None = None  # with the dashboard: swarm-gcs --web and these options (--port ...)
    progress: bool = True
    zenoh_port: int | None = None  # None: 7447 if free, else a free one
    base_port: int | None = None  # UDP port of vehicle 0; None: free ones
    homes: str = "shared"  # "own": each vehicle's home (EKF origin) a few hundred metres off (the vehicle host's)
    sensor: str = "autopilot"  # the vehicle host's sensor: "component" = a separate board without SIGSEQ
    robot_sensor: SensorSource | None = None  # how robots read it; None: sim (SIGSEQ) or, for "component", mavlink
    announce: bool = False  # where to attach (ports, session file) on stdout's first lines; else on stderr
    signing: bool = True  # MAVLink 2 signing on every link (robots, vehicles, ground station)
    signing_key: Path | None = None  # the swarm's key file; None: a new one in the run folder
    zenoh_auth: bool = True  # Zenoh users and passwords (one per robot, one for the ground station) and the ACL
    # One part of a swarm spread over several hosts (simulated_vehicles/parts.py): this host's share,
    # the swarm's secrets directory (swarmctl secrets), this host's router and the routers it meshes with.
    part: PartSpec | None = None
    secrets: Path | None = None
    router_name: str | None = None
    router_listen: tuple[str, ...] = ()
    router_connect: tuple[str, ...] = ()
    fork_robots: bool = True  # robots forked from a preloaded server (robot_forks); False: one interpreter each


@dataclass(frozen=True)
class RunLayout:
    root: Path

    @property
    def robots(self) -> Path:
        return self.root / "robots"

    @property
    def world(self) -> Path:
        return self.root / "world"

    @property
    def robot_file(self) -> Path:
        return self.robots / "robot.toml"

    @property
    def scenario_file(self) -> Path:
        return self.world / "scenario.toml"

    @property
    def truth_file(self) -> Path:
        return self.world / "truth.jsonl"

    @property
    def signing_key_file(self) -> Path:
        return self.root / "signing.key"

    @property
    def zenoh(self) -> Path:
        """Zenoh credentials (0600): the router's users and dictionary, one file per robot and the GCS's."""
        return self.root / "zenoh"

    def credentials(self, user: str) -> Path:
        return self.zenoh / f"{user}.toml"

    @property
    def session_file(self) -> Path:
        return self.root / session_schema.SESSION_FILE

    def robot_log(self, robot_id: int) -> Path:
        return self.robots / f"robot_{robot_id}.jsonl"


class TruthFollower:
    """Follows the vehicle host's ground-truth file as it grows."""

    def __init__(self, path: Path):
        self.path = path
        self._fh: IO[str] | None = None
        self._buf = ""
        self.header: truth_schema.TruthHeader | None = None
        self.samples: dict[int, truth_schema.TruthSample] = {}
        self.last_seq = -1

    def poll(self) -> None:
        if self._fh is None:
            if not self.path.exists():
                return
            self._fh = open(self.path, encoding="utf-8")
        self._buf += self._fh.read()
        *lines, self._buf = self._buf.split("\n")
        for line in lines:
            if not line:
                continue
            rec = truth_schema.decode_line(line)
            if isinstance(rec, truth_schema.TruthHeader):
                self.header = rec
            else:
                self.samples[rec.seq] = rec
                self.last_seq = max(self.last_seq, rec.seq)

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()


class Referee:
    """Watches the swarm's state messages and scores capture claims against the truth."""

    def __init__(self, n_targets: int, capture_m: float):
        self.n_targets = n_targets
        self.book = CaptureBook.empty(1, n_targets, capture_m)
        self.start_seq: int | None = None
        self.pending: list[tuple[int, int, int]] = []  # (seq, robot, target) claims awaiting their truth sample
        # Where each robot said it was at a step, against where the truth had it at that step's sample:
        # robots agree on one swarm frame whatever their vehicles' homes (max and sum of errors, count).
        self.positions: list[tuple[int, int, float, float]] = []  # (seq, robot, x, y) awaiting the truth
        self.position_error_max_m = 0.0
        self.position_error_sum_m = 0.0
        self.position_checks = 0
        self.latest_step: dict[int, int] = {}
        self.messages = 0
        self.bad_messages = 0

    def on_message(self, key: str, payload: bytes) -> None:
        try:
            rec = decode(payload, self.n_targets)
        except BadMessage:
            self.bad_messages += 1
            return
        if robot_id_in(key) != rec.robot_id:  # a message speaking for another robot is not its claim
            self.bad_messages += 1
            return
        self.messages += 1
        if not rec.sensed:  # a hello (sent before the robot's first step) starts nothing
            return
        self.latest_step[rec.robot_id] = max(rec.step, self.latest_step.get(rec.robot_id, rec.step))
        self.start_seq = rec.step if self.start_seq is None else min(self.start_seq, rec.step)
        self.positions.append((rec.step, rec.robot_id, rec.pos_m[0], rec.pos_m[1]))
        if rec.mode == SearchMode.CAPTURE and rec.target is not None:
            self.pending.append((rec.step, rec.robot_id, rec.target))

    def check(self, truth: TruthFollower) -> None:
        waiting = []
        for seq, rid, tgt in self.pending:
            sample = truth.samples.get(seq)
            if sample is None:
                waiting.append((seq, rid, tgt))
            else:
                self.book.judge(0, tgt, seq, sample.target_distance_m[rid][tgt])
        self.pending = waiting
        later = []
        for seq, rid, x, y in self.positions:
            sample = truth.samples.get(seq)
            if sample is None:
                if seq > truth.last_seq:
                    later.append((seq, rid, x, y))
                continue  # a step the truth never sampled (the host's first moments): nothing to compare
            tx, ty = sample.pos_m[rid][0], sample.pos_m[rid][1]
            err = math.hypot(x - tx, y - ty)
            self.position_error_max_m = max(self.position_error_max_m, err)
            self.position_error_sum_m += err
            self.position_checks += 1
        self.positions = later

    @property
    def captured(self) -> int:
        return int(self.book.captured[0].sum())


def _child_env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def _check_tcp_free(port: int, what: str = "the Zenoh router") -> None:
    s = socket.socket()
    # as the servers bind: a port left in TIME_WAIT by the last run is free; one with a listener is not
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        s.bind(("127.0.0.1", port))
    except OSError as exc:
        raise ConfigError(f"TCP port {port} for {what} is not available: {exc.strerror}") from None
    finally:
        s.close()


def _check_udp_free(base: int, count: int) -> None:
    for k in range(count):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind(("127.0.0.1", base + k))
        except OSError as exc:
            what = f"vehicle {k}" if k < count - 1 else "the ground-station port"
            raise ConfigError(f"UDP port {base + k} for {what} is not available: {exc.strerror}") from None
        finally:
            s.close()


def _spawn(argv: list[str], out: Path | None) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, "-m", *argv],
        stdout=open(out, "w") if out is not None else None,  # the child writes it
        stderr=subprocess.STDOUT if out is not None else None,
        env=_child_env(),
        start_new_session=True,
    )


def _tcp_free(port: int) -> bool:
    try:
        _check_tcp_free(port)
    except ConfigError:
        return False
    return True


def _signing_key(opt: LaunchOptions, run: RunLayout) -> Path | None:
    """The key file every child reads (checked here, so a bad one is one line before anything starts)."""
    if not opt.signing:
        return None
    path = opt.signing_key or (run.signing_key_file if opt.secrets is None else opt.secrets / "signing.key")
    if opt.signing_key is None and opt.secrets is None and not path.exists():
        write_key_file(path)  # mode 0600 from its creation (a part's key is the swarm's: never made here)
    try:
        load_key_file(path)
    except SigningKeyError as exc:
        raise ConfigError(str(exc)) from None
    return path.resolve()


def _zenoh_security(opt: LaunchOptions, run: RunLayout, swarm: str, robots: int) -> RouterSecurity | None:
    """New users for this launch (a robot's file holds only its own password) and the router's ACL."""
    if not opt.zenoh_auth:
        return None
    users = {access.robot_user(i): credentials.new_password() for i in range(robots)}
    users[access.GCS_USER] = credentials.new_password()
    if run.zenoh.exists():  # a reused run folder: this launch's passwords replace the last one's
        for old in run.zenoh.glob("*"):
            old.unlink()
    for user, pw in users.items():
        credentials.write(run.credentials(user), {user: pw})
    dictionary = run.zenoh / "dictionary.txt"
    write_private(dictionary, access.dictionary_text(users))
    return RouterSecurity(dictionary, access.swarm_acl(swarm, list(users)))


def _check_part(sc: Scenario, opt: LaunchOptions) -> None:
    """A part of a multi-host swarm needs the swarm's secrets, its router's name, and real time."""
    if opt.secrets is None or opt.router_name is None:
        raise ConfigError("--part needs --secrets DIR and --router-name NAME (swarmctl secrets made them)")
    if not (opt.signing and opt.zenoh_auth):
        raise ConfigError("--part runs secured (the hosts share the secrets directory's key and users)")
    if opt.speedup != 1.0:  # every host's simulated UTC must agree with the others': real time
        raise ConfigError("--part runs at --speedup 1 (the hosts' clocks must agree on the swarm's steps)")
    try:
        sec = secrets_dir.load(opt.secrets)
    except secrets_dir.BadSecrets as exc:
        raise ConfigError(str(exc)) from None
    try:
        credentials.load(sec.users_file)  # the router's dictionary: checked now, one line if unusable
        assert opt.part is not None
        for i in range(opt.part.first, opt.part.first + opt.part.count):  # this host's robots only
            credentials.login(sec.credentials(access.robot_user(i)), access.robot_user(i))
    except access.BadCredentials as exc:
        raise ConfigError(str(exc)) from None
    if sec.robots != sc.world.robots:
        raise ConfigError(f"the secrets are for {sec.robots} robots, the scenario has {sc.world.robots}")
    if opt.router_name not in sec.routers:
        raise ConfigError(f"{opt.secrets} has no router {opt.router_name!r} (it has {', '.join(sec.routers)})")


def _prepare(sc: Scenario, opt: LaunchOptions) -> tuple[RunLayout, str, int, Path | None]:
    """Check the options, write the run folder's two sides, pick the ports: (run, endpoint, base port,
    signing key file)."""
    if not (opt.speedup > 0 and math.isfinite(opt.speedup)):
        raise ConfigError(f"--speedup must be a positive number, got {opt.speedup}")
    if opt.signing_key is not None and not opt.signing:
        raise ConfigError("--signing-key and --no-signing contradict each other")
    if opt.part is not None:
        _check_part(sc, opt)
    run = RunLayout(opt.run_dir)
    run.robots.mkdir(parents=True, exist_ok=True)
    run.world.mkdir(parents=True, exist_ok=True)
    run.scenario_file.write_text(scenario_text(sc), encoding="utf-8")
    sensor = opt.robot_sensor or (SensorSource.MAVLINK if opt.sensor == "component" else SensorSource.SIM)
    if sensor == SensorSource.SIM and opt.sensor == "component":
        raise ConfigError("robots cannot read a sensor board that sends no SIGSEQ as 'sim': use mavlink")
    runtime = dataclasses.replace(sc.runtime, sensor=sensor)
    run.robot_file.write_text(robot_file_text(sc.robot_config(), runtime), encoding="utf-8")
    run.truth_file.unlink(missing_ok=True)
    (run.world / "vehicles_stats.json").unlink(missing_ok=True)  # a reused run folder: not this run's
    key = _signing_key(opt, run)
    if opt.zenoh_port is not None:
        _check_tcp_free(opt.zenoh_port)
    if opt.dashboard and opt.web_map is not None:  # before anything flies: a map that cannot start is an error
        port = int(opt.web_map[1]) if opt.web_map[:1] == ("--port",) else WEB_DEFAULT_PORT
        if port:
            _check_tcp_free(port, "the ground station's live map (--web-port)")
    if opt.base_port is not None:
        _check_udp_free(opt.base_port, sc.world.robots + 1)  # the vehicles, then the ground-station port
    if opt.zenoh_port is not None:
        zport = opt.zenoh_port
    else:
        zport = ZENOH_DEFAULT_PORT if _tcp_free(ZENOH_DEFAULT_PORT) else free_tcp_port()
    try:
        # the vehicles, then the host's ground-station port right after them
        base = opt.base_port if opt.base_port is not None else free_udp_base(sc.world.robots + 1)
    except OSError as exc:
        raise ConfigError(str(exc)) from None
    return run, f"tcp/127.0.0.1:{zport}", base, key


class _Swarm:
    """The children of one launch (vehicle host, robots, ground station) and what watches them."""

    def __init__(self, sc: Scenario, opt: LaunchOptions, run: RunLayout, endpoint: str, base: int,
                 key: Path | None = None):  # fmt: skip
        self.sc, self.opt, self.run, self.endpoint, self.base = sc, opt, run, endpoint, base
        self.key = key
        self.key_args = [] if key is None else ["--signing-key", str(key)]
        self.part = opt.part
        self.secrets = None if opt.secrets is None else secrets_dir.load(opt.secrets)
        self.swarm = f"s{os.getpid()}" if self.secrets is None else self.secrets.swarm
        # this host's robots: all of them, or the part's block of ids
        self.first_id, self.n_local = (0, sc.world.robots) if self.part is None else (self.part.first, self.part.count)
        self.t0 = time.monotonic()
        self.tls: TlsFiles | None = None
        self.security: RouterSecurity | None
        if self.secrets is not None:
            assert opt.router_name is not None
            run.zenoh.mkdir(parents=True, exist_ok=True)
            (run.zenoh / "dictionary.txt").unlink(missing_ok=True)  # a reused run folder
            users = credentials.load(self.secrets.users_file)
            self.security = security_for(self.swarm, users, run.zenoh, own=access.router_user(opt.router_name))
            cert, tls_key = self.secrets.router_cert(opt.router_name)
            self.tls = TlsFiles(self.secrets.ca, cert, tls_key)
        else:
            self.security = _zenoh_security(opt, run, self.swarm, sc.world.robots)
        self.router = self._open_router(opt)
        self.monitor = Monitor(self.swarm, self.router)
        self.first_sysid = 1  # chosen when the session is registered (start)
        self.relay: Relay | None = None
        self.truth: Any = TruthFollower(run.truth_file)
        if self.part is not None:  # the whole swarm's truth, from every host's referee
            self.relay = Relay(self.router, keys.referee_truth_key(self.swarm, self.part.index),
                               keys.all_referee_truth(self.swarm))  # fmt: skip
            self.truth = MergedTruth(self.part, self.truth, sc.world.robot_radius_m, self.relay.publish,
                                     self.relay.drain)  # fmt: skip
        self.ref = Referee(sc.world.n_targets, sc.world.capture_gain)
        self.children: list[Child] = []  # the host first, then robots, then the GCS
        self.robots: list[Child] = []
        self.forks: RobotForks | None = None  # the robots' fork server (opt.fork_robots)
        self.startup_s: float | None = None  # wall s from the start to the first robot deciding
        self.all_deciding_s: float | None = None  # ... to every robot of the swarm deciding
        self.first_capture_s: float | None = None  # wall s from the start to the first confirmed capture
        self.registered: Path | None = None  # the session's copy in the registry, while the launch runs

    def _open_router(self, opt: LaunchOptions) -> Any:
        """The embedded router; if Zenoh's default port was taken meanwhile (another launch starting at
        the same moment), a free one instead; a port the user asked for is theirs or an error."""
        listen, connect = list(opt.router_listen), list(opt.router_connect)
        try:
            return open_router([self.endpoint, *listen], connect, security=self.security, tls=self.tls)
        except Exception as exc:  # zenoh.ZError: the endpoint cannot be listened on
            if opt.zenoh_port is not None or listen:
                raise LaunchError(f"cannot open the Zenoh router at {[self.endpoint, *listen]}: {exc}") from None
        self.endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
        try:
            return open_router([self.endpoint, *listen], connect, security=self.security, tls=self.tls)
        except Exception as exc:
            raise LaunchError(f"cannot open the Zenoh router at {self.endpoint}: {exc}") from None

    @property
    def gcs_port(self) -> int:
        return self.base + self.n_local

    def session(self, first_sysid: int) -> session_schema.Session:
        w = self.sc.world
        return session_schema.Session(
            pid=os.getpid(), started_unix=time.time(), swarm=self.swarm, zenoh=self.endpoint,
            mavlink=f"udpout:127.0.0.1:{self.gcs_port}",
            vehicles=[f"udp:127.0.0.1:{self.base + i}" for i in range(self.n_local)],
            streams=[f"udp:{h}:{p}" for h, p in self.opt.streams],
            origin=[w.origin_lat_deg, w.origin_lon_deg, w.origin_alt_m], area_m=[w.area_width_m, w.area_height_m],
            robots=self.n_local, run_dir=str(self.run.root), first_sysid=first_sysid,
            signing_key="" if self.key is None else str(self.key),
            zenoh_credentials="" if self.security is None else str(self._credentials(access.GCS_USER).resolve()),
            detect_range_m=w.detect_range_m, comm_range_m=self.sc.model.comm_range_m,
        )  # fmt: skip

    def _credentials(self, user: str) -> Path:
        return self.run.credentials(user) if self.secrets is None else self.secrets.credentials(user)

    def announce(self, s: session_schema.Session) -> None:
        n, out = self.n_local, sys.stdout if self.opt.announce else sys.stderr
        streams = ", ".join(s.streams) or "none"
        sysids = f"system ids {self.first_sysid}..{self.first_sysid + n - 1}"
        print(f"zenoh: {self.endpoint} (swarm {self.swarm})", file=out, flush=True)
        print(f"mavlink: vehicles udp:127.0.0.1:{self.base}..{self.base + n - 1} ({sysids}); ground-station port "
              f"{s.mavlink}; streaming to {streams}", file=out, flush=True)  # fmt: skip
        print(f"session: {self.run.session_file} (swarm-gcs attaches to the newest launch)", file=out, flush=True)
        signing = "off (--no-signing)" if self.key is None else f"MAVLink 2, key file {self.key}"
        users = (
            "off (--no-zenoh-auth)" if self.security is None else f"a user per robot and gcs, ACL; {self.run.zenoh}/"
        )
        print(f"signing: {signing}; zenoh auth: {users}", file=out, flush=True)

    def start(self) -> None:
        opt, run, n = self.opt, self.run, self.n_local
        if self.part is None:
            # Registered first, under the registry's lock: the system-id range is this launch's from now on.
            s, self.registered = sessions.register_new(n, self.session, MAX_VEHICLE_SYSTEM_ID)
        else:  # a part of a swarm: its system ids are the swarm's (robot id + 1)
            s = self.session(self.first_id + 1)
            self.registered = sessions.register(s)
        self.first_sysid = s.first_sysid
        run.session_file.write_text(s.to_json(), encoding="utf-8")
        gcs_args = [a for h, p in opt.streams for a in ("--gcs", f"udp:{h}:{p}")] or ["--no-gcs"]
        host = _spawn(
            ["simulated_vehicles.cli", "--count", str(n), "--base-port", str(self.base), "--world",
             str(run.scenario_file), "--seed", str(opt.seed), "--speedup", str(opt.speedup), "--truth",
             str(run.truth_file), "--stats", str(run.world / "vehicles_stats.json"), "--gcs-port", str(self.gcs_port),
             "--homes", opt.homes, "--sensor", opt.sensor, "--first-sysid", str(self.first_sysid),
             "--fleet-size", str(self.sc.world.robots), "--first-index", str(self.first_id),
             "--parent-pid", str(os.getpid()), *gcs_args, *self.key_args],
            run.world / "vehicles.out",
        )  # fmt: skip
        self.children.append(host)
        if opt.fork_robots:
            # Started now, its imports (~0.5 s) overlap the host's start-up instead of following it.
            # It lowers itself (ROBOT_NICE) before importing them, so on one core the host's start
            # comes first once the server's interpreter is up.
            self.forks = RobotForks(str(run.robots), _child_env(), nice=ROBOT_NICE)
        _wait_for(lambda: run.truth_file.exists() and run.truth_file.stat().st_size > 0, 30.0, host, "vehicle host")
        self.announce(s)  # on stdout, or on stderr when stdout is kept for --json
        # The robots' random streams get a key of their own: the episode seed also places random
        # targets, and a robot that knew it could re-derive them. Kept with the world, for the record.
        robot_seed = secrets.randbits(63)
        (run.world / "seeds.json").write_text(json.dumps({"world": opt.seed, "robots": robot_seed}) + "\n")
        for i in range(n):  # each one in `children` as soon as it runs: a failure later still stops it
            robot = self._start_robot(i, robot_seed)
            self.robots.append(robot)
            self.children.append(robot)
        if opt.dashboard:
            self.children.append(
                _spawn(
                    [
                        "gcs.cli",
                        "--session",
                        str(run.session_file),
                        "--plot",
                        str(run.root / "gcs_map.png"),
                        "--parent-pid",
                        str(os.getpid()),
                        *(() if opt.web_map is None else ("--web", *opt.web_map)),
                    ],
                    None,
                )  # fmt: skip
            )

    def _start_robot(self, i: int, robot_seed: int) -> Child:
        """Robot `first_id + i`: forked from the preloaded server (robot_forks), or its own interpreter."""
        run = self.run
        rid = self.first_id + i
        login = [] if self.security is None else ["--zenoh-credentials", str(self._credentials(access.robot_user(rid)))]
        argv = ["--id", str(rid), "--vehicle", f"udpout:127.0.0.1:{self.base + i}", "--zenoh", self.endpoint,
                "--config", str(run.robot_file), "--swarm", self.swarm, "--log-dir", str(run.robots),
                "--seed", str(robot_seed), "--sysid", str(self.first_sysid + i), *self.key_args, *login]  # fmt: skip
        out = run.robots / f"robot_{rid}.out"
        if self.forks is not None:
            try:
                return self.forks.start(argv, out)
            except ForkServerError as exc:
                raise LaunchError(str(exc)) from None
        return _spawn(["swarmctl.cli", "robot", *argv, "--parent-pid", str(os.getpid())], out)

    def supervise(self) -> None:
        """Referee until every target is captured, T steps have passed, or nobody is left to search."""
        from tqdm import tqdm

        sc, ref, truth, n = self.sc, self.ref, self.truth, self.sc.world.robots
        # the ground station takes the terminal: the progress bar steps aside
        bar = tqdm(total=sc.world.n_targets, unit="target", desc="launch", dynamic_ncols=True,
                   disable=not self.opt.progress or self.opt.dashboard)  # fmt: skip
        last_bar = 0.0
        try:
            while True:
                for key, payload in self.monitor.drain():
                    ref.on_message(key, payload)
                truth.poll()
                ref.check(truth)
                if ref.start_seq is not None and self.startup_s is None:
                    self.startup_s = time.monotonic() - self.t0
                if self.all_deciding_s is None and len(ref.latest_step) >= n:
                    self.all_deciding_s = time.monotonic() - self.t0
                if ref.captured and self.first_capture_s is None:
                    self.first_capture_s = time.monotonic() - self.t0
                if time.monotonic() - last_bar > 0.5:
                    bar.n = ref.captured
                    step = (truth.last_seq - ref.start_seq) if ref.start_seq is not None else 0
                    bar.set_postfix_str(f"step {max(step, 0)}, {len(ref.latest_step)}/{n} robots deciding", False)
                    bar.refresh()
                    last_bar = time.monotonic()
                if self._finished():
                    return
                time.sleep(0.02)
        finally:
            bar.close()

    def _finished(self) -> bool:
        ref, run = self.ref, self.run
        if ref.captured == self.sc.world.n_targets:
            return True
        if ref.start_seq is not None and self.truth.last_seq - ref.start_seq >= self.sc.world.max_steps:
            return True
        if self.children[0].poll() is not None:
            raise LaunchError(f"the vehicle host exited early (see {run.world / 'vehicles.out'})")
        if all(c.poll() is not None for c in self.robots):
            if ref.start_seq is None:
                raise LaunchError(f"every robot exited before the search started (see {run.robots}/robot_0.out)")
            return True  # nobody left to search: report what was achieved
        if ref.start_seq is None and time.monotonic() - self.t0 > START_TIMEOUT_S:
            raise LaunchError(f"no robot started searching within {START_TIMEOUT_S:.0f} s (see {run.root})")
        return False

    def shut_down(self) -> None:
        if self.registered is not None:
            self.registered.unlink(missing_ok=True)
        _stop_all(self.children)
        if self.forks is not None:
            self.forks.close()
        self.truth.poll()
        self.ref.check(self.truth)
        self.monitor.close()
        if self.relay is not None:
            self.relay.close()
        self.router.close()
        self.truth.close()


def launch(sc: Scenario, opt: LaunchOptions) -> dict[str, Any]:
    """Run one swarm against simulated vehicles; the summary `simulate --json` prints, plus launch's own."""
    run, endpoint, base, key = _prepare(sc, opt)
    swarm = _Swarm(sc, opt, run, endpoint, base, key)
    interrupted = False
    try:
        swarm.start()
        swarm.supervise()
    except KeyboardInterrupt:
        interrupted = True
    finally:
        swarm.shut_down()
    wall = time.monotonic() - swarm.t0
    out = summarise(sc, swarm.ref, swarm.truth)
    out.update(seed=opt.seed, wall_s=round(wall, 2), interrupted=interrupted,
               startup_s=None if swarm.startup_s is None else round(swarm.startup_s, 2),
               all_deciding_s=None if swarm.all_deciding_s is None else round(swarm.all_deciding_s, 2),
               first_capture_s=None if swarm.first_capture_s is None else round(swarm.first_capture_s, 2))  # fmt: skip
    # each robot's last stop record: a reused --log-dir keeps earlier runs' records before it
    last = [
        next((e for e in reversed(read_log(f)) if e.event == LogEvent.STOP), None)
        for f in run.robots.glob("robot_*.jsonl")
    ]
    stops = [e for e in last if e is not None]  # a killed robot writes none
    out.update(robots_missed_samples=sum(int(e.fields.get("missed_samples", 0)) for e in stops),
               robots_late_holds=sum(int(e.fields.get("late_holds", 0)) for e in stops),
               robots_cpu_ms_per_step=_cpu_ms_per_step(stops))  # fmt: skip
    try:  # the vehicle host's own counters: did it keep its ticks on time?
        host = json.loads((run.world / "vehicles_stats.json").read_text())
        out.update(vehicle_ticks=host["ticks"], vehicle_late_ticks=host["late_ticks"],
                   vehicle_guided_timeouts=host.get("guided_timeouts"))  # fmt: skip
    except (OSError, ValueError, KeyError):
        out.update(vehicle_ticks=None, vehicle_late_ticks=None, vehicle_guided_timeouts=None)
    if isinstance(swarm.truth, MergedTruth):  # a part: what the referee saw between hosts
        d = swarm.truth.min_cross_distance_m
        out.update(cross_host_min_distance_m=round(d, 2) if math.isfinite(d) else None,
                   bad_truth_relays=swarm.truth.bad_relays)  # fmt: skip
    return out


def _cpu_ms_per_step(stops: list[LogRecord]) -> float | None:
    """All the robots' CPU (user and system, all threads, from each robot's run's start) over all the
    steps they decided; take-off and landing included, so it depends on how long the mission is (None
    without a step, or when a stop record has no cpu_s)."""
    steps = sum(int(e.fields.get("steps", 0)) for e in stops)
    if steps == 0 or not all("cpu_s" in e.fields for e in stops):
        return None
    return round(1000 * sum(float(e.fields["cpu_s"]) for e in stops) / steps, 2)


def _wait_for(cond: Callable[[], bool], timeout_s: float, proc: subprocess.Popen[bytes], what: str) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return
        if proc.poll() is not None:
            raise LaunchError(f"the {what} exited with status {proc.returncode} before it was ready")
        time.sleep(0.02)
    raise LaunchError(f"the {what} was not ready within {timeout_s:.0f} s")


def _signal(c: Child, sig: signal.Signals) -> None:
    """To the child's process group where it leads one (the vehicle host, a robot started with its own
    interpreter), else to the child alone (a robot forked by the server, which leads their group)."""
    try:
        os.killpg(c.pid, sig)
    except (ProcessLookupError, PermissionError):
        try:
            os.kill(c.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass


def _stop_all(children: list[Child]) -> None:
    """SIGINT robots first (they command a landing), then the vehicles; SIGKILL what lingers."""
    robots, host = children[1:], children[:1]
    for group in (robots, host):
        for c in group:
            if c.poll() is None:
                _signal(c, signal.SIGINT)
        end = time.monotonic() + STOP_GRACE_S / 2
        for c in group:
            try:
                c.wait(timeout=max(0.0, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                _signal(c, signal.SIGKILL)
                c.wait()


def summarise(sc: Scenario, ref: Referee, truth: TruthFollower) -> dict[str, Any]:
    """The episode's summary from the referee and the truth file: the fields `simulate --json` has, and
    the contacts by kind with the step of the first (what a contact's inquiry starts from)."""
    start = ref.start_seq
    caps = [None if (c is None or start is None) else c - start for c in ref.book.capture_steps(0)]
    done = all(c is not None for c in caps)
    seqs = sorted(s for s in truth.samples if start is not None and s >= start)
    confirmed = [c for c in ref.book.capture_steps(0) if c is not None]
    end_seq = max(confirmed) if done else (seqs[-1] if seqs else 0)
    seqs = [s for s in seqs if s <= end_seq]
    first = next((s - start for s in seqs if start is not None and truth.samples[s].detected_by_anyone()), None)
    n = sc.world.robots
    path = np.zeros(n)
    for a, b in zip(seqs, seqs[1:], strict=False):
        pa = np.array(truth.samples[a].pos_m)[:, :2]
        pb = np.array(truth.samples[b].pos_m)[:, :2]
        path += np.hypot(*(pb - pa).T)
    last = truth.samples[seqs[-1]] if seqs else None
    # the first sample that counted a contact, in steps from the release (negative: while taking off)
    touched = next((s for s in sorted(truth.samples) if s <= end_seq and truth.samples[s].robot_contacts
                    + truth.samples[s].target_contacts > 0), None)  # fmt: skip
    return {
        "completed": bool(done),
        "steps": int(end_seq - start) if start is not None else 0,
        "first_detection_step": first,
        "capture_steps": caps,
        "targets_total": sc.world.n_targets,
        "targets_captured": sum(c is not None for c in caps),
        "path_length_mean": float(path.mean()),
        "collisions": 0 if last is None else last.robot_contacts + last.target_contacts,
        "robot_contacts": 0 if last is None else last.robot_contacts,
        "target_contacts": 0 if last is None else last.target_contacts,
        "first_contact_step": None if touched is None or start is None else touched - start,
        "robots": n,
        "false_captures": int(ref.book.false_captures[0]),
        "messages_seen": ref.messages,
        "position_error_max_m": round(ref.position_error_max_m, 3),
        "position_error_mean_m": round(ref.position_error_sum_m / max(ref.position_checks, 1), 3),
        "bad_messages": ref.bad_messages,
        "roaming": str(sc.model.roaming),
        "search": str(sc.model.search),
    }
