"""Invariants that no correct simulation can break, checked on many seeds and both stacks."""

import numpy as np
import pytest

from simulated_vehicles.batch.engine import run_episodes
from swarmctl.config import scenario

SEEDS = list(range(100, 116))


@pytest.mark.parametrize(
    "roaming, search, stop",
    [("spiral", "pso", "capture"), ("apf-spiral", "ao-pso", "capture"), ("apf-spiral", "pso", "detect")],
)
def test_no_robot_outruns_vmax_leaves_the_area_or_beats_the_travel_bound(roaming, search, stop):
    cfg = scenario(robots=10, targets=((520.0, 480.0),), detect_range_m=150.0, roaming=roaming, search=search)
    worst = {"speed": 0.0, "out": 0}

    def watch(step, world):
        sp = np.linalg.norm(world.vel_mps, axis=-1)
        worst["speed"] = max(worst["speed"], float(sp.max()))
        p = world.pos_m
        worst["out"] += int(
            ((p < 0) | (p[..., 0:1] > cfg.world.area_width_m) | (p[..., 1:2] > cfg.world.area_height_m)).sum()
        )

    res = run_episodes(cfg, SEEDS, stop=stop, record=True, on_step=watch)
    assert worst["speed"] <= cfg.world.vmax_mps + 1e-9
    assert worst["out"] == 0
    tgt = np.array([520.0, 480.0])
    reach = cfg.world.capture_gain if stop == "capture" else cfg.world.detect_range_m
    for r in res:
        assert r.completed
        assert r.robot_contacts == 0 and r.target_contacts == 0, r.seed
        assert r.steps >= np.floor(r.travel_bound_steps)
        traj = np.array(r.trajectory_m)  # (steps+1, N, 2)
        step_len = np.linalg.norm(np.diff(traj, axis=0), axis=-1)
        assert step_len.max() <= cfg.world.vmax_mps * cfg.world.step_s + 1e-9
        assert r.path_length_mean <= cfg.world.vmax_mps * r.steps + 1e-6
        # no robot can reach the target's disc faster than flying straight at Vmax from its release
        bound = (np.linalg.norm(traj[0] - tgt, axis=1).min() - reach) / cfg.world.vmax_mps
        assert r.steps >= np.floor(bound)
