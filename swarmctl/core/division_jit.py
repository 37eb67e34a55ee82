"""The divide stage (stages/divide.py: captures and gossip, the stimulus, the ranking and the mode
machine of modes.py) compiled with numba, one robot at a time, for the batch engine.

The numpy code remains the definition; this follows it step for step, with the same results
(tests/unit/test_division_jit.py compares them). Little of it is floating point: the stimulus,
max(I, 0) times a gain, and the response probability s^2 / (s^2 + theta^2). The rest is comparisons,
and its ties go as numpy's do. `np.maximum` returns its second argument on a tie between +0 and -0,
and `np.argmax` returns the first maximum. The response draws are rng_jit's, drawn where they are
read.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from swarmctl.protocol.state import NO_TARGET, SearchMode

from .jit_numpy import drop_stale_caches  # noqa: F401  (its import checks the kernel caches)
from .rng_jit import lane_uniform

F64 = NDArray[np.float64]
B8 = NDArray[np.bool_]
I64 = NDArray[np.int64]
U64 = NDArray[np.uint64]

_ROAMING, _SEARCH, _CAPTURE, _DONE = (int(m) for m in SearchMode)
_NO = NO_TARGET


@numba.njit(cache=True)
def _outranked(
    i: int,
    key: float,
    my_id: int,
    target: int,
    valid: B8,
    slot: I64,
    nb_mode: I64,
    nb_target: I64,
    nb_i: F64,
    nb_id: I64,
) -> int:
    """division.outranked_by for robot i: neighbours searching `target` above it (intensity, then id)."""
    if target < 0:
        return 0
    mine = key if math.isfinite(key) else 0.0
    count = 0
    for k in range(valid.shape[1]):  # branch-free, as divide_rows' loops
        q = slot[i, k]
        theirs = nb_i[q, target]
        theirs = theirs if math.isfinite(theirs) else 0.0
        above = theirs > mine or (theirs == mine and nb_id[q] < my_id)
        count += valid[i, k] and nb_mode[q] == _SEARCH and nb_target[q] == target and above
    return count


@numba.njit(cache=True)
def divide_rows(
    step: int, readings: F64, capture_intensity: float, was_captured: B8, own_i: F64, gain: float, theta: float,
    seed: U64, step_key: np.uint64, stream: np.uint64, mode0: I64, target0: I64, robot_id: I64,
    last_improve_step: I64, punished_until: I64,
    valid: B8, slot: I64, nb_captured: B8, nb_i: F64, nb_mode: I64, nb_target: I64, nb_id: I64,
    alliance_max: int, patience: int, punishment: int,
    captured: B8, captured_now: B8, stimulus: F64, mode: I64, target: I64, joined: I64, exited: I64, displaced: I64,
) -> None:  # fmt: skip
    """Fill the arrays after `punishment` (all (B, ...) outputs); `last_improve_step` and
    `punished_until` are updated in place (the caller passes copies). A roaming robot's response draw
    (rng.uniform(seed, robot_id, step, stream, (M,)), `seed` and `step_key` as uint64 bits) is drawn
    here, only for a target it has a stimulus from: the same number, for a few robots of the batch."""
    b, m = readings.shape
    n_slots = valid.shape[1]
    theta2 = theta * theta
    allowed_s = np.empty(m)
    # A message that tells of no capture and no finite intensity adds nothing to a robot's gossip or to
    # its best heard intensity: a robot that hears only such messages (every robot of an episode before
    # its first detection) skips those two loops over the slots.
    news = np.empty(nb_i.shape[0], np.bool_)
    for q in range(nb_i.shape[0]):
        told = False
        for j in range(m):
            told |= nb_captured[q, j] | math.isfinite(nb_i[q, j])
        news[q] = told
    for i in range(b):
        hears_news = False
        for k in range(n_slots):
            hears_news |= valid[i, k] & news[slot[i, k]]
        # captures: own reading at the standard (not known already), and the neighbours' gossip
        for j in range(m):
            # Branch-free loops over the slots (no early exit, a select per slot: 2x faster than branching
            # on each). An unheard slot's row is still a row of the table, so reading it is safe.
            gossip = False
            if hears_news:
                for k in range(n_slots):
                    gossip |= valid[i, k] & nb_captured[slot[i, k], j]
            now = readings[i, j] >= capture_intensity and not was_captured[i, j] and not gossip
            captured_now[i, j] = now
            captured[i, j] = was_captured[i, j] or gossip or now
            # stimulus (division.stimulus): own filtered reading, else the best heard times the gain
            own = own_i[i, j]
            if math.isfinite(own):
                stimulus[i, j] = own if own > 0.0 else 0.0
            else:
                best = -math.inf
                for k in range(n_slots if hears_news else 0):
                    h = nb_i[slot[i, k], j]
                    best = h if (valid[i, k] and math.isfinite(h) and h > best) else best
                stimulus[i, j] = (best if best > 0.0 else 0.0) * gain if math.isfinite(best) else 0.0
        # the mode machine (modes.next_modes)
        m0, t = mode0[i], target0[i]
        md = m0
        if m0 == _CAPTURE:  # CAPTURE lasts one step
            md, t = _ROAMING, _NO
        tgt = max(target0[i], 0)
        my_key = own_i[i, tgt]
        ex = dp = jn = _NO
        if m0 == _SEARCH:
            done_target = captured[i, tgt]
            stale = not done_target and step - last_improve_step[i, tgt] >= patience
            crowded = (
                not done_target
                and not stale
                and _outranked(i, my_key, robot_id[i], t, valid, slot, nb_mode, nb_target, nb_i, nb_id) >= alliance_max
            )
            if stale:
                ex = t
                punished_until[i, tgt] = step + punishment
            if crowded:
                dp = t
            if done_target or stale or crowded:
                md, t = _ROAMING, _NO
        if m0 == _ROAMING:  # respond to the strongest allowed stimulus, if there is room
            choice = 0
            for j in range(m):
                s = stimulus[i, j]
                responds = s > 0 and lane_uniform(seed[i], np.uint64(robot_id[i]), step_key, stream, j) < s * s / (
                    s * s + theta2
                )
                ok = responds and not captured[i, j] and punished_until[i, j] <= step
                allowed_s[j] = s if ok else -math.inf
                if allowed_s[j] > allowed_s[choice]:
                    choice = j
            if math.isfinite(allowed_s[choice]):
                key = own_i[i, choice]
                if _outranked(i, key, robot_id[i], choice, valid, slot, nb_mode, nb_target, nb_i, nb_id) < alliance_max:
                    md, t, jn = _SEARCH, choice, choice
                    last_improve_step[i, choice] = step
        # own capture overrides everything; every target known captured ends the search
        first_cap = -1
        all_done = True
        for j in range(m):
            if captured_now[i, j] and first_cap < 0:
                first_cap = j
            all_done = all_done and captured[i, j]
        if first_cap >= 0:
            md, t = _CAPTURE, first_cap
        elif all_done:
            md, t = _DONE, _NO
        mode[i], target[i] = md, t
        joined[i], exited[i], displaced[i] = jn, ex, dp
