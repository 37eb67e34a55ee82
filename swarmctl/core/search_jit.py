"""The particle swarm search of the steer stage (stages/steer.py: `social_pull`, Eq. 7-10's three-robot
estimate of orientation.py, the §4.3 fallback, negative information, Eq. 11's velocity of pso.py and the
lone detector's orbit) compiled with numba, one searching robot at a time, for the batch engine.

The numpy code remains the definition; this follows it operation for operation, so the results are
the same bit for bit (tests/unit/test_search_jit.py compares them). numpy's rules that matter here:
`np.argmax` takes the first maximum, the stable `argsort` of -I keeps ties in slot order, a sum over
three range sigmas is a running total from +0, `np.linalg.norm` of a pair is jit_numpy.np_norm2 while
`np.hypot` is jit_numpy.np_hypot, and the orbit's cos and sin come in computed by numpy. Homing search
(Search.HOMING) stays numpy.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from .jit_numpy import circle_points, np_hypot, np_max, np_min, np_norm2
from .perception_jit import plausible_one
from .rng_jit import lane_uniform

F64 = NDArray[np.float64]
B8 = NDArray[np.bool_]
I64 = NDArray[np.int64]
U64 = NDArray[np.uint64]


@numba.njit(cache=True, error_model="numpy")
def _ruled_out(ex: float, ey: float, cur_p: F64, nothing: B8, n: int, reach_m: float) -> bool:
    """negative.ruled_out for one estimate against n observers (cur_p (n, 2), nothing (n,))."""
    if not math.isfinite(ex):
        return False
    for j in range(n):
        if nothing[j] and np_hypot(cur_p[j, 0] - ex, cur_p[j, 1] - ey) < reach_m:
            return True
    return False


@numba.njit(cache=True, error_model="numpy")
def _three_robot(p: F64, d: F64, tol: float) -> tuple[float, float]:
    """orientation.three_robot_estimate: p (3, 2) best first, d (3,) ranges. NaN where it cannot choose."""
    dx, dy = p[1, 0] - p[0, 0], p[1, 1] - p[0, 1]
    s1x, s1y, s2x, s2y, ok = circle_points(p[0, 0], p[0, 1], dx, dy, np_hypot(dx, dy), d[0], d[1])
    # choose_intersection (Eq. 9-10)
    e1 = abs(np_norm2(p[2, 0] - s1x, p[2, 1] - s1y) - d[2])
    e2 = abs(np_norm2(p[2, 0] - s2x, p[2, 1] - s2y) - d[2])
    pick1 = e1 < tol and tol < e2
    pick2 = e2 < tol and tol < e1
    close = np_norm2(s1x - s2x, s1y - s2y) < tol and np_min(e1, e2) < tol
    pick1 = pick1 or (close and e1 <= e2)
    pick2 = pick2 or (close and e2 < e1)
    if not ok:
        return math.nan, math.nan
    if pick1:
        return s1x, s1y
    if pick2:
        return s2x, s2y
    return math.nan, math.nan


@numba.njit(cache=True, error_model="numpy")
def _orbit(vx: float, vy: float, c: float, s: float, speed: float) -> tuple[float, float]:
    """steer._orbit: rotate by the angle of cos c, sin s at full speed (+x if the robot was still)."""
    rx, ry = c * vx - s * vy, s * vx + c * vy
    n = np_hypot(rx, ry)
    if n > 1e-9:
        nn = np_max(n, 1e-9)
        return rx / nn * speed, ry / nn * speed
    return 1.0 * speed, 0.0 * speed


@numba.njit(cache=True, error_model="numpy")
def search_rows(
    step: int, rows: I64, target: I64, pos: F64, vel: F64, own_i: F64, own_var: F64, best_i: F64,
    best_pos: F64, est: F64, est_step: I64, seed: U64, robot_id: I64, step_key: np.uint64, stream: np.uint64,
    valid: B8, slot: I64, nb_best_i: F64, nb_best_pos: F64, nb_i: F64, nb_pos: F64, nb_sensed: B8,
    nb_est_step: I64, nb_est: F64,
    ao: bool, eq10: bool, negative: bool, orbit_on: bool, power: float, noise_var: float, sigmas: float,
    tolerance_m: float, baseline_m: float, detect_range_m: float, ttl_steps: int, reach_m: float,
    w: float, wp: float, wn: float, turn_cos: float, turn_sin: float, vmax: float, out: F64,
) -> None:  # fmt: skip
    """out (S, 2): the velocity of each searching robot (rows (S,) of the batch, target (S,)), as
    steer._search. Arrays of the batch are (B, ...) and indexed by rows; neighbour messages are rows
    slot (B, K) of the (R, ...) tables. The AO estimates adopted are written into est and est_step (B, M),
    as _search writes them into the perception's. `seed` (B,) as uint64 bits and `step_key` key the
    random terms, as divide_rows' response draws."""
    k = valid.shape[1]
    m = own_i.shape[1]
    cur_i = np.empty(k + 1)
    cur_p = np.empty((k + 1, 2))
    nothing = np.empty(k + 1, np.bool_)
    ck = np.empty(k + 1)
    n_best = np.empty(k)
    top = np.empty(3, np.int64)
    tp = np.empty((3, 2))
    d = np.empty(3)
    for s in range(rows.shape[0]):
        i = rows[s]
        t_raw = target[s]
        t = max(t_raw, 0)  # np.clip(target, 0, None), as social_pull reads
        px, py = pos[i, 0], pos[i, 1]
        # the sub-swarm best x*_n (self first, then the slots; numpy's first maximum)
        g_key = best_i[i, t] if math.isfinite(best_i[i, t]) else -math.inf
        gx, gy = best_pos[i, t, 0], best_pos[i, t, 1]
        for j in range(k):
            q = slot[i, j]
            n_best[j] = nb_best_i[q, t] if valid[i, j] else math.nan
            key = n_best[j] if math.isfinite(n_best[j]) else -math.inf
            if key > g_key:
                g_key, gx, gy = key, nb_best_pos[q, t, 0], nb_best_pos[q, t, 1]
        if not math.isfinite(g_key):
            gx, gy = math.nan, math.nan
        # this step's readings on the target: self first, then the neighbours heard
        cur_i[0] = own_i[i, t]
        cur_p[0, 0], cur_p[0, 1] = px, py
        nothing[0] = not math.isfinite(own_i[i, t])
        for j in range(k):
            q = slot[i, j]
            cur_i[j + 1] = nb_i[q, t] if valid[i, j] else math.nan
            cur_p[j + 1, 0], cur_p[j + 1, 1] = nb_pos[q, 0], nb_pos[q, 1]
            nothing[j + 1] = valid[i, j] and nb_sensed[q] and not math.isfinite(cur_i[j + 1])
        n_d = 0
        for j in range(k + 1):
            ck[j] = cur_i[j] if math.isfinite(cur_i[j]) else -math.inf
            n_d += math.isfinite(ck[j])
        ex, ey = math.nan, math.nan
        deterministic = False
        from3 = False
        if ao:
            three = n_d >= 3 and eq10
            d_fs = 0.0
            if k + 1 >= 3 and eq10:
                # the three strongest, ties in slot order (numpy's stable argsort of -I)
                for a in range(3):
                    best = -1
                    for j in range(k + 1):
                        taken = False
                        for b in range(a):
                            taken = taken or top[b] == j
                        if not taken and (best < 0 or -ck[j] < -ck[best]):
                            best = j
                    top[a] = best
                for a in range(3):
                    tp[a, 0], tp[a, 1] = cur_p[top[a], 0], cur_p[top[a], 1]
                ss = 0.0
                for a in range(3):
                    ti = ck[top[a]] if three else 1.0
                    d[a] = math.sqrt(power / ti) if ti > 0 else math.inf  # signal.distance_from_intensity
                    tv = own_var[i, t] if top[a] == 0 else noise_var
                    sig = d[a] / (2.0 * ti) * math.sqrt(np_max(tv, 0.0))
                    ss += sig * sig
                tol = np_max(sigmas * math.sqrt(ss), tolerance_m)
                e3x, e3y = _three_robot(tp, d, tol)
                d_fs = np_norm2(tp[0, 0] - tp[1, 0], tp[0, 1] - tp[1, 1])
                inside = True
                for a in range(3):
                    inside = inside and np_norm2(tp[a, 0] - e3x, tp[a, 1] - e3y) <= detect_range_m
                use3 = three and d_fs >= baseline_m and math.isfinite(e3x) and inside
                if use3 and negative:
                    use3 = not _ruled_out(e3x, e3y, cur_p, nothing, k + 1, reach_m)
                deterministic = deterministic or three
                if use3:
                    ex, ey = e3x, e3y
                from3 = use3
            # §4.3: own estimate first, else the strongest neighbour's (fresh ones only)
            fallback = not three or (three and not math.isfinite(ex) and d_fs >= baseline_m)
            pick_key, hx, hy = -math.inf, math.nan, math.nan
            for j in range(k):
                q = slot[i, j]
                fresh = valid[i, j] and step - nb_est_step[q, t] <= ttl_steps
                nx = nb_est[q, t, 0] if fresh else math.nan
                nk = (n_best[j] if math.isfinite(n_best[j]) else 0.0) if math.isfinite(nx) else -math.inf
                if j == 0 or nk > pick_key:
                    pick_key = nk
                    hx, hy = (nb_est[q, t, 0], nb_est[q, t, 1]) if fresh else (math.nan, math.nan)
            if not math.isfinite(pick_key):
                hx, hy = math.nan, math.nan
            ox, oy = est[i, t, 0], est[i, t, 1]
            sx, sy = (ox, oy) if math.isfinite(ox) else (hx, hy)
            on_t = math.isfinite(own_i[i, t])
            ok1 = plausible_one(sx, sy, px, py, own_i[i, t], own_var[i, t], on_t, power, tolerance_m, detect_range_m)
            if ok1 and negative:
                ok1 = not _ruled_out(sx, sy, cur_p, nothing, k + 1, reach_m)
            if fallback and ok1:
                ex, ey = sx, sy
                deterministic = True
        lone = n_d < 3 and math.isfinite(own_i[i, t]) and not deterministic and not math.isfinite(ex)
        # Eq. 11 (pso.pso_velocity): social pull to the estimate where there is one, else to x*_n
        socx, socy = (ex, ey) if math.isfinite(ex) else (gx, gy)
        vx, vy = vel[i, 0], vel[i, 1]
        mbx, mby = best_pos[i, t, 0], best_pos[i, t, 1]
        # Eq. 11's rand() terms: rng.uniform(seed, robot_id, step, STREAM_PSO, (2, 2)) drawn here, lane
        # by lane (the same numbers: each lane is its own hash), and r2 only where it is read
        sd, rid = seed[i], np.uint64(robot_id[i])
        r1x, r1y = lane_uniform(sd, rid, step_key, stream, 0), lane_uniform(sd, rid, step_key, stream, 1)
        r2x, r2y = 1.0, 1.0
        if not deterministic:
            r2x, r2y = lane_uniform(sd, rid, step_key, stream, 2), lane_uniform(sd, rid, step_key, stream, 3)
        ptx = mbx - px if math.isfinite(mbx) else 0.0
        pty = mby - py if math.isfinite(mby) else 0.0
        stx = socx - px if math.isfinite(socx) else 0.0
        sty = socy - py if math.isfinite(socy) else 0.0
        out[s, 0] = w * vx + wp * r1x * ptx + wn * r2x * stx
        out[s, 1] = w * vy + wp * r1y * pty + wn * r2y * sty
        if lone and orbit_on:
            out[s, 0], out[s, 1] = _orbit(vx, vy, turn_cos, turn_sin, vmax)
        # the estimate adopted goes into the perception's arrays (a fresh Eq. 10 one restarts its clock)
        if math.isfinite(ex):
            tw = t_raw if t_raw >= 0 else t_raw + m  # numpy's index wrap, as _search writes
            est[i, tw, 0], est[i, tw, 1] = ex, ey
            if from3:
                est_step[i, tw] = step
