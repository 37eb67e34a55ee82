"""The robot's mode machine (§2.2). Every mode transition lives in this module and nowhere else.

ROAMING --responds to a stimulus, fewer than Nmax better robots on it--> SEARCH(j)
SEARCH(j) --target j known captured--> ROAMING
SEARCH(j) --best reading not improved for K steps--> ROAMING, punished for j for T steps (exit)
SEARCH(j) --Nmax better robots on j--> ROAMING (displaced by the ranking of §2.7)
any --own reading reaches P/lambda^2--> CAPTURE(j)  (announced by gossip of the captured set)
CAPTURE --next step--> ROAMING, on to the remaining targets
any --every target known captured--> DONE
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .division import outranked_by
from .state import B8, F64, I64, NO_TARGET, Events, Inbox, SearchMode


@dataclass(frozen=True)
class ModeRules:
    alliance_max: int
    exit_patience_steps: int
    punishment_steps: int


@dataclass
class ModeUpdate:
    mode: I64
    target: I64
    last_improve_step: I64
    punished_until: I64
    events: Events


@dataclass
class ModeInputs:
    """Everything the transitions depend on, for a batch of B robots (M target frequencies)."""

    step: int
    robot_id: I64  # (B,)
    mode: I64  # (B,) SearchMode before this step
    target: I64  # (B,)
    own_intensity: F64  # (B, M) filtered, NaN where not detected: the ranking key of §2.7
    captured: B8  # (B, M) known captured (own, gossip, or this step)
    captured_now: B8  # (B, M) own capture this step
    last_improve_step: I64  # (B, M)
    punished_until: I64  # (B, M)
    responds: B8  # (B, M) the response-threshold draw came up for this target
    stimulus: F64  # (B, M)


def next_modes(rules: ModeRules, x: ModeInputs, inbox: Inbox) -> ModeUpdate:
    step, robot_id, mode, target = x.step, x.robot_id, x.mode, x.target
    own_intensity, captured, captured_now = x.own_intensity, x.captured, x.captured_now
    last_improve_step, punished_until, responds, stimulus = (
        x.last_improve_step,
        x.punished_until,
        x.responds,
        x.stimulus,
    )
    b = mode.shape[0]
    rows = np.arange(b)
    mode0 = mode
    mode = mode.copy()
    target = target.copy()
    last_improve_step = last_improve_step.copy()
    punished_until = punished_until.copy()
    no = np.full(b, NO_TARGET, np.int64)
    tgt = np.clip(target, 0, None)
    my_key = own_intensity[rows, tgt]

    # CAPTURE lasts one step: then back to roaming for the remaining targets.
    mode = np.where(mode0 == SearchMode.CAPTURE, SearchMode.ROAMING, mode)
    target = np.where(mode0 == SearchMode.CAPTURE, NO_TARGET, target)

    # Members of an alliance.
    searching = mode0 == SearchMode.SEARCH
    done_target = searching & captured[rows, tgt]
    stale = searching & ~done_target & (step - last_improve_step[rows, tgt] >= rules.exit_patience_steps)
    crowded = searching & ~done_target & ~stale & (outranked_by(my_key, robot_id, target, inbox) >= rules.alliance_max)
    exited = np.where(stale, target, no)
    displaced = np.where(crowded, target, no)
    punished_until[rows[stale], tgt[stale]] = step + rules.punishment_steps
    leave = done_target | stale | crowded
    mode = np.where(leave, SearchMode.ROAMING, mode)
    target = np.where(leave, NO_TARGET, target)

    # Roaming robots (not those that left this step) respond to stimuli.
    roaming = mode0 == SearchMode.ROAMING
    allowed = responds & ~captured & (punished_until <= step)
    cand_s = np.where(allowed, stimulus, -np.inf)
    choice = np.argmax(cand_s, axis=1)
    has = roaming & np.isfinite(cand_s[rows, choice])
    key = own_intensity[rows, choice]
    room = outranked_by(key, robot_id, np.where(has, choice, NO_TARGET), inbox) < rules.alliance_max
    join = has & room
    mode = np.where(join, SearchMode.SEARCH, mode)
    target = np.where(join, choice, target)
    last_improve_step[rows[join], choice[join]] = step
    joined = np.where(join, choice, no)

    # Own capture overrides everything this step.
    cap_any = captured_now.any(axis=1)
    mode = np.where(cap_any, SearchMode.CAPTURE, mode)
    target = np.where(cap_any, np.argmax(captured_now, axis=1), target)

    all_done = captured.all(axis=1)
    mode = np.where(all_done & ~cap_any, SearchMode.DONE, mode)
    target = np.where(all_done & ~cap_any, NO_TARGET, target)

    events = Events(mode_before=mode0, joined=joined, exited=exited, displaced=displaced, captured_now=captured_now)
    return ModeUpdate(mode, target, last_improve_step, punished_until, events)
