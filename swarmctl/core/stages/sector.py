"""Roaming by sector sweep (roaming = sector-sweep, beyond the paper; swarmctl.core.sweep): part of
stage 4, steer. Every robot, in every mode, adds what it senses and what its neighbours say they
swept to its grid of swept ground; roaming robots fly their sector's next sweep point, or, once the
sector is done, the nearest unswept cell no neighbour is closer to.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmctl.config import RobotConfig

from .. import rng, sweep
from ..state import B8, F64, I64, U8, RobotState, SearchMode, SweepPlan
from .hear import Neighbourhood


@dataclass
class PlanState:
    plan: I64
    sector_rad: F64
    reach_m: F64
    ring: I64
    idx: I64
    goal_m: F64
    swept: U8
    n: I64  # robots the sectors were cut for

    @classmethod
    def kept(cls, st: RobotState) -> PlanState:
        """The plan as it is, in `st`'s own arrays: for the stages that leave it alone (spiral and APF
        roaming never plan), so that a step does not copy seven arrays it never changes (~1 % of an
        experiment). Nothing writes a state's plan arrays in place: the sector stage updates the copies
        `of` gives it. (The one in-place writer of a state's arrays is the compiled perceive stage under
        `consume`, and only its filters and history.)"""
        return cls(
            st.plan, st.plan_sector_rad, st.plan_reach_m, st.plan_ring, st.plan_idx, st.goal_m, st.swept, st.plan_n
        )

    @classmethod
    def of(cls, st: RobotState) -> PlanState:
        """The plan as a copy, for the sector stage to update in place."""
        return cls(
            st.plan.copy(), st.plan_sector_rad.copy(), st.plan_reach_m.copy(),
            st.plan_ring.copy(), st.plan_idx.copy(), st.goal_m.copy(), st.swept, st.plan_n.copy(),
        )  # fmt: skip


def update_swept(cfg: RobotConfig, st: RobotState, pos_m: F64, hood: Neighbourhood, sensed: B8) -> U8:
    """The robot's grid after this step: its own coverage now (where its sensor answered), OR-ed with
    every grid it heard."""
    if st.swept.shape[1] == 0:
        return st.swept
    area, rmax = cfg.mission.area_m, cfg.mission.detect_range_m
    mine = sweep.mark_swept(st.swept, pos_m, np.nonzero(sensed)[0], area, rmax)
    return sweep.merge_heard(mine, hood.inbox.valid, hood.inbox.msg.swept)


def sector_roam(
    cfg: RobotConfig, st: RobotState, mode: I64, pos_m: F64, hood: Neighbourhood, step: int, sensed: B8
) -> tuple[F64, PlanState]:
    """Velocity setpoints (B, 2) for the roaming robots (zero for the rest) and the new plan state."""
    mission = cfg.mission
    area, rmax, vmax, dt = mission.area_m, mission.detect_range_m, mission.vmax_mps, mission.step_s
    ps = PlanState.of(st)
    ps.swept = update_swept(cfg, st, pos_m, hood, sensed)
    cmd = np.zeros((mode.shape[0], 2))
    roam = np.nonzero(mode == SearchMode.ROAMING)[0]
    if roam.size == 0:
        return cmd, ps
    hop = vmax * dt
    # The sectors' centre is the mission's release point, the same for every robot (not state).
    release = np.broadcast_to(np.array([mission.release_x_m, mission.release_y_m]), (mode.shape[0], 2))
    # Cut the sectors once the whole swarm is heard (at release everyone hears everyone; in a launch
    # robots take off one after another, so a robot holds until the swarm is up or sweep_wait_steps
    # pass), and again while the swarm heard grows beyond what they were cut for (robots up later still).
    heard_n = 1 + hood.inbox.valid.sum(axis=1)
    unplanned = roam[ps.plan[roam] == SweepPlan.UNPLANNED]
    waiting = unplanned[(heard_n[unplanned] < mission.swarm_size) & (ps.ring[unplanned] < cfg.model.sweep_wait_steps)]
    ps.ring[waiting] += 1  # an unplanned robot's ring counts the steps it has waited
    grown = (ps.plan[roam] == SweepPlan.SWEEPING) & (heard_n[roam] > ps.n[roam])
    new = np.union1d(np.setdiff1d(unplanned, waiting), roam[grown])
    if new.size:
        sector, reach = sweep.plan_sectors(
            release[new], pos_m[new], hood.inbox.msg.pos_m[new], hood.inbox.valid[new], area
        )
        ps.sector_rad[new], ps.reach_m[new] = sector, reach
        ps.ring[new], ps.idx[new], ps.n[new] = 0, -1, heard_n[new]
        ps.plan[new] = SweepPlan.SWEEPING
        ps.goal_m[new] = np.nan
    # Sweepers: a new point once the current one is reached, or swept by someone else meanwhile.
    sw = roam[ps.plan[roam] == SweepPlan.SWEEPING]
    if sw.size:
        goal = ps.goal_m[sw]
        dist = np.hypot(goal[:, 0] - pos_m[sw, 0], goal[:, 1] - pos_m[sw, 1])
        gone = np.isfinite(goal[:, 0]) & (dist > rmax)
        if ps.swept.shape[1]:
            cells = sweep.cell_of(np.nan_to_num(goal), area, rmax)[:, None]
            gone &= sweep.is_swept(ps.swept[sw], cells)[:, 0]
        again = sw[~np.isfinite(goal[:, 0]) | (dist <= hop) | gone]
        if again.size:
            ring, idx, point, done = sweep.next_waypoint(
                release[again], ps.sector_rad[again], ps.reach_m[again], ps.ring[again], ps.idx[again],
                ps.swept[again], area=area, detect_range_m=rmax, margin_m=mission.robot_radius_m,
            )  # fmt: skip
            ps.ring[again], ps.idx[again], ps.goal_m[again] = ring, idx, point
            ps.plan[again[done]] = SweepPlan.FRONTIER
            ps.goal_m[again[done]] = np.nan
    # Frontier: the nearest unswept cell no heard neighbour is closer to.
    fr = roam[ps.plan[roam] == SweepPlan.FRONTIER]
    if fr.size and ps.swept.shape[1]:
        goal = ps.goal_m[fr]
        dist = np.hypot(goal[:, 0] - pos_m[fr, 0], goal[:, 1] - pos_m[fr, 1])
        cells = sweep.cell_of(np.nan_to_num(goal), area, rmax)[:, None]
        stale = ~np.isfinite(goal[:, 0]) | (dist <= hop) | sweep.is_swept(ps.swept[fr], cells)[:, 0]
        pick = fr[stale]
        if pick.size:
            others = hood.inbox.msg.pos_m[pick]
            ps.goal_m[pick] = sweep.nearest_unswept(
                ps.swept[pick], pos_m[pick], others, hood.inbox.valid[pick], area, rmax
            )
            # All swept and a target still missing (one lost by its alliance, or in a cell's unsensed
            # corner): fly to random points until someone senses it again.
            lost = pick[~np.isfinite(ps.goal_m[pick, 0])]
            if lost.size:
                u = rng.uniform(st.seed[lost], st.robot_id[lost], step, rng.STREAM_SPIRAL, (2,))
                ps.goal_m[lost] = u * np.array(area)
    goal = ps.goal_m[roam]  # NaN for a robot still waiting for the swarm: it holds
    to = np.where(np.isfinite(goal), goal - pos_m[roam], 0.0)
    d = np.hypot(to[:, 0], to[:, 1])
    speed = np.minimum(vmax, d / dt)
    cmd[roam] = to / np.maximum(d, 1e-9)[:, None] * speed[:, None]
    return cmd, ps
