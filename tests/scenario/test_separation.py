"""No contacts, ever: seeded episodes of crowded swarms, every stack (the separation layer's guarantee)."""

import numpy as np
import pytest

from simulated_vehicles.batch.engine import run_episodes
from swarmctl.config import Stack, scenario


@pytest.mark.parametrize("stack, episodes", [(Stack.SWEEP, 200), (Stack.PAPER, 40), (Stack.PAPER_BASELINE, 40)])
def test_fifty_robots_in_a_thousand_metre_square_never_touch(stack, episodes):
    roaming, search = stack.parts
    sc = scenario(robots=50, targets_count=3, roaming=roaming, search=search)
    closest = [np.inf]

    def watch(step, world):
        d = world.pos_m[:, :, None, :] - world.pos_m[:, None, :, :]
        dist = np.hypot(d[..., 0], d[..., 1])
        n = dist.shape[1]
        dist[:, np.arange(n), np.arange(n)] = np.inf
        closest[0] = min(closest[0], float(dist.min()))

    res = run_episodes(sc, list(range(episodes)), on_step=watch if stack == Stack.SWEEP else None)
    assert sum(r.robot_contacts for r in res) == 0
    assert sum(r.target_contacts for r in res) == 0
    assert all(r.completed for r in res) or stack != Stack.SWEEP
    if stack == Stack.SWEEP:
        assert closest[0] >= 2 * sc.world.robot_radius_m
