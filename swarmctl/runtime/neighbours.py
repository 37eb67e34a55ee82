"""Between the wire's state records and the core's arrays: a robot's own message out, its neighbours in.

The core speaks numpy (`StateMessage`, `Inbox`, NaN for "none"); the wire speaks `StateRecord`
(plain values, None for "none"). These two functions are the only translation between them, used by
the robot process and by the one-brain test, so both feed the core exactly the same arrays.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from swarmctl.core.state import Inbox, StateMessage, empty_inbox
from swarmctl.protocol.state import NO_TARGET, XY, SearchMode, StateRecord


def _opt(x: float) -> float | None:
    return None if math.isnan(x) else float(x)


def _opt_xy(p: np.ndarray) -> XY | None:
    return None if math.isnan(p[0]) or math.isnan(p[1]) else (float(p[0]), float(p[1]))


def record_of(msg: StateMessage, step: int, row: int = 0) -> StateRecord:
    """Row `row` of a decision's outbound message as the record to publish for `step`."""
    m = msg.intensity.shape[-1]
    target = int(msg.target[row])
    return StateRecord(
        robot_id=int(msg.robot_id[row]),
        step=int(step),
        pos_m=(float(msg.pos_m[row, 0]), float(msg.pos_m[row, 1])),
        vel_mps=(float(msg.vel_mps[row, 0]), float(msg.vel_mps[row, 1])),
        mode=SearchMode(int(msg.mode[row])),
        target=None if target == NO_TARGET else target,
        intensity=tuple(_opt(msg.intensity[row, k]) for k in range(m)),
        best_pos_m=tuple(_opt_xy(msg.best_pos_m[row, k]) for k in range(m)),
        best_intensity=tuple(_opt(msg.best_intensity[row, k]) for k in range(m)),
        estimate_m=tuple(_opt_xy(msg.estimate_m[row, k]) for k in range(m)),
        estimate_step=tuple(int(msg.estimate_step[row, k]) for k in range(m)),
        captured=tuple(bool(msg.captured[row, k]) for k in range(m)),
        pos_next_m=_opt_xy(msg.pos_next_m[row]),
        swept=msg.swept[row].tobytes(),
        sensed=bool(msg.sensed[row]),
    )


def predicted_position(
    r: StateRecord, step: int, step_s: float, life_steps: float = 0.0, accel_mps2: float = math.inf
) -> XY:
    """Where the sender of `r` is at `step`: its position if the record is of that step, the next
    position it announced if the record is one step old (the usual case), and beyond that its
    commanded velocity carries it on (a late or lost message). With a setpoint life (`life_steps`
    > 0, RuntimeSettings.setpoint_life_steps) no farther than its vehicle can fly a setpoint: to the
    end of the life, then braking at `accel_mps2` to a stop (docs/model.md, "Separation")."""
    lag = step - r.step
    if lag <= 0:
        return r.pos_m
    (vx, vy), dt = r.vel_mps, step_s
    nxt = r.pos_next_m or (r.pos_m[0] + vx * dt, r.pos_m[1] + vy * dt)
    extra = (lag - 1) * dt
    if life_steps > 0 and lag > life_steps:
        # stopped by its GUID_TIMEOUT: flown to the life's end, then the braking distance |v|^2 / 2a
        extra = (life_steps - 1) * dt + math.hypot(vx, vy) / (2.0 * accel_mps2)
    return nxt[0] + vx * extra, nxt[1] + vy * extra


def stack(
    records: Sequence[StateRecord], n_targets: int, step: int | None = None, step_s: float = 1.0, grid_bytes: int = 0,
    life_steps: float = 0.0, accel_mps2: float = math.inf,
) -> Inbox:  # fmt: skip
    """One robot's neighbour table (B = 1, K = len(records)) from the records it heard, for deciding
    at `step` (default: one step after each record, as in the batch engine), with swept grids of
    `grid_bytes` (the sector sweep's; 0 otherwise); late records are carried on as `predicted_position`
    says."""
    if not records:
        return empty_inbox(1, n_targets)
    # One pass over the records into plain lists, then one array each: a robot stacks every neighbour
    # it heard every step (99 of them in a tight swarm), so the per-record work is kept to appends.
    ids, pos, vel, nxt, mode, target, inten, best_p, best_i, est, est_step, cap, swept, sensed = (
        [], [], [], [], [], [], [], [], [], [], [], [], [], []
    )  # fmt: skip
    nan_xy = (math.nan, math.nan)
    empty = bytes(grid_bytes)
    for r in records:
        ids.append(r.robot_id)
        pos.append(r.pos_m)
        vel.append(r.vel_mps)
        nxt.append(predicted_position(r, r.step + 1 if step is None else step, step_s, life_steps, accel_mps2))
        mode.append(int(r.mode))
        target.append(NO_TARGET if r.target is None else r.target)
        inten.append([math.nan if x is None else x for x in r.intensity])
        best_p.append([nan_xy if q is None else q for q in r.best_pos_m])
        best_i.append([math.nan if x is None else x for x in r.best_intensity])
        est.append([nan_xy if q is None else q for q in r.estimate_m])
        est_step.append(r.estimate_step)
        cap.append(r.captured)
        swept.append(r.swept if len(r.swept) == grid_bytes else empty)  # another size counts as empty
        # Readings count as this step's only from a message one step old, as the batch engine delivers them.
        sensed.append(r.sensed and (step is None or step - r.step <= 1))
    k = len(records)
    msg = StateMessage(
        robot_id=np.array([ids], np.int64),
        pos_m=np.array([pos], np.float64),
        vel_mps=np.array([vel], np.float64),
        pos_next_m=np.array([nxt], np.float64),
        mode=np.array([mode], np.int64),
        target=np.array([target], np.int64),
        intensity=np.array([inten], np.float64),
        best_pos_m=np.array([best_p], np.float64),
        best_intensity=np.array([best_i], np.float64),
        estimate_m=np.array([est], np.float64),
        estimate_step=np.array([est_step], np.int64),
        captured=np.array([cap], bool),
        swept=np.frombuffer(b"".join(swept), np.uint8).reshape(1, k, grid_bytes).copy(),
        sensed=np.array([sensed], bool),
    )
    return Inbox(valid=np.ones((1, len(records)), bool), msg=msg)
