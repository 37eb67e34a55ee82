"""One robot = one OS process: `swarmctl robot --id I --vehicle URL [--zenoh ENDPOINT] [--scenario FILE]`.

One fixed-rate loop: drain MAVLink, drain Zenoh, and when the vehicle delivers a complete sensor
sample (one per control step, on the vehicle's clock) step the same core the batch engine uses;
then send: the velocity setpoint (re-sent four times per vehicle second, well inside the 3 s guided
timeout), a heartbeat each vehicle second, and the state message to the neighbours.

Neighbours are whoever Zenoh delivers from the cells around us (swarmctl.runtime.zenoh_link); the
core makes the exact Rcom check. A neighbour whose liveliness token disappears is dropped at once.
Bad network data is counted, logged and dropped. The mission log records every mode change,
alliance join/exit, estimate and capture, fsync'd as it happens.
"""

from __future__ import annotations

import logging
import math
import os
import signal
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmctl.config import SwarmConfig
from swarmctl.core.controller import decide
from swarmctl.core.state import NO_TARGET, initial_state
from swarmctl.protocol.ardupilot import CopterMode
from swarmctl.protocol.mavlink import vehicle_system_id
from swarmctl.protocol.state import BadMessage, SearchMode, StateRecord, decode, encode

from .mavlink_link import LinkError, VehicleLink
from .mission_log import MissionLog
from .neighbours import record_of, stack
from .zenoh_link import ZenohLink

log = logging.getLogger("swarmctl.robot")

DEFAULT_ZENOH = "tcp/127.0.0.1:7447"
DEFAULT_ALTITUDE_M = 10.0
FRESH_STEPS = 3  # neighbour messages older than this many steps are not used
SETPOINT_PERIOD_S = 0.25  # vehicle seconds between setpoint re-sends
LOOP_WAIT_S = 0.005  # wall: how long one loop iteration may wait for MAVLink traffic


@dataclass
class RobotStats:
    steps: int = 0
    missed_samples: int = 0
    bad_messages: int = 0
    decide_ms_max: float = 0.0


class Robot:
    def __init__(
        self,
        cfg: SwarmConfig,
        robot_id: int,
        vehicle_url: str,
        zenoh_endpoint: str,
        swarm: str,
        log_dir: Path,
        seed: int,
        sysid: int | None = None,
        altitude_m: float = DEFAULT_ALTITUDE_M,
    ):
        self.cfg, self.id, self.seed, self.altitude_m = cfg, robot_id, seed, altitude_m
        self.m = cfg.n_targets
        self.log = MissionLog(log_dir / f"robot_{robot_id}.jsonl")
        self.stats = RobotStats()
        self.running = True
        self.vehicle = VehicleLink(vehicle_url, sysid if sysid is not None else vehicle_system_id(robot_id))
        self.net = ZenohLink(swarm, robot_id, zenoh_endpoint, cell_m=cfg.comm_range_m, radius_m=cfg.comm_range_m)
        self.neighbours: dict[int, StateRecord] = {}
        self.state = None
        self.cmd = (0.0, 0.0)
        self.last_seq: int | None = None
        self.last_estimate: tuple[float, float] | None = None
        self.heard: set[int] = set()
        self.overridden = False
        self.recovering = False
        self._last_idle_hb = 0.0

    # ------------------------------------------------------------ lifecycle
    def start(self) -> None:
        self.log.event("start", robot=self.id, vehicle=self.vehicle.url, seed=self.seed, pid=os.getpid())
        deadline = time.monotonic() + 10.0
        while not self.net.router_connected():
            if time.monotonic() > deadline:
                raise LinkError(f"no Zenoh router at {self.net.endpoint}")
            time.sleep(0.05)
        self.vehicle.wait_heartbeat(30.0)
        self.vehicle.take_off(self.altitude_m)
        t = self.vehicle.telemetry
        self.log.event("airborne", alt_m=round(t.alt_m, 2), x_m=round(t.x_m, 2), y_m=round(t.y_m, 2))
        self.state = initial_state(
            np.array([self.id]),
            np.array([self.seed]),
            np.array([[t.x_m, t.y_m]]),
            np.zeros((1, 2)),
            self.m,
            self.cfg.history_len,
        )
        self.vehicle.samples.clear()  # decide on samples taken in the air only

    def stop(self) -> None:
        self.running = False

    def close(self, land: bool = True) -> None:
        self.log.event(
            "stop",
            steps=self.stats.steps,
            missed_samples=self.stats.missed_samples,
            bad_messages=self.stats.bad_messages,
            decide_ms_max=round(self.stats.decide_ms_max, 2),
            zenoh=vars(self.net.counters),
            mavlink=vars(self.vehicle.counters),
        )
        if land:
            self.vehicle.land()
        self.net.close()
        self.vehicle.close()
        self.log.close()

    # ------------------------------------------------------------ the loop
    def run(self) -> None:
        last_sent_vt = -1e9
        last_hb_vt = -1e9
        while self.running:
            self.vehicle.poll(LOOP_WAIT_S)
            self._drain_network()
            if self.vehicle.check_link():
                self.log.event("link_lost")
            if self.vehicle.lost:
                continue
            t = self.vehicle.telemetry
            if t.mode not in (-1, CopterMode.GUIDED) or not t.armed:
                if t.failsafe or self.recovering:
                    # our own silence tripped the vehicle's failsafe: fly again (until airborne,
                    # though setting GUIDED clears the vehicle's failsafe flag on the way)
                    self.recovering = True
                    self._recover()
                else:
                    self._yield_to_operator()  # someone (a GCS hold-all / land-all) took over
                continue
            self.overridden = False
            while self.vehicle.samples:
                seq, sample = self.vehicle.samples.pop(0)
                if self.vehicle.samples:  # a newer sample is already here: this one is stale
                    continue  # (counted as missed by the gap _step sees)
                self._step(seq, sample)
                last_sent_vt = -1e9
            vt = self.vehicle.telemetry.vehicle_time_s
            if vt - last_sent_vt >= SETPOINT_PERIOD_S:
                self.vehicle.velocity(*self.cmd)
                last_sent_vt = vt
            if vt - last_hb_vt >= 1.0 or vt < last_hb_vt:
                self.vehicle.heartbeat()
                last_hb_vt = vt

    def _yield_to_operator(self) -> None:
        """A mode change we did not make and no failsafe: the operator rules. Stop commanding and
        wait until the vehicle is handed back (GUIDED, armed) before deciding again."""
        if not self.overridden:
            t = self.vehicle.telemetry
            self.log.event("operator_override", mode=t.mode, armed=t.armed)
            self.overridden = True
        self.vehicle.samples.clear()
        now = time.monotonic()
        if now - self._last_idle_hb > 0.2:  # stay visible to the vehicle while we wait
            self.vehicle.heartbeat()
            self._last_idle_hb = now

    def _recover(self) -> None:
        """The vehicle left GUIDED or disarmed (failsafe, operator): hold, then take off again."""
        t = self.vehicle.telemetry
        self.log.event("recover", mode=t.mode, armed=t.armed, landed_state=t.landed_state)
        try:
            self.vehicle.take_off(self.altitude_m)
            self.recovering = False
            self.log.event("resumed")
        except LinkError as exc:
            self.log.event("recover_failed", error=str(exc))
            time.sleep(0.2)

    def _drain_network(self) -> None:
        for rid, alive in self.net.liveliness_events():
            if not rid.isdigit() or int(rid) == self.id:
                continue
            if not alive and int(rid) in self.neighbours:
                del self.neighbours[int(rid)]
            self.log.event("peer_joined" if alive else "peer_left", peer=int(rid))
        for key, payload in self.net.drain():
            try:
                rec = decode(payload, self.m)
            except BadMessage as exc:
                self.stats.bad_messages += 1
                log.warning("dropped a bad message on %s: %s", key, exc)
                if self.stats.bad_messages <= 20:
                    self.log.event("bad_message", key=key, error=str(exc))
                continue
            if rec.robot_id == self.id:
                continue
            prev = self.neighbours.get(rec.robot_id)
            if prev is None or rec.step >= prev.step:
                self.neighbours[rec.robot_id] = rec

    def _step(self, seq: int, sample: dict[int, float]) -> None:
        t0 = time.perf_counter()
        if self.last_seq is not None and seq > self.last_seq + 1:
            self.stats.missed_samples += seq - self.last_seq - 1
        self.last_seq = seq
        t = self.vehicle.telemetry
        pos = np.array([[t.x_m, t.y_m]])
        readings = np.full((1, self.m), np.nan)
        for k, v in sample.items():
            if 0 <= k < self.m:
                readings[0, k] = v
        fresh = [r for r in self.neighbours.values() if r.step >= seq - FRESH_STEPS]
        dec = decide(self.cfg, self.state, pos, readings, stack(fresh, self.m), seq)
        self.state = dec.state
        self.cmd = (float(dec.command_mps[0, 0]), float(dec.command_mps[0, 1]))
        self.vehicle.velocity(*self.cmd)
        self.net.publish(t.x_m, t.y_m, encode(record_of(dec.message, seq)))
        self.net.follow(t.x_m, t.y_m)
        self._log_events(seq, dec)
        # who the core actually listened to (within Rcom of us): logged as it changes
        heard = {r.robot_id for r in fresh if math.dist((t.x_m, t.y_m), r.pos_m) <= self.cfg.comm_range_m}
        if heard != self.heard:
            self.log.event("neighbours", seq, ids=sorted(heard))
            self.heard = heard
        self.stats.steps += 1
        self.stats.decide_ms_max = max(self.stats.decide_ms_max, 1000 * (time.perf_counter() - t0))

    def _log_events(self, seq: int, dec) -> None:
        ev, st = dec.events, dec.state
        mode_before, mode = int(ev.mode_before[0]), int(st.mode[0])
        if mode != mode_before:
            self.log.event(
                "mode",
                seq,
                **{"from": SearchMode(mode_before).label, "to": SearchMode(mode).label, "target": int(st.target[0])},
            )
        if ev.joined[0] != NO_TARGET:
            self.log.event("join", seq, target=int(ev.joined[0]))
        if ev.exited[0] != NO_TARGET:
            self.log.event(
                "exit", seq, target=int(ev.exited[0]), punished_until=int(st.punished_until[0, ev.exited[0]])
            )
        if ev.displaced[0] != NO_TARGET:
            self.log.event("displaced", seq, target=int(ev.displaced[0]))
        for k in np.nonzero(ev.captured_now[0])[0]:
            t = self.vehicle.telemetry
            self.log.event("capture", seq, target=int(k), x_m=round(t.x_m, 2), y_m=round(t.y_m, 2))
        tgt = int(st.target[0])
        if tgt >= 0 and np.isfinite(st.estimate_m[0, tgt, 0]):
            e = (float(st.estimate_m[0, tgt, 0]), float(st.estimate_m[0, tgt, 1]))
            if self.last_estimate is None or math.dist(e, self.last_estimate) > 1.0:
                self.log.event("estimate", seq, target=tgt, x_m=round(e[0], 2), y_m=round(e[1], 2))
                self.last_estimate = e


def run_robot(
    cfg: SwarmConfig,
    robot_id: int,
    vehicle_url: str,
    zenoh_endpoint: str,
    swarm: str,
    log_dir: Path,
    seed: int,
    sysid: int | None = None,
) -> int:
    robot = Robot(cfg, robot_id, vehicle_url, zenoh_endpoint, swarm, log_dir, seed, sysid)

    def _stop(signum: int, frame: object) -> None:
        robot.stop()

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    try:
        robot.start()
        robot.run()
    finally:
        robot.close(land=True)
    return 0
