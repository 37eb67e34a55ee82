"""Stage 1, hear: which neighbour messages count, and where their senders are relative to us.

The transport only narrows traffic down to nearby grid cells (or, in the batch engine, to the
episode): a message counts only if its sender was within Rcom when it spoke (§2.3).
"""

from __future__ import annotations

import numpy as np

from swarmctl.config import Roaming, RobotConfig

from ..apf import pair_geometry
from ..kernels import kernel
from ..state import F64, Inbox, Observation, message_rows


class Neighbourhood:
    """What the robot heard: `inbox` (its `valid` now marks the messages heard within Rcom), `dist_m`
    (B, K) the distance to each neighbour (+inf where not heard) and `delta_m` (B, K, 2) the vector
    from each neighbour to the robot. Given None, `delta_m` is worked out from `pos_m` on first use
    (the same subtraction): the compiled stages read it only for APF roaming."""

    def __init__(self, inbox: Inbox, delta_m: F64 | None, dist_m: F64, *, pos_m: F64 | None = None):
        if delta_m is None and pos_m is None:
            raise ValueError("a neighbourhood without its vectors needs the robots' positions")
        self.inbox, self.dist_m = inbox, dist_m
        self._delta_m, self._pos_m = delta_m, pos_m

    @property
    def delta_m(self) -> F64:
        if self._delta_m is None:
            assert self._pos_m is not None
            self._delta_m = self._pos_m[:, None, :] - self.inbox.msg.pos_m
        return self._delta_m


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
    # the vectors are written only where a compiled stage reads them (APF roaming): 16 bytes a slot
    vectors = cfg.model.roaming == Roaming.APF_SPIRAL
    delta, dist, heard = np.empty((b, k, 2) if vectors else (0, 0, 2)), np.empty((b, k)), np.empty((b, k), bool)
    pos = np.ascontiguousarray(obs.pos_m, np.float64)
    kernel("hearing_jit").hear_rows(
        pos, other.astype(np.float64, copy=False), slot, np.ascontiguousarray(inbox.valid, bool),
        float(cfg.model.comm_range_m), vectors, delta, dist, heard,
    )  # fmt: skip
    heard_inbox = Inbox(valid=heard, msg=inbox.msg)
    if vectors:
        return Neighbourhood(heard_inbox, delta, dist)
    # without the vectors, a copy of the positions to work them out from: the batch engine's are the
    # world's own array, which the flight moves in place after the decision
    return Neighbourhood(heard_inbox, None, dist, pos_m=pos.copy())
