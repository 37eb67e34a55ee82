"""The world's hot loop, compiled with numba: point-mass flight of every vehicle over one step, in
segments, with the geofence and contact counting.

Why compiled: at 10 segments per step and a contact check between every pair of bodies at every
segment, this loop dominated the batch engine in numpy (~40 % of an experiment). It is the
simulator's physics, not the robots' logic: the search core stays numpy and identical in both
runtimes.

Model (per vehicle, per segment of dt = step / segments): the velocity moves towards the setpoint
by at most a_max dt (acceleration limit), the setpoint having been clamped to Vmax first, so the
speed never exceeds Vmax; the position integrates that piecewise-linear velocity exactly and is held
inside the area, a blocked
velocity component being zeroed (the fence stops the vehicle). A contact is counted when two
bodies that were apart come within the sum of their radii, in the plane, with one exception: a robot
parked (on the ground, disarmed: its robot has not started, or has landed) does not touch one flying
over it at two radii or more (a launch's vehicles have altitudes; the batch engine's have none, and
nothing parked). Altitudes are held through a step: the vehicle host's step is one 50 ms physics
tick, in which a climb moves ~0.1 m. A robot climbing under another is still counted, as every other
pair: what the swarm must keep apart in the plane. Targets are on the plane, as in the paper.

The vehicle host flies its one world with this kernel's numpy twin (flight_numpy), which needs no
numba: the same model bit for bit.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .bodies import F64, Bodies, Limits


@numba.njit(cache=True, error_model="numpy")
def _segment(
    px: F64, py: F64, vx: F64, vy: F64, cx: F64, cy: F64, path: F64,
    dt: float, dvmax: float, lo_x: float, lo_y: float, hi_x: float, hi_y: float,
) -> None:  # fmt: skip
    """One segment for every vehicle of the batch, on flat arrays, in place. Written without branches
    (each `if` a select, both sides computed: numpy's error model makes a discarded 0/0 harmless) so
    that the loop runs in SIMD lanes."""
    for i in range(px.size):
        u0, u1 = vx[i], vy[i]
        d0, d1 = cx[i] - u0, cy[i] - u1
        dn = math.sqrt(d0 * d0 + d1 * d1)
        big = dn > dvmax
        s = dvmax / dn
        d0 = d0 * s if big else d0
        d1 = d1 * s if big else d1
        f = 1.0 if big else (dn / dvmax if dvmax > 0.0 else 1.0)  # the fraction spent accelerating
        v0, v1 = u0 + d0, u1 + d1
        x0, y0 = px[i], py[i]
        # exact for the piecewise-linear velocity (the separation layer predicts with the same model)
        x = x0 + ((u0 + v0) * 0.5 * f + v0 * (1.0 - f)) * dt
        y = y0 + ((u1 + v1) * 0.5 * f + v1 * (1.0 - f)) * dt
        xl, xh = x < lo_x, x > hi_x  # the fence stops the vehicle: a blocked component is zeroed
        yl, yh = y < lo_y, y > hi_y
        x = lo_x if xl else (hi_x if xh else x)
        v0 = 0.0 if (xl or xh) else v0
        y = lo_y if yl else (hi_y if yh else y)
        v1 = 0.0 if (yl or yh) else v1
        sx, sy = x - x0, y - y0
        path[i] += math.sqrt(sx * sx + sy * sy)
        px[i], py[i], vx[i], vy[i] = x, y, v0, v1


@numba.njit(cache=True, fastmath=False)
def fly_step(
    bodies: Bodies,
    cmd: F64,  # (E, N, 2) velocity setpoints
    targets: F64,  # (E, M, 2)
    lim: Limits,
    segments: int,
) -> None:
    """Fly every vehicle for `segments` segments of lim.dt under its setpoint, updating `bodies` in
    place. The vehicles move in flat arrays (_segment, all of them at once), then each segment's new
    contacts are counted, among the pairs close enough to touch in this step, each pair only at the
    segments where it can (two robots 6 m apart at 5 m/s cannot touch in the next four segments of
    0.1 s): the same counts as checking every pair at every segment, for a fraction of the work."""
    pos, vel, path, rr_touch, rt_touch = bodies.pos, bodies.vel, bodies.path, bodies.rr_touch, bodies.rt_touch
    robot_contacts, target_contacts = bodies.robot_contacts, bodies.target_contacts
    alt, parked = bodies.alt, bodies.parked
    dt, vmax, amax, robot_r, target_r = lim.dt, lim.vmax, lim.amax, lim.robot_r, lim.target_r
    lo_x, lo_y, hi_x, hi_y = lim.lo_x, lim.lo_y, lim.hi_x, lim.hi_y
    e_n, n, _ = pos.shape
    m = targets.shape[1]
    dvmax = amax * dt
    rr2 = (2.0 * robot_r) ** 2
    rt2 = (robot_r + target_r) ** 2
    nb = e_n * n  # the vehicles, flat, for _segment: setpoints clamped to Vmax, then the state
    px, py, vx, vy = np.empty(nb), np.empty(nb), np.empty(nb), np.empty(nb)
    cx, cy, pth = np.empty(nb), np.empty(nb), np.empty(nb)
    for e in range(e_n):
        for i in range(n):
            r = e * n + i
            c0, c1 = cmd[e, i, 0], cmd[e, i, 1]
            if not (math.isfinite(c0) and math.isfinite(c1)):
                c0 = 0.0
                c1 = 0.0
            s = math.sqrt(c0 * c0 + c1 * c1)
            if s > vmax:
                c0 *= vmax / s
                c1 *= vmax / s
            cx[r], cy[r] = c0, c1
            px[r], py[r], vx[r], vy[r], pth[r] = pos[e, i, 0], pos[e, i, 1], vel[e, i, 0], vel[e, i, 1], path[e, i]
    # The pairs that can touch during this step: apart by less than twice the distance either can fly
    # in it (pairs, flat indices into px/py, their touch state) and robots that can reach a target.
    # No vehicle flies further than dmax in a segment: its velocity stays between its speed now and
    # its setpoint's (<= Vmax), and the fence only shortens a move that starts inside it.
    dmax = vmax * dt
    inside = True
    for r in range(nb):
        inside = inside and lo_x <= px[r] <= hi_x and lo_y <= py[r] <= hi_y
        dmax = max(dmax, math.sqrt(vx[r] * vx[r] + vy[r] * vy[r]) * dt)
    # A small absolute margin covers the rounding of the positions (without it a pair exactly `reach`
    # apart, closing a few ulps more than 2 dmax a step, touched uncounted: found in review). It holds
    # while coordinates stay below ~1e8 m, where an ulp is 1.5e-8 m.
    margin = 1e-6
    reach = 2.0 * robot_r + 2.0 * dmax * segments + margin
    treach = robot_r + target_r + dmax * segments + margin
    reach2, treach2 = reach * reach, treach * treach
    if not inside:  # the fence can move a vehicle outside it further: every pair, at every segment
        reach2 = treach2 = math.inf
    pa = np.empty(e_n * (n * (n - 1) // 2), np.int64)
    pb = np.empty_like(pa)
    pe = np.empty_like(pa)
    ptouch = np.empty(pa.size, np.bool_)
    n_pairs = 0
    for e in range(e_n):
        for i in range(n):
            for j in range(i + 1, n):
                dx = pos[e, i, 0] - pos[e, j, 0]
                dy = pos[e, i, 1] - pos[e, j, 1]
                # flying over a parked robot (a NaN altitude compares False: counted)
                over = (parked[e, i] and alt[e, j] - alt[e, i] >= 2.0 * robot_r) or (
                    parked[e, j] and alt[e, i] - alt[e, j] >= 2.0 * robot_r
                )
                if dx * dx + dy * dy < reach2 and not over:
                    pa[n_pairs], pb[n_pairs], pe[n_pairs] = e * n + i, e * n + j, e
                    ptouch[n_pairs] = rr_touch[e, i, j]
                    n_pairs += 1
                else:
                    rr_touch[e, i, j] = False
    ta = np.empty(e_n * n * m, np.int64)
    tb = np.empty_like(ta)
    te = np.empty_like(ta)
    ttouch = np.empty(ta.size, np.bool_)
    n_tp = 0
    for e in range(e_n):
        for i in range(n):
            for j in range(m):
                dx = pos[e, i, 0] - targets[e, j, 0]
                dy = pos[e, i, 1] - targets[e, j, 1]
                if dx * dx + dy * dy < treach2:
                    ta[n_tp], tb[n_tp], te[n_tp] = e * n + i, j, e
                    ttouch[n_tp] = rt_touch[e, i, j]
                    n_tp += 1
                else:
                    rt_touch[e, i, j] = False
    # A pair found apart by d at one segment cannot touch for (d - contact) / closing segments more
    # (closing: 2 dmax for two vehicles, dmax for a vehicle and a target): it is checked again only
    # then, with the same margin for rounding. Outside the fence (a host's vehicle placed there) the
    # fence itself can move a vehicle further: then every pair is a candidate and is checked at every
    # segment.
    skip = inside and dmax > 0.0
    rr_c, rt_c = 2.0 * robot_r + margin, robot_r + target_r + margin
    pnext = np.zeros(n_pairs, np.int64)
    tnext = np.zeros(n_tp, np.int64)
    for s in range(segments):
        _segment(px, py, vx, vy, cx, cy, pth, dt, dvmax, lo_x, lo_y, hi_x, hi_y)
        for p in range(n_pairs):
            if pnext[p] <= s:
                a, b = pa[p], pb[p]
                dx = px[a] - px[b]
                dy = py[a] - py[b]
                d2 = dx * dx + dy * dy
                t = d2 < rr2
                if t and not ptouch[p]:
                    robot_contacts[pe[p]] += 1
                ptouch[p] = t
                if skip and not t:
                    pnext[p] = s + 1 + int((math.sqrt(d2) - rr_c) / (2.0 * dmax))
        for p in range(n_tp):
            if tnext[p] <= s:
                a, j = ta[p], tb[p]
                e = te[p]
                dx = px[a] - targets[e, j, 0]
                dy = py[a] - targets[e, j, 1]
                d2 = dx * dx + dy * dy
                t = d2 < rt2
                if t and not ttouch[p]:
                    target_contacts[e] += 1
                ttouch[p] = t
                if skip and not t:
                    tnext[p] = s + 1 + int((math.sqrt(d2) - rt_c) / dmax)
    for p in range(n_pairs):  # a pair skipped to the end cannot touch at its end
        e, a, b = pe[p], pa[p] - pe[p] * n, pb[p] - pe[p] * n
        rr_touch[e, a, b] = ptouch[p]
    for p in range(n_tp):
        e, a = te[p], ta[p] - te[p] * n
        rt_touch[e, a, tb[p]] = ttouch[p]
    for e in range(e_n):
        for i in range(n):
            r = e * n + i
            pos[e, i, 0], pos[e, i, 1], vel[e, i, 0], vel[e, i, 1], path[e, i] = px[r], py[r], vx[r], vy[r], pth[r]
