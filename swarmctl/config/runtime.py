"""[runtime]: how a robot process paces itself and how long it waits (rates, timeouts).

Times marked "vehicle s" run on the vehicle's clock (time_boot_ms), so they scale with a simulation's
speed-up; the others are wall-clock seconds of the robot's own machine.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from swarmctl.protocol.ardupilot import (
    FS_GCS_TIMEOUT_DEFAULT_S,
    GUID_TIMEOUT_DEFAULT_S,
    GUID_TIMEOUT_MAX_S,
    GUID_TIMEOUT_MIN_S,
)

from .fields import ConfigError, choice, integer, real, spec, validate


class SensorSource(StrEnum):
    """Where a robot's signal readings come from (swarmctl.protocol.sensor says how each is sent)."""

    MAVLINK = "mavlink"  # NAMED_VALUE_FLOAT "SIG<k>" from any component of the vehicle's system
    ZENOH = "zenoh"  # a sensor on the companion computer, publishing under keys.sensor_key
    SIM = "sim"  # our simulator's autopilot: decide the moment its SIGSEQ closes a sample


# A decision's setpoint is sent (and re-sent) only in the first three quarters of its step; the
# vehicle's GUID_TIMEOUT is what is left of the setpoint's life after that. (At half a step, 12 robots
# at speed-up 10 on two cores held one decision in six: they finish late while waiting for a core.)
SETPOINT_SEND_WINDOW_STEPS = 0.75
# The shortest auto-disarm a robot re-arms after: it tells one from a disarm by someone else by how long
# the vehicle was armed, measured 2.5 s short at worst (swarmctl.runtime.machine.AUTO_DISARM_SLACK_S).
AUTO_DISARM_MIN_S = 5.0


@dataclass(frozen=True)
class RuntimeSettings:
    altitude_m: float = spec(10.0, real(0, strict=True), "take-off and search altitude")
    setpoint_period_s: float = spec(
        0.25, real(0, strict=True), "vehicle s between re-sends of a step's velocity setpoint (a lost datagram)"
    )
    setpoint_life_steps: float = spec(
        1.25,
        real(0),
        "steps a decision's setpoint may be flown: the robot sends it only in its step's first three "
        "quarters and sets GUID_TIMEOUT to the rest, so a robot that falls behind stops its vehicle; 0: no limit",
    )
    heartbeat_period_s: float = spec(1.0, real(0, strict=True), "vehicle s between heartbeats while searching")
    idle_heartbeat_period_s: float = spec(
        0.2, real(0, strict=True), "wall s between heartbeats while not searching (taking off, yielding)"
    )
    vehicle_link_lost_after_s: float = spec(
        3.0, real(0, strict=True), "wall s without a vehicle heartbeat before the robot holds (< FS_GCS_TIMEOUT)"
    )
    command_timeout_s: float = spec(1.0, real(0, strict=True), "wall s to wait for each COMMAND_ACK")
    command_tries: int = spec(5, integer(1), "COMMAND_LONG attempts before giving up")
    takeoff_timeout_s: float = spec(60.0, real(0, strict=True), "wall s from NAV_TAKEOFF to airborne")
    auto_disarm_s: float = spec(
        10.0,
        real(0),
        "vehicle s the autopilot stays armed on the ground before disarming itself (its DISARM_DELAY: set the "
        f"same): a take-off lost until then is armed again; 0: never re-arm, else at least {AUTO_DISARM_MIN_S:g}",
    )
    vehicle_wait_s: float = spec(30.0, real(0, strict=True), "wall s to wait for the vehicle's first heartbeat")
    router_wait_s: float = spec(10.0, real(0, strict=True), "wall s to wait for the Zenoh router")
    recover_retry_s: float = spec(0.2, real(0, strict=True), "wall s between failed recovery attempts")
    position_interval_s: float = spec(
        0.25, real(0, strict=True), "GLOBAL_POSITION_INT interval asked of the vehicle (carried to the step's start)"
    )
    neighbour_fresh_steps: int = spec(3, integer(0), "neighbour messages older than this many steps are not used")
    lost_neighbour_after_steps: int = spec(
        2, integer(1), "steps without a close neighbour's message before the robot holds still until it is heard"
    )
    lost_neighbour_hold_max_steps: int = spec(
        60, integer(1), "steps a robot holds for a silent neighbour before it gives that neighbour up (gone for good)"
    )
    loop_wait_s: float = spec(0.05, real(0, strict=True), "wall s one loop iteration may wait for MAVLink traffic")
    sensor: SensorSource = spec(SensorSource.MAVLINK, choice(SensorSource), "mavlink | zenoh | sim (see docs)")
    sensor_component: int = spec(0, integer(0, 255), "MAVLink component of the sensor; 0: any of the vehicle's")
    sensor_latency_s: float = spec(
        0.2, real(0), "vehicle s after a step's start before deciding on it: the sensor's sample has arrived"
    )
    sensor_silent_after_steps: int = spec(3, integer(1), "steps without a reading before the sensor is called silent")

    def guided_timeout_s(self, step_s: float) -> float | None:
        """The GUID_TIMEOUT a robot sets on its vehicle (None: it leaves the vehicle's own)."""
        if self.setpoint_life_steps == 0:
            return None
        return (self.setpoint_life_steps - SETPOINT_SEND_WINDOW_STEPS) * step_s

    def check_steps(self, step_s: float) -> None:
        """What only the mission's step length decides (Scenario and load_robot_file call this)."""
        g = self.guided_timeout_s(step_s)
        if g is None:
            return
        if self.setpoint_life_steps < 1.0:
            raise ConfigError("setpoint_life_steps must be at least 1 (or 0: no limit): a setpoint lasts its step")
        if not GUID_TIMEOUT_MIN_S <= g <= GUID_TIMEOUT_MAX_S:
            w = SETPOINT_SEND_WINDOW_STEPS
            raise ConfigError(
                f"(setpoint_life_steps - {w:g}) x step_s = ({self.setpoint_life_steps:g} - {w:g}) x {step_s:g} s = "
                f"{g:g} s would be the vehicle's GUID_TIMEOUT, which ArduCopter keeps within "
                f"{GUID_TIMEOUT_MIN_S:g}..{GUID_TIMEOUT_MAX_S:g} s: choose setpoint_life_steps to fit, or 0"
            )

    def __post_init__(self) -> None:
        validate(self)
        if 0 < self.auto_disarm_s < AUTO_DISARM_MIN_S:
            raise ConfigError(
                f"auto_disarm_s must be 0 (never re-arm) or at least {AUTO_DISARM_MIN_S:g} s: a shorter "
                "auto-disarm cannot be told from a disarm by someone else"
            )
        if self.setpoint_period_s >= GUID_TIMEOUT_DEFAULT_S:
            raise ConfigError(
                f"setpoint_period_s must be below the vehicle's guided timeout ({GUID_TIMEOUT_DEFAULT_S} s)"
            )
        if self.heartbeat_period_s >= FS_GCS_TIMEOUT_DEFAULT_S:
            raise ConfigError(
                f"heartbeat_period_s must be below the vehicle's GCS failsafe ({FS_GCS_TIMEOUT_DEFAULT_S} s)"
            )
