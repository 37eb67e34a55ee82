"""Radio range as key expressions: which grid cells a communication disc touches.

Zenoh knows nothing of distance, so a robot publishes under the key of its grid cell (side >= Rcom)
and subscribes only to the cells its disc of radius Rcom touches: the router then forwards only
nearby traffic, and the receiver makes the exact distance check (swarmctl.core.controller).
"""

from __future__ import annotations

import math


def cell_of(x_m: float, y_m: float, cell_m: float) -> tuple[int, int]:
    return math.floor(x_m / cell_m), math.floor(y_m / cell_m)


def cells_touching_disc(x_m: float, y_m: float, radius_m: float, cell_m: float) -> set[tuple[int, int]]:
    """Every cell whose square comes within radius_m of (x, y)."""
    out = set()
    for cx in range(math.floor((x_m - radius_m) / cell_m), math.floor((x_m + radius_m) / cell_m) + 1):
        for cy in range(math.floor((y_m - radius_m) / cell_m), math.floor((y_m + radius_m) / cell_m) + 1):
            nx = min(max(x_m, cx * cell_m), (cx + 1) * cell_m)
            ny = min(max(y_m, cy * cell_m), (cy + 1) * cell_m)
            if math.hypot(nx - x_m, ny - y_m) <= radius_m:
                out.add((cx, cy))
    return out
