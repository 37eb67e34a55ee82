"""Stage 5, avoid: collision avoidance in every moving mode, then the Vmax clamp (§2.5) and the geofence.

Robots avoid where their neighbours will be: each neighbour's last position advanced by the velocity
it announced (one step of message latency), against where this robot is now. Robots in CAPTURE or
DONE hold still.
"""

from __future__ import annotations

import numpy as np

from swarmctl.config import RobotConfig

from ..apf import avoidance_force, clamp_speed, pair_geometry
from ..kernels import kernel
from ..state import F64, I64, Observation, SearchMode, message_rows
from .hear import Neighbourhood


def avoid(
    cfg: RobotConfig, command_mps: F64, mode: I64, hood: Neighbourhood, obs: Observation, *, compiled: bool = False
) -> F64:
    """The velocity setpoint each robot sends for the next step. `compiled`: by the numba kernel
    (swarmctl.core.avoid_jit), with the same result."""
    if compiled:
        return _avoid_compiled(cfg, command_mps, mode, hood, obs)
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


def _avoid_compiled(cfg: RobotConfig, command_mps: F64, mode: I64, hood: Neighbourhood, obs: Observation) -> F64:
    m, mission = cfg.model, cfg.mission
    b, k = hood.dist_m.shape
    msg = hood.inbox.msg
    (nb_pos, slot), (nb_vel, slot_v) = message_rows(msg, "pos_m"), message_rows(msg, "vel_mps")
    # the kernel is not bounds-checked: shapes that numpy would refuse must not reach it
    assert nb_pos.shape == nb_vel.shape and nb_pos.shape[1:] == (2,) and obs.pos_m.shape == command_mps.shape == (b, 2)
    assert slot.shape == slot_v.shape == (b, k), "avoid: neighbour slots disagree"  # (one index, or two aranges)
    assert mode.shape == (b,)
    margin = mission.robot_radius_m
    hi = np.array(mission.area_m) - margin
    out = np.empty((b, 2))
    kernel("avoid_jit").avoid_rows(
        np.ascontiguousarray(command_mps), np.ascontiguousarray(mode), np.ascontiguousarray(obs.pos_m),
        np.ascontiguousarray(hood.dist_m), nb_pos, nb_vel, slot,
        m.avoid_range_m + 2.0 * mission.vmax_mps * mission.step_s,
        m.avoid_gain, m.avoid_range_m, mission.vmax_mps, mission.step_s, margin, margin, float(hi[0]), float(hi[1]),
        out,
    )  # fmt: skip
    return out
