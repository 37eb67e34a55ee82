"""Stage 6, separate: the last word on every setpoint, in every mode and every stack: no contacts.

The setpoint from the earlier stages (or zero for robots that hold still) is replaced, where it has
to be, by the nearest one that keeps this robot clear of
* its neighbours: the reciprocal rules of swarmctl.core.separation against where each neighbour will
  be now (its message's predicted next position, one step of latency);
* the targets: a target is a body too, and a robot knows of it only its range sqrt(P / I) (Eq. 7).
  Two ranges from two positions (this step's and last step's) place it at one of two mirror points,
  both kept clear; with one range only (a robot that has not moved) the whole path is kept shorter
  than the range;
* the geofence, as before.
docs/model.md "Separation" states what this guarantees and under which assumptions.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from swarmctl.config import RobotConfig

from ..kernels import kernel
from ..orientation import circle_intersections
from ..separation import (
    along_setpoints,
    blind_violation,
    displacement,
    obstacle_violation,
    pair_violation,
    pick,
    ring_setpoints,
)
from ..state import B8, F64, Observation, message_rows
from .hear import Neighbourhood

# Beyond this many steps' flight (plus braking) of a target's range no rule can bind this step.
_TARGET_REACH_STEPS = 2.0


@dataclass
class Separation:
    command_mps: F64  # (B, 2) the setpoint sent
    pos_next_m: F64  # (B, 2) where it takes the robot by the next step (announced to neighbours)
    range_m: F64  # (B, M) this step's ranges to the sources (NaN where none is detected)


@dataclass
class _TargetGeometry:
    """The targets near some rows: mirror points where two ranges place them, else a range only."""

    u_pt: F64  # (R, 2M, 2) bearing to each mirror point
    gap_pt: F64  # (R, 2M) clearance to keep beyond
    pt_valid: B8  # (R, 2M)
    gap_blind: F64  # (R, M) clearance when only the range is known
    blind: B8  # (R, M)

    @classmethod
    def of(
        cls, cfg: RobotConfig, p_r: F64, prev_p: F64, r_prev: F64, r_now: F64, r_lo: F64, near: B8, d_keep: float
    ) -> _TargetGeometry | None:
        """Rows' positions now and a step ago, their ranges then and now, the noise-proof lower
        bound of the range now, and which (row, frequency) pairs are near enough to matter."""
        if not near.any():
            return None
        sigma, power = cfg.mission.noise_sigma, cfg.mission.signal_power
        base = np.hypot(p_r[:, 0] - prev_p[:, 0], p_r[:, 1] - prev_p[:, 1])
        s1, s2, ok = circle_intersections(prev_p[:, None, :], r_prev, p_r[:, None, :], r_now)
        placed = near & ok & np.isfinite(r_prev) & (base[:, None] > 0.5)
        # Range error (3 sigma of Eq. 7 through the noise) magnified by a short baseline.
        sig_d = r_now**3 * sigma / (2.0 * power)
        slack = 0.5 + 3.0 * sig_d * r_now / np.maximum(base[:, None], 0.5)
        pts = np.concatenate([s1, s2], axis=1)
        to_pt = pts - p_r[:, None, :]
        d_pt = np.hypot(to_pt[..., 0], to_pt[..., 1])
        gap_pt = d_pt - d_keep - np.concatenate([slack, slack], axis=1)
        pt_valid = np.concatenate([placed, placed], axis=1) & np.isfinite(gap_pt)
        return cls(
            u_pt=to_pt / np.maximum(d_pt, 1e-9)[..., None],
            gap_pt=np.nan_to_num(gap_pt),
            pt_valid=pt_valid,
            gap_blind=np.nan_to_num(r_lo - d_keep),
            blind=near & ~placed,
        )

    def violation(self, v0: F64, cand: F64, r: slice | np.ndarray, accel: float, dt: float) -> F64:
        out = obstacle_violation(v0, cand, self.u_pt[r], self.gap_pt[r], self.pt_valid[r], accel_mps2=accel, dt_s=dt)
        out += blind_violation(v0, cand, self.gap_blind[r], self.blind[r], accel_mps2=accel, dt_s=dt)
        return out


def _fence(cfg: RobotConfig, pos_m: F64, cmd: F64) -> F64:
    mission = cfg.mission
    margin, dt = mission.robot_radius_m, mission.step_s
    lo, hi = np.array([margin, margin]), np.array(mission.area_m) - margin
    out: F64 = (np.clip(pos_m + cmd * dt, lo, hi) - pos_m) / dt
    return out


@dataclass(frozen=True)
class _Reach:
    """The stage's distances: beyond them no rule can bind this step."""

    d_min: float  # the pairs' minimum distance
    pair_reach: float  # a predicted gap beyond this binds no pair rule
    maybe: float  # a neighbour heard farther than this (a step ago) cannot be within pair_reach now
    d_keep: float  # the targets' keep-out distance
    near_target: float  # a range floor beyond this binds no target rule


@dataclass
class _Near:
    """The rows near something (a neighbour or a target) and what the filter needs of them."""

    rows: NDArray[np.intp]  # (R,) row indices into the batch
    d_min: float  # the pairs' minimum distance
    pair_reach: float  # beyond this predicted gap no pair rule can bind this step
    d_keep: float  # the targets' keep-out distance
    r_now: F64  # (R, M) this step's ranges to the sources, NaN where none is detected
    r_lo: F64  # (R, M) the range the noise cannot make shorter
    near_t: B8  # (R, M) the ranges short enough to matter


def _filter_rows(
    cfg: RobotConfig, cmd: F64, near: _Near, pos: F64, v0_mps: F64, hood: Neighbourhood, prev_pos_m: F64,
    prev_range_m: F64,
) -> None:  # fmt: skip
    """Replace, in place, each near row's setpoint by the nearest one that breaks no rule."""
    mission = cfg.mission
    dt, accel, vmax, gamma = mission.step_s, mission.max_accel_mps2, mission.vmax_mps, cfg.model.separation_gamma
    rows = near.rows
    msg = hood.inbox.msg
    to_nb = msg.pos_next_m[rows] - pos[rows, None, :]
    dist = np.hypot(to_nb[..., 0], to_nb[..., 1])
    nn = hood.inbox.valid[rows] & (dist < near.pair_reach)
    # Only the near neighbours of these rows, packed into as few columns as needed.
    k = max(int(nn.sum(axis=1).max()), 1)
    order = np.argsort(np.where(nn, dist, np.inf), axis=1, kind="stable")[:, :k]  # nearest first
    sel_valid = np.take_along_axis(nn, order, axis=1)
    sel_vec = np.take_along_axis(to_nb, order[..., None], axis=1)
    sel_d = np.take_along_axis(dist, order, axis=1)
    u_nb = sel_vec / np.maximum(sel_d, 1e-9)[..., None]
    gap_nb = sel_d - near.d_min
    p_r, v0 = pos[rows], v0_mps[rows]
    targets = _TargetGeometry.of(
        cfg, p_r, prev_pos_m[rows], prev_range_m[rows], near.r_now, near.r_lo, near.near_t, near.d_keep
    )

    def violation(cand: F64, r: slice | np.ndarray = slice(None)) -> F64:
        viol = pair_violation(v0[r], cand, u_nb[r], gap_nb[r], sel_valid[r], gamma=gamma, accel_mps2=accel, dt_s=dt)
        if targets is not None:
            viol += targets.violation(v0[r], cand, r, accel, dt)
        return viol

    # Most of the time the desired setpoint breaks no rule; where it does, try it shorter or sliding
    # past the nearest neighbour, and only then a ring of headings.
    bad = np.nonzero(violation(cmd[rows][:, None, :])[:, 0] > 1e-9)[0]
    if bad.size:
        desired = cmd[rows[bad]]
        # Neighbours are packed nearest first. (A row near a target only has no near neighbour: its
        # first column is then its first slot's, whatever that holds; kept so results stay as they were.)
        worst = u_nb[bad, 0] if u_nb.shape[1] else np.zeros((bad.size, 2))
        cand = _fence(cfg, p_r[bad][:, None, :], along_setpoints(desired, worst))
        viol = violation(cand, bad)
        best = pick(desired, cand, viol)
        stuck = np.nonzero(viol.min(axis=1) > 1e-9)[0]
        if stuck.size:
            ring = _fence(cfg, p_r[bad[stuck]][:, None, :], ring_setpoints(stuck.size, vmax))
            ring = np.concatenate([cand[stuck], ring], axis=1)
            best[stuck] = pick(desired[stuck], ring, violation(ring, bad[stuck]))
        cmd[rows[bad]] = best


@functools.cache
def _ring(vmax_mps: float) -> F64:
    """The ring of headings for the kernel, built once per Vmax (numpy's sines and cosines)."""
    ring = np.ascontiguousarray(ring_setpoints(1, vmax_mps)[0])
    ring.flags.writeable = False  # shared between calls
    return ring


def _separate_compiled(
    cfg: RobotConfig, desired_mps: F64, v0_mps: F64, hood: Neighbourhood, obs: Observation, prev_pos_m: F64,
    prev_range_m: F64, rng_m: F64, rng_lo: F64, reach: _Reach,
) -> Separation:  # fmt: skip
    """`separate` after the ranges by the numba kernel (swarmctl.core.separation_jit.separate_rows):
    the same result, bit for bit."""
    mission = cfg.mission
    pos = obs.pos_m
    b, k = hood.inbox.valid.shape
    m = rng_m.shape[1]
    nb_next, slot = message_rows(hood.inbox.msg, "pos_next_m")
    # the kernel is not bounds-checked: shapes that numpy would refuse must not reach it
    assert desired_mps.shape == (b, 2) and pos.shape == (b, 2) and v0_mps.shape == (b, 2), "separate: rows disagree"
    assert prev_pos_m.shape == (b, 2) and prev_range_m.shape == (b, m) and rng_lo.shape == (b, m)
    assert nb_next.shape[1:] == (2,) and slot.shape == hood.dist_m.shape == (b, k), "separate: neighbour slots disagree"
    assert reach.pair_reach > 0.0
    vmax, dt = mission.vmax_mps, mission.step_s
    # what numpy computes with vectorised functions of its own is handed over, not recomputed; the
    # kernel reads the range's noise only on rows near a target (its _target_geometry), so the power,
    # which costs numpy ~11 ns a NaN, is taken there alone (each element's result is its own)
    sig_d = np.full((b, m), np.nan)
    t_rows = np.flatnonzero((np.isfinite(rng_lo) & (rng_lo < reach.near_target)).any(axis=1))  # kernel's near_all
    if t_rows.size:
        sig_d[t_rows] = rng_m[t_rows] ** 3 * mission.noise_sigma / (2.0 * mission.signal_power)
    margin = mission.robot_radius_m
    hi = np.array(mission.area_m) - margin
    cmd, pos_next = np.empty((b, 2)), np.empty((b, 2))

    def c64(a: F64) -> F64:
        return np.ascontiguousarray(a, np.float64)

    kernel("separation_jit").separate_rows(
        c64(desired_mps), c64(v0_mps), c64(pos), c64(hood.dist_m), c64(nb_next), slot,
        np.ascontiguousarray(hood.inbox.valid, bool), c64(prev_pos_m), c64(prev_range_m), c64(rng_m), c64(rng_lo),
        c64(sig_d), _ring(vmax), reach.maybe, reach.near_target, reach.d_min, reach.pair_reach,
        cfg.model.separation_gamma, mission.max_accel_mps2, dt, reach.d_keep,
        margin, margin, float(hi[0]), float(hi[1]), cmd, pos_next,
    )  # fmt: skip
    return Separation(cmd, pos_next, rng_m)


def separate(
    cfg: RobotConfig, desired_mps: F64, v0_mps: F64, hood: Neighbourhood, obs: Observation, *, prev_pos_m: F64,
    prev_range_m: F64, compiled: bool = False,
) -> Separation:  # fmt: skip
    """`desired_mps` (B, 2) from the earlier stages, `v0_mps` the robot's velocity now (its last
    setpoint), `prev_*` last step's position and ranges. `compiled`: filter the rows near something
    with the numba kernel (swarmctl.core.separation_jit), bit for bit the numpy code's result."""
    m, mission = cfg.model, cfg.mission
    dt, accel, vmax = mission.step_s, mission.max_accel_mps2, mission.vmax_mps
    pos = obs.pos_m
    b = pos.shape[0]
    power, sigma = mission.signal_power, mission.noise_sigma
    with np.errstate(divide="ignore", invalid="ignore"):
        i = obs.readings
        ok_i = np.isfinite(i) & (i > 0)
        rng_m = np.where(ok_i, np.sqrt(power / np.where(ok_i, i, 1.0)), np.nan)
        hi_i = i + 4.0 * sigma  # a range the noise cannot make shorter
        rng_lo = np.where(ok_i, np.sqrt(power / np.where(ok_i, hi_i, 1.0)), np.nan)

    # Neighbours: where each will be now, and the gap beyond the minimum distance. `hear` measured the
    # distance to where they were (one step ago); only pairs that may be within reach now are re-measured.
    d_min = 2.0 * mission.robot_radius_m + m.separation_margin_m
    gamma = m.separation_gamma
    # Beyond this gap neither rule can bind this step: peak closing <= Vmax dt, braking <= Vmax^2 / 2a.
    pair_reach = d_min + max(2.0 * vmax * dt / gamma, vmax * vmax / (accel * gamma * (1.0 - gamma))) + 1.0
    maybe_reach = pair_reach + 2.0 * vmax * dt  # `hear`'s distances are a step old
    # Targets: keep-out distance, and which ranges are short enough to matter.
    d_keep = mission.robot_radius_m + mission.target_radius_m + m.separation_margin_m
    near_reach = d_keep + _TARGET_REACH_STEPS * vmax * dt
    if compiled:
        reach = _Reach(d_min, pair_reach, maybe_reach, d_keep, near_reach)
        return _separate_compiled(cfg, desired_mps, v0_mps, hood, obs, prev_pos_m, prev_range_m, rng_m, rng_lo, reach)
    maybe = np.nonzero((hood.dist_m < maybe_reach).any(axis=1))[0]
    near_t = np.isfinite(rng_lo) & (rng_lo < near_reach)
    t_rows = np.nonzero(near_t.any(axis=1))[0]

    cmd = _fence(cfg, pos, desired_mps)
    rows = np.union1d(maybe, t_rows)
    if rows.size:
        cmd = cmd.copy()
        near = _Near(rows, d_min, pair_reach, d_keep, rng_m[rows], rng_lo[rows], near_t[rows])
        _filter_rows(cfg, cmd, near, pos, v0_mps, hood, prev_pos_m, prev_range_m)
    # Where the setpoint takes the robot, held inside the fence as the vehicle is.
    margin = mission.robot_radius_m
    pos_next = np.clip(pos + displacement(v0_mps, cmd, accel, dt), margin, np.array(mission.area_m) - margin)
    assert cmd.shape == (b, 2)
    return Separation(cmd, pos_next, rng_m)
