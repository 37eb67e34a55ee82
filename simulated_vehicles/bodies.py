"""What a flight step takes: the world's bodies and the flight's limits. Both kernels take them, the
compiled one (kinematics, for the batch engine) and its numpy twin (flight_numpy, for the vehicle
host), so they are named here, where importing them loads neither numba nor the kernels."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


class Bodies(NamedTuple):
    """The world's bodies and what their flight accumulates; every array is updated in place."""

    pos: F64  # (E, N, 2)
    vel: F64  # (E, N, 2)
    path: F64  # (E, N) distance flown
    rr_touch: NDArray[np.bool_]  # (E, N, N) robot pairs in contact now (i < j)
    rt_touch: NDArray[np.bool_]  # (E, N, M) robot-target pairs in contact now
    robot_contacts: NDArray[np.int64]  # (E,) contacts counted so far
    target_contacts: NDArray[np.int64]  # (E,)
    alt: F64  # (E, N) altitude, m, held through the step (the batch engine's: all 0)
    parked: NDArray[np.bool_]  # (E, N) on the ground, disarmed (the batch engine's: none)


class Limits(NamedTuple):
    dt: float  # one segment, s
    vmax: float
    amax: float
    lo_x: float  # the fence (the area shrunk by the robot radius)
    lo_y: float
    hi_x: float
    hi_y: float
    robot_r: float
    target_r: float
