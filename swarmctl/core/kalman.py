"""Kalman filter over each (robot, frequency) intensity reading, batched over any leading shape.

State [I, dI/dt] with a white-noise-acceleration model (filterpy's `Q_discrete_white_noise`): a moving
robot sees the intensity ramp (dI/dd = -2P/d^3), so a constant-level model would lag. The ramp's
curvature grows with the level itself (d2I/dt2 = 6 P v^2 / d^4 on a straight approach), so the
process variance is `process_var_abs + process_var_rel * I^2`: smooth far out where the noise
matters, quick close in where the signal dwarfs it. The matrices and the predict/update equations
are filterpy's (`Q_discrete_white_noise(dim=2)`, `KalmanFilter` with its Joseph-form update) written
out for a 2-state, 1-measurement filter, so that thousands run as one numpy expression and a robot
process does not import filterpy at run time: filterpy imports scipy (~490 modules, ~40 MiB per
process), which a robot on a companion computer should not pay for a 2x2 matrix.
tests/unit/test_kalman.py checks Q against `Q_discrete_white_noise` and every step against
`filterpy.kalman.KalmanFilter` itself.

Covariance is stored symmetric as [p00, p01, p11] in the last axis.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray


@lru_cache(maxsize=16)
def process_noise(dt_s: float, var: float) -> tuple[float, float, float]:
    """[q00, q01, q11] of the discrete white-noise acceleration model (Bar-Shalom et al. 2001, p. 274),
    exactly as filterpy's `Q_discrete_white_noise(dim=2, dt, var)` builds it: var * G G' with
    G = [dt^2 / 2, dt]."""
    q00 = 0.25 * dt_s**4 * var
    q01 = 0.5 * dt_s**3 * var
    q11 = dt_s**2 * var
    return q00, q01, q11


@dataclass(frozen=True)
class KalmanParams:
    dt_s: float
    process_var_abs: float
    process_var_rel: float
    measurement_var: float
    init_rate_var: float

    @property
    def q_unit(self) -> tuple[float, float, float]:
        """Q for unit acceleration variance; scaled per filter by its level."""
        return process_noise(self.dt_s, 1.0)

    def process_var(self, level: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.process_var_abs + self.process_var_rel * np.maximum(level, 0.0) ** 2


def kalman_step(
    x: NDArray[np.float64],
    p: NDArray[np.float64],
    on: NDArray[np.bool_],
    z: NDArray[np.float64],
    prm: KalmanParams,
    hold: NDArray[np.bool_] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """One predict + update. `z` is NaN where there is no reading; such filters are reset (the robot
    has left the detection disc, so its old estimate says nothing about the next entry).
    Filters that get their first reading are initialised on it. `hold` marks filters whose sensor was
    silent this step (no sample, as opposed to an empty one): those running keep the prediction alone
    (x = F x, P = F P F' + Q, the variance growing), the others stay off. Returns new (x, p, on)."""
    have = np.isfinite(z)
    if hold is not None:
        have = have & ~hold
    u00, u01, u11 = prm.q_unit
    qs = prm.process_var(x[..., 0])
    q00, q01, q11 = u00 * qs, u01 * qs, u11 * qs
    dt = prm.dt_s
    r = prm.measurement_var
    # predict: x = F x, P = F P F' + Q with F = [[1, dt], [0, 1]]
    x0 = x[..., 0] + dt * x[..., 1]
    x1 = x[..., 1]
    p00 = p[..., 0] + 2.0 * dt * p[..., 1] + dt * dt * p[..., 2] + q00
    p01 = p[..., 1] + dt * p[..., 2] + q01
    p11 = p[..., 2] + q11
    # update (H = [1, 0]); Joseph form P = (I-KH) P (I-KH)' + K R K', as filterpy does
    zz = np.where(have, z, 0.0)
    s = p00 + r
    k0 = p00 / s
    k1 = p01 / s
    y = zz - x0
    u0 = x0 + k0 * y
    u1 = x1 + k1 * y
    a = 1.0 - k0
    n00 = a * a * p00 + k0 * k0 * r
    n01 = a * (p01 - k1 * p00) + k0 * k1 * r
    n11 = p11 - 2.0 * k1 * p01 + k1 * k1 * p00 + k1 * k1 * r
    upd = have & on
    init = have & ~on
    out_x = np.empty_like(x)
    out_p = np.empty_like(p)
    out_x[..., 0] = np.where(upd, u0, np.where(init, zz, 0.0))
    out_x[..., 1] = np.where(upd, u1, 0.0)
    out_p[..., 0] = np.where(upd, n00, r)
    out_p[..., 1] = np.where(upd, n01, 0.0)
    out_p[..., 2] = np.where(upd, n11, prm.init_rate_var)
    if hold is None:
        return out_x, out_p, have
    coast = hold & on  # filterpy's predict() without update()
    out_x[..., 0] = np.where(coast, x0, out_x[..., 0])
    out_x[..., 1] = np.where(coast, x1, out_x[..., 1])
    out_p[..., 0] = np.where(coast, p00, out_p[..., 0])
    out_p[..., 1] = np.where(coast, p01, out_p[..., 1])
    out_p[..., 2] = np.where(coast, p11, out_p[..., 2])
    return out_x, out_p, have | coast
