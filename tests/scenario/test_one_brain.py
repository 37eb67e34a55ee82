"""One brain, two runtimes: a robot deciding alone (B = 1, hearing only its in-range neighbours, as
a robot process does) makes exactly the decisions the batch engine makes for it."""

import numpy as np

from simulated_vehicles.world import World, initial_conditions
from swarmctl.batch.engine import run_episodes
from swarmctl.config import SwarmConfig
from swarmctl.core.controller import decide
from swarmctl.core.state import Inbox, StateMessage, empty_inbox, initial_state


def _stack(msgs: list[StateMessage], m: int) -> Inbox:
    if not msgs:
        return empty_inbox(1, m)
    fields = {f: np.stack([getattr(x, f)[0] for x in msgs])[None] for f in StateMessage.__dataclass_fields__}
    return Inbox(valid=np.ones((1, len(msgs)), bool), msg=StateMessage(**fields))


def _per_robot_episode(cfg: SwarmConfig, seed: int, steps: int) -> np.ndarray:
    ic = initial_conditions(cfg, seed)
    world = World(cfg, [seed], [ic])
    n, m = cfg.robots, cfg.n_targets
    robots = [
        initial_state(
            np.array([i]), np.array([seed]), ic.robot_pos_m[i : i + 1], ic.robot_vel_mps[i : i + 1], m, cfg.history_len
        )
        for i in range(n)
    ]
    last: list[StateMessage | None] = [None] * n
    traj = [world.pos_m[0].copy()]
    for step in range(steps):
        readings = world.sense(step)[0]
        pos = world.pos_m[0]
        cmds, sent = [], []
        for i in range(n):
            heard = [
                last[j]
                for j in range(n)
                if j != i and last[j] is not None and np.linalg.norm(pos[i] - last[j].pos_m[0]) <= cfg.comm_range_m
            ]
            d = decide(cfg, robots[i], pos[i : i + 1], readings[i : i + 1], _stack(heard, m), step)
            robots[i] = d.state
            cmds.append(d.command_mps[0])
            sent.append(d.message)
        last = sent
        world.advance(np.array(cmds)[None])
        traj.append(world.pos_m[0].copy())
    return np.array(traj)


def test_robots_deciding_one_by_one_fly_the_batch_engines_trajectories():
    cfg = SwarmConfig(
        robots=6, targets=((330.0, 300.0),), area_width_m=600.0, area_height_m=600.0, detect_range_m=120.0
    )
    batch = run_episodes(cfg, [4], stop="capture", record=True)[0]
    assert batch.completed
    steps = batch.steps
    alone = _per_robot_episode(cfg, 4, steps)
    np.testing.assert_allclose(alone, np.array(batch.trajectory_m)[: steps + 1], rtol=0, atol=1e-7)
