"""Threshold-based task division (§2.6) and its adjustment (§2.7).

* stimulus: a robot's drive towards target j is its own filtered intensity when it detects j
  directly, else a neighbour's reading of j scaled by `indirect_stimulus_gain` (indirect detection);
* response threshold (Bonabeau's model, as in Zhang 2014): respond with probability s^2/(s^2+theta^2);
* ranking: an alliance holds at most Nmax robots ranked by intensity; a robot counts the neighbours on
  the same target that outrank it, and stays out (or leaves) when Nmax of them do.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .state import Inbox, SearchMode

F64 = NDArray[np.float64]


def stimulus(own_intensity: F64, inbox: Inbox, indirect_gain: float) -> F64:
    """(B, M) stimulus; 0 where the robot knows nothing of a target."""
    heard = np.where(inbox.valid[..., None], inbox.msg.intensity, np.nan)
    indirect = (
        np.nanmax(np.where(np.isfinite(heard), heard, -np.inf), axis=1)
        if heard.shape[1]
        else np.full(own_intensity.shape, -np.inf)
    )
    indirect = np.where(np.isfinite(indirect), np.maximum(indirect, 0.0) * indirect_gain, 0.0)
    direct = np.where(np.isfinite(own_intensity), np.maximum(own_intensity, 0.0), 0.0)
    return np.where(np.isfinite(own_intensity), direct, indirect)


def response_probability(s: F64, theta: float) -> F64:
    s2 = s * s
    return s2 / (s2 + theta * theta)


def outranked_by(my_key: F64, my_id: NDArray[np.int64], target: NDArray[np.int64], inbox: Inbox) -> NDArray[np.int64]:
    """How many neighbours searching `target` rank above me (higher intensity; ties: lower id)."""
    same = (
        inbox.valid
        & (inbox.msg.mode == SearchMode.SEARCH)
        & (inbox.msg.target == target[:, None])
        & (target[:, None] >= 0)
    )
    count = np.zeros(target.shape[0], np.int64)
    rows = np.nonzero(same.any(axis=1))[0]
    if rows.size == 0:
        return count
    tgt = target[rows]
    theirs = np.take_along_axis(inbox.msg.intensity[rows], tgt[:, None, None], axis=2)[..., 0]
    theirs = np.where(np.isfinite(theirs), theirs, 0.0)
    mine = np.where(np.isfinite(my_key[rows]), my_key[rows], 0.0)[:, None]
    above = (theirs > mine) | ((theirs == mine) & (inbox.msg.robot_id[rows] < my_id[rows, None]))
    count[rows] = (same[rows] & above).sum(axis=1)
    return count
