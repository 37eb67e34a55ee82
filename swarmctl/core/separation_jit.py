"""The separation filter's row loop (stage 6, stages/separate.py) compiled with numba, for the batch engine.

It is the same arithmetic as the numpy code in stages/separate.py (`_filter_rows`), operation for
operation and in the same order, so that both give the same setpoints bit for bit
(tests/unit/test_separation_jit.py holds them to it, on built inputs and whole episodes). Only work
whose result is known is left out: candidates after the first clean one in the order of their cost
(the pick cannot be another), and rows that turn out near nothing (their setpoint stays). What that
takes, and why it matters: a robot's setpoint picks the nearest clean candidate, so one differing
last bit can flip a near-tie and send an episode elsewhere. Hence:
* sums are numpy's pairwise summation, not a running total (jit_numpy.np_sum);
* `np.maximum`, `np.minimum`, `np.clip` and `np.argmin` keep numpy's rules for NaN and for a tie
  between +0 and -0 (jit_numpy, and `_pick` here);
* values numpy takes from functions with vectorised implementations of their own (r**3, the ring's
  sines and cosines) come in computed by numpy.
Only the batch engine uses it: for one robot (B = 1) numpy's overhead is spread over few rows and the
filter is under a tenth of a decision, so a robot process does not pay numba's import and compile
(docs/architecture.md "Compiled stages").
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from .jit_numpy import circle_points, np_clip, np_hypot, np_hypot_many, np_max, np_min, np_nan_to_num, np_sum

F64 = NDArray[np.float64]
B8 = NDArray[np.bool_]
I64 = NDArray[np.int64]

_CLEAN = 1e-9  # a violation this small is none (separation.pick)


@numba.njit(cache=True)
def _peak(w0: float, wc: float, t: float, dt: float) -> float:
    """separation._peak for one (candidate, bearing)."""
    end = (w0 + wc) * (t / 2.0) + wc * (dt - t)
    mid = 0.0
    if w0 > 0 and wc < 0:
        mid = (w0 * w0) * t / (2.0 * (w0 - wc))
    return np_max(np_max(end, mid), 0.0)


@numba.njit(cache=True)
def _pick(dx: float, dy: float, cand: F64, viol: F64, n: int) -> int:
    """separation.pick's argmin (numpy's: the first minimum, and a NaN before anything)."""
    best, best_key = 0, 0.0
    for j in range(n):
        cost = np_hypot(cand[j, 0] - dx, cand[j, 1] - dy)
        key = cost if viol[j] <= _CLEAN else 1e6 + viol[j] * 1e3 + cost * 1e-3
        if key != key:
            return j
        if j == 0 or key < best_key:
            best, best_key = j, key
    return best


@numba.njit(cache=True)
def near_neighbours(rows: I64, pos: F64, nb_next: F64, slot: I64, nb_valid: B8, pair_reach: float, near_nb: B8) -> int:
    """near_nb[r, j]: is robot rows[r]'s neighbour in slot j valid and within pair_reach of it at its
    next position, hypot(dx, dy) < pair_reach, as numpy decides it? Returns the most any row has.
    pair_reach > 0 and pair_reach**2 a normal number (it is metres: >= 1)."""
    n_rows, n_slots = rows.shape[0], nb_valid.shape[1]
    sure_in, sure_out = pair_reach * pair_reach * (1.0 - 1e-9), pair_reach * pair_reach * (1.0 + 1e-9)
    most = 0
    for r in range(n_rows):
        g = rows[r]
        c = 0
        unsure = False
        for j in range(n_slots):
            # decided by the squares wherever they can tell (they are within a few units in the last
            # place of it: a margin of 1e-9 is far more than enough). An overflow (s2 = inf) is far; a
            # NaN, or a pair within rounding of the reach, is unsure: the row is then done again with
            # hypot. No branch in this loop: it is the filter's busiest.
            q = slot[g, j]
            dx, dy = nb_next[q, 0] - pos[g, 0], nb_next[q, 1] - pos[g, 1]
            s2 = dx * dx + dy * dy
            sure_near, sure_far = s2 < sure_in, s2 > sure_out
            near_nb[r, j] = nb_valid[g, j] & sure_near
            unsure |= nb_valid[g, j] & ~(sure_near | sure_far)
            c += near_nb[r, j]
        if unsure:
            c = 0
            for j in range(n_slots):
                q = slot[g, j]
                dx, dy = nb_next[q, 0] - pos[g, 0], nb_next[q, 1] - pos[g, 1]
                s2 = dx * dx + dy * dy
                near_j = s2 < sure_in
                if not (near_j or s2 > sure_out):
                    near_j = np_hypot(dx, dy) < pair_reach
                near_nb[r, j] = nb_valid[g, j] & near_j
                c += near_nb[r, j]
        most = max(most, c)
    return most


@numba.njit(cache=True)
def filter_rows(
    cmd: F64, rows: I64, pos: F64, v0: F64, nb_next: F64, slot: I64, nb_valid: B8,
    prev_p: F64, r_prev: F64, r_now: F64, r_lo: F64, near: B8, sig_d: F64, ring: F64,
    d_min: float, pair_reach: float, gamma: float, accel: float, dt: float, d_keep: float,
    lo_x: float, lo_y: float, hi_x: float, hi_y: float,
) -> None:  # fmt: skip
    """Replace, in place, cmd[g] by the nearest setpoint that keeps robot g clear, for each g of `rows`,
    as the numpy `_filter_rows` of stages/separate.py does. The arrays are every robot's (B, ...), read
    at `rows` only, and the neighbours' next positions rows `slot` (B, K) of nb_next (R, 2): nothing is
    copied out. Their shapes must agree (the caller checks: nothing here is bounds-checked).
    pair_reach > 0."""
    n_rows, n_slots = rows.shape[0], nb_valid.shape[1]
    n_m = r_now.shape[1]
    scales = (1.0, 0.7, 0.45, 0.25, 0.1, 0.0)
    # The neighbours are packed, nearest first, into as many columns as the busiest row needs: the
    # columns summed (padding included) decide numpy's summation order, so the width is the batch's.
    near_nb = np.empty((n_rows, n_slots), np.bool_)
    width = max(near_neighbours(rows, pos, nb_next, slot, nb_valid, pair_reach, near_nb), 1)
    k = min(width, n_slots)
    # A row near no target adds +0 for the targets (numpy sums their zeros): it skips them, as numpy
    # skips them all when no row is near one.
    row_t = np.zeros(n_rows, np.bool_)
    for r in range(n_rows):
        for j in range(n_m):
            row_t[r] = row_t[r] or near[rows[r], j]
    dist = np.empty(n_slots)
    is_near = np.empty(n_slots, np.bool_)
    sel = np.empty(n_slots, np.int64)
    u = np.empty((max(k, 1), 2))
    gap = np.empty(max(k, 1))
    ok = np.zeros(max(k, 1), np.bool_)
    u_pt = np.zeros((2 * n_m, 2))
    gap_pt = np.zeros(2 * n_m)
    pt_ok = np.zeros(2 * n_m, np.bool_)
    gap_blind = np.zeros(n_m)
    blind = np.zeros(n_m, np.bool_)
    scratch = np.empty(max(k, 2 * n_m, 1))
    n_ring = ring.shape[0]
    spare = 7 + n_ring  # the desired setpoint's own slot, after the candidates and the ring
    cand = np.empty((spare + 1, 2))
    viol = np.empty(spare + 1)
    cost = np.empty(7)
    order = np.zeros(7, np.int64)
    tried = 0
    g1 = gamma * (1.0 - gamma)
    n_pt = 2 * n_m
    ramp_far2 = ramp_far_squared(accel, dt)
    for r in range(n_rows):
        g = rows[r]
        px, py = pos[g, 0], pos[g, 1]
        # nearest first (a stable sort: ties keep slot order), then the slots not near, in slot order
        n_near = 0
        for j in range(n_slots):
            is_near[j] = near_nb[r, j]
            if is_near[j]:
                dist[j] = np_hypot(nb_next[slot[g, j], 0] - px, nb_next[slot[g, j], 1] - py)
                a = n_near
                while a > 0 and dist[sel[a - 1]] > dist[j]:
                    sel[a] = sel[a - 1]
                    a -= 1
                sel[a] = j
                n_near += 1
        if n_near == 0 and not row_t[r]:
            # near nothing after all (its neighbours were within a step's reach of it, not now): every
            # term is zero, so the desired setpoint is clean and stays (its row adds nothing to `k`)
            continue
        fill = n_near
        for j in range(n_slots):
            if fill >= k:
                break
            if not is_near[j]:
                sel[fill] = j
                fill += 1
        for q in range(k):
            j = sel[q]
            ok[q] = q < n_near
            if not ok[q] and q > 0:  # padding: only slot 0's bearing is ever read (the slide candidate)
                u[q, 0], u[q, 1], gap[q] = 0.0, 0.0, 0.0
                continue
            nx, ny = nb_next[slot[g, j], 0] - px, nb_next[slot[g, j], 1] - py
            d = dist[j] if ok[q] else np_hypot(nx, ny)
            dd = np_max(d, 1e-9)
            u[q, 0] = nx / dd
            u[q, 1] = ny / dd
            gap[q] = d - d_min
        targets = row_t[r]
        if targets:
            _target_geometry(g, px, py, prev_p, r_prev, r_now, r_lo, near, sig_d, d_keep,
                             u_pt, gap_pt, pt_ok, gap_blind, blind)  # fmt: skip
        v0x, v0y = v0[g, 0], v0[g, 1]
        dx, dy = cmd[g, 0], cmd[g, 1]
        cand[spare, 0], cand[spare, 1] = dx, dy
        speed0 = np_hypot(v0x, v0y) if targets else 0.0  # the blind rule's, the same for every candidate
        # Most of the time the desired setpoint breaks no rule; where it does, try it shorter or sliding
        # past the nearest neighbour, and only then a ring of headings. One loop evaluates each set of
        # candidates: its body is written once and inline, as a function taking this many arrays would
        # cost numba ~30 atomic reference counts a call.
        first, last, stage = spare, spare + 1, 0
        while True:
            # how far each candidate breaks the rules against the row's packed neighbours and targets
            # (separation's pair_violation + obstacle_violation + blind_violation, summed as numpy does)
            for c in range(first, last):
                cx, cy = cand[c, 0], cand[c, 1]
                t = _ramp(cx - v0x, cy - v0y, accel, dt, ramp_far2)
                brake = (cx * cx + cy * cy) / (2.0 * accel)  # braking_m
                for q in range(k):
                    if ok[q]:
                        ux, uy = u[q, 0], u[q, 1]
                        peak = _peak(v0x * ux + v0y * uy, cx * ux + cy * uy, t, dt)
                        h = gap[q]
                        scratch[q] = np_max(peak - gamma * h / 2.0, 0.0) + np_max(brake - g1 * h / 2.0, 0.0)
                    else:
                        scratch[q] = 0.0
                total = np_sum(scratch, 0, k)
                if targets:
                    for p in range(n_pt):
                        if pt_ok[p]:
                            ux, uy = u_pt[p, 0], u_pt[p, 1]
                            peak = _peak(v0x * ux + v0y * uy, cx * ux + cy * uy, t, dt)
                            scratch[p] = np_max(peak + brake - gap_pt[p], 0.0)
                        else:
                            scratch[p] = 0.0
                    obstacles = np_sum(scratch, 0, n_pt)
                    reach = np_max(speed0, np_hypot(cx, cy)) * dt + brake
                    for j in range(n_m):
                        scratch[j] = np_max(reach - gap_blind[j], 0.0) if blind[j] else 0.0
                    obstacles += np_sum(scratch, 0, n_m)
                    total = total + obstacles
                viol[c] = total
            if stage == 0:  # the desired setpoint
                if not viol[spare] > _CLEAN:
                    break
                wx, wy = (u[0, 0], u[0, 1]) if k > 0 else (0.0, 0.0)
                for s in range(6):
                    cand[s, 0], cand[s, 1] = dx * scales[s], dy * scales[s]
                towards = np_max(dx * wx + dy * wy, 0.0)
                cand[6, 0], cand[6, 1] = dx - towards * wx, dy - towards * wy
                for s in range(7):  # the fence, as separate._fence
                    cand[s, 0] = _fence_one(px, cand[s, 0], lo_x, hi_x, dt)
                    cand[s, 1] = _fence_one(py, cand[s, 1], lo_y, hi_y, dt)
                # separation.pick takes the nearest clean candidate, so they are tried nearest first and
                # the first clean one is the pick (3.2 of the seven tried, on average). That holds where
                # every key is a number: a clean key (its cost) then sorts before any other (1e6 + ...),
                # and argmin's ties go to the lower index, as here. Where an input is not finite, or a
                # violation tried is NaN (finite inputs near overflow can make inf / inf), all seven
                # are evaluated and picked from as numpy does: argmin takes the first NaN.
                fast = _finite_row(dx, dy, v0x, v0y, k, ok, u, gap, targets, n_pt, pt_ok, u_pt, gap_pt, gap_blind)
                fast = _cost_order(cand, dx, dy, cost, order) and fast
                if not fast:
                    first, last, stage = 0, 7, 1
                    continue
                tried, stage = -1, 3  # none tried yet: stage 3 below goes on to the nearest
            if stage == 3:  # the candidate order[tried] was evaluated: the pick if clean, else the next
                if tried >= 0 and viol[order[tried]] != viol[order[tried]]:  # NaN: as numpy, all seven
                    first, last, stage = 0, 7, 1
                    continue
                if tried >= 0 and not viol[order[tried]] > _CLEAN:
                    cmd[g, 0], cmd[g, 1] = cand[order[tried], 0], cand[order[tried], 1]
                    break
                tried += 1
                # a candidate that is the desired setpoint to the bit (the full one, fenced again; a
                # slide with nothing to take away) breaks the rules as it does: not evaluated again
                while tried < 7 and _same_bits(cand[order[tried], 0], dx) and _same_bits(cand[order[tried], 1], dy):
                    viol[order[tried]] = viol[spare]
                    tried += 1
                if tried < 7:
                    first, last = order[tried], order[tried] + 1
                    continue
                stage = 1  # none of the seven is clean: all are evaluated, on to the ring below
            if stage == 1:
                lowest = math.inf
                for s in range(7):
                    lowest = np_min(lowest, viol[s])
                if lowest > _CLEAN:  # stuck: then a ring of headings as well
                    for s in range(n_ring):
                        cand[7 + s, 0] = _fence_one(px, ring[s, 0], lo_x, hi_x, dt)
                        cand[7 + s, 1] = _fence_one(py, ring[s, 1], lo_y, hi_y, dt)
                    first, last, stage = 7, 7 + n_ring, 2
                    continue
            best = _pick(dx, dy, cand, viol, last)
            cmd[g, 0], cmd[g, 1] = cand[best, 0], cand[best, 1]
            break


@numba.njit(cache=True)
def ramp_far_squared(accel: float, dt: float) -> float:
    """A square of |c - v0| beyond which the ramp takes the whole step (_ramp); +inf (never) where the
    margin would not cover the square's rounding: (a dt)^2 subnormal, or a not positive."""
    far2 = (accel * dt) * (accel * dt) * (1.0 + 1e-9)
    return far2 if accel > 0.0 and far2 > 1e-280 else math.inf  # (a dt <= 0: min(dt, .) is dt anyway)


@numba.njit(cache=True, inline="always")
def _ramp(ex: float, ey: float, accel: float, dt: float, far2: float) -> float:
    """separation.ramp_time for c - v0 = (ex, ey), min(dt, |c - v0| / a): dt where the square says
    so (beyond far2 = ramp_far_squared: the margin is far above its rounding), without the length."""
    return dt if ex * ex + ey * ey > far2 else np_min(dt, np_hypot(ex, ey) / accel)


@numba.njit(cache=True, inline="always")
def _cost_order(cand: F64, dx: float, dy: float, cost: F64, order: I64) -> bool:
    """order[:7]: candidates 0..6 by their cost, hypot(cand - (dx, dy)), as numpy's stable sort of
    numpy's lengths orders them (argmin's ties go to the lower index). Returns whether every cost is
    below 1e6 (then a clean candidate's key sorts before any other's, see separation.pick).

    By the squared costs where they tell the lengths' order: each far from overflow and underflow
    (an offset of exactly zero is fine), no two within 1e-9 of each other but two exact zeros (hypot
    is faithful, so squares further apart than that order its lengths alike; nearer ones may not:
    one case in ~700 of equal lengths). Else by numpy's lengths. A length costs as much as the rest
    of a candidate's set-up, and the desired setpoint breaks a rule on a fifth of the rows."""
    sure = True
    for s in range(7):
        ex, ey = cand[s, 0] - dx, cand[s, 1] - dy
        c2 = ex * ex + ey * ey
        sure = sure and c2 < 1e11 and (c2 > 1e-280 or (ex == 0.0 and ey == 0.0))
        _insert(cost, order, s, c2)
    for q in range(1, 7):
        lo_c2, hi_c2 = cost[order[q - 1]], cost[order[q]]
        sure = sure and (hi_c2 > lo_c2 * (1.0 + 1e-9) or hi_c2 == 0.0)
    if sure:  # every cost below 1e6 (its square below 1e11)
        return True
    below = True
    for s in range(7):
        _insert(cost, order, s, np_hypot(cand[s, 0] - dx, cand[s, 1] - dy))
        below = below and cost[s] < 1e6
    return below


@numba.njit(cache=True, inline="always")
def _insert(cost: F64, order: I64, s: int, value: float) -> None:
    """cost[s] = value, and s into order[:s + 1] by cost: a stable insertion (ties keep index order)."""
    cost[s] = value
    a = s
    while a > 0 and cost[order[a - 1]] > value:
        order[a] = order[a - 1]
        a -= 1
    order[a] = s


@numba.njit(cache=True, inline="always")
def _same_bits(a: float, b: float) -> bool:
    """a and b are the same float, sign of zero included (NaN never: it is no candidate's)."""
    return a == b and math.copysign(1.0, a) == math.copysign(1.0, b)


@numba.njit(cache=True)
def _finite_row(
    dx: float, dy: float, v0x: float, v0y: float, k: int, ok: B8, u: F64, gap: F64, targets: bool, n_pt: int,
    pt_ok: B8, u_pt: F64, gap_pt: F64, gap_blind: F64,
) -> bool:  # fmt: skip
    """Is everything a candidate's violation is computed from a finite number (so that no violation of
    a finite candidate is NaN)? The desired setpoint, the velocity, and the packed neighbours' and
    targets' bearings and gaps that are read."""
    fin = math.isfinite(dx) and math.isfinite(dy) and math.isfinite(v0x) and math.isfinite(v0y)
    for q in range(k):
        if ok[q]:
            fin = fin and math.isfinite(u[q, 0]) and math.isfinite(u[q, 1]) and math.isfinite(gap[q])
    if targets:
        for p in range(n_pt):
            if pt_ok[p]:
                fin = fin and math.isfinite(u_pt[p, 0]) and math.isfinite(u_pt[p, 1]) and math.isfinite(gap_pt[p])
        for j in range(gap_blind.shape[0]):
            fin = fin and math.isfinite(gap_blind[j])
    return fin


@numba.njit(cache=True)
def _target_geometry(
    r: int, px: float, py: float, prev_p: F64, r_prev: F64, r_now: F64, r_lo: F64, near: B8, sig_d: F64,
    d_keep: float, u_pt: F64, gap_pt: F64, pt_ok: B8, gap_blind: F64, blind: B8,
) -> None:  # fmt: skip
    """separate._TargetGeometry.of for row r, into the arrays after `d_keep` (orientation.
    circle_intersections from last step's position and range to this step's)."""
    n_m = r_now.shape[1]
    qx, qy = prev_p[r, 0], prev_p[r, 1]
    ex0, ey0 = px - qx, py - qy
    base = np_hypot(ex0, ey0)
    for j in range(n_m):
        d1, d2 = r_prev[r, j], r_now[r, j]
        s1x, s1y, s2x, s2y, ok = circle_points(qx, qy, ex0, ey0, base, d1, d2)
        placed = near[r, j] and ok and math.isfinite(d1) and base > 0.5
        slack = 0.5 + 3.0 * sig_d[r, j] * d2 / np_max(base, 0.5)
        for side in range(2):
            sx, sy = (s1x, s1y) if side == 0 else (s2x, s2y)
            tx, ty = sx - px, sy - py
            d_pt = np_hypot(tx, ty)
            gp = d_pt - d_keep - slack
            p = side * n_m + j
            dd = np_max(d_pt, 1e-9)
            u_pt[p, 0], u_pt[p, 1] = tx / dd, ty / dd
            pt_ok[p] = placed and math.isfinite(gp)
            gap_pt[p] = np_nan_to_num(gp)
        gap_blind[j] = np_nan_to_num(r_lo[r, j] - d_keep)
        blind[j] = near[r, j] and not placed


@numba.njit(cache=True)
def _fence_one(p: float, c: float, lo: float, hi: float, dt: float) -> float:
    """separate._fence for one coordinate: (clip(p + c dt, lo, hi) - p) / dt, clip with array bounds."""
    return (np_clip(p + c * dt, lo, hi) - p) / dt


@numba.njit(cache=True)
def separate_rows(
    desired: F64, v0: F64, pos: F64, dist: F64, nb_next: F64, slot: I64, nb_valid: B8, prev_p: F64, r_prev: F64,
    r_now: F64, r_lo: F64, sig_d: F64, ring: F64, maybe_reach: float, near_reach: float,
    d_min: float, pair_reach: float, gamma: float, accel: float, dt: float, d_keep: float,
    lo_x: float, lo_y: float, hi_x: float, hi_y: float, cmd: F64, pos_next: F64,
) -> None:  # fmt: skip
    """The whole of stages/separate.py after the ranges, for all B rows: the fence, the rows near a
    neighbour (`dist` (B, K) below maybe_reach) or a target (a range floor below near_reach), the
    filter over those (filter_rows), and where the setpoint takes each robot (separation.displacement,
    clipped to the fence). The neighbours' next positions are rows slot (B, K) of nb_next (R, 2).
    Fills cmd and pos_next (B, 2). Shapes must agree (the caller checks)."""
    b, k = nb_valid.shape
    m = r_now.shape[1]
    for i in range(b):
        cmd[i, 0] = _fence_one(pos[i, 0], desired[i, 0], lo_x, hi_x, dt)
        cmd[i, 1] = _fence_one(pos[i, 1], desired[i, 1], lo_y, hi_y, dt)
    # the rows near something, ascending (np.union1d of the two sets)
    pick = np.zeros(b, np.bool_)
    near_all = np.zeros((b, m), np.bool_)
    n_rows = 0
    for i in range(b):
        hit = False
        for j in range(k):
            if dist[i, j] < maybe_reach:
                hit = True
                break
        for t in range(m):
            lo_t = r_lo[i, t]
            near_all[i, t] = math.isfinite(lo_t) and lo_t < near_reach
            hit = hit or near_all[i, t]
        pick[i] = hit
        n_rows += hit
    if n_rows:
        rows = np.empty(n_rows, np.int64)
        c = 0
        for i in range(b):
            if pick[i]:
                rows[c] = i
                c += 1
        filter_rows(cmd, rows, pos, v0, nb_next, slot, nb_valid, prev_p, r_prev, r_now, r_lo, near_all, sig_d, ring,
                    d_min, pair_reach, gamma, accel, dt, d_keep, lo_x, lo_y, hi_x, hi_y)  # fmt: skip
    # separation.ramp_time's lengths, all at once: the port runs in SIMD lanes that way (numpy's hypot
    # over an array, 3.4 ns a length here against 13 ns one call at a time)
    dvx, dvy, dv = np.empty(b), np.empty(b), np.empty(b)
    for i in range(b):
        dvx[i], dvy[i] = cmd[i, 0] - v0[i, 0], cmd[i, 1] - v0[i, 1]
    np_hypot_many(dvx, dvy, dv)
    for i in range(b):
        cx, cy, vx, vy = cmd[i, 0], cmd[i, 1], v0[i, 0], v0[i, 1]
        ramp = np_min(dt, dv[i] / accel)  # separation.ramp_time
        pos_next[i, 0] = np_clip(pos[i, 0] + ((vx + cx) * ramp / 2.0 + cx * (dt - ramp)), lo_x, hi_x)
        pos_next[i, 1] = np_clip(pos[i, 1] + ((vy + cy) * ramp / 2.0 + cy * (dt - ramp)), lo_y, hi_y)
