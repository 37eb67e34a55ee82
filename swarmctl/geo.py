"""Local metres <-> WGS-84 around a home point (flat-earth, as SITL does over a few km).

World frame: x east, y north, altitude up, metres from the area's origin corner. MAVLink's local
frame is NED: north = y, east = x, down = -altitude.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

EARTH_RADIUS_M = 6378137.0  # WGS-84 equatorial radius


@dataclass(frozen=True)
class Home:
    lat_deg: float = 47.397742  # ArduPilot/PX4 SITL's default home (Zurich), a familiar map spot
    lon_deg: float = 8.545594
    alt_m: float = 488.0  # AMSL

    def to_global(self, x_east_m: float, y_north_m: float) -> tuple[float, float]:
        lat = self.lat_deg + math.degrees(y_north_m / EARTH_RADIUS_M)
        lon = self.lon_deg + math.degrees(x_east_m / (EARTH_RADIUS_M * math.cos(math.radians(self.lat_deg))))
        return lat, lon

    def to_local(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        y = math.radians(lat_deg - self.lat_deg) * EARTH_RADIUS_M
        x = math.radians(lon_deg - self.lon_deg) * EARTH_RADIUS_M * math.cos(math.radians(self.lat_deg))
        return x, y


DEFAULT_HOME = Home()
