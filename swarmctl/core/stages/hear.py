"""Stage 1, hear: which neighbour messages count, and where their senders are relative to us.

The transport only narrows traffic down to nearby grid cells (or, in the batch engine, to the
episode): a message counts only if its sender was within Rcom when it spoke (§2.3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmctl.config import RobotConfig

from ..apf import pair_geometry
from ..state import F64, Inbox, Observation


@dataclass
class Neighbourhood:
    inbox: Inbox  # `valid` now marks the messages heard within Rcom
    delta_m: F64  # (B, K, 2) from each neighbour to the robot
    dist_m: F64  # (B, K) distance to each neighbour; +inf where not heard


def hear(cfg: RobotConfig, obs: Observation, inbox: Inbox) -> Neighbourhood:
    delta, dist = pair_geometry(obs.pos_m, inbox.msg.pos_m, inbox.valid)
    heard = dist <= cfg.model.comm_range_m
    return Neighbourhood(Inbox(valid=heard, msg=inbox.msg), delta, np.where(heard, dist, np.inf))
