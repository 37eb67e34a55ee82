"""Stage 1, hear: which neighbour messages count, and where their senders are relative to us.

The transport only narrows traffic down to nearby grid cells (or, in the batch engine, to the
episode): a message counts only if its sender was within Rcom when it spoke (§2.3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmctl.config import RobotConfig

from ..apf import pair_geometry
from ..kernels import kernel
from ..state import F64, Inbox, Observation, message_rows


@dataclass
class Neighbourhood:
    inbox: Inbox  # `valid` now marks the messages heard within Rcom
    delta_m: F64  # (B, K, 2) from each neighbour to the robot
    dist_m: F64  # (B, K) distance to each neighbour; +inf where not heard


def hear(cfg: RobotConfig, obs: Observation, inbox: Inbox, *, compiled: bool = False) -> Neighbourhood:
    """`compiled`: by the numba kernel (swarmctl.core.hearing_jit), bit for bit this code's result."""
    if compiled:
        return _hear_compiled(cfg, obs, inbox)
    delta, dist = pair_geometry(obs.pos_m, inbox.msg.pos_m, inbox.valid)
    heard = dist <= cfg.model.comm_range_m
    return Neighbourhood(Inbox(valid=heard, msg=inbox.msg), delta, np.where(heard, dist, np.inf))


def _hear_compiled(cfg: RobotConfig, obs: Observation, inbox: Inbox) -> Neighbourhood:
    b, k = inbox.valid.shape
    other, slot = message_rows(inbox.msg, "pos_m")
    # the kernel is not bounds-checked: shapes that numpy would refuse must not reach it
    assert obs.pos_m.shape == (b, 2) and other.shape[1:] == (2,) and slot.shape == (b, k), "hear: slots disagree"
    delta, dist, heard = np.empty((b, k, 2)), np.empty((b, k)), np.empty((b, k), bool)
    kernel("hearing_jit").hear_rows(
        np.ascontiguousarray(obs.pos_m, np.float64), other.astype(np.float64, copy=False), slot,
        np.ascontiguousarray(inbox.valid, bool), float(cfg.model.comm_range_m), delta, dist, heard,
    )  # fmt: skip
    return Neighbourhood(Inbox(valid=heard, msg=inbox.msg), delta, dist)
