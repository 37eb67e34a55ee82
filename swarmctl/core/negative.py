"""Negative information: a robot that reads nothing on a frequency rules the source out of its
detection disc. Nothing is sensed beyond Rmax and everything is sensed inside it (Eq. 1 with the
detector's range), so an estimate that lies within Rmax of a robot whose reading on that frequency is
known to be empty this step (the robot's own, or a neighbour's message) cannot be right, however
many robots gossip it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
B8 = NDArray[np.bool_]


def ruled_out(est_m: F64, observer_m: F64, reads_nothing: B8, reach_m: float) -> B8:
    """est_m (..., 2); observer_m (..., K, 2) and reads_nothing (..., K): observers whose reading on
    the estimate's frequency is known and empty. True where one of them lies within reach_m."""
    d = np.hypot(observer_m[..., 0] - est_m[..., None, 0], observer_m[..., 1] - est_m[..., None, 1])
    out: B8 = (reads_nothing & (d < reach_m)).any(axis=-1) & np.isfinite(est_m[..., 0])
    return out
