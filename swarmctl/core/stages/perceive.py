"""Stage 2, perceive: what the robot's own sensor says, filtered, remembered and turned into an estimate.

* every reading through the robot's Kalman filter (NaN = no detection this step; a step whose sensor
  was silent keeps the filters' prediction and adds no best, no history and no negative information);
* personal bests x* (Eq. 11) and the §4.3 ring buffer of (position, filtered intensity, variance);
* the single-robot estimate (§4.3), re-solved only where a reading was added;
* estimate hygiene: estimates expire, and one that contradicts what the robot senses now, or that a
  robot reading nothing rules out (negative information, swarmctl.core.negative), is dropped.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarmctl.config import RobotConfig

from ..kalman import KalmanParams, kalman_step
from ..kernels import kernel
from ..negative import ruled_out
from ..orientation import history_estimate
from ..state import B8, F64, I64, Observation, RobotState, message_rows
from .hear import Neighbourhood


@dataclass
class Perception:
    kf_x: F64  # (B, M, 2) Kalman state [I, dI/dt]
    kf_p: F64  # (B, M, 3)
    kf_on: B8  # (B, M) detected directly this step
    own_i: F64  # (B, M) filtered intensity, NaN where not detected
    best_intensity: F64  # (B, M)
    best_pos_m: F64  # (B, M, 2)
    last_improve_step: I64  # (B, M)
    hist_pos_m: F64  # (B, M, H, 2)
    hist_intensity: F64  # (B, M, H)
    hist_var: F64  # (B, M, H)
    hist_count: I64  # (B, M)
    estimate_m: F64  # (B, M, 2) the robot's own estimates after hygiene (fresh arrays: later stages add to them)
    estimate_step: I64  # (B, M)

    @property
    def own_var(self) -> F64:
        """(B, M) Kalman variance of the filtered intensity."""
        return self.kf_p[..., 0]


def kalman_params(cfg: RobotConfig) -> KalmanParams:
    m = cfg.model
    # A noise-free sensor still gets a tiny R, so the filter's gain stays defined.
    return KalmanParams(
        cfg.mission.step_s,
        m.kalman_process_var_abs,
        m.kalman_process_var_rel,
        max(cfg.mission.noise_sigma, 1e-6) ** 2,
        m.kalman_init_rate_var,
    )


def plausible(cfg: RobotConfig, est: F64, pos: F64, own_i: F64, own_var: F64, on: B8) -> B8:
    """Can the source be at `est` given what the robot senses now? While it detects the target, the
    estimate must lie within Rmax and match the range of Eq. 7 within 3 sigma (from the Kalman
    variance) plus h. Without a detection nothing contradicts it. NaN estimates are not plausible."""
    d_est = np.linalg.norm(est - pos, axis=-1)
    i_safe = np.where(on & (own_i > 0), own_i, 1.0)
    d_now = np.sqrt(cfg.mission.signal_power / i_safe)
    sigma = d_now / (2.0 * i_safe) * np.sqrt(np.maximum(own_var, 0.0))
    agree = (np.abs(d_est - d_now) <= 3.0 * sigma + cfg.model.ao_choice_tolerance_m) & (
        d_est <= cfg.mission.detect_range_m
    )
    ok: B8 = np.isfinite(d_est) & np.where(on & (own_i > 0), agree, True)
    return ok


def negative_reach_m(cfg: RobotConfig) -> float:
    """How close an empty reading must be to rule an estimate out (Rmax less the estimate's slack)."""
    return cfg.mission.detect_range_m - cfg.model.negative_information_slack_m


def _ruled_out_own(cfg: RobotConfig, est: F64, pos_m: F64, kf_on: B8, sensed: B8, hood: Neighbourhood) -> B8:
    """(B, M): estimates ruled out by this robot's empty readings or its neighbours' (this step's)."""
    out = np.zeros(kf_on.shape, bool)
    rows = np.nonzero(np.isfinite(est[..., 0]).any(axis=1))[0]
    if rows.size == 0:
        return out
    msg, valid = hood.inbox.msg, hood.inbox.valid[rows]
    observers = np.concatenate([pos_m[rows, None, :], msg.pos_m[rows]], axis=1)  # (R, K+1, 2)
    empty_nb = (valid & msg.sensed[rows])[..., None] & np.isnan(msg.intensity[rows])  # (R, K, M)
    empty_own = ~kf_on[rows] & sensed[rows, None]  # a silent sensor's 'nothing' is no evidence
    empty = np.concatenate([empty_own[:, None, :], empty_nb], axis=1)  # (R, K+1, M)
    out[rows] = ruled_out(est[rows], observers[:, None, :, :], np.swapaxes(empty, 1, 2), negative_reach_m(cfg))
    return out


def perceive(
    cfg: RobotConfig, st: RobotState, obs: Observation, hood: Neighbourhood, *, compiled: bool = False,
    consume: bool = False,
) -> Perception:  # fmt: skip
    """`compiled`: the Kalman step, bests, history, estimate and its plausibility by the numba kernel
    (swarmctl.core.perception_jit), bit for bit this code's result. `consume` (compiled only): `st`
    is the caller's no more, and its filters and history are updated in place (controller.decide)."""
    if compiled:
        return _perceive_compiled(cfg, st, obs, hood, consume)
    pos_m, readings, step = obs.pos_m, obs.readings, obs.step
    sensed = obs.sensed
    hold = None if obs.fresh is None else np.broadcast_to(~sensed[:, None], readings.shape)
    kf_x, kf_p, kf_on = kalman_step(st.kf_x, st.kf_p, st.kf_on, readings, kalman_params(cfg), hold)
    own_i = np.where(kf_on, kf_x[..., 0], np.nan)
    measured = kf_on & sensed[:, None]  # a prediction alone is no reading: no best, no history

    # Personal bests and the §4.3 reading history.
    better = measured & ~(own_i <= st.best_intensity)  # NaN best counts as worse
    best_intensity = np.where(better, own_i, st.best_intensity)
    best_pos = np.where(better[..., None], pos_m[:, None, :], st.best_pos_m)
    last_improve = np.where(better, step, st.last_improve_step)
    h = st.hist_intensity.shape[-1]
    slot = st.hist_count % h
    hist_pos = st.hist_pos_m.copy()
    hist_i = st.hist_intensity.copy()
    r_idx, t_idx = np.nonzero(measured)
    hist_pos[r_idx, t_idx, slot[r_idx, t_idx]] = pos_m[r_idx]
    hist_i[r_idx, t_idx, slot[r_idx, t_idx]] = own_i[r_idx, t_idx]
    hist_v = st.hist_var.copy()
    hist_v[r_idx, t_idx, slot[r_idx, t_idx]] = kf_p[r_idx, t_idx, 0]
    hist_count = st.hist_count + measured

    # The estimate changes only where a reading was added: solve just those (robot, target) pairs.
    single_est = st.estimate_m.copy()
    est_step = st.estimate_step.copy()
    if r_idx.size and cfg.model.ao_history:
        hv = np.arange(h)[None, :] < np.minimum(hist_count[r_idx, t_idx], h)[:, None]
        fresh = history_estimate(
            hist_pos[r_idx, t_idx],
            hist_i[r_idx, t_idx],
            hist_v[r_idx, t_idx],
            hv,
            power=cfg.mission.signal_power,
            max_sigma_m=cfg.model.ao_estimate_max_sigma_m,
            max_range_m=cfg.mission.detect_range_m,
        )
        # A track that has straightened out says nothing new: keep the last good estimate.
        ok = np.isfinite(fresh[:, 0])
        single_est[r_idx, t_idx] = np.where(ok[:, None], fresh, single_est[r_idx, t_idx])
        est_step[r_idx, t_idx] = np.where(ok, step, est_step[r_idx, t_idx])
    # Estimates expire, and one that contradicts what the robot senses now is dropped.
    keep = plausible(cfg, single_est, pos_m[:, None, :], own_i, kf_p[..., 0], kf_on)  # kf_p[..., 0]: own_var
    keep &= step - est_step <= cfg.model.ao_estimate_ttl_steps
    if cfg.model.negative_information:
        keep &= ~_ruled_out_own(cfg, single_est, pos_m, kf_on, sensed, hood)
    single_est = np.where(keep[..., None], single_est, np.nan)
    return Perception(
        kf_x=kf_x,
        kf_p=kf_p,
        kf_on=kf_on,
        own_i=own_i,
        best_intensity=best_intensity,
        best_pos_m=best_pos,
        last_improve_step=last_improve,
        hist_pos_m=hist_pos,
        hist_intensity=hist_i,
        hist_var=hist_v,
        hist_count=hist_count,
        estimate_m=single_est,
        estimate_step=est_step,
    )


def _perceive_compiled(
    cfg: RobotConfig, st: RobotState, obs: Observation, hood: Neighbourhood, consume: bool
) -> Perception:
    """`perceive` by the numba kernel: the same result, bit for bit."""
    b, m = obs.readings.shape
    h = st.hist_intensity.shape[-1]
    # the kernel is not bounds-checked: shapes that numpy would refuse must not reach it
    assert obs.pos_m.shape == (b, 2) and obs.sensed.shape == (b,), "perceive: rows disagree"
    assert st.kf_x.shape == (b, m, 2) and st.kf_p.shape == (b, m, 3) and st.kf_on.shape == (b, m)
    assert st.best_intensity.shape == (b, m) and st.best_pos_m.shape == (b, m, 2)
    assert st.last_improve_step.shape == (b, m) and st.hist_count.shape == (b, m) and h >= 1
    assert st.hist_pos_m.shape == (b, m, h, 2) and st.hist_var.shape == st.hist_intensity.shape == (b, m, h)
    assert st.estimate_m.shape == (b, m, 2) and st.estimate_step.shape == (b, m)
    prm = kalman_params(cfg)
    u00, u01, u11 = prm.q_unit
    f64, i64 = np.float64, np.int64

    def fresh(a: NDArray[Any], dtype: type) -> NDArray[Any]:
        return np.array(a, dtype=dtype, order="C")  # a C-ordered copy: the kernel writes it in place

    def private(a: NDArray[Any], dtype: type) -> NDArray[Any]:
        """An array only the state holds (no message shares it): the state's own when it is handed over
        and the kernel can write it as it is, else a copy (~0.8 ms a step at 10,800 rows, mostly the
        history)."""
        if consume and a.dtype == dtype and a.flags.c_contiguous and a.flags.writeable:
            return a
        return fresh(a, dtype)

    kf_x, kf_p, kf_on = private(st.kf_x, f64), private(st.kf_p, f64), private(st.kf_on, bool)
    best_i, best_pos = fresh(st.best_intensity, f64), fresh(st.best_pos_m, f64)  # the messages share these
    last_improve, hist_count = private(st.last_improve_step, i64), private(st.hist_count, i64)
    hist_pos, hist_i = private(st.hist_pos_m, f64), private(st.hist_intensity, f64)
    hist_v = private(st.hist_var, f64)
    est, est_step = fresh(st.estimate_m, f64), fresh(st.estimate_step, i64)
    own_i, keep = np.empty((b, m)), np.empty((b, m), bool)
    model, mission = cfg.model, cfg.mission
    pos, sensed = np.ascontiguousarray(obs.pos_m, f64), np.ascontiguousarray(obs.sensed, bool)
    kernel("perception_jit").perceive_rows(
        obs.step, pos, np.ascontiguousarray(obs.readings, f64), sensed, obs.fresh is not None,
        kf_x, kf_p, kf_on, best_i, best_pos, last_improve, hist_pos, hist_i, hist_v, hist_count, est, est_step,
        prm.dt_s, prm.process_var_abs, prm.process_var_rel, prm.measurement_var, prm.init_rate_var, u00, u01, u11,
        model.ao_history, mission.signal_power, model.ao_estimate_max_sigma_m, mission.detect_range_m,
        model.ao_choice_tolerance_m, model.ao_estimate_ttl_steps, own_i, keep,
    )  # fmt: skip
    if model.negative_information:
        (nb_pos, slot), (nb_sensed, _), (nb_i, _) = (
            message_rows(hood.inbox.msg, f) for f in ("pos_m", "sensed", "intensity")
        )
        k = hood.inbox.valid.shape[1]
        assert hood.inbox.valid.shape == slot.shape == (b, k) and nb_pos.shape[1:] == (2,), "perceive: slots disagree"
        assert nb_sensed.shape == nb_pos.shape[:1] and nb_i.shape == (nb_pos.shape[0], m)
        kernel("perception_jit").drop_ruled_out(
            est, pos, kf_on, sensed, np.ascontiguousarray(hood.inbox.valid, bool), slot, nb_pos.astype(f64, copy=False),
            nb_sensed.astype(bool, copy=False), nb_i.astype(f64, copy=False), negative_reach_m(cfg), keep,
        )  # fmt: skip
    return Perception(
        kf_x=kf_x,
        kf_p=kf_p,
        kf_on=kf_on,
        own_i=own_i,
        best_intensity=best_i,
        best_pos_m=best_pos,
        last_improve_step=last_improve,
        hist_pos_m=hist_pos,
        hist_intensity=hist_i,
        hist_var=hist_v,
        hist_count=hist_count,
        estimate_m=np.where(keep[..., None], est, np.nan),
        estimate_step=est_step,
    )
