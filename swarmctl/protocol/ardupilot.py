"""What we rely on from ArduPilot Copter, named once: mode numbers, failsafe actions, parameters.

Our simulated vehicles claim ArduPilot Copter mode numbers, so they behave like it (take off only in
GUIDED, brake on the guided timeout, the GCS failsafe); a robot and the ground station speak the same
numbers to them and, unchanged, to ArduPilot SITL or an aircraft.
"""

from __future__ import annotations

from enum import IntEnum


class CopterMode(IntEnum):
    """HEARTBEAT custom_mode of ArduPilot Copter (ArduCopter/mode.h)."""

    STABILIZE = 0
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    LOITER = 5
    RTL = 6
    LAND = 9
    BRAKE = 17


def mode_name(custom_mode: int) -> str:
    """'GUIDED', ..., or the number itself for a mode we do not know."""
    try:
        return CopterMode(custom_mode).name
    except ValueError:
        return str(custom_mode)


# Modes ArduCopter arms in (AUTO and the navigation modes refuse to arm on the ground).
ARMABLE_MODES = frozenset(
    {CopterMode.STABILIZE, CopterMode.ALT_HOLD, CopterMode.GUIDED, CopterMode.LOITER, CopterMode.BRAKE}
)
# The swarm flies in GUIDED; the operator's hold-all switches to BRAKE (ArduCopter's "stop here").
SWARM_MODE = CopterMode.GUIDED
HOLD_MODE = CopterMode.BRAKE


class GcsFailsafe(IntEnum):
    """FS_GCS_ENABLE values we implement: what the vehicle does when its controller falls silent."""

    DISABLED = 0
    LAND = 5
    BRAKE = 7


# MAV_CMD_COMPONENT_ARM_DISARM param2: disarm even in flight (ArduPilot's force flag).
FORCE_DISARM_MAGIC = 21196

# Parameter defaults the robots' timing relies on (ArduCopter parameter names).
GUID_TIMEOUT_PARAM = "GUID_TIMEOUT"  # the robot sets it at take-off (RuntimeSettings.setpoint_life_steps)
GUID_TIMEOUT_DEFAULT_S = 3.0  # GUID_TIMEOUT: velocity setpoints older than this -> brake and hold
GUID_TIMEOUT_MIN_S, GUID_TIMEOUT_MAX_S = 0.1, 5.0  # the range ArduCopter accepts for GUID_TIMEOUT
FS_GCS_TIMEOUT_DEFAULT_S = 5.0  # FS_GCS_TIMEOUT: controller heartbeat silence -> FS_GCS_ENABLE action
WPNAV_SPEED_DEFAULT_CMPS = 500.0  # WPNAV_SPEED: horizontal speed limit, cm/s (the paper's Vmax = 5 m/s)


def flight_sw_version(major: int, minor: int, patch: int, release_type: int = 255) -> int:
    """AUTOPILOT_VERSION.flight_sw_version as ArduPilot encodes it (255 = official release)."""
    return (major << 24) | (minor << 16) | (patch << 8) | release_type
