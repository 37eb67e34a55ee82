"""The perceive stage (stages/perceive.py: the Kalman step of kalman.py, personal bests, the §4.3
reading history, the single-robot estimate of orientation.history_estimate and the plausibility and
expiry of estimates) compiled with numba, one (robot, frequency) pair at a time, for the batch engine.

The numpy code remains the definition; this follows it operation for operation, so the results are
the same bit for bit (tests/unit/test_perception_jit.py compares them): every product and sum is
grouped as numpy's left-to-right evaluation groups it, `np.maximum` is jit_numpy.np_max, a sum over
the history's last axis is numpy's pairwise sum (jit_numpy.np_sum) and one over a middle axis a
running total from +0, and `np.linalg.norm` over a pair is jit_numpy.np_norm2.
`error_model="numpy"`: a division by zero gives inf or NaN, as in numpy, where numba would raise.
Negative information (stages/perceive._ruled_out_own) is left to numpy: it reads the neighbours'
messages, which the engine gathers only when an estimate exists.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from .jit_numpy import np_hypot, np_max, np_norm2, np_sum

F64 = NDArray[np.float64]
B8 = NDArray[np.bool_]
I64 = NDArray[np.int64]


@numba.njit(cache=True, error_model="numpy")
def plausible_one(
    ex: float, ey: float, px: float, py: float, own_i: float, own_var: float, on: bool, power: float,
    tolerance_m: float, detect_range_m: float,
) -> bool:  # fmt: skip
    """stages/perceive.plausible for one estimate (ex, ey) seen from (px, py)."""
    d_est = np_norm2(ex - px, ey - py)
    detect = on and own_i > 0
    i_safe = own_i if detect else 1.0
    d_now = math.sqrt(power / i_safe)
    sigma = d_now / (2.0 * i_safe) * math.sqrt(np_max(own_var, 0.0))
    agree = abs(d_est - d_now) <= 3.0 * sigma + tolerance_m and d_est <= detect_range_m
    return math.isfinite(d_est) and (agree if detect else True)


@numba.njit(cache=True, error_model="numpy")
def _history_estimate(
    pos: F64, inten: F64, var: F64, n_valid: int, power: float, max_sigma_m: float, max_range_m: float,
    w: F64, t1: F64, t2: F64, t3: F64, t4: F64, t5: F64, t6: F64, t7: F64,
) -> tuple[float, float]:  # fmt: skip
    """orientation.history_estimate for one ring buffer: pos (H, 2), inten and var (H,), slots below
    `n_valid` filled. `w` and `t1`..`t7` are (H,) scratch rows. NaN, NaN where it cannot place one."""
    h = inten.shape[0]
    n = 0
    for j in range(h):
        v = j < n_valid and inten[j] > 0 and var[j] > 0
        i_safe = inten[j] if v else 1.0
        d2 = power / i_safe
        w[j] = (i_safe * i_safe) / ((d2 * d2) * var[j]) if v else 0.0
        t1[j] = d2 if v else 0.0  # dd
        n += v
    ws = np_max(np_sum(w, 0, h), 1e-300)
    xb0 = 0.0  # (pos * w[..., None]).sum(axis=-2): a middle axis, a running total
    xb1 = 0.0
    for j in range(h):
        xb0 += pos[j, 0] * w[j]
        xb1 += pos[j, 1] * w[j]
    xb0 /= ws
    xb1 /= ws
    for j in range(h):
        t2[j] = (0.0 + pos[j, 0] * pos[j, 0]) + pos[j, 1] * pos[j, 1]  # sq
        t3[j] = t2[j] * w[j]
        t4[j] = t1[j] * w[j]
    msq = np_sum(t3, 0, h) / ws
    mdd = np_sum(t4, 0, h) / ws
    for j in range(h):
        rhs = (t2[j] - msq) - (t1[j] - mdd)
        dx0 = pos[j, 0] - xb0
        dx1 = pos[j, 1] - xb1
        t3[j] = (w[j] * dx0) * dx0
        t4[j] = (w[j] * dx0) * dx1
        t5[j] = (w[j] * dx1) * dx1
        t6[j] = (w[j] * dx0) * rhs
        t7[j] = (w[j] * dx1) * rhs
    sxx = np_sum(t3, 0, h)
    sxy = np_sum(t4, 0, h)
    syy = np_sum(t5, 0, h)
    bx = np_sum(t6, 0, h)
    by = np_sum(t7, 0, h)
    det = sxx * syy - sxy * sxy
    ok = n >= 3 and det > 0
    safe_det = det if ok else 1.0
    sigma = math.sqrt((sxx + syy) / (4.0 * safe_det)) if ok else math.inf
    good = ok and sigma <= max_sigma_m
    sx = 0.5 * (syy * bx - sxy * by) / safe_det
    sy = 0.5 * (sxx * by - sxy * bx) / safe_det
    for j in range(h):
        v = j < n_valid and inten[j] > 0 and var[j] > 0
        if v and np_norm2(pos[j, 0] - sx, pos[j, 1] - sy) > max_range_m:
            good = False
    if good:
        return sx, sy
    return math.nan, math.nan


@numba.njit(cache=True, error_model="numpy")
def perceive_rows(
    step: int, pos: F64, z: F64, sensed: B8, holding: bool,
    kf_x: F64, kf_p: F64, kf_on: B8, best_i: F64, best_pos: F64, last_improve: I64,
    hist_pos: F64, hist_i: F64, hist_v: F64, hist_count: I64, est: F64, est_step: I64,
    dt: float, var_abs: float, var_rel: float, r: float, init_rate_var: float, u00: float, u01: float, u11: float,
    ao_history: bool, power: float, max_sigma_m: float, detect_range_m: float, tolerance_m: float, ttl_steps: int,
    own_i: F64, keep: B8,
) -> None:  # fmt: skip
    """Everything in place: the state arrays (copies the caller made) become the new ones, and
    `own_i` and `keep` (the plausible, unexpired estimates, before negative information) are filled.
    `holding`: the step has a sensed flag per robot (Observation.fresh given), and a robot whose
    sensor was silent keeps the filters' prediction."""
    b, m = z.shape
    h = hist_i.shape[2]
    scratch = np.empty((8, h))
    for i in range(b):
        for t in range(m):
            # kalman.kalman_step: predict, then the Joseph-form update, as numpy evaluates it
            zi = z[i, t]
            have = math.isfinite(zi) and not (holding and not sensed[i])
            on = kf_on[i, t]
            xa, xr = kf_x[i, t, 0], kf_x[i, t, 1]
            pa, pb, pc = kf_p[i, t, 0], kf_p[i, t, 1], kf_p[i, t, 2]
            lvl = np_max(xa, 0.0)
            qs = var_abs + var_rel * (lvl * lvl)
            q00, q01, q11 = u00 * qs, u01 * qs, u11 * qs
            x0 = xa + dt * xr
            x1 = xr
            p00 = pa + 2.0 * dt * pb + dt * dt * pc + q00
            p01 = pb + dt * pc + q01
            p11 = pc + q11
            zz = zi if have else 0.0
            s = p00 + r
            k0 = p00 / s
            k1 = p01 / s
            y = zz - x0
            upd = have and on
            coast = holding and not sensed[i] and on
            if upd:
                a = 1.0 - k0
                kf_x[i, t, 0] = x0 + k0 * y
                kf_x[i, t, 1] = x1 + k1 * y
                kf_p[i, t, 0] = a * a * p00 + k0 * k0 * r
                kf_p[i, t, 1] = a * (p01 - k1 * p00) + k0 * k1 * r
                kf_p[i, t, 2] = p11 - 2.0 * k1 * p01 + k1 * k1 * p00 + k1 * k1 * r
            elif coast:  # filterpy's predict() without update()
                kf_x[i, t, 0], kf_x[i, t, 1] = x0, x1
                kf_p[i, t, 0], kf_p[i, t, 1], kf_p[i, t, 2] = p00, p01, p11
            else:
                kf_x[i, t, 0] = zz if have else 0.0
                kf_x[i, t, 1] = 0.0
                kf_p[i, t, 0], kf_p[i, t, 1], kf_p[i, t, 2] = r, 0.0, init_rate_var
            now_on = have or coast
            kf_on[i, t] = now_on
            oi = kf_x[i, t, 0] if now_on else math.nan
            own_i[i, t] = oi
            measured = now_on and sensed[i]
            # personal bests (Eq. 11's x*_p); a NaN best counts as worse
            if measured and not (oi <= best_i[i, t]):
                best_i[i, t] = oi
                best_pos[i, t, 0], best_pos[i, t, 1] = pos[i, 0], pos[i, 1]
                last_improve[i, t] = step
            # the §4.3 ring buffer, and the estimate re-solved where a reading was added
            if measured:
                slot = hist_count[i, t] % h
                hist_pos[i, t, slot, 0], hist_pos[i, t, slot, 1] = pos[i, 0], pos[i, 1]
                hist_i[i, t, slot] = oi
                hist_v[i, t, slot] = kf_p[i, t, 0]
                hist_count[i, t] += 1
                if ao_history:
                    sx, sy = _history_estimate(
                        hist_pos[i, t], hist_i[i, t], hist_v[i, t], min(hist_count[i, t], h), power, max_sigma_m,
                        detect_range_m, scratch[0], scratch[1], scratch[2], scratch[3], scratch[4], scratch[5],
                        scratch[6], scratch[7],
                    )  # fmt: skip
                    if math.isfinite(sx):
                        est[i, t, 0], est[i, t, 1] = sx, sy
                        est_step[i, t] = step
            # perceive.plausible, then expiry
            ok = plausible_one(est[i, t, 0], est[i, t, 1], pos[i, 0], pos[i, 1], oi, kf_p[i, t, 0], now_on, power,
                               tolerance_m, detect_range_m)  # fmt: skip
            keep[i, t] = ok and step - est_step[i, t] <= ttl_steps


@numba.njit(cache=True, error_model="numpy")
def drop_ruled_out(
    est: F64, pos: F64, kf_on: B8, sensed: B8, valid: B8, slot: I64, nb_pos: F64, nb_sensed: B8, nb_i: F64,
    reach_m: float, keep: B8,
) -> None:  # fmt: skip
    """stages/perceive._ruled_out_own, in place on `keep` (B, M): an estimate is dropped where this
    robot read nothing on its frequency (a sensed step without a detection), or a neighbour heard this
    step did (its message sensed and its intensity NaN), from within reach_m of it (negative.ruled_out).
    The neighbours' records are rows slot (B, K) of nb_pos (R, 2), nb_sensed (R,), nb_i (R, M)."""
    b, m = keep.shape
    k = valid.shape[1]
    for i in range(b):
        for t in range(m):
            ex, ey = est[i, t, 0], est[i, t, 1]
            if not keep[i, t] or not math.isfinite(ex):
                continue
            out = not kf_on[i, t] and sensed[i] and np_hypot(pos[i, 0] - ex, pos[i, 1] - ey) < reach_m
            for j in range(k):
                if out:
                    break
                q = slot[i, j]
                if valid[i, j] and nb_sensed[q] and math.isnan(nb_i[q, t]):
                    out = np_hypot(nb_pos[q, 0] - ex, nb_pos[q, 1] - ey) < reach_m
            keep[i, t] = not out
