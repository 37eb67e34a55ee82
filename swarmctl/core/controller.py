"""One control step of the search, for any batch of robots: observations in, command and message out.

    decide(cfg, state, pos_m, readings, inbox, step) -> Decision(state', velocity command, message, events)

Both runtimes call this and nothing else: the batch engine for every robot of many episodes at once,
a robot process for itself alone. Inputs are only what a real robot has: its configuration (never
ground truth), its own position (telemetry), its sensor readings (NaN where it detects nothing) and
its neighbours' messages. The step runs as named stages (swarmctl.core.stages):

    hear -> perceive -> divide -> steer -> avoid -> separate
"""

from __future__ import annotations

from dataclasses import dataclass

from swarmctl.config import Roaming, RobotConfig

from . import sweep
from .stages.avoid import avoid
from .stages.divide import divide
from .stages.hear import hear
from .stages.perceive import perceive
from .stages.separate import separate
from .stages.steer import steer
from .state import B8, F64, Events, Inbox, Observation, RobotState, StateMessage


def swept_grid_bytes(cfg: RobotConfig) -> int:
    """Size of the swept-ground grid a robot keeps and shares (only the sector sweep uses one)."""
    if cfg.model.roaming != Roaming.SECTOR:
        return 0
    return sweep.grid_bytes(cfg.mission.area_m, cfg.mission.detect_range_m)


@dataclass
class Decision:
    state: RobotState
    command_mps: F64  # (B, 2) velocity setpoint for the next step
    message: StateMessage
    events: Events


def decide(
    cfg: RobotConfig, st: RobotState, pos_m: F64, readings: F64, inbox: Inbox, step: int, fresh: B8 | None = None,
    *, compiled: bool = False, consume: bool = False,
) -> Decision:  # fmt: skip
    """`compiled`: run the stages that have a numba kernel with it (the batch engine does; a robot
    process, deciding for itself alone, runs numpy: docs/architecture.md "Compiled stages"). The result
    is the same bit for bit either way. `consume`: the caller hands `st` over and never reads it
    again (the batch engine replaces it by the new state at once), so the compiled perceive stage
    updates the state's private arrays (Kalman filters, the reading history) in place instead of
    copying them; arrays a message shares are never written."""
    obs = Observation(pos_m, readings, step, fresh)
    hood = hear(cfg, obs, inbox, compiled=compiled)
    per = perceive(cfg, st, obs, hood, compiled=compiled, consume=consume)
    div = divide(cfg, st, per, hood, obs, compiled=compiled)
    modes = div.modes
    steering = steer(cfg, st, modes, per, hood, obs, compiled=compiled)
    wanted = avoid(cfg, steering.command_mps, modes.mode, hood, obs, compiled=compiled)
    sep = separate(
        cfg, wanted, st.vel_mps, hood, obs, prev_pos_m=st.prev_pos_m, prev_range_m=st.prev_range_m, compiled=compiled
    )
    cmd = sep.command_mps
    new = RobotState(
        robot_id=st.robot_id,
        seed=st.seed,
        mode=modes.mode,
        target=modes.target,
        vel_mps=cmd,
        spiral_center_m=steering.spiral_center_m,
        spiral_phi=steering.spiral_phi,
        kf_x=per.kf_x,
        kf_p=per.kf_p,
        kf_on=per.kf_on,
        best_pos_m=per.best_pos_m,
        best_intensity=per.best_intensity,
        last_improve_step=modes.last_improve_step,
        punished_until=modes.punished_until,
        captured=div.captured,
        estimate_m=per.estimate_m,
        estimate_step=per.estimate_step,
        hist_pos_m=per.hist_pos_m,
        hist_intensity=per.hist_intensity,
        hist_var=per.hist_var,
        hist_count=per.hist_count,
        prev_pos_m=pos_m.copy(),
        prev_range_m=sep.range_m,
        plan=steering.plan.plan,
        plan_n=steering.plan.n,
        plan_sector_rad=steering.plan.sector_rad,
        plan_reach_m=steering.plan.reach_m,
        plan_ring=steering.plan.ring,
        plan_idx=steering.plan.idx,
        goal_m=steering.plan.goal_m,
        swept=steering.plan.swept,
    )
    msg = StateMessage(
        robot_id=st.robot_id,
        pos_m=pos_m.copy(),
        vel_mps=cmd,
        pos_next_m=sep.pos_next_m,
        mode=modes.mode,
        target=modes.target,
        intensity=per.own_i,
        best_pos_m=per.best_pos_m,
        best_intensity=per.best_intensity,
        estimate_m=per.estimate_m,
        estimate_step=per.estimate_step,
        captured=div.captured,
        swept=steering.plan.swept,
        sensed=obs.sensed.copy(),  # a robot whose sensor was silent says nothing of what is (not) there
    )
    return Decision(new, cmd, msg, modes.events)
