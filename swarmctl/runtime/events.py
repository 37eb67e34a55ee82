"""What goes into the robot's state machine (events) and what comes out (actions).

The adapters translate at the edge: the MAVLink adapter turns frames into vehicle events and
`SendCommand`/`SendSetpoint`/`SendHeartbeat` into frames; the Zenoh adapter turns samples into peer
events and `Publish`/`Follow` into puts and subscriptions; the I/O loop writes `Log` records and ends
on `Exit`. Positions are metres in the swarm frame (x east, y north); times are seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import Any

from swarmctl.protocol.mavlink import LandedState
from swarmctl.protocol.mission_log import LogEvent
from swarmctl.protocol.state import StateRecord


class Request(Enum):
    """The vehicle commands a robot issues (the MAVLink adapter maps each to its COMMAND_LONG)."""

    SET_POSITION_RATE = "set_position_rate"  # SET_MESSAGE_INTERVAL(GLOBAL_POSITION_INT, arg = interval s)
    SET_GUIDED = "set_guided"  # DO_SET_MODE(custom mode GUIDED)
    ARM = "arm"  # COMPONENT_ARM_DISARM(1)
    TAKEOFF = "takeoff"  # NAV_TAKEOFF(arg = altitude m)
    LAND = "land"  # NAV_LAND


# ------------------------------------------------------------------ events


@dataclass(frozen=True)
class VehicleHeartbeat:
    mode: int  # HEARTBEAT custom_mode (a CopterMode when the vehicle is an ArduPilot Copter)
    armed: bool
    failsafe: bool  # system_status CRITICAL: the autopilot acted on a failsafe


@dataclass(frozen=True)
class VehiclePosition:
    x_m: float  # swarm frame (GLOBAL_POSITION_INT around the swarm origin)
    y_m: float
    alt_m: float
    vehicle_time_s: float  # the vehicle's clock (time_boot_ms)
    east_mps: float = 0.0
    north_mps: float = 0.0


@dataclass(frozen=True)
class SystemTime:
    unix_s: float  # SYSTEM_TIME.time_unix_usec: the vehicle's UTC (GPS) clock
    vehicle_time_s: float  # its time_boot_ms at the same moment


@dataclass(frozen=True)
class VehicleLanded:
    landed_state: LandedState


@dataclass(frozen=True)
class CommandAck:
    request: Request
    result: int  # MAV_RESULT


@dataclass(frozen=True)
class ParamValue:
    """PARAM_VALUE: one of the vehicle's parameters, as it now holds it (the echo of a PARAM_SET)."""

    name: str
    value: float


@dataclass(frozen=True)
class SensorSample:
    """A complete sample from our simulator (its SIGSEQ closed it): the step it belongs to is `seq`."""

    seq: int  # the sample number: the control step it belongs to
    readings: dict[int, float]  # frequency -> intensity; a frequency not present was not detected
    vehicle_time_s: float


@dataclass(frozen=True)
class SensorReading:
    """Readings from a sensor that numbers nothing (NAMED_VALUE_FLOAT from any component, or Zenoh)."""

    readings: dict[int, float]  # frequency -> intensity of detections; {} : the sensor detected nothing


@dataclass(frozen=True)
class SensorBad:
    source: str  # where a reading that cannot be used came from
    error: str


@dataclass(frozen=True)
class PeerState:
    record: StateRecord  # a neighbour's state message, decoded and checked by the Zenoh adapter


@dataclass(frozen=True)
class PeerBad:
    key: str  # where a payload that is not a valid state message arrived
    error: str


@dataclass(frozen=True)
class PeerJoined:
    robot_id: int


@dataclass(frozen=True)
class PeerLeft:
    robot_id: int


@dataclass(frozen=True)
class RouterStatus:
    connected: bool  # a wrong endpoint or password still opens a session, with nobody on it


@dataclass(frozen=True)
class StopRequested:
    reason: str = "stop requested"


Event = (
    VehicleHeartbeat | VehiclePosition | SystemTime | VehicleLanded | CommandAck | ParamValue | SensorSample
    | SensorReading | SensorBad | PeerState | PeerBad | PeerJoined | PeerLeft | RouterStatus | StopRequested
)  # fmt: skip

# ------------------------------------------------------------------ actions


@dataclass(frozen=True)
class SendHeartbeat:
    pass


@dataclass(frozen=True)
class SendSetpoint:
    east_mps: float
    north_mps: float


@dataclass(frozen=True)
class SendCommand:
    request: Request
    attempt: int  # COMMAND_LONG confirmation: 0 first, counting up on each retry
    arg: float = 0.0


@dataclass(frozen=True)
class SetParam:
    """PARAM_SET of one vehicle parameter (REAL32); the vehicle answers with its PARAM_VALUE."""

    name: str
    value: float


@dataclass(frozen=True)
class Publish:
    x_m: float  # where the robot is: the Zenoh adapter publishes under this position's grid cell
    y_m: float
    record: StateRecord


@dataclass(frozen=True)
class Follow:
    x_m: float  # subscribe to the cells the Rcom disc around this point touches
    y_m: float


@dataclass(frozen=True)
class Log:
    event: LogEvent
    step: int | None = None
    fields: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Exit:
    code: int  # 0: stopped as asked; 1: gave up (`reason` says why)
    reason: str = ""


Action = SendHeartbeat | SendSetpoint | SendCommand | SetParam | Publish | Follow | Log | Exit
