"""What a simulated vehicle streams about itself: one builder per MAVLink message, from the world's
true position and velocity of that vehicle and its autopilot's state.

The host gives each autopilot its builders at construction (`Autopilot.streams`); the autopilot
decides when each is due (its SET_MESSAGE_INTERVAL schedule) and calls them. World metres become
latitude and longitude around the home point here, at the edge, as a GPS and an EKF would give them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from swarmctl.geo import Home
from swarmctl.protocol.ardupilot import CopterMode
from swarmctl.protocol.mavlink import time_boot_ms

from .autopilot import CAPABILITIES, FLIGHT_SW_VERSION, SENSORS, Autopilot
from .world import World

UID_BASE = 0x53574D4300000000  # "SWMC" + system id: a stable AUTOPILOT_VERSION uid
MIN_HEADING_SPEED_MPS = 0.2  # below this the heading is noise: report north


class VehicleStreams:
    """The streamed messages of vehicle `index` of a one-episode world."""

    def __init__(self, world: World, index: int, home: Home, clock_s: Callable[[], float], utc_start_s: float = 0.0):
        """`home` is the world's origin on Earth; `utc_start_s` the UTC of the simulation's time 0."""
        self.world, self.i, self.home, self.clock_s, self.utc_start_s = world, index, home, clock_s, utc_start_s

    def table(self) -> dict[int, Callable[[Autopilot], Any]]:
        return {
            mav.MAVLINK_MSG_ID_HEARTBEAT: self.heartbeat,
            mav.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
            mav.MAVLINK_MSG_ID_GPS_RAW_INT: self.gps_raw,
            mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.global_position,
            mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self.local_position,
            mav.MAVLINK_MSG_ID_ATTITUDE: self.attitude,
            mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.extended_state,
            mav.MAVLINK_MSG_ID_HOME_POSITION: self.home_position,
            mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version,
            mav.MAVLINK_MSG_ID_SYSTEM_TIME: self.system_time,
            mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT: self.ekf_status,
            mav.MAVLINK_MSG_ID_VFR_HUD: self.vfr_hud,
            mav.MAVLINK_MSG_ID_BATTERY_STATUS: self.battery_status,
        }

    # ------------------------------------------------------------ the vehicle's truth
    def _state(self) -> tuple[float, float, float, float]:
        x, y = self.world.pos_m[0, self.i]
        vx, vy = self.world.vel_mps[0, self.i]
        return float(x), float(y), float(vx), float(vy)

    @staticmethod
    def _heading_rad(vx: float, vy: float) -> float:
        return math.atan2(vx, vy) % (2 * math.pi) if math.hypot(vx, vy) > MIN_HEADING_SPEED_MPS else 0.0

    def _boot_ms(self) -> int:
        return time_boot_ms(self.clock_s())

    # ------------------------------------------------------------ the messages
    def heartbeat(self, ap: Autopilot) -> Any:
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
        if ap.mode == CopterMode.GUIDED:
            base |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
        if ap.armed:
            base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
        if ap.failsafe_active:
            status = mav.MAV_STATE_CRITICAL  # how ArduPilot says a failsafe is acting
        else:
            status = mav.MAV_STATE_ACTIVE if ap.armed else mav.MAV_STATE_STANDBY
        return mav.MAVLink_heartbeat_message(
            mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, base, ap.mode, status, 3
        )

    def sys_status(self, ap: Autopilot) -> Any:
        health = SENSORS & ~(mav.MAV_SYS_STATUS_GEOFENCE if ap.at_fence else 0)
        remaining = max(0, 100 - int(self.clock_s() / 60.0))  # a battery that lasts 100 minutes
        voltage_mv = 12600 - 10 * (100 - remaining)
        current_ca = 1000 if ap.armed else 50
        return mav.MAVLink_sys_status_message(
            SENSORS, SENSORS, health, 150, voltage_mv, current_ca, remaining, 0, 0, 0, 0, 0, 0
        )

    def gps_raw(self, ap: Autopilot) -> Any:
        x, y, vx, vy = self._state()
        lat, lon = self.home.to_global(x, y)
        fix, sats = (mav.GPS_FIX_TYPE_3D_FIX, 14) if ap.gps_fixed else (mav.GPS_FIX_TYPE_NO_FIX, 3)
        return mav.MAVLink_gps_raw_int_message(
            int(self.clock_s() * 1e6), fix, int(lat * 1e7), int(lon * 1e7),
            int((self.home.alt_m + ap.alt_m) * 1000), 80, 120, int(math.hypot(vx, vy) * 100),
            int(math.degrees(self._heading_rad(vx, vy)) * 100), sats,
        )  # fmt: skip

    def global_position(self, ap: Autopilot) -> Any:
        x, y, vx, vy = self._state()
        if not ap.gps_fixed:  # as ArduPilot: stale zeros until the EKF has an origin (robots must wait)
            return mav.MAVLink_global_position_int_message(self._boot_ms(), 0, 0, 0, 0, 0, 0, 0, 0)
        lat, lon = self.home.to_global(x, y)
        return mav.MAVLink_global_position_int_message(
            self._boot_ms(), int(lat * 1e7), int(lon * 1e7), int((self.home.alt_m + ap.alt_m) * 1000),
            int(ap.alt_m * 1000), int(vy * 100), int(vx * 100), 0, int(math.degrees(self._heading_rad(vx, vy)) * 100),
        )  # fmt: skip

    def local_position(self, ap: Autopilot) -> Any:
        x, y, vx, vy = self._state()  # NED from the vehicle's home: north = y, east = x
        return mav.MAVLink_local_position_ned_message(
            self._boot_ms(), y - ap.home_y_m, x - ap.home_x_m, -ap.alt_m, vy, vx, 0.0
        )

    def attitude(self, ap: Autopilot) -> Any:
        _, _, vx, vy = self._state()
        return mav.MAVLink_attitude_message(self._boot_ms(), 0.0, 0.0, self._heading_rad(vx, vy), 0.0, 0.0, 0.0)

    def extended_state(self, ap: Autopilot) -> Any:
        return mav.MAVLink_extended_sys_state_message(mav.MAV_VTOL_STATE_UNDEFINED, ap.landed_state)

    def home_position(self, ap: Autopilot) -> Any:
        lat, lon = self.home.to_global(ap.home_x_m, ap.home_y_m)
        return mav.MAVLink_home_position_message(
            int(lat * 1e7), int(lon * 1e7), int(self.home.alt_m * 1000), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
            0.0, 0.0, 0.0, int(self.clock_s() * 1e6),
        )  # fmt: skip

    def system_time(self, ap: Autopilot) -> Any:
        """UTC as the GPS gives it (0 until the fix, as ArduPilot sends it)."""
        unix_us = int((self.utc_start_s + self.clock_s()) * 1e6) if ap.gps_fixed else 0
        return mav.MAVLink_system_time_message(unix_us, self._boot_ms())

    def ekf_status(self, ap: Autopilot) -> Any:
        """EKF_STATUS_REPORT: attitude and velocity from boot, position (and the flags DroneKit's
        is_armable and QGroundControl's readiness read) once the GPS has its fix."""
        flags = mav.EKF_ATTITUDE | mav.EKF_VELOCITY_HORIZ | mav.EKF_VELOCITY_VERT | mav.EKF_POS_VERT_ABS
        if ap.gps_fixed:
            flags |= (mav.EKF_POS_HORIZ_REL | mav.EKF_POS_HORIZ_ABS | mav.EKF_PRED_POS_HORIZ_REL
                      | mav.EKF_PRED_POS_HORIZ_ABS | mav.EKF_POS_VERT_AGL)  # fmt: skip
        else:
            flags |= mav.EKF_CONST_POS_MODE
        return mav.MAVLink_ekf_status_report_message(flags, 0.02, 0.03, 0.02, 0.01, 0.0, 0.0)

    def vfr_hud(self, ap: Autopilot) -> Any:
        _, _, vx, vy = self._state()
        speed = math.hypot(vx, vy)
        throttle = 0 if not ap.armed else (35 if ap.flying else 0)
        return mav.MAVLink_vfr_hud_message(
            speed, speed, int(math.degrees(self._heading_rad(vx, vy))) % 360, throttle,
            self.home.alt_m + ap.alt_m, 0.0,
        )  # fmt: skip

    def battery_status(self, ap: Autopilot) -> Any:
        remaining = max(0, 100 - int(self.clock_s() / 60.0))  # the same 100-minute battery as SYS_STATUS
        cell_mv = 4200 - 3 * (100 - remaining)
        cells = [cell_mv] * 3 + [65535] * 7  # a 3S pack; 65535 = no such cell
        return mav.MAVLink_battery_status_message(
            0, mav.MAV_BATTERY_FUNCTION_ALL, mav.MAV_BATTERY_TYPE_LIPO, 3000, cells, 1000 if ap.armed else 50,
            -1, -1, remaining,
        )  # fmt: skip

    def autopilot_version(self, ap: Autopilot) -> Any:
        return mav.MAVLink_autopilot_version_message(
            CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0x1209, 0x5A01, UID_BASE | ap.sysid
        )
