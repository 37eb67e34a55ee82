"""MAVLink numbers this project puts on the wire, named once.

Pure: no pymavlink import here (only the adapters import it); tests/unit/test_protocol.py checks every
value against pymavlink's common / ardupilotmega dialect.
"""

from __future__ import annotations

from enum import IntEnum

# --- who speaks (MAV_COMPONENT, and the system id conventions tools rely on) ---
AUTOPILOT_COMPONENT = 1  # MAV_COMP_ID_AUTOPILOT1: the vehicle itself
# A robot speaks as its vehicle's companion computer: the vehicle's own system id, this component. The
# vehicle then counts its heartbeat as its controller's (ArduPilot's GCS failsafe) and tools do not take
# it for a ground station (pymavlink's default source system 255 would).
COMPANION_COMPONENT = 191  # MAV_COMP_ID_ONBOARD_COMPUTER
GCS_SYSTEM_ID = 255  # a ground station's conventional system id
GCS_COMPONENT = 190  # MAV_COMP_ID_MISSIONPLANNER
MAX_VEHICLE_SYSTEM_ID = 250  # vehicles use 1..250; 251-255 are ground stations by convention
GCS_UDP_PORT = 14550  # where QGroundControl, MAVProxy (and swarm-gcs) listen, and SITL streams, by default


def vehicle_system_id(robot_id: int) -> int:
    """Robot i flies the vehicle with MAVLink system id i + 1 (system id 0 means 'broadcast')."""
    return robot_id + 1


def robot_id_of(system_id: int) -> int:
    return system_id - 1


def time_boot_ms(seconds_since_boot: float) -> int:
    """The uint32 `time_boot_ms` field of many messages (it wraps after about 49.7 days)."""
    return int(seconds_since_boot * 1000) & 0xFFFFFFFF


# --- SET_POSITION_TARGET_LOCAL_NED (POSITION_TARGET_TYPEMASK): a set bit means IGNORE that field ---
IGNORE_X, IGNORE_Y, IGNORE_Z = 1, 2, 4
IGNORE_VX, IGNORE_VY, IGNORE_VZ = 8, 16, 32
IGNORE_AX, IGNORE_AY, IGNORE_AZ = 64, 128, 256
IGNORE_YAW, IGNORE_YAW_RATE = 1024, 2048
IGNORE_POSITION = IGNORE_X | IGNORE_Y | IGNORE_Z
IGNORE_VELOCITY = IGNORE_VX | IGNORE_VY | IGNORE_VZ
IGNORE_ACCELERATION = IGNORE_AX | IGNORE_AY | IGNORE_AZ
# "Use velocity" and "use position" as ArduPilot's guided-mode documentation gives them (3527, 3576).
VELOCITY_ONLY = IGNORE_POSITION | IGNORE_ACCELERATION | IGNORE_YAW | IGNORE_YAW_RATE
POSITION_ONLY = IGNORE_VELOCITY | IGNORE_ACCELERATION | IGNORE_YAW | IGNORE_YAW_RATE

FRAME_LOCAL_NED = 1  # MAV_FRAME_LOCAL_NED: north, east, down from the vehicle's local origin


class ModeFlag(IntEnum):
    """HEARTBEAT base_mode bits (MAV_MODE_FLAG) we read or set."""

    CUSTOM_MODE_ENABLED = 1
    GUIDED_ENABLED = 8
    STABILIZE_ENABLED = 16
    SAFETY_ARMED = 128


class SystemStatus(IntEnum):
    """HEARTBEAT system_status (MAV_STATE). CRITICAL is how our vehicles (and ArduPilot) say a failsafe acted."""

    UNINIT = 0
    BOOT = 1
    CALIBRATING = 2
    STANDBY = 3
    ACTIVE = 4
    CRITICAL = 5
    EMERGENCY = 6


class LandedState(IntEnum):
    """EXTENDED_SYS_STATE landed_state (MAV_LANDED_STATE)."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class CommandResult(IntEnum):
    """COMMAND_ACK result (MAV_RESULT)."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5
    COMMAND_LONG_ONLY = 7
    COMMAND_INT_ONLY = 8


def result_name(result: int) -> str:
    """'ACCEPTED', ..., or the number itself for a value outside MAV_RESULT."""
    try:
        return CommandResult(result).name
    except ValueError:
        return str(result)
