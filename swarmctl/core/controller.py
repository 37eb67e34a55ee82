"""One control step of the search, for any batch of robots: observations in, command and message out.

    decide(cfg, state, pos_m, readings, inbox, step) -> (state', velocity command, message, events)

Both runtimes call this and nothing else: the batch engine for every robot of many episodes at once,
a robot process for itself alone. Inputs are only what a real robot has: its own position
(telemetry), its sensor readings (NaN where it detects nothing) and its neighbours' messages.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..config import SwarmConfig
from . import rng
from .apf import avoidance_force, clamp_speed, pair_geometry, roaming_force
from .division import response_probability, stimulus
from .kalman import KalmanParams, kalman_step
from .modes import ModeRules, next_modes
from .orientation import history_estimate, three_robot_estimate
from .pso import pso_velocity
from .signal import distance_from_intensity
from .spiral import advance as spiral_advance
from .state import CAPTURE, DONE, ROAMING, SEARCH, Events, Inbox, RobotState, StateMessage

F64 = NDArray[np.float64]


@dataclass
class Decision:
    state: RobotState
    command_mps: F64  # (B, 2) velocity setpoint for the next step
    message: StateMessage
    events: Events


def _kalman_params(cfg: SwarmConfig) -> KalmanParams:
    return KalmanParams(
        cfg.step_s,
        cfg.kalman_process_var_abs,
        cfg.kalman_process_var_rel,
        max(cfg.noise_sigma, 1e-6) ** 2,
        cfg.kalman_init_rate_var,
    )


def _column(a: NDArray, tgt: NDArray[np.int64]) -> NDArray:
    """a (B, K, M, ...) -> (B, K, ...): each robot's slice for its own target index."""
    if a.shape[2] == 1:
        return a[:, :, 0]
    idx = tgt.reshape((-1,) + (1,) * (a.ndim - 1))
    return np.take_along_axis(a, idx, axis=2)[:, :, 0]


def _plausible(
    cfg: SwarmConfig, est: F64, pos: F64, own_i: F64, own_var: F64, on: NDArray[np.bool_]
) -> NDArray[np.bool_]:
    """Can the source be at `est` given what the robot senses now? While it detects the target, the
    estimate must lie within Rmax and match the range of Eq. 7 within 3 sigma (from the Kalman
    variance) plus h. Without a detection nothing contradicts it. NaN estimates are not plausible."""
    d_est = np.linalg.norm(est - pos, axis=-1)
    i_safe = np.where(on & (own_i > 0), own_i, 1.0)
    d_now = np.sqrt(cfg.signal_power / i_safe)
    sigma = d_now / (2.0 * i_safe) * np.sqrt(np.maximum(own_var, 0.0))
    agree = (np.abs(d_est - d_now) <= 3.0 * sigma + cfg.ao_choice_tolerance_m) & (d_est <= cfg.detect_range_m)
    return np.isfinite(d_est) & np.where(on & (own_i > 0), agree, True)


def _social_targets(
    cfg: SwarmConfig,
    st: RobotState,
    pos: F64,
    own_i: F64,
    own_var: F64,
    inbox: Inbox,
    rows: NDArray[np.intp],
    step: int,
) -> tuple[F64, F64, F64, NDArray[np.bool_], NDArray[np.bool_]]:
    """For each robot and its target: the sub-swarm best x*_n, the AO estimate x_sz (NaN if none),
    its personal best, whether the social pull is deterministic (Eq. 11's AO branches) or random
    (standard PSO), and whether the estimate is a fresh Eq. 10 one."""
    tgt = np.clip(st.target, 0, None)
    valid = inbox.valid
    # candidates = neighbours + self, for the robot's own target
    n_best_i = np.where(valid, _column(inbox.msg.best_intensity, tgt), np.nan)
    n_best_p = _column(inbox.msg.best_pos_m, tgt)
    n_i = np.where(valid, _column(inbox.msg.intensity, tgt), np.nan)
    n_p = inbox.msg.pos_m
    my_best_i = st.best_intensity[rows, tgt]
    my_best_p = st.best_pos_m[rows, tgt]
    all_best_i = np.concatenate([my_best_i[:, None], n_best_i], axis=1)
    all_best_p = np.concatenate([my_best_p[:, None], n_best_p], axis=1)
    key = np.where(np.isfinite(all_best_i), all_best_i, -np.inf)
    g = np.argmax(key, axis=1)
    gbest = np.where(np.isfinite(key[rows, g])[:, None], all_best_p[rows, g], np.nan)

    estimate = np.full((rows.size, 2), np.nan)
    deterministic = np.zeros(rows.size, bool)
    from3 = np.zeros(rows.size, bool)
    if cfg.search == "ao-pso":
        cur_i = np.concatenate([own_i[rows, tgt][:, None], n_i], axis=1)
        cur_p = np.concatenate([pos[:, None], n_p], axis=1)
        ck = np.where(np.isfinite(cur_i), cur_i, -np.inf)
        n_d = np.isfinite(ck).sum(axis=1)
        if cur_i.shape[1] >= 3:
            top = np.argsort(-ck, axis=1, kind="stable")[:, :3]
            tp = np.take_along_axis(cur_p, top[..., None], axis=1)
            ti = np.take_along_axis(ck, top, axis=1)
            three = n_d >= 3
            d = distance_from_intensity(cfg.signal_power, np.where(three[:, None], ti, 1.0))
            est3 = three_robot_estimate(tp, d, cfg.ao_choice_tolerance_m)
            d_fs_all = np.linalg.norm(tp[:, 0] - tp[:, 1], axis=-1)
            # the source was detected by all three: it lies within Rmax of each
            inside = (np.linalg.norm(tp - est3[:, None, :], axis=-1) <= cfg.detect_range_m).all(axis=1)
            use3 = three & (d_fs_all >= cfg.ao_min_baseline_m) & np.isfinite(est3[:, 0]) & inside
            # Eq. 11, N_d >= 3 and d_fs < L: deterministic pull to the sub-swarm best.
            deterministic |= three
            estimate = np.where(use3[:, None], est3, estimate)
            from3 = use3
        else:
            three = np.zeros(rows.size, bool)
            d_fs_all = np.zeros(rows.size)
        # §4.3: without a usable Eq. 10 estimate (N_d < 3, or three robots whose ranges leave the
        # choice ambiguous), the best known estimate guides: own first, else the strongest
        # neighbour's. Eq. 11's u(L - d_fs) branch (first two robots too close) keeps x*_n.
        fallback = ~three | (three & ~np.isfinite(estimate[:, 0]) & (d_fs_all >= cfg.ao_min_baseline_m))
        fresh = valid & (step - _column(inbox.msg.estimate_step, tgt) <= cfg.ao_estimate_ttl_steps)
        n_est = np.where(fresh[..., None], _column(inbox.msg.estimate_m, tgt), np.nan)
        has_est = np.isfinite(n_est[..., 0])
        nk = np.where(has_est, np.where(np.isfinite(n_best_i), n_best_i, 0.0), -np.inf)
        pick = np.argmax(nk, axis=1) if nk.shape[1] else np.zeros(rows.size, np.intp)
        heard = (
            np.where(np.isfinite(nk[rows, pick])[:, None], n_est[rows, pick], np.nan)
            if nk.shape[1]
            else np.full((rows.size, 2), np.nan)
        )
        own = st.estimate_m[rows, tgt]
        single = np.where(np.isfinite(own[:, :1]), own, heard)
        on_t = np.isfinite(own_i[rows, tgt])
        ok1 = _plausible(cfg, single, pos, own_i[rows, tgt], own_var[rows, tgt], on_t)
        use1 = fallback & ok1
        estimate = np.where(use1[:, None], single, estimate)
        deterministic |= use1
    return gbest, estimate, my_best_p, deterministic, from3


class _RowView:
    """Some rows of a message table, gathered on first use of each field."""

    def __init__(self, base: object, rows: NDArray[np.intp]):
        self._base, self._rows = base, rows

    def __getattr__(self, name: str) -> NDArray:
        out = getattr(self._base, name)[self._rows]
        self.__dict__[name] = out
        return out


def _orbit(v: F64, turn_rad: float, speed_mps: float) -> F64:
    """Rotate the velocity by turn_rad at full speed (a heading of +x if the robot was still)."""
    c, s_ = np.cos(turn_rad), np.sin(turn_rad)
    rot = np.stack([c * v[:, 0] - s_ * v[:, 1], s_ * v[:, 0] + c * v[:, 1]], axis=-1)
    n = np.hypot(rot[:, 0], rot[:, 1])
    rot = np.where((n > 1e-9)[:, None], rot / np.maximum(n, 1e-9)[:, None], np.array([1.0, 0.0]))
    return rot * speed_mps


def decide(cfg: SwarmConfig, st: RobotState, pos_m: F64, readings: F64, inbox: Inbox, step: int) -> Decision:
    b, m = readings.shape
    area = (cfg.area_width_m, cfg.area_height_m)
    # The exact Rcom check on receipt (the transport only narrows traffic down to nearby cells):
    # a message counts only if its sender was within Rcom when it spoke.
    delta, dist = pair_geometry(pos_m, inbox.msg.pos_m, inbox.valid)
    heard = dist <= cfg.comm_range_m
    dist = np.where(heard, dist, np.inf)
    inbox = Inbox(valid=heard, msg=inbox.msg)

    # 1. Kalman-filter every reading (NaN = no detection this step).
    kf_x, kf_p, kf_on = kalman_step(st.kf_x, st.kf_p, st.kf_on, readings, _kalman_params(cfg))
    own_i = np.where(kf_on, kf_x[..., 0], np.nan)

    # 2. Personal bests and the §4.3 reading history.
    better = kf_on & ~(own_i <= st.best_intensity)  # NaN best counts as worse
    best_intensity = np.where(better, own_i, st.best_intensity)
    best_pos = np.where(better[..., None], pos_m[:, None, :], st.best_pos_m)
    last_improve = np.where(better, step, st.last_improve_step)
    h = st.hist_intensity.shape[-1]
    slot = st.hist_count % h
    hist_pos = st.hist_pos_m.copy()
    hist_i = st.hist_intensity.copy()
    r_idx, t_idx = np.nonzero(kf_on)
    hist_pos[r_idx, t_idx, slot[r_idx, t_idx]] = pos_m[r_idx]
    hist_i[r_idx, t_idx, slot[r_idx, t_idx]] = own_i[r_idx, t_idx]
    hist_v = st.hist_var.copy()
    hist_v[r_idx, t_idx, slot[r_idx, t_idx]] = kf_p[r_idx, t_idx, 0]
    hist_count = st.hist_count + kf_on
    # The estimate changes only where a reading was added: solve just those (robot, target) pairs.
    single_est = st.estimate_m.copy()
    est_step = st.estimate_step.copy()
    if r_idx.size:
        hv = np.arange(h)[None, :] < np.minimum(hist_count[r_idx, t_idx], h)[:, None]
        fresh = history_estimate(
            hist_pos[r_idx, t_idx],
            hist_i[r_idx, t_idx],
            hist_v[r_idx, t_idx],
            hv,
            cfg.signal_power,
            cfg.ao_estimate_max_sigma_m,
            cfg.detect_range_m,
        )
        # A track that has straightened out says nothing new: keep the last good estimate.
        ok = np.isfinite(fresh[:, 0])
        single_est[r_idx, t_idx] = np.where(ok[:, None], fresh, single_est[r_idx, t_idx])
        est_step[r_idx, t_idx] = np.where(ok, step, est_step[r_idx, t_idx])
    # Estimates expire, and one that contradicts what the robot senses now is dropped.
    plausible = _plausible(cfg, single_est, pos_m[:, None, :], own_i, kf_p[..., 0], kf_on)
    keep = plausible & (step - est_step <= cfg.ao_estimate_ttl_steps)
    single_est = np.where(keep[..., None], single_est, np.nan)

    # 3. Captures: own reading reaches the standard P/lambda^2 (§2.2); others' arrive by gossip.
    gossip = (inbox.valid[..., None] & inbox.msg.captured).any(axis=1)
    captured_now = (readings >= cfg.capture_intensity) & ~st.captured & ~gossip
    captured = st.captured | gossip | captured_now

    # 4. Task division and the mode machine.
    s = stimulus(own_i, inbox, cfg.indirect_stimulus_gain)
    theta = cfg.response_threshold_factor * cfg.detect_threshold
    u = rng.uniform(st.seed, st.robot_id, step, rng.STREAM_RESPONSE, (m,))
    responds = (s > 0) & (u < response_probability(s, theta))
    rules = ModeRules(cfg.alliance_max, cfg.exit_patience_steps, cfg.punishment_steps)
    mu = next_modes(
        rules,
        step,
        st.robot_id,
        st.mode,
        st.target,
        own_i,
        captured,
        captured_now,
        last_improve,
        st.punished_until,
        responds,
        s,
        inbox,
    )
    mode, target = mu.mode, mu.target

    new = RobotState(
        robot_id=st.robot_id,
        seed=st.seed,
        mode=mode,
        target=target,
        vel_mps=st.vel_mps,
        spiral_center_m=st.spiral_center_m,
        spiral_phi=st.spiral_phi,
        kf_x=kf_x,
        kf_p=kf_p,
        kf_on=kf_on,
        best_pos_m=best_pos,
        best_intensity=best_intensity,
        last_improve_step=mu.last_improve_step,
        punished_until=mu.punished_until,
        captured=captured,
        estimate_m=single_est,
        estimate_step=est_step,
        hist_pos_m=hist_pos,
        hist_intensity=hist_i,
        hist_var=hist_v,
        hist_count=hist_count,
    )

    # 5. Velocity by mode.
    vmax_step = cfg.vmax_mps * cfg.step_s
    cmd = np.zeros((b, 2))
    # Roaming (Eq. 2, and Eq. 3-6 for apf-spiral); a robot entering roaming starts a new spiral here.
    roam = mode == ROAMING
    restart = roam & (st.mode != ROAMING)
    center = np.where(restart[:, None], pos_m, st.spiral_center_m)
    phi = np.where(restart, 0.0, st.spiral_phi)
    if roam.any():
        if cfg.roaming == "apf-spiral":
            f = roaming_force(
                delta,
                dist,
                cfg.apf_gravity * cfg.apf_mass**2,
                cfg.apf_r1_m,
                cfg.apf_r2_m,
                cfg.apf_r3_m,
                cfg.apf_attraction_k,
            )
            # Eq. 6: the field's velocity increment displaces the robot's spiral with it.
            center = np.where(roam[:, None], center + clamp_speed(f, cfg.vmax_mps) * cfg.step_s, center)
            center = np.clip(center, 0.0, np.array(area))
        c2, p2, carrot = spiral_advance(
            center, phi, pos_m, cfg.spiral_pitch_m, cfg.spiral_start_angle_rad, vmax_step, area
        )
        center = np.where(roam[:, None], c2, center)
        phi = np.where(roam, p2, phi)
        cmd = np.where(roam[:, None], (carrot - pos_m) / cfg.step_s, cmd)
    new.spiral_center_m, new.spiral_phi = center, phi

    # Particle swarm search (Eq. 11, 13).
    srch = mode == SEARCH
    if srch.any():
        # Only the searching robots pay for the PSO bookkeeping.
        sr = np.nonzero(srch)[0]
        sub = new.take(sr)
        sub_inbox = Inbox(valid=inbox.valid[sr], msg=_RowView(inbox.msg, sr))  # type: ignore[arg-type]
        r12 = rng.uniform(sub.seed, sub.robot_id, step, rng.STREAM_PSO, (2, 2))
        gbest, est, pbest, det, from3 = _social_targets(
            cfg, sub, pos_m[sr], own_i[sr], kf_p[sr, :, 0], sub_inbox, np.arange(sr.size), step
        )
        social = np.where(np.isfinite(est[:, :1]), est, gbest)
        r2 = np.where(det[:, None], 1.0, r12[:, 1])
        v = pso_velocity(
            sub.vel_mps,
            pos_m[sr],
            pbest,
            social,
            cfg.pso_inertia,
            cfg.pso_personal_weight,
            cfg.pso_social_weight,
            r12[:, 0],
            r2,
        )
        tgt = sub.target
        if cfg.search == "ao-pso":
            # §4.3: a lone direct detector with no estimate yet orbits to scatter its readings.
            probe = ~det & kf_on[sr, tgt] & ~np.isfinite(est[:, 0])
            v = np.where(probe[:, None], _orbit(sub.vel_mps, cfg.ao_probe_turn_rad, cfg.vmax_mps), v)
        cmd[sr] = v
        adopt = np.isfinite(est[:, 0])
        new.estimate_m[sr[adopt], tgt[adopt]] = est[adopt]
        fresh3 = adopt & from3
        new.estimate_step[sr[fresh3], tgt[fresh3]] = step

    # Collision avoidance in every moving mode, then the Vmax clamp (§2.5) and the geofence.
    moving = (mode == ROAMING) | (mode == SEARCH)
    # Avoid where neighbours will be: their last position advanced by the velocity they announced
    # (one step of message latency), against where this robot is now.
    # Only pairs that can be that close are worth the second geometry.
    avoid = np.zeros((b, 2))
    close = dist < cfg.avoid_range_m + 2.0 * cfg.vmax_mps * cfg.step_s
    cr = np.nonzero(close.any(axis=1))[0]
    if cr.size:
        pred = inbox.msg.pos_m[cr] + inbox.msg.vel_mps[cr] * cfg.step_s
        p_delta, p_dist = pair_geometry(pos_m[cr], pred, close[cr])
        avoid[cr] = avoidance_force(p_delta, p_dist, cfg.avoid_gain, cfg.avoid_range_m)
    cmd = np.where(moving[:, None], cmd + avoid, 0.0)
    cmd = clamp_speed(cmd, cfg.vmax_mps)
    margin = cfg.robot_radius_m
    lo, hi = np.array([margin, margin]), np.array(area) - margin
    cmd = (np.clip(pos_m + cmd * cfg.step_s, lo, hi) - pos_m) / cfg.step_s
    cmd = np.where(((mode == CAPTURE) | (mode == DONE))[:, None], 0.0, cmd)
    new.vel_mps = cmd

    msg = StateMessage(
        robot_id=st.robot_id,
        pos_m=pos_m.copy(),
        vel_mps=cmd,
        mode=mode,
        target=target,
        intensity=own_i,
        best_pos_m=best_pos,
        best_intensity=best_intensity,
        estimate_m=new.estimate_m,
        estimate_step=new.estimate_step,
        captured=captured,
    )
    return Decision(new, cmd, msg, mu.events)
