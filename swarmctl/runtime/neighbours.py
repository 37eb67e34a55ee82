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
    )


def _nan(x: float | None) -> float:
    return math.nan if x is None else x


def _nan_xy(p: XY | None) -> XY:
    return (math.nan, math.nan) if p is None else p


def stack(records: Sequence[StateRecord], n_targets: int) -> Inbox:
    """One robot's neighbour table (B = 1, K = len(records)) from the records it heard."""
    if not records:
        return empty_inbox(1, n_targets)
    msg = StateMessage(
        robot_id=np.array([[r.robot_id for r in records]], np.int64),
        pos_m=np.array([[r.pos_m for r in records]], np.float64),
        vel_mps=np.array([[r.vel_mps for r in records]], np.float64),
        mode=np.array([[int(r.mode) for r in records]], np.int64),
        target=np.array([[NO_TARGET if r.target is None else r.target for r in records]], np.int64),
        intensity=np.array([[[_nan(x) for x in r.intensity] for r in records]], np.float64),
        best_pos_m=np.array([[[_nan_xy(p) for p in r.best_pos_m] for r in records]], np.float64),
        best_intensity=np.array([[[_nan(x) for x in r.best_intensity] for r in records]], np.float64),
        estimate_m=np.array([[[_nan_xy(p) for p in r.estimate_m] for r in records]], np.float64),
        estimate_step=np.array([[list(r.estimate_step) for r in records]], np.int64),
        captured=np.array([[list(r.captured) for r in records]], bool),
    )
    return Inbox(valid=np.ones((1, len(records)), bool), msg=msg)
