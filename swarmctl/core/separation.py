"""Guaranteed separation: the geometry of one control step under an acceleration limit, and a safety
filter that picks the setpoint nearest the desired one among those that keep every body clear.

Motion model (the vehicles' own, simulated_vehicles/kinematics.py, and a multirotor's velocity loop to
first order): over one step of dt the velocity moves in a straight line from v0 towards the setpoint c
at most `a` per second, then holds c. Along a unit vector u the velocity is therefore piecewise linear,
w(tau) = w0 + (wc - w0) min(1, tau / T) with T = min(dt, |c - v0| / a), and the displacement along u
is known in closed form, including its peak inside the step (a robot braking from v0 towards a
reversed c first keeps closing, then opens).

Pairwise rule (reciprocal, as ORCA shares a manoeuvre): two robots i, j at predicted gap d (j's
position predicted from its last message, see docs/model.md "Separation") with h = d - d_min each
promise, for this step,

    (1) peak closing of its own towards the other  <=  gamma h / 2
    (2) its braking distance |c|^2 / 2a            <=  gamma (1 - gamma) h / 2

(1) for both keeps the gap at least d_min + (1 - gamma) h at every instant of the step, so bodies never
touch; (2) makes "stop" a setpoint that satisfies (1) at the next step whatever direction the pair's
line then has, so the constraints can always be met (c = 0 is feasible by induction). A still obstacle
(a target, whose position a robot only infers from ranges) gets the whole gap: peak + braking <= h.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
B8 = NDArray[np.bool_]


def _dot(a: F64, b: F64) -> F64:
    out: F64 = a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]
    return out


def ramp_time(v0: F64, c: F64, accel_mps2: float, dt_s: float) -> F64:
    """T: how long the velocity takes to reach the setpoint (at most one step)."""
    dv = c - v0
    t: F64 = np.minimum(dt_s, np.hypot(dv[..., 0], dv[..., 1]) / accel_mps2)
    return t


def displacement(v0: F64, c: F64, accel_mps2: float, dt_s: float) -> F64:
    """Where one step under setpoint c takes a body flying at v0, relative to where it is (..., 2)."""
    t = ramp_time(v0, c, accel_mps2, dt_s)[..., None]
    out: F64 = (v0 + c) * t / 2.0 + c * (dt_s - t)
    return out


def peak_closing(v0: F64, c: F64, u: F64, accel_mps2: float, dt_s: float) -> F64:
    """Largest displacement along u reached at any instant of the step (>= 0: the start counts)."""
    t = ramp_time(v0, c, accel_mps2, dt_s)
    w0, wc = _dot(v0, u), _dot(c, u)
    return _peak(w0, wc, t, dt_s)


def _peak(w0: F64, wc: F64, t: F64, dt_s: float) -> F64:
    end = (w0 + wc) * (t / 2.0) + wc * (dt_s - t)
    # Closing at first and opening by the end: the peak is where w = 0, at w0 tau / 2 with
    # tau = t w0 / (w0 - wc); otherwise at an end of the step.
    turn = (w0 > 0) & (wc < 0)
    mid = np.where(turn, (w0 * w0) * t / (2.0 * np.where(turn, w0 - wc, 1.0)), 0.0)
    peak: F64 = np.maximum(np.maximum(end, mid), 0.0)
    return peak


def braking_m(c: F64, accel_mps2: float) -> F64:
    """Distance to stop from velocity c at the acceleration limit."""
    out: F64 = _dot(c, c) / (2.0 * accel_mps2)
    return out


def along_setpoints(desired: F64, u_worst: F64) -> F64:
    """(R, 7, 2): the first candidates: the desired setpoint, shorter ones along it down to a stop,
    and the desired setpoint with its component towards the worst neighbour removed (sliding past)."""
    scales = np.array([1.0, 0.7, 0.45, 0.25, 0.1, 0.0])
    along = desired[:, None, :] * scales[None, :, None]
    towards = np.maximum(_dot(desired, u_worst), 0.0)[:, None]
    slide = desired - towards * u_worst
    return np.concatenate([along, slide[:, None, :]], axis=1)


def ring_setpoints(r: int, vmax_mps: float, headings: int = 16) -> F64:
    """(R, 2 headings, 2): the fallback candidates, a ring of headings at full and 40 % speed."""
    ang = np.arange(headings) * (2.0 * np.pi / headings)
    dirs = np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    ring = np.concatenate([dirs * vmax_mps, dirs * (0.4 * vmax_mps)], axis=0)
    return np.broadcast_to(ring, (r, ring.shape[0], 2))


def pair_violation(
    v0: F64, cand: F64, u: F64, gap_m: F64, valid: B8, *, gamma: float, accel_mps2: float, dt_s: float
) -> F64:
    """(R, C): how far each candidate breaks rules (1) and (2) against the neighbours (R, K)."""
    t = ramp_time(v0[:, None, :], cand, accel_mps2, dt_s)[:, :, None]  # (R, C, 1)
    w0 = _dot(v0[:, None, :], u)[:, None, :]  # (R, 1, K)
    wc = np.einsum("rcx,rkx->rck", cand, u)
    peak = _peak(w0, wc, t, dt_s)
    h = gap_m[:, None, :]
    v1 = np.maximum(peak - gamma * h / 2.0, 0.0)
    v2 = np.maximum(braking_m(cand, accel_mps2)[:, :, None] - gamma * (1.0 - gamma) * h / 2.0, 0.0)
    out: F64 = np.where(valid[:, None, :], v1 + v2, 0.0).sum(axis=-1)
    return out


def obstacle_violation(v0: F64, cand: F64, u: F64, gap_m: F64, valid: B8, *, accel_mps2: float, dt_s: float) -> F64:
    """(R, C): against still obstacles at known bearings u (R, P, 2) and gaps (R, P): peak + braking <= gap."""
    peak = peak_closing(v0[:, None, None, :], cand[:, :, None, :], u[:, None, :, :], accel_mps2, dt_s)
    v = np.maximum(peak + braking_m(cand, accel_mps2)[:, :, None] - gap_m[:, None, :], 0.0)
    out: F64 = np.where(valid[:, None, :], v, 0.0).sum(axis=-1)
    return out


def blind_violation(v0: F64, cand: F64, gap_m: F64, valid: B8, *, accel_mps2: float, dt_s: float) -> F64:
    """(R, C): against obstacles at unknown bearings (only a range): the whole path may point at them.
    The speed along the velocity ramp never exceeds max(|v0|, |c|), so the step's path is at most that."""
    s0 = np.hypot(v0[:, 0], v0[:, 1])[:, None]
    sc = np.hypot(cand[..., 0], cand[..., 1])
    reach = np.maximum(s0, sc) * dt_s + braking_m(cand, accel_mps2)
    v = np.maximum(reach[:, :, None] - gap_m[:, None, :], 0.0)
    out: F64 = np.where(valid[:, None, :], v, 0.0).sum(axis=-1)
    return out


def pick(desired: F64, cand: F64, violation: F64) -> F64:
    """The candidate nearest the desired setpoint among those breaking no rule; if none is clean (the
    rules were already broken, e.g. robots released too close), the least-violating one."""
    cost = np.hypot(cand[..., 0] - desired[:, None, 0], cand[..., 1] - desired[:, None, 1])
    clean = violation <= 1e-9
    key = np.where(clean, cost, 1e6 + violation * 1e3 + cost * 1e-3)
    best = np.argmin(key, axis=1)
    out: F64 = cand[np.arange(cand.shape[0]), best]
    return out
