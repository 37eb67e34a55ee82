"""One robot = one OS process: `swarmctl robot --id I --vehicle URL [--zenoh ENDPOINT] [--config FILE]`.

The I/O loop around the sans-IO `RobotMachine` (machine.py): wait briefly for MAVLink traffic, turn
what arrived (vehicle frames, Zenoh samples) into events, let the machine step on them with the time,
and carry out the actions it returns: frames to the vehicle, puts and subscriptions on Zenoh, records
in the mission log. Nothing here decides anything.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from dataclasses import asdict, dataclass, field
from types import FrameType

from swarmctl.config import RobotConfig, RuntimeSettings, SensorSource
from swarmctl.credentials import Login
from swarmctl.lifeline import die_with_parent
from swarmctl.protocol import mission_log as schema
from swarmctl.protocol.mission_log import LogEvent, LogRecord

from .events import (
    Action,
    Event,
    Exit,
    Follow,
    Log,
    Publish,
    Request,
    RouterStatus,
    SendCommand,
    SendHeartbeat,
    SendSetpoint,
    SetParam,
    StopRequested,
)
from .machine import RobotIdentity, RobotMachine
from .mavlink_link import LinkError, VehicleLink
from .mission_log import MissionLog
from .zenoh_link import RouterUnreachable, TlsFiles, ZenohLink

__all__ = ["RobotIdentity", "RobotSecrets", "run_robot"]


@dataclass(frozen=True)
class RobotSecrets:
    """What proves a robot is one of the swarm's (kept apart from RobotIdentity, which is logged)."""

    signing_key: bytes | None = field(default=None, repr=False)  # MAVLink 2 signing secret
    zenoh_login: Login | None = None  # its Zenoh user robot-<id>
    zenoh_tls: TlsFiles | None = None  # CA (and own certificate) for tls/ endpoints


VEHICLE_TICK_S = 0.05  # vehicle s: a 20 Hz autopilot loop (ArduCopter's position stream is slower)
ROUTER_RETRY_S = 0.5  # wall s between attempts to open the Zenoh session while no router answers


def run_robot(
    cfg: RobotConfig,
    runtime: RuntimeSettings,
    who: RobotIdentity,
    secrets: RobotSecrets | None = None,
    parent_pid: int | None = None,
) -> int:
    """Run one robot until it is stopped (SIGINT/SIGTERM: land, exit 0) or gives up (exit 1). With
    `parent_pid` (a launch's robot) it is stopped so too when that parent exits (swarmctl.lifeline)."""
    cpu0_s = time.process_time()  # the run's CPU, not the interpreter's start and imports (an exec'd robot's)
    log = MissionLog(who.log_dir / f"robot_{who.robot_id}.jsonl")
    log.write(LogRecord(time.time(), LogEvent.START, None, {
        "v": schema.SCHEMA_VERSION, "robot": who.robot_id, "vehicle": who.vehicle, "seed": who.seed,
        "pid": os.getpid(),
    }))  # fmt: skip
    machine = RobotMachine(cfg, runtime, who, timer=time.perf_counter)
    secrets = secrets or RobotSecrets()
    stop: list[StopRequested] = []

    def _stop(signum: int, frame: FrameType | None) -> None:
        stop.append(StopRequested(f"signal {signal.Signals(signum).name}"))

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    if parent_pid is not None:  # after the handler: the parent's going is a stop like Ctrl-C, logged
        die_with_parent(parent_pid)
    vehicle: VehicleLink | None = None
    net: ZenohLink | None = None
    next_open_s = 0.0
    try:
        vehicle = VehicleLink(who.vehicle, who.vehicle_sysid, cfg.mission.origin, runtime.sensor_component,
                              signing_key=secrets.signing_key)  # fmt: skip
        while not machine.finished:
            if net is None and time.monotonic() >= next_open_s:  # a robot may start before its router
                try:
                    net = ZenohLink(who.swarm, who.robot_id, who.zenoh, cell_m=cfg.model.comm_range_m,
                                    radius_m=cfg.model.comm_range_m, n_targets=cfg.n_targets,
                                    sensor=runtime.sensor == SensorSource.ZENOH, login=secrets.zenoh_login,
                                    tls=secrets.zenoh_tls)  # fmt: skip
                except RouterUnreachable:
                    next_open_s = time.monotonic() + ROUTER_RETRY_S
            # never longer than one vehicle tick of the vehicle's time: a vehicle simulated faster than
            # real time has deadlines (sensor latency, setpoint period) in its own, quicker time
            vehicle.wait(min(runtime.loop_wait_s, VEHICLE_TICK_S / max(machine.clock.rate, 1.0)))
            events: list[Event] = vehicle.poll()
            if net is not None:
                events += net.events()
            if not machine.router_confirmed:
                events.append(RouterStatus(net is not None and net.router_connected()))
            events += stop
            stop.clear()
            for action in machine.step(events, time.monotonic()):
                if isinstance(action, Exit) and action.code != 0:
                    print(f"swarmctl robot {who.robot_id}: error: {action.reason}", file=sys.stderr)
                _carry_out(action, vehicle, net, log)
    except LinkError as exc:
        print(f"swarmctl robot {who.robot_id}: error: {exc}", file=sys.stderr)
        machine.exit_code = 1
    finally:
        if vehicle is not None and not machine.finished and machine.telemetry.last_heartbeat_s is not None:
            # leaving without the machine's own landing (a crash, or a link we could not open):
            # one best-effort NAV_LAND rather than leaving the vehicle in GUIDED
            vehicle.send_command(Request.LAND, 0, 0.0)
            log.write(LogRecord(time.time(), LogEvent.LANDING, None, {"reason": "the robot process is failing"}))
        s = machine.stats
        mavlink = asdict(vehicle.counters) if vehicle is not None else {}
        mavlink.update(commands_retried=s.commands_retried, link_losses=s.link_losses)
        if vehicle is not None and vehicle.signing is not None:
            mavlink["signing"] = {"accepted": vehicle.signing.accepted, **vehicle.signing.rejected}
        log.write(LogRecord(time.time(), LogEvent.STOP, None, {
            "steps": s.steps, "missed_samples": s.missed_samples, "late_holds": s.late_holds,
            "decide_lag_s_max": round(s.decide_lag_s_max, 3),
            "decide_lag_s_mean": round(s.decide_lag_s_sum / s.steps, 3) if s.steps else None,
            "stale_steps": s.stale_steps,
            "sensor_silences": s.sensor_silences, "bad_readings": s.bad_readings, "bad_messages": s.bad_messages,
            "decide_ms_max": round(s.decide_ms_max, 2), "speedup": round(machine.clock.rate, 2),
            "cpu_s": round(time.process_time() - cpu0_s, 3),
            "zenoh": asdict(net.counters) if net is not None else {}, "mavlink": mavlink, "exit": machine.exit_code,
        }))  # fmt: skip
        if net is not None:
            net.close()
        if vehicle is not None:
            vehicle.close()
        log.close()
    return machine.exit_code or 0


def _carry_out(action: Action, vehicle: VehicleLink, net: ZenohLink | None, log: MissionLog) -> None:
    if isinstance(action, SendSetpoint):
        vehicle.send_velocity(action.east_mps, action.north_mps)
    elif isinstance(action, SendHeartbeat):
        vehicle.send_heartbeat()
    elif isinstance(action, SendCommand):
        vehicle.send_command(action.request, action.attempt, action.arg)
    elif isinstance(action, SetParam):
        vehicle.send_param(action.name, action.value)
    elif isinstance(action, Publish) and net is not None:
        net.publish(action.x_m, action.y_m, action.record)
    elif isinstance(action, Follow) and net is not None:
        net.follow(action.x_m, action.y_m)
    elif isinstance(action, Log):
        log.write(LogRecord(time.time(), action.event, action.step, action.fields))
    # Exit: the loop ends once the machine has finished
