"""The robot's lifecycle as one sans-IO state machine. Every lifecycle transition lives in this file.

Events in (telemetry, acknowledgements, sensor samples, peer messages, the time), actions out
(setpoints, commands with their retry state, heartbeats, publications, log records). Nothing here
blocks, touches a socket or reads a clock of its own: `step(events, now_s)` acts on the machine's
state, the events and the time it is given, so tests drive it with a fake clock. (An optional
`timer`, injected by the I/O loop, only measures how long decisions take.)

    CONNECTING ----router and first vehicle heartbeat----> TAKING_OFF
    TAKING_OFF ----rate, GUIDED (seen in a heartbeat), arm, NAV_TAKEOFF, climb--> SEARCHING  (fails: LANDING, exit 1)
    SEARCHING  ----vehicle left GUIDED or disarmed, failsafe flag--> RECOVERING
    SEARCHING  ----vehicle left GUIDED or disarmed, no failsafe-----> OPERATOR_HOLD
    RECOVERING ----the take-off sequence again----------> SEARCHING            (fails: retried)
    OPERATOR_HOLD --GUIDED and armed again---------------> SEARCHING  (a failsafe meanwhile: RECOVERING)
    any airborne phase --no vehicle heartbeat for vehicle_link_lost_after_s--> LINK_LOST
    LINK_LOST  ----a heartbeat again---> SEARCHING (a take-off or recovery under way starts over)
    any        ----StopRequested-------------------------> LANDING ----NAV_LAND acked or given up----> DONE

Why each rule: the robot commands only in GUIDED (ArduPilot's offboard mode); a mode change it did not
make and that is no failsafe is an operator's (swarm-gcs hold-all / land-all) and is obeyed, never
overridden; while the vehicle is silent the robot sends nothing at all, so a vehicle that still hears
a blind robot falls back on its own GCS failsafe (FS_GCS_TIMEOUT) instead of being kept alive by it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from enum import Enum, StrEnum
from pathlib import Path
from typing import Any

import numpy as np

from swarmctl.config import RobotConfig, RuntimeSettings, SensorSource
from swarmctl.core.controller import Decision, decide, swept_grid_bytes
from swarmctl.core.state import NO_TARGET, RobotState, StateMessage, hello_message, initial_state
from swarmctl.protocol.ardupilot import GUID_TIMEOUT_PARAM, CopterMode
from swarmctl.protocol.mavlink import CommandResult, LandedState, vehicle_system_id
from swarmctl.protocol.mission_log import LogEvent
from swarmctl.protocol.sensor import step_of
from swarmctl.protocol.state import SearchMode, StateRecord

from .clock import VehicleClock
from .events import (
    Action,
    CommandAck,
    Event,
    Exit,
    Follow,
    Log,
    ParamValue,
    PeerBad,
    PeerJoined,
    PeerLeft,
    PeerState,
    Publish,
    Request,
    RouterStatus,
    SendCommand,
    SendHeartbeat,
    SendSetpoint,
    SensorBad,
    SensorReading,
    SensorSample,
    SetParam,
    StopRequested,
    SystemTime,
    VehicleHeartbeat,
    VehicleLanded,
    VehiclePosition,
)
from .neighbours import predicted_position, record_of, stack

# The send window's last re-send is due this far before the window closes: the loop wakes at least once
# a vehicle tick (0.05 step), so it lands inside the window.
LAST_SEND_SLACK_STEPS = 0.1
PARAM_RETRY_S = 1.0  # wall s between PARAM_SETs of GUID_TIMEOUT while searching, until the vehicle echoes it
# Landing on the way out is best effort: a process told to stop should be gone within seconds.
LAND_TRIES = 2
LAND_TIMEOUT_S = 0.5
BAD_MESSAGES_LOGGED = 20  # the first few bad peer messages go to the mission log; all are counted
ESTIMATE_LOG_MOVE_M = 1.0  # an estimate is logged again once it moves this far
# Beyond this the vehicle is not in the swarm's area: a wrong origin (flat-earth metres also stop
# being metres at this range). The whole area plus a generous approach.
ORIGIN_REACH_MARGIN_M = 10_000.0
UTC_WAIT_S = 3.0  # wall s an airborne robot waits for the vehicle's UTC before numbering steps on its boot clock
PEER_STEP_SKEW_LIMIT = 100  # a peer this many steps off ours counts steps on another clock: unusable
# A take-off retry refused, then the vehicle seen disarmed on the ground in GUIDED (_Refusal): armed
# again only if it had been armed about as long as its auto-disarm takes. What the robot measures is a
# lower bound (from its ARM's acknowledgement to the last heartbeat that showed it armed), short of the
# truth by a heartbeat period or two where heartbeats are lost: hence the slack. At most
# TAKEOFF_REARMS_MAX times from the start of a take-off or recovery (a lossy link cannot keep it going).
AUTO_DISARM_SLACK_S = 2.5
TAKEOFF_REARMS_MAX = 2
REFUSAL_DISARMED_HEARTBEATS = 2  # in a row after the refusal: one may be older than the arm, held back
REFUSAL_HEARTBEATS = 3  # after the refusal, beyond which it no longer counts (an auto-disarm shows at once)


class Phase(StrEnum):
    CONNECTING = "connecting"
    TAKING_OFF = "taking_off"
    SEARCHING = "searching"
    LINK_LOST = "link_lost"
    OPERATOR_HOLD = "operator_hold"
    RECOVERING = "recovering"
    LANDING = "landing"
    DONE = "done"


class _Climb(Enum):
    """Where the take-off sequence stands (in TAKING_OFF and RECOVERING)."""

    RATE = "rate"  # SET_MESSAGE_INTERVAL for positions: any answer will do
    GUIDED = "guided"  # DO_SET_MODE GUIDED sent
    CONFIRM = "confirm"  # GUIDED accepted: waiting for a heartbeat that shows it
    FIX = "fix"  # waiting for a position: no arming before the vehicle knows where it is (GPS fix)
    CLEAR = "clear"  # on the ground: waiting for the sky above to be clear of neighbours
    ARM = "arm"
    TAKEOFF = "takeoff"
    CLIMB = "climb"  # waiting to be reported in the air, in GUIDED and armed


@dataclass(frozen=True)
class RobotIdentity:
    robot_id: int
    vehicle: str  # MAVLink connection string
    zenoh: str  # Zenoh router endpoint
    swarm: str = "default"
    log_dir: Path = Path("runs/robots")
    seed: int = 1  # keys the robot's random stream
    sysid: int | None = None  # the vehicle's system id; default robot_id + 1

    @property
    def vehicle_sysid(self) -> int:
        return self.sysid if self.sysid is not None else vehicle_system_id(self.robot_id)


@dataclass
class Telemetry:
    mode: int = -1  # HEARTBEAT custom_mode; -1 until the first heartbeat
    armed: bool = False
    failsafe: bool = False
    landed_state: LandedState = LandedState.UNDEFINED
    x_m: float = math.nan
    y_m: float = math.nan
    alt_m: float = 0.0
    vehicle_time_s: float = 0.0
    east_mps: float = 0.0
    north_mps: float = 0.0
    position_vt: float = 0.0  # vehicle time of the newest position
    last_heartbeat_s: float | None = None  # wall (the `now_s` it arrived with)
    heartbeats: int = 0  # how many have come: "a heartbeat after X" (UDP may hold one back past a later ACK)

    @property
    def flying_guided(self) -> bool:
        return self.mode == CopterMode.GUIDED and self.armed


@dataclass
class RobotStats:
    steps: int = 0
    missed_samples: int = 0  # steps no decision was made for (the robot fell behind, or its vehicle went quiet)
    stale_steps: int = 0  # steps decided without a fresh sensor reading (the Kalman prediction stood in)
    lost_neighbour_holds: int = 0  # steps held still because a close neighbour fell silent
    late_holds: int = 0  # steps decided too late to fly (the robot fell behind its vehicle): held still
    decide_lag_s_max: float = 0.0  # vehicle s from a step's start (its sample) to its decision, at most
    decide_lag_s_sum: float = 0.0  # and in all (over `steps`)
    sensor_silences: int = 0  # times the sensor fell silent for sensor_silent_after_steps steps
    bad_readings: int = 0
    bad_messages: int = 0
    decide_ms_max: float = 0.0
    commands_retried: int = 0
    link_losses: int = 0


@dataclass
class _Pending:
    """One command awaiting its COMMAND_ACK: resent (confirmation counting up) until acked or given up."""

    request: Request
    arg: float
    attempt: int
    sent_s: float
    tries: int
    timeout_s: float


@dataclass
class _Refusal:
    """A take-off retry refused: "taken already, its ACK lost" (the vehicle climbs) or "never taken, and
    the vehicle disarmed itself since" (ArduCopter's DISARM_DELAY). The heartbeats after it tell."""

    heartbeats: int  # Telemetry.heartbeats when it came
    disarmed: int = 0  # heartbeats since then in a row that showed the vehicle disarmed, on the ground, in GUIDED


@dataclass
class _Pacing:
    """When things were last sent: setpoints and search heartbeats on vehicle time, others on wall time."""

    setpoint_vt: float = -1e9
    setpoint_m: float | None = None  # mission time of the last setpoint sent (for the window's last re-send)
    heartbeat_vt: float = -1e9
    idle_heartbeat_s: float = -1e9


ALOFT_ALT_M = 1.0  # above home: a vehicle this high is off the ground whatever its landed state says


def _seems_up(t: Telemetry) -> bool:
    """Off the ground as far as the telemetry tells: reported so, or (the 1 Hz landed state not heard
    yet, as after a restart) armed well above home by its 4 Hz positions."""
    if t.landed_state in (LandedState.IN_AIR, LandedState.TAKEOFF, LandedState.LANDING):
        return True
    return t.landed_state == LandedState.UNDEFINED and t.alt_m > ALOFT_ALT_M


@dataclass
class RobotMachine:
    cfg: RobotConfig
    runtime: RuntimeSettings
    who: RobotIdentity
    timer: Callable[[], float] | None = None  # a clock for decide_ms_max only (the I/O loop passes one)
    phase: Phase = Phase.CONNECTING
    telemetry: Telemetry = field(default_factory=Telemetry)
    stats: RobotStats = field(default_factory=RobotStats)
    neighbours: dict[int, StateRecord] = field(default_factory=dict)
    core: RobotState | None = None  # the search core's state, from the first airborne moment on
    command_mps: tuple[float, float] = (0.0, 0.0)
    exit_code: int | None = None

    def __post_init__(self) -> None:
        self._out: list[Action] = []
        self._t0: float | None = None  # first step's time: start of the router wait
        self._router_ok = False
        self._router_s: float | None = None  # when the router was first seen: start of the vehicle wait
        self._pending: _Pending | None = None
        self._climb: _Climb | None = None
        self._climb_deadline_s = 0.0
        self._armed_vt = 0.0  # vehicle s the take-off's arm was acknowledged (or found armed): armed by then
        self._armed_seen_vt = -math.inf  # vehicle s of the newest heartbeat that showed the vehicle armed
        self._refusal: _Refusal | None = None  # a take-off retry refused, not yet judged
        self._rearms = 0  # re-arms since the take-off or recovery began (TAKEOFF_REARMS_MAX)
        self._retry_at_s: float | None = None  # a failed recovery is tried again then
        self._pace = _Pacing()
        self._last_seq: int | None = None
        self._heard: set[int] = set()
        self._last_estimate: tuple[float, float] | None = None
        self._exit_after_landing = Exit(0)
        self._lost_in = Phase.SEARCHING  # the phase the link was lost in
        self._gone: set[int] = set()  # peers whose liveliness token went (until they join again)
        # Close neighbours that fell silent (a partition, a dead radio, a robot gone): where they were
        # last, until they are heard again. Separation cannot see them, so we do not move while one
        # might be within reach (see _lost_hold).
        self._ghosts: dict[int, StateRecord] = {}
        self._ghost_since: dict[int, int] = {}
        self._takeoff_waiting_for: int | None = None  # the neighbour a take-off waits for (logged as it changes)
        self._heard_vt: dict[int, float] = {}  # when each neighbour's newest record came, on the vehicle's clock
        self.clock = VehicleClock(self.cfg.mission.step_s)
        self._window: dict[int, float] = {}  # readings since the last decision (sensors that number nothing)
        self._window_fresh = False
        self._silent_steps = 0
        self._origin_checked = False
        self._first_step: int | None = None  # the step the search began in: the clock decides none before it
        self._airborne_s = 0.0
        self._hello: StateMessage | None = None  # announced once the step clock is fixed
        # A setpoint lasts its decision's step and a little more (setpoint_life_steps): the vehicle's
        # GUID_TIMEOUT, set at take-off, stops it when no new one comes; re-sends stay within the life.
        self._guided_timeout_s = self.runtime.guided_timeout_s(self.cfg.mission.step_s)
        self._guided_timeout_set = self._guided_timeout_s is None  # confirmed by the vehicle's PARAM_VALUE
        self._setpoint_expiry: float | None = None  # mission s the current setpoint must not be flown past
        self._guided_timeout_warned = False
        self._guided_timeout_asked_s = -1e9
        self._presence: RobotState | None = None  # what a robot taking off announces (still, nothing known)
        self._presence_step: int | None = None
        self._skewed: set[int] = set()  # peers whose step numbers are on another clock (logged once each)

    # ---------------------------------------------------------------- the one entry point
    @property
    def finished(self) -> bool:
        return self.phase == Phase.DONE

    @property
    def router_confirmed(self) -> bool:
        return self._router_ok

    def step(self, events: Iterable[Event], now_s: float) -> list[Action]:
        """Take every event that arrived, then act on the time: the actions to carry out, in order."""
        if self._t0 is None:
            self._t0 = now_s
        samples: list[SensorSample] = []
        for ev in events:
            if isinstance(ev, SensorSample):
                samples.append(ev)
                self.telemetry.vehicle_time_s = max(self.telemetry.vehicle_time_s, ev.vehicle_time_s)
                self.clock.observe(ev.vehicle_time_s, now_s)
                if self.runtime.sensor == SensorSource.SIM and not self.clock.has_utc:
                    # our simulator numbers its samples on the swarm's steps: as good a clock as SYSTEM_TIME
                    self.clock.observe_mission(ev.seq * self.cfg.mission.step_s, ev.vehicle_time_s)
                self._window.update(ev.readings)  # also a sample mark for clock-driven sources
                self._window_fresh = True
            else:
                self._on_event(ev, now_s)
        if self.phase != Phase.DONE:
            self._on_time(now_s, samples)
        out, self._out = self._out, []
        return out

    # ---------------------------------------------------------------- events
    def _on_event(self, ev: Event, now_s: float) -> None:
        t = self.telemetry
        if isinstance(ev, VehicleHeartbeat):
            t.mode, t.armed, t.failsafe, t.last_heartbeat_s = ev.mode, ev.armed, ev.failsafe, now_s
            t.heartbeats += 1
            if ev.armed and self._refusal is None:
                # stamped with the newest vehicle time received, not one projected on: with what the
                # arm was stamped with (_vehicle_now, on), their difference is short of the time armed,
                # not beyond it; after a refusal an armed heartbeat is old news, or the climb's
                self._armed_seen_vt = t.vehicle_time_s
            if self._refusal is not None:
                self._judge_refusal()
            if self.phase == Phase.LINK_LOST:
                self._log(LogEvent.LINK_RESTORED)
                # A take-off or recovery starts over; otherwise search, and the mode check decides.
                self.phase = self._lost_in if self._lost_in in (Phase.TAKING_OFF, Phase.RECOVERING) else Phase.SEARCHING
                if self.phase != Phase.SEARCHING:
                    self._start_climb(now_s)
        elif isinstance(ev, VehiclePosition):
            t.x_m, t.y_m, t.alt_m, t.vehicle_time_s = ev.x_m, ev.y_m, ev.alt_m, ev.vehicle_time_s
            t.east_mps, t.north_mps, t.position_vt = ev.east_mps, ev.north_mps, ev.vehicle_time_s
            self.clock.observe(ev.vehicle_time_s, now_s)
            if self._refusal is not None and t.alt_m > ALOFT_ALT_M:
                self._refusal = None  # the refused retry's first attempt was taken: the climb decides
            if not self._origin_checked:
                self._origin_checked = True
                self._check_origin(now_s)
        elif isinstance(ev, SystemTime):
            self.clock.observe_utc(ev.unix_s, ev.vehicle_time_s)
            self.clock.observe(ev.vehicle_time_s, now_s)
        elif isinstance(ev, SensorReading):
            if self.runtime.sensor != SensorSource.SIM:
                m = self.cfg.n_targets
                bad = sorted(k for k in ev.readings if not 0 <= k < m)
                if bad:
                    self._on_event(SensorBad("sensor", f"frequency {bad[0]} beyond the mission's {m}"), now_s)
                self._window.update({k: v for k, v in ev.readings.items() if 0 <= k < m})  # newest per frequency
                self._window_fresh = self._window_fresh or len(bad) < len(ev.readings) or not ev.readings
        elif isinstance(ev, SensorBad):
            self.stats.bad_readings += 1
            if self.stats.bad_readings <= BAD_MESSAGES_LOGGED:
                self._log(LogEvent.BAD_READING, source=ev.source, error=ev.error)
        elif isinstance(ev, VehicleLanded):
            t.landed_state = ev.landed_state
            if self._refusal is not None and _seems_up(t):
                self._refusal = None  # the refused retry's first attempt was taken: the climb decides
        elif isinstance(ev, ParamValue):
            self._on_param(ev)
        elif isinstance(ev, CommandAck):
            p = self._pending
            if p is not None and p.request == ev.request:
                self._pending = None
                self._on_result(ev.request, ev.result, now_s, retried=p.attempt > 0)
        elif isinstance(ev, PeerState):
            self._on_peer(ev.record, now_s)
        elif isinstance(ev, PeerBad):
            self.stats.bad_messages += 1
            if self.stats.bad_messages <= BAD_MESSAGES_LOGGED:
                self._log(LogEvent.BAD_MESSAGE, key=ev.key, error=ev.error)
        elif isinstance(ev, PeerJoined | PeerLeft):
            if ev.robot_id != self.who.robot_id:
                joined = isinstance(ev, PeerJoined)
                if joined:
                    self._gone.discard(ev.robot_id)
                else:  # its liveliness token went: forget it, and ignore what it sent before it went
                    last = self.neighbours.pop(ev.robot_id, None)
                    self._gone.add(ev.robot_id)
                    if last is not None:  # but where it was matters if it was close (a partition, not a landing)
                        self._ghosts.setdefault(ev.robot_id, last)
                self._log(LogEvent.PEER_JOINED if joined else LogEvent.PEER_LEFT, peer=ev.robot_id)
        elif isinstance(ev, RouterStatus):
            self._router_ok = self._router_ok or ev.connected
        elif isinstance(ev, StopRequested) and self.phase not in (Phase.LANDING, Phase.DONE):
            self._land(Exit(0), ev.reason, now_s)

    def _on_peer(self, rec: StateRecord, now_s: float) -> None:
        if rec.robot_id == self.who.robot_id or rec.robot_id in self._gone:
            return
        if self._last_seq is not None and abs(rec.step - self._last_seq) > PEER_STEP_SKEW_LIMIT:
            # numbered on another clock (a vehicle without UTC among vehicles with it): unusable, and
            # dangerous to ignore silently, since separation cannot see it
            self.stats.bad_messages += 1
            if rec.robot_id not in self._skewed:
                self._skewed.add(rec.robot_id)
                self._log(LogEvent.BAD_MESSAGE, key=f"robot {rec.robot_id}",
                          error=f"step {rec.step} is far from ours ({self._last_seq}): another step clock")  # fmt: skip
            return
        prev = self.neighbours.get(rec.robot_id)
        if prev is None or rec.step >= prev.step:
            self.neighbours[rec.robot_id] = rec
            self._heard_vt[rec.robot_id] = self._vehicle_now(now_s)
        ghost = self._ghosts.get(rec.robot_id)
        if ghost is not None and rec.step > ghost.step:  # heard again: separation sees it once more
            del self._ghosts[rec.robot_id]
            since = self._ghost_since.pop(rec.robot_id, None)
            if since is not None:
                self._log(LogEvent.NEIGHBOUR_BACK, peer=rec.robot_id, steps=rec.step - since)

    # ---------------------------------------------------------------- time
    def _on_time(self, now_s: float, samples: list[SensorSample]) -> None:
        if self.phase == Phase.LANDING:
            self._command_timeouts(now_s)
            return
        self._check_link(now_s)
        phase = self.phase
        if phase == Phase.CONNECTING:
            self._connecting(now_s)
        elif phase in (Phase.TAKING_OFF, Phase.RECOVERING):
            self._idle_heartbeat(now_s)
            self._climbing(now_s)
            if self.phase == phase:
                self._announce_presence(now_s)
        elif phase == Phase.SEARCHING:
            self._searching(now_s, samples)
        elif phase == Phase.OPERATOR_HOLD:
            self._holding(now_s)
        # LINK_LOST: silent on purpose (see the module docstring)

    def _check_link(self, now_s: float) -> None:
        last = self.telemetry.last_heartbeat_s
        if self.phase in (Phase.CONNECTING, Phase.LINK_LOST) or last is None:
            return
        if now_s - last > self.runtime.vehicle_link_lost_after_s:
            self.stats.link_losses += 1
            self._pending = None
            self._climb = None
            self._refusal = None
            self._retry_at_s = None
            self._lost_in = self.phase
            self.phase = Phase.LINK_LOST
            self._log(LogEvent.LINK_LOST)

    def _connecting(self, now_s: float) -> None:
        assert self._t0 is not None
        rt = self.runtime
        if not self._router_ok:
            if now_s - self._t0 > rt.router_wait_s:
                self._give_up(f"no Zenoh router at {self.who.zenoh} (or it refused this robot's user and password)",
                              now_s)  # fmt: skip
            return
        if self._router_s is None:
            self._router_s = now_s
        if self.telemetry.last_heartbeat_s is None:
            self._idle_heartbeat(now_s)  # udpout links must speak first
            if now_s - self._router_s > rt.vehicle_wait_s:
                self._give_up(
                    f"no heartbeat from vehicle {self.who.vehicle_sysid} at {self.who.vehicle} within "
                    f"{rt.vehicle_wait_s:.0f} s",
                    now_s,
                )
            return
        self.phase = Phase.TAKING_OFF
        self._begin_takeoff(now_s)

    # ---------------------------------------------------------------- take-off (and recovery)
    def _begin_takeoff(self, now_s: float) -> None:
        """A take-off or a recovery begins (not its retries, nor a restart after a lost link)."""
        self._rearms = 0
        self._start_climb(now_s)

    def _start_climb(self, now_s: float) -> None:
        self._climb = _Climb.RATE
        self._refusal = None
        self._send(Request.SET_POSITION_RATE, now_s, arg=self.runtime.position_interval_s)

    def _ask_guided_timeout(self) -> None:
        """PARAM_SET GUID_TIMEOUT (no ACK to wait for: its PARAM_VALUE echo confirms it), with every
        take-off command until confirmed; the take-off does not wait for it (an autopilot without the
        parameter still flies, warned of at take-off)."""
        if not self._guided_timeout_set and self._guided_timeout_s is not None:
            self._emit(SetParam(GUID_TIMEOUT_PARAM, self._guided_timeout_s))

    def _on_param(self, ev: ParamValue) -> None:
        want = self._guided_timeout_s
        if ev.name != GUID_TIMEOUT_PARAM or want is None or self._guided_timeout_set:
            return
        if abs(ev.value - want) <= 1e-3:  # REAL32 on the wire
            self._guided_timeout_set = True
            self._log(LogEvent.PARAM_SET, name=ev.name, value=round(ev.value, 3))

    def _announce_presence(self, now_s: float) -> None:
        """While taking off (or climbing again after a failsafe), say once a step where we are, still:
        robots already searching must keep clear of a vehicle climbing through their altitude (a
        launch's robots take off one after another; under load, a late one was flown into)."""
        t = self.telemetry
        mission_now = self.clock.mission_now(now_s)
        if not self.clock.has_utc or self.clock.use_utc is False or mission_now is None or not math.isfinite(t.x_m):
            return  # no swarm step number yet (ours must agree with the others'), or no position
        if not t.armed:
            return  # on the ground, disarmed: nothing to keep clear of yet (and no ghost if it never flies)
        step = step_of(mission_now, self.cfg.mission.step_s)
        if self._presence_step is not None and step <= self._presence_step:
            return
        self._presence_step = step
        if self.core is not None:  # climbing again after a failsafe: still its alliance's member
            st = dataclasses.replace(self.core, vel_mps=np.zeros((1, 2)))
        else:
            if self._presence is None:
                self._presence = initial_state(
                    np.array([self.who.robot_id]), np.array([self.who.seed]), np.zeros((1, 2)), np.zeros((1, 2)),
                    self.cfg.n_targets, self.cfg.model.history_len, swept_grid_bytes(self.cfg),
                )  # fmt: skip
            st = self._presence
        here = np.array([[t.x_m, t.y_m]])
        self._emit(Publish(t.x_m, t.y_m, record_of(hello_message(st, here), step)))

    def _climbing(self, now_s: float) -> None:
        if self._retry_at_s is not None:
            if now_s < self._retry_at_s:
                return
            self._retry_at_s = None
            self._log_recover()
            self._start_climb(now_s)
            return
        self._command_timeouts(now_s)
        t, rt, sysid = self.telemetry, self.runtime, self.who.vehicle_sysid
        if self._climb == _Climb.CLEAR:
            self._climb_when_clear(now_s)
        if self._climb == _Climb.CONFIRM:
            # GUIDED was accepted; act on a heartbeat that shows it, not on telemetry from before it.
            if t.mode == CopterMode.GUIDED:
                self._after_guided(now_s)
            elif now_s > self._climb_deadline_s:
                self._climb_failed(f"vehicle {sysid} accepted GUIDED but never reported it", now_s)
        if self._climb == _Climb.FIX:
            if math.isfinite(t.x_m):
                self._after_guided(now_s)
            elif now_s > self._climb_deadline_s:
                self._climb_failed(f"no position (GPS fix) from vehicle {sysid} within {rt.vehicle_wait_s:.0f} s",
                                   now_s)  # fmt: skip
        if self._climb == _Climb.CLIMB:
            if t.landed_state == LandedState.IN_AIR and t.flying_guided:
                self._airborne(now_s)
            elif self._refusal is not None and self._refusal.disarmed >= REFUSAL_DISARMED_HEARTBEATS:
                self._rearm_or_fail(now_s)
            elif now_s > self._climb_deadline_s:
                self._climb_failed(
                    f"vehicle {sysid} did not reach {rt.altitude_m} m within {rt.takeoff_timeout_s:.0f} s", now_s
                )

    def _climb_when_clear(self, now_s: float) -> None:
        """Arm (or, armed already, take off) only once no neighbour may be over us or reach it before it
        acts on our first announcement (takeoff_clearance_m). A vehicle on the ground is announced only
        once armed (docs/model.md, "Timing"), so a robot already searching may be flying over it, and
        it must not climb into that robot. No deadline: a neighbour that stays (held by its operator)
        keeps us on the ground, which is safe; a silent one counts for as long as separation would hold
        for it (lost_neighbour_hold_max_steps)."""
        blocker = self._nearest_overhead(now_s)
        if blocker is None and self.telemetry.mode != CopterMode.GUIDED:
            # GUIDED was confirmed before this wait, which has no deadline: an operator may have taken
            # the vehicle since. Arming it (or taking off) in their mode would override them.
            self._give_up(f"vehicle {self.who.vehicle_sysid} left GUIDED before taking off (mode "
                          f"{self.telemetry.mode}): not armed", now_s)  # fmt: skip
        elif blocker is None:
            self._takeoff_waiting_for = None
            if self.telemetry.armed:  # armed on the ground (an operator, a restart): straight to the climb
                self._armed_vt, self._armed_seen_vt = self._vehicle_now(now_s), -math.inf  # armed by then
                self._climb = _Climb.TAKEOFF
                self._send(Request.TAKEOFF, now_s, arg=self.runtime.altitude_m)
            else:
                self._climb = _Climb.ARM
                self._send(Request.ARM, now_s)
        elif blocker[0] != self._takeoff_waiting_for:
            self._takeoff_waiting_for = blocker[0]
            self._log(LogEvent.TAKEOFF_WAIT, peer=blocker[0], distance_m=round(blocker[1], 2))

    def _nearest_overhead(self, now_s: float) -> tuple[int, float] | None:
        """The nearest neighbour that may be within the take-off clearance of our position, and how far.
        Records age by when we heard them (on the vehicle's clock, so with or without UTC): a neighbour
        for neighbour_fresh_steps, a silent one (a ghost: its liveliness went, or it fell silent while
        we searched) for lost_neighbour_hold_max_steps, predicted on to now (its setpoint's life, then
        braking: a silent robot stops)."""
        t, mission, rt = self.telemetry, self.cfg.mission, self.runtime
        if not math.isfinite(t.x_m):
            return None
        step_s, vt_now = mission.step_s, self._vehicle_now(now_s)
        near: tuple[int, float] | None = None
        for rid in self.neighbours.keys() | self._ghosts.keys():
            heard, ghost = self.neighbours.get(rid), self._ghosts.get(rid)
            r = max((x for x in (heard, ghost) if x is not None), key=lambda x: x.step)
            keep_steps = rt.neighbour_fresh_steps if ghost is None else rt.lost_neighbour_hold_max_steps
            age_steps = max(0.0, vt_now - self._heard_vt.get(rid, vt_now)) / step_s
            if age_steps > keep_steps:
                continue
            if t.armed and r.vel_mps == (0.0, 0.0) and rid > self.who.robot_id:
                # Two vehicles armed on the ground side by side would each wait for the other (both
                # announce themselves still): the lower id climbs first. A still robot hovering over
                # us hears our announcement and moves off during our climb (~4 steps to its altitude).
                continue
            x, y = predicted_position(r, r.step + 1 + int(age_steps), step_s, rt.setpoint_life_steps,
                                      mission.max_accel_mps2)  # fmt: skip
            d = math.dist((x, y), (t.x_m, t.y_m))
            if d <= self.takeoff_clearance_m(math.hypot(*r.vel_mps)) and (near is None or d < near[1]):
                near = (rid, d)
        return near

    def takeoff_clearance_m(self, speed_mps: float) -> float:
        """How far a neighbour flying at `speed_mps` must be for us to arm: the pairs' minimum distance,
        plus a step on its command and a step at Vmax, from a decision that may not yet include our
        first announcement. A neighbour hovering still (one climbing beside us: releases are at least
        8 m apart) needs 7 m at the defaults, one at Vmax 12 m."""
        m = self.cfg.mission
        return 2.0 * m.robot_radius_m + self.cfg.model.separation_margin_m + (speed_mps + m.vmax_mps) * m.step_s

    def _after_guided(self, now_s: float) -> None:
        """In GUIDED: already flying (a brake or landing interrupted), armed on the ground, or to be armed."""
        t = self.telemetry
        if t.armed and _seems_up(t):
            self._climb = _Climb.CLIMB  # ArduCopter holds in GUIDED: wait to be reported in the air
            self._climb_deadline_s = now_s + self.runtime.takeoff_timeout_s
        elif not math.isfinite(t.x_m):
            # An autopilot sends no GLOBAL_POSITION_INT worth reading before its GPS fix and EKF origin
            # (the adapter drops ArduPilot's zero-filled ones): wait for one, and check it, before arming
            # (or, armed already, before the take-off: whether the sky over us is clear needs it too).
            self._climb = _Climb.FIX
            self._climb_deadline_s = now_s + self.runtime.vehicle_wait_s
        else:  # on the ground, armed or not: once the sky over us is clear
            self._climb = _Climb.CLEAR
            self._climb_when_clear(now_s)

    def _on_result(self, request: Request, result: int, now_s: float, retried: bool = False) -> None:
        if self.phase == Phase.LANDING:
            self._finish()
            return
        if self.phase not in (Phase.TAKING_OFF, Phase.RECOVERING):
            return
        t, sysid = self.telemetry, self.who.vehicle_sysid
        if request == Request.SET_POSITION_RATE:  # any answer will do
            if t.landed_state == LandedState.IN_AIR and t.flying_guided:
                self._airborne(now_s)  # already up and ours (a robot restarted over a flying vehicle)
            else:
                self._climb = _Climb.GUIDED
                self._send(Request.SET_GUIDED, now_s)
        elif request == Request.SET_GUIDED:
            if result != CommandResult.ACCEPTED:
                self._climb_failed(f"vehicle {sysid} refused GUIDED (result {result})", now_s)
            else:
                self._climb = _Climb.CONFIRM
                self._climb_deadline_s = now_s + self.runtime.command_timeout_s * self.runtime.command_tries
        elif request == Request.ARM:
            if result not in (CommandResult.ACCEPTED, CommandResult.TEMPORARILY_REJECTED):  # already armed: fine
                self._climb_failed(f"vehicle {sysid} refused to arm (result {result})", now_s)
            else:
                self._armed_vt = self._vehicle_now(now_s)  # armed by now (or, "already armed", before)
                self._armed_seen_vt = -math.inf
                self._climb = _Climb.TAKEOFF
                self._send(Request.TAKEOFF, now_s, arg=self.runtime.altitude_m)
        elif request == Request.TAKEOFF:
            refused = result != CommandResult.ACCEPTED
            if refused and not retried and not (t.armed and _seems_up(t)):
                self._climb_failed(f"vehicle {sysid} refused take-off (result {result})", now_s)
            else:  # accepted; or refused because the vehicle is up already (a retry whose first attempt's
                # ACK was lost, or a robot restarted over a flying vehicle before its landed state was
                # reported): the climb decides (airborne, or the take-off timeout gives up). A retry
                # refused because no attempt got through and the vehicle disarmed itself meanwhile
                # reads the same until the heartbeats after it show the disarm (_judge_refusal).
                self._climb = _Climb.CLIMB
                self._climb_deadline_s = now_s + self.runtime.takeoff_timeout_s
                self._refusal = _Refusal(t.heartbeats) if refused and retried and not _seems_up(t) else None

    def _judge_refusal(self) -> None:
        """A heartbeat after a refused take-off retry. The refusal alone cannot tell "taken already, its
        ACK lost" from "never taken, and the vehicle disarmed itself since": the telemetry the robot
        holds when it comes may be older than the disarm (1 Hz heartbeats). An auto-disarm shows in
        the heartbeats that follow, at once, on the ground and in GUIDED (it changes no mode): two in a
        row (one sent before the refusal may arrive after it), within the first REFUSAL_HEARTBEATS.
        Anything else (the vehicle seen up, by its landed state or its altitude, in _on_event; another
        mode; armed all along) leaves the climb to decide."""
        r, t = self._refusal, self.telemetry
        assert r is not None
        if r.disarmed >= REFUSAL_DISARMED_HEARTBEATS:
            return  # judged: _climbing acts on it (heartbeats after it in the same batch change nothing)
        if t.heartbeats - r.heartbeats > REFUSAL_HEARTBEATS:
            self._refusal = None
            return
        # (a failsafe disarms a landed vehicle without a mode change too: that one is not ours to undo)
        grounded = not t.armed and t.mode == CopterMode.GUIDED and t.landed_state == LandedState.ON_GROUND
        r.disarmed = r.disarmed + 1 if grounded and not t.failsafe else 0

    def _rearm_or_fail(self, now_s: float) -> None:
        """Every take-off attempt was lost until the vehicle disarmed itself on the ground (ArduCopter's
        DISARM_DELAY: armed 10 s without taking off; the fault suite's lossy radio does this). Arm
        again, but only a vehicle armed that long: one disarmed sooner was disarmed by someone (an
        operator, a check) and stays on the ground; and only TAKEOFF_REARMS_MAX times."""
        rt, sysid = self.runtime, self.who.vehicle_sysid
        self._refusal = None
        armed_s = max(self._armed_seen_vt - self._armed_vt, 0.0)  # at least this long (see AUTO_DISARM_SLACK_S)
        self_disarmed = rt.auto_disarm_s > 0 and armed_s >= rt.auto_disarm_s - AUTO_DISARM_SLACK_S
        if self_disarmed and self._rearms < TAKEOFF_REARMS_MAX:
            self._rearms += 1
            self._log(LogEvent.REARM, armed_s=round(armed_s, 2), rearms=self._rearms)
            self._climb = _Climb.CLEAR
            self._climb_when_clear(now_s)
        # The rest give up, in a recovery too (whose retry would arm the vehicle again regardless).
        elif self_disarmed:  # and re-armed TAKEOFF_REARMS_MAX times already
            self._give_up(f"vehicle {sysid} disarmed itself before taking off {self._rearms + 1} times", now_s)
        elif rt.auto_disarm_s == 0:
            self._give_up(f"vehicle {sysid} was disarmed on the ground before taking off (auto_disarm_s = 0: "
                          "not armed again)", now_s)  # fmt: skip
        else:
            self._give_up(
                f"vehicle {sysid} was disarmed on the ground before taking off, {armed_s:.1f} s or more after "
                f"arming: sooner than its auto-disarm ({rt.auto_disarm_s:g} s), so by someone else; not armed again",
                now_s,
            )

    def _climb_failed(self, reason: str, now_s: float) -> None:
        self._pending = None
        self._climb = None
        if self.phase == Phase.RECOVERING:
            self._log(LogEvent.RECOVER_FAILED, error=reason)
            self._retry_at_s = now_s + self.runtime.recover_retry_s
        else:
            self._give_up(reason, now_s)

    def _airborne(self, now_s: float) -> None:
        t = self.telemetry
        self._climb = None
        if self.phase == Phase.RECOVERING or self.core is not None:
            self._log(LogEvent.RESUMED)
        else:
            self._airborne_s = now_s
            self._log(LogEvent.AIRBORNE, alt_m=round(t.alt_m, 2), x_m=round(t.x_m, 2), y_m=round(t.y_m, 2))
            self.core = initial_state(
                np.array([self.who.robot_id]), np.array([self.who.seed]), np.array([[t.x_m, t.y_m]]),
                np.zeros((1, 2)), self.cfg.n_targets, self.cfg.model.history_len, swept_grid_bytes(self.cfg),
            )  # fmt: skip
            # Announce where we hover before the first step: neighbours keep clear of us from their first.
            hello = hello_message(self.core, np.array([[t.x_m, t.y_m]]))
            self._hello = hello
            self._try_freeze_clock(now_s)
        if not self._guided_timeout_set and not self._guided_timeout_warned:
            self._guided_timeout_warned = True
            self._log(LogEvent.PARAM_UNCONFIRMED, name=GUID_TIMEOUT_PARAM, value=self._guided_timeout_s)
        self.phase = Phase.SEARCHING
        self._enter_searching()

    def _enter_searching(self) -> None:
        self._pace = _Pacing()
        self._setpoint_expiry = None
        self.command_mps = (0.0, 0.0)  # hover until the next decision: the last one's step is over
        self._window, self._window_fresh = {}, False  # readings from before (a hold, a recovery) are old

    def _try_freeze_clock(self, now_s: float) -> bool:
        """Fix the step clock's basis once: UTC as soon as the vehicle gives it, its boot clock if it has not
        within UTC_WAIT_S (a robot restarted over a flying vehicle may be airborne before SYSTEM_TIME comes).
        Then announce where we hover, before the first step: neighbours keep clear of us from their first."""
        if self.clock.use_utc is not None:
            return True
        if not self.clock.has_utc and now_s - self._airborne_s < UTC_WAIT_S:
            return False
        self.clock.freeze()
        mission_now = self.clock.mission_now(now_s)
        step = -1 if mission_now is None else step_of(mission_now, self.cfg.mission.step_s) - 1
        self._first_step = step + 1
        basis = "utc" if self.clock.use_utc else "boot"
        self._log(LogEvent.STEP_CLOCK, basis=basis, speedup=round(self.clock.rate, 2), first_step=step + 1)
        if self._hello is not None:
            t = self.telemetry
            self._emit(Publish(t.x_m, t.y_m, record_of(self._hello, step)))
            self._hello = None
        return True

    def _log_recover(self) -> None:
        t = self.telemetry
        self._log(LogEvent.RECOVER, mode=t.mode, armed=t.armed, landed_state=int(t.landed_state))

    # ---------------------------------------------------------------- searching, holding
    def _searching(self, now_s: float, samples: list[SensorSample]) -> None:
        t = self.telemetry
        if not t.flying_guided:
            if t.failsafe:  # our own silence (or a fault) tripped the vehicle's failsafe: fly again
                self.phase = Phase.RECOVERING
                self._log_recover()
                self._begin_takeoff(now_s)
            else:  # a mode change we did not make and no failsafe: the operator rules
                self.phase = Phase.OPERATOR_HOLD
                self._log(LogEvent.OPERATOR_OVERRIDE, mode=t.mode, armed=t.armed)
                self._idle_heartbeat(now_s)
            return
        self._step_if_due(now_s, samples)
        if not self._guided_timeout_set and now_s - self._guided_timeout_asked_s >= PARAM_RETRY_S:
            self._ask_guided_timeout()  # not confirmed at take-off: keep asking (once logged as unconfirmed)
            self._guided_timeout_asked_s = now_s
        vt, rt = t.vehicle_time_s, self.runtime
        # Re-sends on the vehicle's clock as it is now: telemetry comes only 4 times a vehicle second
        # (and late), which would leave a step's last re-send too early, and the vehicle braking before
        # the next decision.
        svt = self._vehicle_now(now_s)
        periodic = svt - self._pace.setpoint_vt >= rt.setpoint_period_s
        if (periodic or self._last_send_due(now_s)) and self._within_life(now_s):
            self._emit(SendSetpoint(*self.command_mps))
            if periodic:  # (the window's last send keeps the period's pace as it was)
                self._pace.setpoint_vt = svt
            self._pace.setpoint_m = self.clock.mission_now(now_s)
        if vt - self._pace.heartbeat_vt >= rt.heartbeat_period_s or vt < self._pace.heartbeat_vt:
            self._emit(SendHeartbeat())
            self._pace.heartbeat_vt = vt

    def _holding(self, now_s: float) -> None:
        t = self.telemetry
        if t.flying_guided:
            self._log(LogEvent.HANDED_BACK)
            self.phase = Phase.SEARCHING
            self._enter_searching()
        elif t.failsafe:
            self.phase = Phase.RECOVERING
            self._log_recover()
            self._begin_takeoff(now_s)
        else:
            self._idle_heartbeat(now_s)  # stay visible to the vehicle while we wait

    def _step_if_due(self, now_s: float, samples: list[SensorSample]) -> None:
        """Decide once per control step: the moment our simulator's sample closes it (`sim`), else on the
        robot's clock `sensor_latency_s` into the step. A step whose reading never came is decided on
        the Kalman prediction (stale), and the sample that arrives after it is dropped."""
        if not self._try_freeze_clock(now_s):
            return  # hover until the step clock's basis is known
        sim, last = self.runtime.sensor == SensorSource.SIM, self._last_seq
        if sim and samples and (last is None or samples[-1].seq > last):
            s = samples[-1]  # the newest: older ones are stale (counted as missed by the gap)
            self._decide(s.seq, s.readings, True, s.vehicle_time_s, now_s)
            return
        mission_now = self.clock.mission_now(now_s)
        if mission_now is None:
            return
        due = step_of(mission_now - self.runtime.sensor_latency_s, self.cfg.mission.step_s)
        if sim:
            due -= 1  # our simulator's own sample closes a step: coast only on one a whole step late
        if (last is not None and due <= last) or (self._first_step is not None and due < self._first_step):
            return
        # The step's readings were taken about its start (our simulator's exactly at it): the core is
        # given where the robot was then, so that readings and position agree as in the batch engine.
        # Every robot applies its command the same sensor_latency_s late, so the swarm's relative
        # geometry (what separation keeps) is the batch engine's, shifted in time.
        vt = self.clock.vehicle_s_of(due * self.cfg.mission.step_s)
        self._decide(due, self._window, self._window_fresh and not sim, vt, now_s)

    def _vehicle_now(self, now_s: float) -> float:
        """The vehicle's time now on the robot's clock; the newest telemetry's before the clock has any."""
        vt = self.clock.vehicle_now(now_s)
        return self.telemetry.vehicle_time_s if vt is None else vt

    def _last_send_due(self, now_s: float) -> bool:
        """The send window's last re-send, as late in the window as the loop's wake-ups allow: the vehicle
        then flies the setpoint to nearly the end of its life, and brakes only if the next decision comes
        more than that late (re-sends on the period alone could leave the last one a period early)."""
        g, expiry, last = self._guided_timeout_s, self._setpoint_expiry, self._pace.setpoint_m
        mission_now = self.clock.mission_now(now_s)
        if g is None or expiry is None or mission_now is None:
            return False
        final = expiry - g - LAST_SEND_SLACK_STEPS * self.cfg.mission.step_s
        return mission_now >= final and (last is None or last < final)

    def _within_life(self, now_s: float) -> bool:
        """Whether a setpoint sent now, which the vehicle flies for up to GUID_TIMEOUT, stays within the
        life of the step it was decided for."""
        g, expiry = self._guided_timeout_s, self._setpoint_expiry
        if g is None or expiry is None:
            return True
        mission_now = self.clock.mission_now(now_s)
        return mission_now is None or mission_now + g <= expiry

    def _check_origin(self, now_s: float) -> None:
        """The first position must lie near the swarm's area: far away means a wrong swarm origin."""
        t, mission = self.telemetry, self.cfg.mission
        reach = max(mission.area_width_m, mission.area_height_m) + ORIGIN_REACH_MARGIN_M
        d = math.hypot(t.x_m - 0.5 * mission.area_width_m, t.y_m - 0.5 * mission.area_height_m)
        if d > reach:
            o = mission.origin
            self._give_up(
                f"vehicle {self.who.vehicle_sysid} is {d / 1000:.1f} km from the swarm's area (origin "
                f"{o.lat_deg:.6f}, {o.lon_deg:.6f}): is the swarm origin (--origin, [mission] origin_*) right?",
                now_s,
            )

    def _position_at(self, vt: float) -> tuple[float, float]:
        """The newest GLOBAL_POSITION_INT carried forward (or back) on its own velocity to vehicle time vt."""
        t = self.telemetry
        step = self.cfg.mission.step_s
        ahead = min(max(vt - t.position_vt, -step), step)
        return t.x_m + t.east_mps * ahead, t.y_m + t.north_mps * ahead

    def _sensor_health(self, fresh: bool, seq: int) -> None:
        rt = self.runtime
        if fresh:
            if self._silent_steps >= rt.sensor_silent_after_steps:
                self._log(LogEvent.SENSOR_BACK, seq, silent_steps=self._silent_steps)
            self._silent_steps = 0
            return
        self.stats.stale_steps += 1
        self._silent_steps += 1
        if self._silent_steps == rt.sensor_silent_after_steps:
            self.stats.sensor_silences += 1
            self._log(LogEvent.SENSOR_SILENT, seq, steps=self._silent_steps)

    def _decide(self, seq: int, sample: dict[int, float], fresh: bool, vt: float, now_s: float) -> None:
        assert self.core is not None
        m = self.cfg.n_targets
        if self._last_seq is not None and seq > self._last_seq + 1:
            self.stats.missed_samples += seq - self._last_seq - 1
        self._last_seq = seq
        self._sensor_health(fresh, seq)
        readings = np.full((1, m), np.nan)
        for k, v in sample.items() if fresh else ():
            if 0 <= k < m and math.isfinite(v):  # NaN: reported, nothing detected
                readings[0, k] = v
        self._window, self._window_fresh = {}, False
        x_m, y_m = self._position_at(vt)
        fresh_from = seq - self.runtime.neighbour_fresh_steps
        recent = [r for r in self.neighbours.values() if fresh_from <= r.step <= seq + 1]  # none from the future
        lost_before = seq - self.runtime.lost_neighbour_after_steps
        for rid, r in self.neighbours.items():
            if r.step < lost_before and rid not in self._ghosts:
                self._ghosts[rid] = r  # fell silent: a ghost where it was last (it holds us only if close)
        t0 = self.timer() if self.timer is not None else 0.0
        mission = self.cfg.mission
        inbox = stack(recent, m, seq, mission.step_s, swept_grid_bytes(self.cfg), self.runtime.setpoint_life_steps,
                      mission.max_accel_mps2)  # fmt: skip
        pos = np.array([[x_m, y_m]])
        dec = decide(self.cfg, self.core, pos, readings, inbox, seq, fresh=np.array([fresh]))
        self.core = dec.state
        self.command_mps = (float(dec.command_mps[0, 0]), float(dec.command_mps[0, 1]))
        record = record_of(dec.message, seq)
        # The setpoint is flown from now to at most the step's start plus setpoint_life_steps (sim: the
        # sample closes the step at its start; other sensors: sensor_latency_s into it).
        start = seq * self.cfg.mission.step_s + (0.0 if self.runtime.sensor == SensorSource.SIM
                                                 else self.runtime.sensor_latency_s)  # fmt: skip
        self._setpoint_expiry = start + self.runtime.setpoint_life_steps * self.cfg.mission.step_s
        # late: judged when the setpoint leaves, after the decision's own compute time (seconds at 100
        # clustered robots on two cores)
        spent_s = self.timer() - t0 if self.timer is not None else 0.0
        late = not self._within_life(now_s + spent_s)
        mission_now = self.clock.mission_now(now_s)
        if mission_now is not None:  # how far into its step each decision comes (the robot's latency)
            lag = mission_now - start
            self.stats.decide_lag_s_max = max(self.stats.decide_lag_s_max, lag)
            self.stats.decide_lag_s_sum += lag
        if late or self._lost_hold(seq, x_m, y_m):
            # hold still, and say so: our neighbours must not expect us where the core meant to go.
            # Late: the decision came after the moment its setpoint could still be flown for its step
            # (separation's rules hold for one step from where the step began: docs/model.md).
            self.command_mps = (0.0, 0.0)
            record = dataclasses.replace(record, vel_mps=(0.0, 0.0), pos_next_m=(x_m, y_m))
            self.core = dataclasses.replace(self.core, vel_mps=np.zeros((1, 2)))  # what the vehicle is told
            if late:
                self.stats.late_holds += 1
                if self.stats.late_holds == 1 and mission_now is not None:
                    self._log(LogEvent.LATE_HOLD, seq, late_s=round(mission_now - start, 3))
            else:
                self.stats.lost_neighbour_holds += 1
        self._emit(SendSetpoint(*self.command_mps))
        self._pace.setpoint_vt = self._vehicle_now(now_s + spent_s)
        self._pace.setpoint_m = self.clock.mission_now(now_s + spent_s)
        self._emit(Publish(x_m, y_m, record))
        self._emit(Follow(x_m, y_m))
        self._log_decision(seq, dec)
        # who the core actually listened to (within Rcom of us): logged as it changes
        rcom = self.cfg.model.comm_range_m
        heard = {r.robot_id for r in recent if math.dist((x_m, y_m), r.pos_m) <= rcom}
        if heard != self._heard:
            self._log(LogEvent.NEIGHBOURS, seq, ids=sorted(heard))
            self._heard = heard
        self.stats.steps += 1
        if self.timer is not None:
            self.stats.decide_ms_max = max(self.stats.decide_ms_max, 1000 * (self.timer() - t0))

    def _lost_hold(self, seq: int, x_m: float, y_m: float) -> bool:
        """Whether a ghost (a neighbour that fell silent) may be within reach: it was last within
        lost_hold_m of us. It may still be moving on its last command until it notices the silence
        too (lost_neighbour_after_steps) and holds, as we do; both holding, the gap cannot close. Held
        until it is heard again, or for at most lost_neighbour_hold_max_steps (then it is taken as gone
        for good: a robot that died must not freeze its neighbours for the rest of the mission; a
        partition that long ends the guarantee). Not covered: what both do in the steps before they
        notice (separation then works on the other's predicted position, as for any late message)."""
        reach = self.lost_hold_m
        step_s = self.cfg.mission.step_s
        near = []
        for rid, g in list(self._ghosts.items()):
            since = self._ghost_since.get(rid)
            if since is not None and seq - since > self.runtime.lost_neighbour_hold_max_steps:
                # silent this long: gone for good (a robot that died or landed), not a partition
                del self._ghosts[rid], self._ghost_since[rid]
                self.neighbours.pop(rid, None)  # its stale record must not make it a ghost again
                self._log(LogEvent.NEIGHBOUR_FORGOTTEN, seq, peer=rid, steps=seq - since)
                continue
            gx, gy = predicted_position(g, g.step + 1, step_s)
            if math.dist((gx, gy), (x_m, y_m)) <= reach:
                near.append(rid)
                if rid not in self._ghost_since:
                    self._ghost_since[rid] = g.step
                    self._log(LogEvent.NEIGHBOUR_LOST, seq, peer=rid, x_m=round(gx, 2), y_m=round(gy, 2))
        return bool(near)

    @property
    def lost_hold_m(self) -> float:
        """How close a silent neighbour may have been for us to hold: what both of us can cover before
        we notice (lost_neighbour_after_steps + 1 steps each at Vmax), plus the separation margin."""
        m = self.cfg.mission
        steps = self.runtime.lost_neighbour_after_steps + 1
        return 2.0 * steps * m.vmax_mps * m.step_s + self.cfg.model.separation_margin_m

    def _log_decision(self, seq: int, dec: Decision) -> None:
        ev, st = dec.events, dec.state
        before, mode, tgt = int(ev.mode_before[0]), int(st.mode[0]), int(st.target[0])
        if mode != before:
            self._log(LogEvent.MODE, seq, **{"from": SearchMode(before).label, "to": SearchMode(mode).label,
                                             "target": tgt})  # fmt: skip
        if ev.joined[0] != NO_TARGET:
            self._log(LogEvent.JOIN, seq, target=int(ev.joined[0]))
        if ev.exited[0] != NO_TARGET:
            left = int(ev.exited[0])
            self._log(LogEvent.EXIT, seq, target=left, punished_until=int(st.punished_until[0, left]))
        if ev.displaced[0] != NO_TARGET:
            self._log(LogEvent.DISPLACED, seq, target=int(ev.displaced[0]))
        for k in np.nonzero(ev.captured_now[0])[0]:
            x, y = (float(v) for v in dec.message.pos_m[0])  # where the robot was when it decided
            self._log(LogEvent.CAPTURE, seq, target=int(k), x_m=round(x, 2), y_m=round(y, 2))
        if tgt >= 0 and np.isfinite(st.estimate_m[0, tgt, 0]):
            e = (float(st.estimate_m[0, tgt, 0]), float(st.estimate_m[0, tgt, 1]))
            if self._last_estimate is None or math.dist(e, self._last_estimate) > ESTIMATE_LOG_MOVE_M:
                self._log(LogEvent.ESTIMATE, seq, target=tgt, x_m=round(e[0], 2), y_m=round(e[1], 2))
                self._last_estimate = e

    # ---------------------------------------------------------------- commands
    def _send(self, request: Request, now_s: float, arg: float = 0.0, tries: int | None = None,
              timeout_s: float | None = None) -> None:  # fmt: skip
        if request != Request.LAND:
            self._ask_guided_timeout()  # with each take-off command, until the vehicle echoes it
        rt = self.runtime
        self._pending = _Pending(request, arg, 0, now_s, tries or rt.command_tries, timeout_s or rt.command_timeout_s)
        self._emit(SendCommand(request, 0, arg))

    def _command_timeouts(self, now_s: float) -> None:
        p = self._pending
        if p is None or now_s - p.sent_s < p.timeout_s:
            return
        self.stats.commands_retried += 1
        self._emit(SendHeartbeat())
        if p.attempt + 1 < p.tries:
            p.attempt += 1
            p.sent_s = now_s
            self._emit(SendCommand(p.request, p.attempt, p.arg))
            return
        self._pending = None
        if self.phase == Phase.LANDING:
            self._finish()
        else:
            reason = f"vehicle {self.who.vehicle_sysid} did not acknowledge {p.request.value} after {p.tries} tries"
            self._climb_failed(reason, now_s)

    # ---------------------------------------------------------------- the way out
    def _give_up(self, reason: str, now_s: float) -> None:
        self._log(LogEvent.ERROR, error=reason)
        self._land(Exit(1, reason), reason, now_s)

    def _land(self, then: Exit, reason: str, now_s: float) -> None:
        self._exit_after_landing = then
        self._climb = None
        self._refusal = None
        self._retry_at_s = None
        self.phase = Phase.LANDING
        self._log(LogEvent.LANDING, reason=reason)
        if self.telemetry.last_heartbeat_s is None:  # no vehicle ever answered: nothing to land
            self._finish()
            return
        self._send(Request.LAND, now_s, tries=LAND_TRIES, timeout_s=LAND_TIMEOUT_S)

    def _finish(self) -> None:
        self._pending = None
        self.phase = Phase.DONE
        self.exit_code = self._exit_after_landing.code
        self._emit(self._exit_after_landing)

    # ---------------------------------------------------------------- output
    def _idle_heartbeat(self, now_s: float) -> None:
        """Heartbeats while not searching: every idle period of wall time, and at least every heartbeat
        period of the vehicle's time (a simulated vehicle at a high speed-up would otherwise time out)."""
        vt, pace = self.telemetry.vehicle_time_s, self._pace
        wall_due = now_s - pace.idle_heartbeat_s >= self.runtime.idle_heartbeat_period_s
        vehicle_due = vt - pace.heartbeat_vt >= self.runtime.heartbeat_period_s or vt < pace.heartbeat_vt
        if wall_due or vehicle_due:
            self._emit(SendHeartbeat())
            pace.idle_heartbeat_s, pace.heartbeat_vt = now_s, vt

    def _emit(self, action: Action) -> None:
        self._out.append(action)

    def _log(self, event: LogEvent, step: int | None = None, **fields: Any) -> None:
        self._out.append(Log(event, step, fields))
