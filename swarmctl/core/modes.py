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
from numpy.typing import NDArray

from .division import outranked_by
from .state import CAPTURE, DONE, NO_TARGET, ROAMING, SEARCH, Events, Inbox

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
B8 = NDArray[np.bool_]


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


def next_modes(
    rules: ModeRules,
    step: int,
    robot_id: I64,
    mode: I64,
    target: I64,
    own_intensity: F64,
    captured: B8,
    captured_now: B8,
    last_improve_step: I64,
    punished_until: I64,
    responds: B8,
    stimulus: F64,
    inbox: Inbox,
) -> ModeUpdate:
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
    mode = np.where(mode0 == CAPTURE, ROAMING, mode)
    target = np.where(mode0 == CAPTURE, NO_TARGET, target)

    # Members of an alliance.
    searching = mode0 == SEARCH
    done_target = searching & captured[rows, tgt]
    stale = searching & ~done_target & (step - last_improve_step[rows, tgt] >= rules.exit_patience_steps)
    crowded = searching & ~done_target & ~stale & (outranked_by(my_key, robot_id, target, inbox) >= rules.alliance_max)
    exited = np.where(stale, target, no)
    displaced = np.where(crowded, target, no)
    punished_until[rows[stale], tgt[stale]] = step + rules.punishment_steps
    leave = done_target | stale | crowded
    mode = np.where(leave, ROAMING, mode)
    target = np.where(leave, NO_TARGET, target)

    # Roaming robots (not those that left this step) respond to stimuli.
    roaming = mode0 == ROAMING
    allowed = responds & ~captured & (punished_until <= step)
    cand_s = np.where(allowed, stimulus, -np.inf)
    choice = np.argmax(cand_s, axis=1)
    has = roaming & np.isfinite(cand_s[rows, choice])
    key = own_intensity[rows, choice]
    room = outranked_by(key, robot_id, np.where(has, choice, NO_TARGET), inbox) < rules.alliance_max
    join = has & room
    mode = np.where(join, SEARCH, mode)
    target = np.where(join, choice, target)
    last_improve_step[rows[join], choice[join]] = step
    joined = np.where(join, choice, no)

    # Own capture overrides everything this step.
    cap_any = captured_now.any(axis=1)
    mode = np.where(cap_any, CAPTURE, mode)
    target = np.where(cap_any, np.argmax(captured_now, axis=1), target)

    all_done = captured.all(axis=1)
    mode = np.where(all_done & ~cap_any, DONE, mode)
    target = np.where(all_done & ~cap_any, NO_TARGET, target)

    events = Events(mode_before=mode0, joined=joined, exited=exited, displaced=displaced, captured_now=captured_now)
    return ModeUpdate(mode, target, last_improve_step, punished_until, events)
