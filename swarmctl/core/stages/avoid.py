"""Stage 5, avoid: collision avoidance in every moving mode, then the Vmax clamp (§2.5) and the geofence.

Robots avoid where their neighbours will be: each neighbour's last position advanced by the velocity
it announced (one step of message latency), against where this robot is now. Robots in CAPTURE or
DONE hold still.
"""

from __future__ import annotations

import numpy as np

from swarmctl.config import RobotConfig

from ..apf import avoidance_force, clamp_speed, pair_geometry
from ..state import F64, I64, Observation, SearchMode
from .hear import Neighbourhood


def avoid(cfg: RobotConfig, command_mps: F64, mode: I64, hood: Neighbourhood, obs: Observation) -> F64:
    """The velocity setpoint each robot sends for the next step."""
    m, mission = cfg.model, cfg.mission
    pos_m, step_s = obs.pos_m, mission.step_s
    moving = (mode == SearchMode.ROAMING) | (mode == SearchMode.SEARCH)
    # Only pairs that can be that close are worth the second geometry.
    push = np.zeros((mode.shape[0], 2))
    close = hood.dist_m < m.avoid_range_m + 2.0 * mission.vmax_mps * step_s
    cr = np.nonzero(close.any(axis=1))[0]
    if cr.size:
        msg = hood.inbox.msg
        pred = msg.pos_m[cr] + msg.vel_mps[cr] * step_s
        p_delta, p_dist = pair_geometry(pos_m[cr], pred, close[cr])
        push[cr] = avoidance_force(p_delta, p_dist, m.avoid_gain, m.avoid_range_m)
    cmd = np.where(moving[:, None], command_mps + push, 0.0)
    cmd = clamp_speed(cmd, mission.vmax_mps)
    margin = mission.robot_radius_m
    lo, hi = np.array([margin, margin]), np.array(mission.area_m) - margin
    cmd = (np.clip(pos_m + cmd * step_s, lo, hi) - pos_m) / step_s
    return np.where(((mode == SearchMode.CAPTURE) | (mode == SearchMode.DONE))[:, None], 0.0, cmd)
