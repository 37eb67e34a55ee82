"""Stage 3, divide: captures, task division (§2.6-2.7) and the mode machine.

* captures: the robot's own raw reading reaches the standard P/lambda^2 (§2.2); others' captures arrive
  by gossip of the captured set in every message, hop by hop;
* the response threshold s^2 / (s^2 + theta^2) over the stimulus decides whom a roaming robot responds to;
* the transitions themselves (join, exit and punishment, displacement, capture, done) are modes.py's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmctl.config import RobotConfig

from .. import rng
from ..division import response_probability, stimulus
from ..kernels import kernel
from ..modes import ModeInputs, ModeRules, ModeUpdate, next_modes
from ..state import B8, Events, Observation, RobotState, message_rows
from .hear import Neighbourhood
from .perceive import Perception


@dataclass
class Division:
    captured: B8  # (B, M) known captured after this step
    modes: ModeUpdate  # the new mode and target of every robot, and what happened


def divide(
    cfg: RobotConfig, st: RobotState, per: Perception, hood: Neighbourhood, obs: Observation, *, compiled: bool = False
) -> Division:
    """`compiled`: the numba kernel (swarmctl.core.division_jit) decides, with the same result."""
    inbox, readings, step = hood.inbox, obs.readings, obs.step
    m = cfg.model
    theta = m.response_threshold_factor * cfg.mission.detect_threshold
    if compiled:  # the kernel draws the few responses it reads itself
        return _divide_compiled(cfg, st, per, hood, obs, theta)
    u = rng.uniform(st.seed, st.robot_id, step, rng.STREAM_RESPONSE, (readings.shape[1],))
    gossip = (inbox.valid[..., None] & inbox.msg.captured).any(axis=1)
    captured_now = (readings >= cfg.mission.capture_intensity) & ~st.captured & ~gossip
    captured = st.captured | gossip | captured_now

    s = stimulus(per.own_i, inbox, m.indirect_stimulus_gain)
    responds = (s > 0) & (u < response_probability(s, theta))
    rules = ModeRules(m.alliance_max, m.exit_patience_steps, m.punishment_steps)
    inputs = ModeInputs(
        step=step,
        robot_id=st.robot_id,
        mode=st.mode,
        target=st.target,
        own_intensity=per.own_i,
        captured=captured,
        captured_now=captured_now,
        last_improve_step=per.last_improve_step,
        punished_until=st.punished_until,
        responds=responds,
        stimulus=s,
    )
    return Division(captured, next_modes(rules, inputs, inbox))


def _divide_compiled(
    cfg: RobotConfig, st: RobotState, per: Perception, hood: Neighbourhood, obs: Observation, theta: float
) -> Division:
    """`divide` by the numba kernel, one robot at a time: the same result."""
    inbox, readings = hood.inbox, obs.readings
    b, m = readings.shape
    k = inbox.valid.shape[1]
    msg = inbox.msg
    fields = [message_rows(msg, name) for name in ("captured", "intensity", "mode", "target", "robot_id")]
    (nb_captured, slot), (nb_i, _), (nb_mode, _), (nb_target, _), (nb_id, _) = fields
    # the kernel is not bounds-checked: shapes that numpy would refuse must not reach it
    r = nb_id.shape[0]
    shapes = [a.shape for a, _ in fields]
    assert shapes == [(r, m), (r, m), (r,), (r,), (r,)], "divide: neighbour messages disagree"
    assert all(s.shape == (b, k) for _, s in fields), "divide: neighbour slots disagree"
    assert m >= 1 and inbox.valid.shape == (b, k)
    assert st.captured.shape == per.own_i.shape == (b, m)
    assert st.mode.shape == st.target.shape == st.robot_id.shape == st.seed.shape == (b,)
    assert st.target.max(initial=-1) < m, "divide: a target beyond the frequencies"
    assert per.last_improve_step.shape == st.punished_until.shape == (b, m)
    rules = cfg.model
    captured, captured_now = np.empty((b, m), bool), np.empty((b, m), bool)
    mode, target = np.empty(b, np.int64), np.empty(b, np.int64)
    joined, exited, displaced = np.empty(b, np.int64), np.empty(b, np.int64), np.empty(b, np.int64)
    last_improve, punished = per.last_improve_step.copy(), st.punished_until.copy()
    kernel("division_jit").divide_rows(
        obs.step, np.ascontiguousarray(readings), cfg.mission.capture_intensity, np.ascontiguousarray(st.captured),
        np.ascontiguousarray(per.own_i), rules.indirect_stimulus_gain, theta,
        *rng.lane_keys(st.seed, obs.step),
        np.uint64(rng.STREAM_RESPONSE), np.ascontiguousarray(st.mode), np.ascontiguousarray(st.target),
        np.ascontiguousarray(st.robot_id),
        last_improve, punished, np.ascontiguousarray(inbox.valid), slot, nb_captured, nb_i, nb_mode, nb_target, nb_id,
        rules.alliance_max, rules.exit_patience_steps, rules.punishment_steps,
        captured, captured_now, np.empty((b, m)), mode, target, joined, exited, displaced,
    )  # fmt: skip
    events = Events(mode_before=st.mode, joined=joined, exited=exited, displaced=displaced, captured_now=captured_now)
    return Division(captured, ModeUpdate(mode, target, last_improve, punished, events))
