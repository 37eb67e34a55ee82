"""The swept-ground grid a state message may carry (`swept`, sector sweep only): its shape.

The area is cut into square cells of Rmax / 2 from the swarm frame's origin, `columns` along x (east)
and `rows` along y (north); cell (ix, iy) is bit iy * columns + ix of the packed bytes, least
significant bit first. Robots OR each other's grids into their own (swarmctl.core.sweep); a ground
station draws them. Both sides compute the shape here, from the area and Rmax.
"""

from __future__ import annotations

import math


def grid_shape(area: tuple[float, float], detect_range_m: float) -> tuple[int, int, float]:
    """(columns, rows, cell size): cells of Rmax / 2, so a pass within 0.7 Rmax of a cell's centre
    senses all of it but its corners."""
    cell = detect_range_m / 2.0
    return max(1, math.ceil(area[0] / cell)), max(1, math.ceil(area[1] / cell)), cell


def grid_bytes(area: tuple[float, float], detect_range_m: float) -> int:
    nx, ny, _ = grid_shape(area, detect_range_m)
    return (nx * ny + 7) // 8
