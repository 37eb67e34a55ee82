"""Stage 3, divide: captures, task division (§2.6-2.7) and the mode machine.

* captures: the robot's own raw reading reaches the standard P/lambda^2 (§2.2); others' captures arrive
  by gossip of the captured set in every message, hop by hop;
* the response threshold s^2 / (s^2 + theta^2) over the stimulus decides whom a roaming robot responds to;
* the transitions themselves (join, exit and punishment, displacement, capture, done) are modes.py's.
"""

from __future__ import annotations

from dataclasses import dataclass

from swarmctl.config import RobotConfig

from .. import rng
from ..division import response_probability, stimulus
from ..modes import ModeInputs, ModeRules, ModeUpdate, next_modes
from ..state import B8, Observation, RobotState
from .hear import Neighbourhood
from .perceive import Perception


@dataclass
class Division:
    captured: B8  # (B, M) known captured after this step
    modes: ModeUpdate  # the new mode and target of every robot, and what happened


def divide(
    cfg: RobotConfig, st: RobotState, per: Perception, hood: Neighbourhood, obs: Observation, *, compiled: bool = False
) -> Division:
    """`compiled`: the response draws from the numba kernel (the same draws)."""
    inbox, readings, step = hood.inbox, obs.readings, obs.step
    gossip = (inbox.valid[..., None] & inbox.msg.captured).any(axis=1)
    captured_now = (readings >= cfg.mission.capture_intensity) & ~st.captured & ~gossip
    captured = st.captured | gossip | captured_now

    m = cfg.model
    s = stimulus(per.own_i, inbox, m.indirect_stimulus_gain)
    theta = m.response_threshold_factor * cfg.mission.detect_threshold
    u = rng.uniform(st.seed, st.robot_id, step, rng.STREAM_RESPONSE, (readings.shape[1],), compiled=compiled)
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
