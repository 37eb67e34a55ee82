"""The vehicle host: N simulated ArduCopter vehicles over one shared world, each its own MAVLink 2
endpoint, plus a copy of every stream to a ground-station endpoint.

* Vehicle k (from 0) has system id k + 1 and listens on UDP 127.0.0.1:(base_port + k). It streams to
  every address that has sent it a valid MAVLink frame (as ArduPilot SITL's serial-over-UDP does).
* Every message a vehicle sends is also sent to each GCS endpoint (default udp:127.0.0.1:14550, as
  SITL streams; several, or none) from one shared socket on its own port (`gcs_port`), vehicles told
  apart by system id, as a multi-vehicle telemetry radio gives. Any tool that sends a frame to that
  port (swarm-gcs attaching to a launch, MAVProxy --master=udpout:...) is streamed to from then on;
  what a GCS sends is dispatched by target system.
* Homes: by default every vehicle's home (EKF origin: LOCAL_POSITION_NED, HOME_POSITION, RTL) is
  where it stands at boot; `homes="own"` puts each a few hundred metres away, as a real fleet's would
  be (booted elsewhere, carried to the release point), which robots must not be fooled by.
* UTC (SYSTEM_TIME, once the GPS has its fix) is `utc_start_s` + simulation time; sensor samples are
  numbered with the swarm's step numbers on it (swarmctl.protocol.sensor).
* One loop on a simulation clock: drain sockets, tick every autopilot, fly the world one physics tick
  (20 Hz by default), sample the signal sensor once per control step, send due streams. `speedup`
  scales simulation time against wall time; ticks that start late are counted.
* The signal sensor (Eq. 1 from the world, nothing beyond Rmax) is reported with standard messages,
  so unmodified tools can graph it. sensor="autopilot": the autopilot sends one NAMED_VALUE_FLOAT
  "SIG<k>" per detected frequency k, then NAMED_VALUE_INT "SIGSEQ" = the sample number, all with the
  same time_boot_ms. sensor="component": a separate sensor board (component 158, its own heartbeat)
  sends "SIG<k>" for every frequency (0 = nothing detected) and no SIGSEQ, as a real one would.
* Signing (`signing_key`, as a key provisioned into each autopilot before flight): every frame out is
  MAVLink 2 signed, and a frame in is taken only if correctly signed and fresh (swarmctl's
  FrameGuard, signature first); unsigned, wrong-key, replayed, time-reversed and MAVLink 1 frames are
  counted per vehicle and dropped. Telemetry still reaches every listener (signing authenticates,
  it does not encrypt). SETUP_SIGNING is taken only from an already trusted path, while disarmed:
  signed with the current key, or, by a vehicle with no key yet, from its own port on loopback (what
  ArduPilot's USB port is to a flight controller). An all-zero key turns signing off.
* Ground truth (true positions, contacts, what each vehicle sensed) is written as JSON lines.
"""

from __future__ import annotations

import dataclasses
import gc
import math
import select
import socket
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from swarmctl.config import WorldConfig
from swarmctl.geo import Home
from swarmctl.protocol.mavlink import AUTOPILOT_COMPONENT, GCS_UDP_PORT, MAX_VEHICLE_SYSTEM_ID, time_boot_ms
from swarmctl.protocol.sensor import STEP_EPOCH_UNIX_S, signal_name, step_of
from swarmctl.protocol.truth import TruthHeader, TruthSample
from swarmctl.runtime.mavlink_frames import next_frame, parse_datagram
from swarmctl.runtime.mavlink_signing import FrameGuard, advance_clock, sign_outgoing

from .autopilot import Autopilot
from .fleet import HOMES, SENSORS
from .lateness import LagMeter, LagSplit, SchedStat
from .outbox import Outbox
from .streams import VehicleStreams
from .world import World, initial_conditions

DEFAULT_BASE_PORT = GCS_UDP_PORT + 10  # vehicle k on base + k, clear of the GCS port
DEFAULT_GCS = ("127.0.0.1", GCS_UDP_PORT)
PHYSICS_HZ = 20.0  # >= 10 Hz inside a control step (§2.5 "segments")
MAX_PEERS = 4
MAX_GCS_PEERS = 8  # tools attached to the ground-station port at once
GCS_PEER_TIMEOUT_S = 10.0  # wall s: a tool silent this long (swarm-gcs heartbeats every second) is dropped
SENSOR_COMPONENT = 158  # MAV_COMP_ID_PERIPHERAL: the signal sensor board in sensor="component"
GCS_LINK = "gcs"  # the ground-station socket's streams, as one link (per-link stream settings)
HOME_OFFSET_M = (200.0, 400.0)  # homes="own": each vehicle's home this far from where it stands
RECV_BUDGET_PER_TICK = 512  # datagrams read per socket per tick before physics gets its turn


class HostError(RuntimeError):
    """Misuse of the host (busy port, bad arguments): one clear line for the user."""


@dataclass
class HostStats(LagSplit):  # and the late ticks' time behind schedule, by where it went (lateness.py)
    ticks: int = 0
    late_ticks: int = 0
    sent: int = 0  # datagrams (each a loop pass's frames for one address: outbox.py)
    send_errors: int = 0  # datagrams sendto failed on (a full buffer, no route, EPERM): dropped
    received: int = 0
    max_lag_s: float = 0.0
    lag_split_known: bool = False  # whether the late_* split is kept (Linux, with schedstat)


@dataclass
class SimVehicle:
    index: int
    ap: Autopilot
    sock: socket.socket
    encoder: Any
    peers: dict[tuple[str, int], float] = field(default_factory=dict)
    sensor_encoder: Any = None  # the sensor board's, in sensor="component"
    guard: FrameGuard | None = None  # signing on: every frame in is checked
    signing_retired: dict[str, int] = field(default_factory=dict)  # counts of guards replaced by SETUP_SIGNING

    @property
    def sysid(self) -> int:
        return self.ap.sysid


def _signed(m: Any) -> bool:
    buf = m.get_msgbuf()
    return len(buf) > 2 and buf[0] == mav.PROTOCOL_MARKER_V2 and bool(buf[2] & mav.MAVLINK_IFLAG_SIGNED)


def _loopback(addr: tuple[str, int] | str) -> bool:
    return isinstance(addr, tuple) and addr[0].startswith("127.")


class VehicleHost:
    def __init__(
        self,
        cfg: WorldConfig,
        count: int,
        *,
        base_port: int = DEFAULT_BASE_PORT,
        seed: int = 1,
        speedup: float = 1.0,
        gcs: Sequence[tuple[str, int]] = (DEFAULT_GCS,),
        truth_path: Path | None = None,
        home: Home | None = None,
        bind_host: str = "127.0.0.1",
        physics_hz: float = PHYSICS_HZ,
        first_sysid: int = 1,
        gcs_port: int = 0,
        homes: str = "shared",
        sensor: str = "autopilot",
        utc_start_s: float | None = None,
        signing_key: bytes | None = None,
        fleet_size: int | None = None,
        first_index: int = 0,
    ):
        """`home` is where the world's origin lies on Earth (default: the scenario's origin);
        `gcs_port` the ground-station socket's port (0: any free one); `utc_start_s` the UTC of
        simulation time 0 (default: now, on a step boundary); `signing_key` the swarm's MAVLink 2
        signing secret (None: unsigned); `fleet_size` and `first_index`: these vehicles are robots
        first_index .. first_index + count - 1 of a swarm of fleet_size spread over several hosts
        (released where that swarm's robots are; default: the whole swarm)."""
        top = MAX_VEHICLE_SYSTEM_ID
        if count < 1 or count > top:
            raise HostError(f"--count must be 1..{top} (MAVLink system ids), got {count}")
        if not 1 <= first_sysid <= top + 1 - count:
            raise HostError(f"--first-sysid {first_sysid} leaves no room for {count} system ids (1..{top})")
        self.first_sysid = first_sysid
        if not (speedup > 0 and math.isfinite(speedup)):
            raise HostError(f"--speedup must be a positive number, got {speedup}")
        if not 1 <= base_port <= 65535 - count:
            raise HostError(f"--base-port {base_port} leaves no room for {count} vehicles")
        fleet = count if fleet_size is None else fleet_size
        if not 0 <= first_index <= fleet - count:
            raise HostError(f"vehicles {first_index}..{first_index + count - 1} are not in a fleet of {fleet}")
        self.cfg = dataclasses.replace(cfg, robots=count)
        self.fleet_size, self.first_index = fleet, first_index
        self.count, self.base_port, self.seed, self.speedup = count, base_port, seed, speedup
        if homes not in HOMES:
            raise HostError(f"--homes must be one of {', '.join(HOMES)}, got {homes!r}")
        if sensor not in SENSORS:
            raise HostError(f"--sensor must be one of {', '.join(SENSORS)}, got {sensor!r}")
        if not 0 <= gcs_port <= 65535:
            raise HostError(f"--gcs-port must be 0..65535, got {gcs_port}")
        self.gcs, self.bind_host = list(gcs), bind_host
        self.home = home if home is not None else cfg.origin
        self.gcs_port, self.homes, self.sensor = gcs_port, homes, sensor
        self.signing_key = signing_key
        step_s = cfg.step_s
        if utc_start_s is None:  # now, on a step boundary: samples then fall on the swarm's steps
            utc_start_s = STEP_EPOCH_UNIX_S + math.ceil((time.time() - STEP_EPOCH_UNIX_S) / step_s) * step_s
        self.utc_start_s = utc_start_s
        self.tick_s = 1.0 / physics_hz
        self.sim_s = 0.0
        self.stats = HostStats()
        whole = initial_conditions(dataclasses.replace(cfg, robots=fleet), seed)  # the swarm's release
        part = slice(first_index, first_index + count)
        self.ic = type(whole)(whole.robot_pos_m[part], whole.robot_vel_mps[part], whole.target_pos_m)
        ic0 = type(self.ic)(self.ic.robot_pos_m, np.zeros_like(self.ic.robot_vel_mps), self.ic.target_pos_m)
        # vehicles start at rest on the ground; one world, in numpy (flight_numpy: no numba to load)
        self.world = World(self.cfg, [seed], [ic0], compiled=False)
        self.sensor_seq = step_of(utc_start_s - STEP_EPOCH_UNIX_S, step_s)  # the swarm's step numbers
        self.first_sensor_seq = self.sensor_seq
        self.next_sensor_s = 0.0
        self.vehicles: list[SimVehicle] = []
        self.gcs_sock: socket.socket | None = None
        self.gcs_peers: dict[tuple[str, int], float] = {}
        self.gcs_proven: set[tuple[str, int]] = set()  # ground stations that sent a correctly signed frame
        self.gcs_guard: FrameGuard | None = None if signing_key is None else FrameGuard(signing_key)
        self._truth: IO[str] | None = None
        self._by_fd: dict[int, SimVehicle] = {}
        self._outbox = Outbox()  # what this pass of the loop sends, one datagram per address
        self._truth_path = truth_path
        self._stop_asked = False  # by stop(), from a signal handler or another thread; the loop takes it

    # ------------------------------------------------------------ setup / teardown
    def open(self) -> None:
        try:
            for k in range(self.count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
                try:
                    s.bind((self.bind_host, self.base_port + k))
                except OSError as exc:
                    s.close()
                    raise HostError(
                        f"UDP port {self.base_port + k} on {self.bind_host} is not available: {exc.strerror}"
                    ) from None
                s.setblocking(False)
                x, y = (float(v) for v in self.ic.robot_pos_m[k])
                sysid = self.first_sysid + k  # consecutive ids from the first (several hosts: several ranges)
                streams = VehicleStreams(self.world, k, self.home, lambda: self.sim_s, self.utc_start_s).table()
                hx, hy = self._home_of(self.first_index + k, x, y)
                ap = Autopilot(sysid=sysid, home=self.home, home_x_m=hx, home_y_m=hy, streams=streams)
                veh = SimVehicle(k, ap, s, mav.MAVLink(None, srcSystem=sysid, srcComponent=AUTOPILOT_COMPONENT))
                if self.sensor == "component":
                    veh.sensor_encoder = mav.MAVLink(None, srcSystem=sysid, srcComponent=SENSOR_COMPONENT)
                    ap.set_interval(mav.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, None)  # the autopilot reports none
                if self.signing_key is not None:
                    self._set_key(veh, self.signing_key)
                self.vehicles.append(veh)
            g = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                g.bind((self.bind_host, self.gcs_port))
            except OSError as exc:
                g.close()
                raise HostError(f"UDP port {self.gcs_port} (ground station) is not available: {exc.strerror}") from None
            g.setblocking(False)
            self.gcs_sock = g
            self.gcs_port = g.getsockname()[1]
        except BaseException:
            self.close()
            raise
        self._by_fd = {v.sock.fileno(): v for v in self.vehicles}
        self._indices = np.array([v.index for v in self.vehicles], dtype=np.intp)
        if self._truth_path is not None:
            self._truth = open(self._truth_path, "w", encoding="utf-8")
            self._write_truth(
                TruthHeader(
                    targets_m=self.ic.target_pos_m.tolist(),
                    start_m=self.ic.robot_pos_m.tolist(),
                    seed=self.seed,
                    area_m=[self.cfg.area_width_m, self.cfg.area_height_m],
                    detect_range_m=self.cfg.detect_range_m,
                    signal_power=self.cfg.signal_power,
                    home=[self.home.lat_deg, self.home.lon_deg, self.home.alt_m],
                ).to_line()
            )

    def guided_timeouts(self) -> int:
        """Brakes on GUID_TIMEOUT over every vehicle: robots that fell behind (or died) mid-flight."""
        return sum(v.ap.counters.guided_timeouts for v in self.vehicles)

    def close(self) -> None:
        self._send_out()  # (run() sends at the end of every pass: nothing is queued unless it raised)
        for v in self.vehicles:
            v.sock.close()
        self.vehicles = []
        if self.gcs_sock is not None:
            self.gcs_sock.close()
            self.gcs_sock = None
        if self._truth is not None:
            self._truth.close()
            self._truth = None

    def _home_of(self, k: int, x: float, y: float) -> tuple[float, float]:
        """Vehicle k's home in world metres: where it stands, or (homes="own") a few hundred metres off
        it, into the area (a fixed pattern: the same vehicles get the same homes every run)."""
        if self.homes == "shared":
            return x, y
        r = HOME_OFFSET_M[0] + (HOME_OFFSET_M[1] - HOME_OFFSET_M[0]) * ((k * 0.618034) % 1.0)
        a = (0.5 * math.pi) * ((k * 0.381966 + 0.1) % 1.0)
        return x + r * math.cos(a), y + r * math.sin(a)

    def endpoints(self) -> list[str]:
        return [
            f"vehicle {v.index} (sysid {v.sysid}): udp:{self.bind_host}:{self.base_port + v.index}"
            for v in self.vehicles
        ]

    # ------------------------------------------------------------ the loop
    def stop(self) -> None:
        """End run() at its loop's next pass. A stop asked before run() starts is kept: run() then
        returns at its first pass. Each stop ends one run(); a later run() goes on from there."""
        self._stop_asked = True

    def run(self, duration_sim_s: float | None = None) -> None:
        """Run until stop() (or for a stretch of simulation time)."""
        period = self.tick_s / self.speedup
        # What start-up built (dialect classes, sockets, the world) stays: the collector's full passes
        # over it were the ticks' longest pauses (several ms: a late tick at speed-up 20).
        gc.collect()
        gc.freeze()
        if self.speedup == 1.0 and self.sim_s == 0.0:
            # real time: the vehicles' UTC is the real one (as a GPS gives), so hosts on several machines
            # sample on the same steps. Start the clock at utc_start_s (at most a step from now).
            delay = self.utc_start_s - time.time()
            if 0.0 < delay <= self.cfg.step_s:
                time.sleep(delay)
        next_wall = time.monotonic()
        end = None if duration_sim_s is None else self.sim_s + duration_sim_s
        socks = [v.sock for v in self.vehicles] + ([self.gcs_sock] if self.gcs_sock else [])
        stat = SchedStat.open()  # this thread's counters: where the time behind schedule went
        meter = LagMeter(None if stat is None else stat.read, self.stats)
        self.stats.lag_split_known = meter.available
        try:
            self._loop(period, next_wall, end, socks, meter)
        finally:
            self.stats.lag_split_known = meter.available
            if stat is not None:
                stat.close()

    def _loop(self, period: float, next_wall: float, end: float | None, socks: list[socket.socket],
              meter: LagMeter) -> None:  # fmt: skip
        while end is None or self.sim_s < end - 1e-9:
            if self._stop_asked:  # taken here, where the loop sees it: no stop is lost, none outlives its run
                self._stop_asked = False
                return
            now = time.monotonic()
            meter.mark(now, next_wall)
            if now < next_wall:
                readable, _, _ = select.select(socks, [], [], next_wall - now)
                meter.mark(time.monotonic(), next_wall, after_wait=True)
                for s in readable:
                    self._drain(s)
                self._send_out()
                continue
            lag = now - next_wall
            self.stats.max_lag_s = max(self.stats.max_lag_s, lag)
            if lag > period:
                self.stats.late_ticks += 1
                meter.late(next_wall, now)  # into self.stats
            for s in socks:
                self._drain(s)
            self.tick()
            self._send_out()
            next_wall += period
            if now - next_wall > 10 * period:  # hopelessly behind (debugger, suspend): do not sprint
                next_wall = now

    def _drain(self, s: socket.socket) -> None:
        for _ in range(RECV_BUDGET_PER_TICK):
            try:
                data, addr = s.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # ICMP port unreachable from a vanished peer, etc.
                return
            self.stats.received += 1
            msgs = parse_datagram(data)
            if s is self.gcs_sock:
                self._from_gcs(msgs, addr)
            else:
                veh = self._by_fd[s.fileno()]
                self._from_peer(veh, msgs, addr)

    # ------------------------------------------------------------ signing
    def _set_key(self, veh: SimVehicle, key: bytes | None) -> None:
        """Sign with `key` from now on and take only frames signed with it (None: signing off)."""
        if veh.guard is not None:  # keep the old guard's counts in the vehicle's totals
            for k, n in veh.guard.counters.rejected.items():
                veh.signing_retired[k] = veh.signing_retired.get(k, 0) + n
            veh.signing_retired["accepted"] = veh.signing_retired.get("accepted", 0) + veh.guard.counters.accepted
        encoders = [e for e in (veh.encoder, veh.sensor_encoder) if e is not None]
        if key is None:
            veh.guard = None
            for e in encoders:
                e.signing.secret_key, e.signing.sign_outgoing = None, False
            return
        veh.guard = FrameGuard(key)
        for e in encoders:
            sign_outgoing(e, key)

    def signing_counts(self) -> dict[str, int]:
        """Frames taken and refused (by reason) over every vehicle, for the host's summary."""
        out: dict[str, int] = {}
        for v in self.vehicles:
            counts = dict(v.signing_retired)
            if v.guard is not None:
                counts["accepted"] = counts.get("accepted", 0) + v.guard.counters.accepted
                for k, n in v.guard.counters.rejected.items():
                    counts[k] = counts.get(k, 0) + n
            for k, n in counts.items():
                out[k] = out.get(k, 0) + n
        return out

    def _admit(self, veh: SimVehicle, m: Any, addr: tuple[str, int] | str) -> bool:
        """Whether vehicle `veh` takes frame `m` (decoded from the wire, not yet acted on)."""
        if m.get_type() == "BAD_DATA":
            return True  # the autopilot counts it
        ok = veh.guard is None or veh.guard.check(m.get_msgbuf()) is None
        if m.get_type() == "SETUP_SIGNING":
            self._setup_signing(veh, m, ok and (veh.guard is not None or _loopback(addr)))
            return False
        return ok

    def _setup_signing(self, veh: SimVehicle, m: Any, trusted: bool) -> None:
        if int(m.target_system) != veh.sysid:
            return
        if not trusted:
            veh.ap.text(mav.MAV_SEVERITY_WARNING, "Signing setup refused: untrusted link")
        elif veh.ap.armed:
            veh.ap.text(mav.MAV_SEVERITY_WARNING, "Signing setup refused: armed")  # as ArduPilot
        else:
            key = bytes(m.secret_key)
            self._set_key(veh, None if not any(key) else key)
            veh.ap.text(mav.MAV_SEVERITY_INFO, "Signing key set" if any(key) else "Signing disabled")
        self._flush(veh)

    def _from_peer(self, veh: SimVehicle, msgs: list[Any], addr: tuple[str, int]) -> None:
        good = False
        for m in msgs:
            if not self._admit(veh, m, addr):
                continue
            veh.ap.handle(m, self.sim_s, link=addr)
            # streamed to only once it proved itself: with signing on, by a signed frame (an unsigned
            # RADIO_STATUS is taken, but must not let a stranger push the robot off the peer list)
            good |= m.get_type() != "BAD_DATA" and (veh.guard is None or _signed(m))
        if good:
            veh.peers[addr] = self.sim_s
            if len(veh.peers) > MAX_PEERS:
                del veh.peers[min(veh.peers, key=veh.peers.__getitem__)]
        self._flush(veh)

    def _from_gcs(self, msgs: list[Any], addr: tuple[str, int]) -> None:
        if not any(m.get_type() != "BAD_DATA" for m in msgs):
            return  # a stranger's garbage does not subscribe it to the streams
        # Any MAVLink sender is streamed to (watching needs no key), but with signing on a ground station
        # that proved itself (a correctly signed, fresh frame) keeps its place: unproven senders take
        # only free places and are the first to go, so strangers cannot push swarm-gcs off the list.
        proven = self.gcs_guard is not None and any(
            m.get_type() != "BAD_DATA" and self.gcs_guard.check(m.get_msgbuf()) is None for m in msgs
        )
        if proven:
            self.gcs_proven.add(addr)
        self._add_gcs_peer(addr)
        for m in msgs:
            target = getattr(m, "target_system", None)
            if m.get_type() == "BAD_DATA" or target is None:
                continue  # the radio link carries no broadcast heartbeats into the failsafe
            for v in self.vehicles:
                if target in (0, v.sysid) and self._admit(v, m, GCS_LINK):
                    v.ap.handle(m, self.sim_s, link=GCS_LINK)
                    self._flush(v)

    # ------------------------------------------------------------ one physics tick
    def tick(self) -> None:
        dt = self.tick_s
        self.sim_s += dt
        self.stats.ticks += 1
        w = self.world
        cmd = np.zeros((1, self.count, 2))
        pos = w.pos_m[0].tolist()  # python floats once, not a numpy scalar per vehicle
        for v in self.vehicles:
            v.ap.tick(self.sim_s, dt)
            x, y = pos[v.index]
            cmd[0, v.index] = v.ap.horizontal_command(x, y)
        before = w.pos_m.copy()
        for v in self.vehicles:  # a robot parked on the ground is not touched by one flying over it
            w.alt_m[0, v.index] = v.ap.alt_m
            w.parked[0, v.index] = v.ap.landed_state == mav.MAV_LANDED_STATE_ON_GROUND and not v.ap.armed
        w.advance(cmd, dt_s=dt, segments=1)
        lo = self.cfg.robot_radius_m
        hi = np.array([self.cfg.area_width_m, self.cfg.area_height_m]) - lo
        idx = self._indices
        grounded = idx[[v.ap.landed_state == mav.MAV_LANDED_STATE_ON_GROUND for v in self.vehicles]]
        w.pos_m[0, grounded] = before[0, grounded]  # on the ground nothing slides
        w.vel_mps[0, grounded] = 0.0
        # held by the fence: at an edge with a command pointing out of the area (not sliding along it)
        p, c = w.pos_m[0, idx], cmd[0, idx]
        held = (((p <= lo + 1e-9) & (c < 0)) | ((p >= hi - 1e-9) & (c > 0))).any(axis=1).tolist()
        for v, h in zip(self.vehicles, held, strict=True):
            v.ap.set_fence_hold(h)
        if self.sim_s + 1e-9 >= self.next_sensor_s:
            self._sample_sensor()
            self._expire_gcs_peers()
            for v in self.vehicles:  # signing timestamps keep up with real time (receivers that join late)
                for e in (v.encoder, v.sensor_encoder):
                    if e is not None:
                        advance_clock(e, v.guard)
        for v in self.vehicles:
            v.ap.emit_due_streams(self.sim_s)
            self._flush(v)

    def _sample_sensor(self) -> None:
        w = self.world
        # The noise is drawn for the world's own step count (0 at the start, as the batch engine's),
        # not for the wire's UTC step number: the same seed then gives the same noise in both runtimes.
        readings = w.sense(self.sensor_seq - self.first_sensor_seq)[0]  # (N, M), NaN = not detected
        t_ms = time_boot_ms(self.sim_s)
        sensed = []
        for v in self.vehicles:
            row = readings[v.index]
            hits = [(k, float(row[k])) for k in range(row.shape[0]) if math.isfinite(row[k])]
            if v.sensor_encoder is None:
                v.ap.report_signal(t_ms, self.sensor_seq, hits)
            else:
                self._sensor_board(v, t_ms, row)
            sensed.append(hits)
        if self._truth is not None:
            d = w.target_distance_m()[0]
            self._write_truth(
                TruthSample(
                    t_s=round(self.sim_s, 3),
                    seq=self.sensor_seq,
                    pos_m=[
                        [round(float(x), 3), round(float(y), 3), round(v.ap.alt_m, 2)]
                        for (x, y), v in zip(w.pos_m[0], self.vehicles, strict=True)
                    ],
                    target_distance_m=np.round(d, 3).tolist(),
                    sensed=sensed,
                    robot_contacts=int(w.robot_contacts[0]),
                    target_contacts=int(w.target_contacts[0]),
                    modes=[int(v.ap.mode) for v in self.vehicles],
                    armed=[v.ap.armed for v in self.vehicles],
                ).to_line()
            )
        self.sensor_seq += 1
        period = (self.vehicles[0].ap.sensor_period_s if self.sensor == "autopilot" else None) or self.cfg.step_s
        self.next_sensor_s = self.sim_s + period

    def _sensor_board(self, v: SimVehicle, t_ms: int, row: np.ndarray) -> None:
        """sensor="component": the board's heartbeat and every frequency's reading (0 = nothing)."""
        msgs = [mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GENERIC, mav.MAV_AUTOPILOT_INVALID, 0, 0,
                                              mav.MAV_STATE_ACTIVE, 3)]  # fmt: skip
        msgs += [mav.MAVLink_named_value_float_message(t_ms, signal_name(k).encode(),
                                                       float(row[k]) if math.isfinite(row[k]) else 0.0)
                 for k in range(row.shape[0])]  # fmt: skip
        for m in msgs:
            self._send_all(v, next_frame(m, v.sensor_encoder))

    def _write_truth(self, line: str) -> None:
        assert self._truth is not None
        self._truth.write(line + "\n")
        self._truth.flush()

    def _flush(self, v: SimVehicle) -> None:
        for m in v.ap.take_outbox():
            self._send_all(v, next_frame(m, v.encoder), m.get_msgId())

    def _send_all(self, v: SimVehicle, data: bytes, msg_id: int = -1) -> None:
        muted = v.ap.muted
        for addr in list(v.peers):
            if msg_id not in muted.get(addr, ()):
                self._send(v.sock, data, addr)
        if self.gcs_sock is not None and msg_id not in muted.get(GCS_LINK, ()):
            for addr in self.gcs:
                self._send(self.gcs_sock, data, addr)
            for addr in self.gcs_peers:
                if addr not in self.gcs:
                    self._send(self.gcs_sock, data, addr)

    def _add_gcs_peer(self, addr: tuple[str, int]) -> None:
        peers, proven = self.gcs_peers, self.gcs_proven
        if addr not in peers and len(peers) >= MAX_GCS_PEERS:
            unproven = [a for a in peers if a not in proven]
            if unproven:
                del peers[min(unproven, key=peers.__getitem__)]
            elif addr in proven:
                del peers[min(peers, key=peers.__getitem__)]
            else:
                return  # full of ground stations that proved themselves: no room for a stranger
        peers[addr] = time.monotonic()

    def _expire_gcs_peers(self) -> None:
        cutoff = time.monotonic() - GCS_PEER_TIMEOUT_S
        for addr in [a for a, t in self.gcs_peers.items() if t < cutoff]:
            del self.gcs_peers[addr]
            self.gcs_proven.discard(addr)

    def _send(self, s: socket.socket, data: bytes, addr: tuple[str, int]) -> None:
        self._outbox.put(s, addr, data)  # sent at the end of the loop's pass (_send_out)

    def _send_out(self) -> None:
        """Every frame queued in this pass of the loop (replies to what it read, or a tick's streams),
        one datagram per socket and address."""
        sent, failed = self._outbox.flush()
        self.stats.sent += sent
        self.stats.send_errors += failed
