"""Stage 4, steer: a velocity for every robot by its mode, before collision avoidance.

* roaming: the spiral of Eq. 2 around the robot's own centre; with the APF rings (Eq. 3-5) the field's
  velocity increment (Eq. 6) displaces that centre with it. A robot entering roaming starts a spiral here;
* particle swarm search (Eq. 11, 13): standard PSO, or AO-PSO where the social term pulls to the
  estimated target (Eq. 7-10 from three robots' ranges, or the §4.3 single-robot estimate);
* beyond the paper: the sector sweep (stages/sector.py) and homing search (fly at the AO estimate,
  else turn until the Kalman range rate says the source is closing);
* capture and done: nothing to steer (the avoid stage holds them still).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarmctl.config import Eq6Reading, Roaming, RobotConfig, Search, SpiralHeading

from .. import rng
from ..apf import clamp_speed, roaming_force
from ..kernels import kernel
from ..modes import ModeUpdate
from ..negative import ruled_out
from ..orientation import three_robot_estimate
from ..pso import pso_velocity
from ..signal import distance_from_intensity
from ..spiral import advance as spiral_advance
from ..state import B8, F64, I64, Inbox, Observation, RobotState, SearchMode, message_rows, select_rows
from .hear import Neighbourhood
from .perceive import Perception, negative_reach_m, plausible
from .sector import PlanState, sector_roam

# plain ints: comparing an array with an IntEnum member costs numpy ~5x as much
_ROAMING, _SEARCH = int(SearchMode.ROAMING), int(SearchMode.SEARCH)


@dataclass
class Steering:
    command_mps: F64  # (B, 2) before avoidance, the Vmax clamp and the fence
    spiral_center_m: F64  # (B, 2)
    spiral_phi: F64  # (B,)
    plan: PlanState  # the sector sweep's (passed through unchanged by the spiral stacks)


@dataclass
class Searchers:
    """The rows (S of them) of the robots searching this step, of everything the PSO stage reads."""

    rows: NDArray[np.intp]  # (S,) their row in the batch
    target: I64  # (S,)
    seed: I64
    robot_id: I64
    vel_mps: F64  # (S, 2) last commanded velocity: v(t) of Eq. 11
    pos_m: F64  # (S, 2)
    own_i: F64  # (S, M)
    own_var: F64  # (S, M)
    kf_on: B8  # (S, M)
    best_intensity: F64  # (S, M)
    best_pos_m: F64  # (S, M, 2)
    estimate_m: F64  # (S, M, 2) own estimates (perception's)
    inbox: Inbox  # their neighbour slots

    @classmethod
    def select(
        cls, st: RobotState, modes: ModeUpdate, per: Perception, pos_m: F64, hood: Neighbourhood
    ) -> Searchers | None:
        sr = np.nonzero(modes.mode == _SEARCH)[0]
        if sr.size == 0:
            return None
        target = modes.target
        inbox = Inbox(valid=hood.inbox.valid[sr], msg=select_rows(hood.inbox.msg, sr))
        return cls(
            rows=sr,
            target=target[sr],
            seed=st.seed[sr],
            robot_id=st.robot_id[sr],
            vel_mps=st.vel_mps[sr],
            pos_m=pos_m[sr],
            own_i=per.own_i[sr],
            own_var=per.own_var[sr],
            kf_on=per.kf_on[sr],
            best_intensity=per.best_intensity[sr],
            best_pos_m=per.best_pos_m[sr],
            estimate_m=per.estimate_m[sr],
            inbox=inbox,
        )


@dataclass
class SocialPull:
    """For each searching robot and its target: what the social term of Eq. 11 pulls towards."""

    swarm_best_m: F64  # (S, 2) sub-swarm best x*_n (self included), NaN if none
    estimate_m: F64  # (S, 2) AO estimate x_sz, NaN if none
    personal_best_m: F64  # (S, 2) x*_p
    deterministic: B8  # (S,) Eq. 11's AO branches: social pull without rand()
    from_three: B8  # (S,) the estimate is a fresh Eq. 10 one (three robots' ranges)
    orbit: B8  # (S,) a lone detector with nothing better to do: circle to scatter its readings


def _column(a: NDArray[Any], tgt: I64) -> NDArray[Any]:
    """a (B, K, M, ...) -> (B, K, ...): each robot's slice for its own target index."""
    if a.shape[2] == 1:
        return a[:, :, 0]
    idx = tgt.reshape((-1,) + (1,) * (a.ndim - 1))
    return np.take_along_axis(a, idx, axis=2)[:, :, 0]


def _orbit(v: F64, turn_rad: float, speed_mps: float) -> F64:
    """Rotate the velocity by turn_rad at full speed (a heading of +x if the robot was still)."""
    c, s_ = np.cos(turn_rad), np.sin(turn_rad)
    rot = np.stack([c * v[:, 0] - s_ * v[:, 1], s_ * v[:, 0] + c * v[:, 1]], axis=-1)
    n = np.hypot(rot[:, 0], rot[:, 1])
    rot = np.where((n > 1e-9)[:, None], rot / np.maximum(n, 1e-9)[:, None], np.array([1.0, 0.0]))
    return rot * speed_mps


def social_pull(cfg: RobotConfig, sub: Searchers, step: int) -> SocialPull:
    """Eq. 11's social term for every searcher: x*_n, or the AO estimate x_sz where one is usable."""
    rows = np.arange(sub.rows.size)
    tgt = np.clip(sub.target, 0, None)
    pos, own_i, own_var, inbox = sub.pos_m, sub.own_i, sub.own_var, sub.inbox
    valid = inbox.valid
    # candidates = neighbours + self, for the robot's own target
    n_best_i = np.where(valid, _column(inbox.msg.best_intensity, tgt), np.nan)
    n_best_p = _column(inbox.msg.best_pos_m, tgt)
    n_i = np.where(valid, _column(inbox.msg.intensity, tgt), np.nan)
    n_p = inbox.msg.pos_m
    my_best_i = sub.best_intensity[rows, tgt]
    my_best_p = sub.best_pos_m[rows, tgt]
    all_best_i = np.concatenate([my_best_i[:, None], n_best_i], axis=1)
    all_best_p = np.concatenate([my_best_p[:, None], n_best_p], axis=1)
    key = np.where(np.isfinite(all_best_i), all_best_i, -np.inf)
    g = np.argmax(key, axis=1)
    gbest = np.where(np.isfinite(key[rows, g])[:, None], all_best_p[rows, g], np.nan)

    # This step's readings on the target: self first, then the neighbours heard.
    cur_i = np.concatenate([own_i[rows, tgt][:, None], n_i], axis=1)
    cur_p = np.concatenate([pos[:, None], n_p], axis=1)
    heard_now = valid & inbox.msg.sensed  # a hello or a late message says nothing of this step's readings
    reads_nothing = np.concatenate([~np.isfinite(own_i[rows, tgt])[:, None], heard_now & ~np.isfinite(n_i)], axis=1)
    ck = np.where(np.isfinite(cur_i), cur_i, -np.inf)
    n_d = np.isfinite(ck).sum(axis=1)
    m, mission = cfg.model, cfg.mission

    def contradicted(est: F64) -> B8:
        if not m.negative_information:
            return np.zeros(rows.size, bool)
        return ruled_out(est, cur_p, reads_nothing, negative_reach_m(cfg))

    estimate = np.full((rows.size, 2), np.nan)
    deterministic = np.zeros(rows.size, bool)
    from3 = np.zeros(rows.size, bool)
    if m.search in (Search.AO_PSO, Search.HOMING):
        three = (n_d >= 3) & m.ao_eq10
        d_fs_all = np.zeros(rows.size)
        if cur_i.shape[1] >= 3 and m.ao_eq10:
            top = np.argsort(-ck, axis=1, kind="stable")[:, :3]
            tp = np.take_along_axis(cur_p, top[..., None], axis=1)
            ti = np.take_along_axis(ck, top, axis=1)
            ti = np.where(three[:, None], ti, 1.0)
            d = distance_from_intensity(mission.signal_power, ti)
            # Range sigmas through Eq. 7 (sigma_d = d sigma_I / 2I): our own Kalman variance, and for a
            # neighbour the sensor's (a Kalman posterior never exceeds the measurement noise).
            noise_var = max(mission.noise_sigma, 1e-6) ** 2
            var_all = np.concatenate([own_var[rows, tgt][:, None], np.full(n_i.shape, noise_var)], axis=1)
            tv = np.take_along_axis(var_all, top, axis=1)
            sig_d = d / (2.0 * ti) * np.sqrt(np.maximum(tv, 0.0))
            # ... with h as a floor: the Kalman variance does not hold the filter's lag on a moving robot.
            tolerance = np.maximum(m.ao_choice_sigmas * np.sqrt((sig_d * sig_d).sum(axis=1)), m.ao_choice_tolerance_m)
            est3 = three_robot_estimate(tp, d, tolerance)
            d_fs_all = np.linalg.norm(tp[:, 0] - tp[:, 1], axis=-1)
            # the source was detected by all three: it lies within Rmax of each
            inside = (np.linalg.norm(tp - est3[:, None, :], axis=-1) <= mission.detect_range_m).all(axis=1)
            use3 = three & (d_fs_all >= m.ao_min_baseline_m) & np.isfinite(est3[:, 0]) & inside
            use3 &= ~contradicted(est3)
            # Eq. 11, N_d >= 3 and d_fs < L: deterministic pull to the sub-swarm best.
            deterministic |= three
            estimate = np.where(use3[:, None], est3, estimate)
            from3 = use3
        # §4.3: without a usable Eq. 10 estimate (N_d < 3, or three robots whose ranges leave the
        # choice ambiguous), the best known estimate guides: own first, else the strongest
        # neighbour's. Eq. 11's u(L - d_fs) branch (first two robots too close) keeps x*_n.
        fallback = ~three | (three & ~np.isfinite(estimate[:, 0]) & (d_fs_all >= m.ao_min_baseline_m))
        fresh = valid & (step - _column(inbox.msg.estimate_step, tgt) <= m.ao_estimate_ttl_steps)
        n_est = np.where(fresh[..., None], _column(inbox.msg.estimate_m, tgt), np.nan)
        has_est = np.isfinite(n_est[..., 0])
        nk = np.where(has_est, np.where(np.isfinite(n_best_i), n_best_i, 0.0), -np.inf)
        pick = np.argmax(nk, axis=1) if nk.shape[1] else np.zeros(rows.size, np.intp)
        heard = (
            np.where(np.isfinite(nk[rows, pick])[:, None], n_est[rows, pick], np.nan)
            if nk.shape[1]
            else np.full((rows.size, 2), np.nan)
        )
        own = sub.estimate_m[rows, tgt]
        single = np.where(np.isfinite(own[:, :1]), own, heard)
        on_t = np.isfinite(own_i[rows, tgt])
        ok1 = plausible(cfg, single, pos, own_i[rows, tgt], own_var[rows, tgt], on_t) & ~contradicted(single)
        use1 = fallback & ok1
        estimate = np.where(use1[:, None], single, estimate)
        deterministic |= use1
    # The lone-detector orbit (both PSO stacks alike): a robot that detects the target, hears fewer
    # than two others detecting it and has no usable estimate circles to scatter its readings.
    lone = (n_d < 3) & np.isfinite(own_i[rows, tgt]) & ~deterministic & ~np.isfinite(estimate[:, 0])
    return SocialPull(gbest, estimate, my_best_p, deterministic, from3, lone & m.lone_detector_orbit)


def spiral_start_angle(cfg: RobotConfig, seed: I64, robot_id: I64) -> F64 | float:
    """Eq. 2's initial angle: pi/4 for all as printed, or a phase of each robot's own (sensitivity)."""
    m = cfg.model
    if m.spiral_heading == SpiralHeading.FIXED:
        return m.spiral_start_angle_rad
    u = rng.uniform(seed, robot_id, 0, rng.STREAM_SPIRAL)
    out: F64 = m.spiral_start_angle_rad + 2.0 * np.pi * u
    return out


def _roam(cfg: RobotConfig, st: RobotState, mode: I64, pos_m: F64, hood: Neighbourhood, compiled: bool) -> Steering:
    """Roaming robots' carrots on their spirals; every other robot keeps its spiral as it was.
    `compiled`: by the numba kernel (swarmctl.core.roam_jit), with the same result."""
    if compiled:
        return _roam_compiled(cfg, st, mode, pos_m, hood)
    m, mission = cfg.model, cfg.mission
    area = mission.area_m
    cmd = np.zeros((mode.shape[0], 2))
    roam = mode == SearchMode.ROAMING
    restart = roam & (st.mode != SearchMode.ROAMING)
    center = np.where(restart[:, None], pos_m, st.spiral_center_m)
    phi = np.where(restart, 0.0, st.spiral_phi)
    if roam.any():
        push = np.zeros((mode.shape[0], 2))
        if m.roaming == Roaming.APF_SPIRAL:
            f = roaming_force(
                hood.delta_m,
                hood.dist_m,
                gm2=m.apf_gravity * m.apf_mass**2,
                r1=m.apf_r1_m,
                r2=m.apf_r2_m,
                r3=m.apf_r3_m,
                k=m.apf_attraction_k,
            )
            push = clamp_speed(f, mission.vmax_mps)
            if m.apf_eq6 == Eq6Reading.CENTRE:
                # Eq. 6, our reading: the field's velocity increment displaces the robot's spiral with it.
                center = np.where(roam[:, None], center + push * mission.step_s, center)
                center = np.clip(center, 0.0, np.array(area))
                push = np.zeros_like(push)
        c2, p2, carrot = spiral_advance(
            center,
            phi,
            pos_m,
            pitch_m=cfg.spiral_pitch_m,
            start_angle=spiral_start_angle(cfg, st.seed, st.robot_id),
            step_m=mission.vmax_mps * mission.step_s,
            area=area,
        )
        center = np.where(roam[:, None], c2, center)
        phi = np.where(roam, p2, phi)
        # Eq. 6 literally (apf_eq6 = velocity): v(t+1) = v_spiral + v_APF; otherwise push is zero here.
        cmd = np.where(roam[:, None], (carrot - pos_m) / mission.step_s + push, cmd)
    return Steering(cmd, center, phi, PlanState.kept(st))


def _roam_compiled(cfg: RobotConfig, st: RobotState, mode: I64, pos_m: F64, hood: Neighbourhood) -> Steering:
    m, mission = cfg.model, cfg.mission
    b, k = hood.dist_m.shape
    # the kernel is not bounds-checked: shapes that numpy would refuse must not reach it
    apf = m.roaming == Roaming.APF_SPIRAL  # only APF roaming reads the vectors (hear writes them only then)
    delta = np.ascontiguousarray(hood.delta_m) if apf else np.empty((0, 0, 2))
    assert not apf or delta.shape == (b, k, 2)
    assert pos_m.shape == st.spiral_center_m.shape == (b, 2)
    assert mode.shape == st.mode.shape == st.spiral_phi.shape == (b,)
    ang = spiral_start_angle(cfg, st.seed, st.robot_id)  # one angle for all (Eq. 2 as printed), or one each
    start = np.full(b, ang) if np.ndim(ang) == 0 else np.ascontiguousarray(np.broadcast_to(ang, (b,)), np.float64)
    w, h = mission.area_m
    cmd, center, phi = np.empty((b, 2)), np.empty((b, 2)), np.empty(b)
    kernel("roam_jit").roam_rows(
        np.ascontiguousarray(mode), np.ascontiguousarray(st.mode), np.ascontiguousarray(pos_m),
        np.ascontiguousarray(st.spiral_center_m), np.ascontiguousarray(st.spiral_phi), start,
        delta, np.ascontiguousarray(hood.dist_m), apf, m.apf_eq6 == Eq6Reading.CENTRE, bool((mode == _ROAMING).any()),
        m.apf_gravity * m.apf_mass**2,
        m.apf_r1_m, m.apf_r2_m, m.apf_r3_m, m.apf_attraction_k, mission.vmax_mps, mission.step_s,
        cfg.spiral_pitch_m, mission.vmax_mps * mission.step_s, float(w), float(h), float(np.hypot(w, h)),
        cmd, center, phi,
    )  # fmt: skip
    return Steering(cmd, center, phi, PlanState.kept(st))


def _search(cfg: RobotConfig, sub: Searchers, per: Perception, step: int, compiled: bool) -> F64:
    """Eq. 11 and 13 for the searchers; the AO estimates they adopt go into `per`'s estimate arrays."""
    m = cfg.model
    r12 = rng.uniform(sub.seed, sub.robot_id, step, rng.STREAM_PSO, (2, 2), compiled=compiled)
    pull = social_pull(cfg, sub, step)
    est = pull.estimate_m
    social = np.where(np.isfinite(est[:, :1]), est, pull.swarm_best_m)
    r2 = np.where(pull.deterministic[:, None], 1.0, r12[:, 1])
    v = pso_velocity(
        sub.vel_mps,
        sub.pos_m,
        pull.personal_best_m,
        social,
        w=m.pso_inertia,
        wp=m.pso_personal_weight,
        wn=m.pso_social_weight,
        r1=r12[:, 0],
        r2=r2,
    )
    sr, tgt = sub.rows, sub.target
    v = np.where(pull.orbit[:, None], _orbit(sub.vel_mps, m.ao_probe_turn_rad, cfg.mission.vmax_mps), v)
    if m.search == Search.HOMING:
        v = _home(cfg, sub, per, pull)
    adopt = np.isfinite(est[:, 0])
    per.estimate_m[sr[adopt], tgt[adopt]] = est[adopt]
    fresh3 = adopt & pull.from_three
    per.estimate_step[sr[fresh3], tgt[fresh3]] = step
    return v


def _home(cfg: RobotConfig, sub: Searchers, per: Perception, pull: SocialPull) -> F64:
    """Homing search: at Vmax straight at the AO estimate when there is one; a direct detector
    without one keeps its heading while the Kalman range rate dI/dt says it closes and turns
    (homing_turn_rad a step) while it does not, which also curves its track so that §4.3 can place
    the source; a member that detects nothing itself heads for the alliance's best reading."""
    vmax = cfg.mission.vmax_mps
    rows = np.arange(sub.rows.size)
    tgt = np.clip(sub.target, 0, None)
    est = pull.estimate_m
    to_est = est - sub.pos_m
    heading = sub.vel_mps
    speed = np.hypot(heading[:, 0], heading[:, 1])
    toward_best = np.where(np.isfinite(pull.swarm_best_m), pull.swarm_best_m - sub.pos_m, 0.0)
    heading = np.where((speed > 1e-6)[:, None], heading, toward_best)
    rate = per.kf_x[sub.rows, tgt, 1]
    detects = np.isfinite(sub.own_i[rows, tgt])
    turning = detects & ~(rate > 0)
    turned = _orbit(heading, cfg.model.homing_turn_rad, vmax)
    straight = _orbit(heading, 0.0, vmax)
    v = np.where(turning[:, None], turned, straight)
    v = np.where((~detects & np.isfinite(pull.swarm_best_m[:, 0]))[:, None], _orbit(toward_best, 0.0, vmax), v)
    has = np.isfinite(est[:, 0])
    n = np.hypot(to_est[:, 0], to_est[:, 1])
    at_est = to_est / np.maximum(n, 1e-9)[:, None] * np.minimum(vmax, n)[:, None]
    out: F64 = np.where(has[:, None], at_est, v)
    return out


def steer(
    cfg: RobotConfig, st: RobotState, modes: ModeUpdate, per: Perception, hood: Neighbourhood, obs: Observation,
    *, compiled: bool = False,
) -> Steering:  # fmt: skip
    """`st` is the state before this step (its spiral, its last velocity); `modes` the new modes and
    targets. Searching robots' AO estimates are written into `per`'s estimate arrays. `compiled`: spiral
    roaming and the PSO's random draws by their numba kernels (the same results)."""
    if cfg.model.roaming == Roaming.SECTOR:
        cmd, plan = sector_roam(cfg, st, modes.mode, obs.pos_m, hood, obs.step, obs.sensed)
        out = Steering(cmd, st.spiral_center_m, st.spiral_phi, plan)
    else:
        out = _roam(cfg, st, modes.mode, obs.pos_m, hood, compiled)
    if compiled and cfg.model.search != Search.HOMING:
        _search_compiled(cfg, st, modes, per, hood, obs, out.command_mps)
        return out
    sub = Searchers.select(st, modes, per, obs.pos_m, hood)
    if sub is not None:  # only the searching robots pay for the PSO bookkeeping
        out.command_mps[sub.rows] = _search(cfg, sub, per, obs.step, compiled)
    return out


def _search_compiled(
    cfg: RobotConfig, st: RobotState, modes: ModeUpdate, per: Perception, hood: Neighbourhood, obs: Observation,
    command_mps: F64,
) -> None:  # fmt: skip
    """`_search` by the numba kernel (swarmctl.core.search_jit), for the searching robots' rows of
    `command_mps`, and the estimates they adopt into `per`'s arrays: the same result, bit for bit."""
    sr = np.nonzero(modes.mode == _SEARCH)[0]
    if sr.size == 0:
        return

    m, mission = cfg.model, cfg.mission
    b, k = hood.inbox.valid.shape
    n_t = per.own_i.shape[1]
    target = np.ascontiguousarray(modes.target[sr], np.int64)
    names = ("best_intensity", "best_pos_m", "intensity", "pos_m", "sensed", "estimate_step", "estimate_m")
    fields = [message_rows(hood.inbox.msg, name) for name in names]
    (nb_best_i, slot), (nb_best_p, _), (nb_i, _), (nb_pos, _), (nb_sensed, _), (nb_est_step, _), (nb_est, _) = fields
    # the kernel is not bounds-checked, and writes the estimates in place: shapes must agree
    r = nb_pos.shape[0]
    assert [a.shape for a, _ in fields] == [(r, n_t), (r, n_t, 2), (r, n_t), (r, 2), (r,), (r, n_t), (r, n_t, 2)]
    assert all(sl.shape == (b, k) for _, sl in fields), "steer: neighbour slots disagree"
    assert -n_t <= target.min() and target.max() < n_t
    assert per.estimate_m.shape == (b, n_t, 2) and per.estimate_m.flags.c_contiguous
    assert per.estimate_step.shape == (b, n_t) and per.estimate_step.flags.c_contiguous
    assert per.estimate_m.dtype == np.float64 and per.estimate_step.dtype == np.int64
    assert obs.pos_m.shape == st.vel_mps.shape == (b, 2) and per.best_pos_m.shape == (b, n_t, 2)
    assert modes.mode.shape == modes.target.shape == st.seed.shape == st.robot_id.shape == (b,)
    assert per.own_i.shape == per.own_var.shape == per.best_intensity.shape == (b, n_t)
    v = np.empty((sr.size, 2))

    def c(a: NDArray[Any]) -> NDArray[Any]:
        return np.ascontiguousarray(a)

    seed_bits, step_key = rng.lane_keys(st.seed, obs.step)
    kernel("search_jit").search_rows(
        obs.step, sr.astype(np.int64), target, c(obs.pos_m), c(st.vel_mps), c(per.own_i), c(per.own_var),
        c(per.best_intensity), c(per.best_pos_m), per.estimate_m, per.estimate_step,
        seed_bits, np.ascontiguousarray(st.robot_id, np.int64), step_key, np.uint64(rng.STREAM_PSO),
        c(hood.inbox.valid), slot, nb_best_i, nb_best_p, nb_i, nb_pos, nb_sensed, nb_est_step, nb_est,
        m.search == Search.AO_PSO, m.ao_eq10, m.negative_information, m.lone_detector_orbit, mission.signal_power,
        max(mission.noise_sigma, 1e-6) ** 2, m.ao_choice_sigmas, m.ao_choice_tolerance_m, m.ao_min_baseline_m,
        mission.detect_range_m, m.ao_estimate_ttl_steps, negative_reach_m(cfg), m.pso_inertia,
        m.pso_personal_weight, m.pso_social_weight, float(np.cos(m.ao_probe_turn_rad)),
        float(np.sin(m.ao_probe_turn_rad)), mission.vmax_mps, v,
    )  # fmt: skip
    command_mps[sr] = v
