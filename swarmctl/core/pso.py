"""Particle swarm velocity updates: standard PSO ("algorithm 2", Zhang 2014) and AO-PSO (Eq. 11).

    standard:  v' = w v + w_p r1 (x*_p - x) + w_n r2 (x*_n - x)
    AO-PSO, N_d >= 3:  v' = w v + w_p r1 (x*_p - x) + w_n u(L - d_fs) (x*_n - x) + w_n e(d_fs - L) (x_sz - x)
    AO-PSO, N_d < 3:   the standard update, or with the §4.3 single-robot estimate as x_sz if one exists

Eq. 11 prints both bests as x*; we read (docs/model.md) the first as the personal best x*_p and the second as
the sub-swarm best x*_n. r1, r2 are per-dimension uniforms (the rand() of Eq. 11); Eq. 13 then moves
the robot by v' (after the Vmax clamp of §2.5, done by the caller).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


def pso_velocity(
    v: F64, x: F64, personal: F64, social: F64, *, w: float, wp: float, wn: float, r1: F64, r2: F64
) -> F64:
    """Batched update; a NaN personal or social best contributes nothing (robot has none yet).
    r2 = 1 gives the deterministic social pull of Eq. 11's AO branches."""
    pt = np.where(np.isfinite(personal), personal - x, 0.0)
    st = np.where(np.isfinite(social), social - x, 0.0)
    return w * v + wp * r1 * pt + wn * r2 * st
