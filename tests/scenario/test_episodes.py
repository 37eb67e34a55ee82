"""Scenario tests: whole episodes in the batch engine on fixed seeds."""

import numpy as np
import pytest

from simulated_vehicles.batch.engine import StopRule, run_episodes
from simulated_vehicles.referee import CAPTURE_TRUTH_SLACK
from simulated_vehicles.world import initial_conditions
from swarmctl.config import scenario
from tests.fixtures import SMALL_EPISODE as SMALL


def test_the_default_proposal_captures_every_target_on_a_fixed_seed():
    (r,) = run_episodes(SMALL, [3])
    assert r.completed and r.targets_captured == 2
    assert all(c is not None and c <= r.steps for c in r.capture_steps)
    assert r.first_detection_step is not None and r.first_detection_step <= min(r.capture_steps)
    assert all(d <= SMALL.world.capture_gain * CAPTURE_TRUTH_SLACK for d in r.capture_distance_m)  # ground truth agrees
    assert r.false_captures == 0


def test_a_seed_reproduces_an_episode_exactly():
    a = run_episodes(SMALL, [11], record=True)[0]
    b = run_episodes(SMALL, [11], record=True)[0]
    assert a.steps == b.steps and a.capture_steps == b.capture_steps
    assert a.trajectory_m == b.trajectory_m


def test_an_episode_does_not_depend_on_the_episodes_batched_with_it():
    alone = run_episodes(SMALL, [21], record=True)[0]
    together = run_episodes(SMALL, [5, 21, 8], record=True)[1]
    assert alone.seed == together.seed == 21
    assert alone.steps == together.steps
    np.testing.assert_allclose(np.array(alone.trajectory_m), np.array(together.trajectory_m), rtol=0, atol=1e-9)


@pytest.mark.parametrize("roaming, search", [("spiral", "pso"), ("apf-spiral", "ao-pso")])
def test_both_paper_stacks_capture_a_single_target_at_700_700(roaming, search):
    cfg = scenario(robots=12, targets=((700.0, 700.0),), detect_range_m=150.0, roaming=roaming, search=search)
    res = run_episodes(cfg, list(range(6)), stop=StopRule.CAPTURE)
    assert all(r.completed for r in res)


def test_stop_at_first_detection_ends_the_episode_when_the_target_is_first_sensed():
    cfg = scenario(robots=6, targets=((500.0, 500.0),), detect_range_m=100.0)
    res = run_episodes(cfg, [1, 2, 3], stop=StopRule.DETECT)
    for r in res:
        assert r.completed and r.steps == r.first_detection_step and r.targets_captured == 0


def test_fixed_targets_come_from_the_scenario_and_random_ones_keep_away_from_the_start():
    fixed = initial_conditions(scenario(targets=((600.0, 650.0),)).world, 1)
    np.testing.assert_array_equal(fixed.target_pos_m, [[600.0, 650.0]])
    for seed in range(30):
        ic = initial_conditions(scenario(targets_count=4).world, seed)
        assert (np.linalg.norm(ic.target_pos_m, axis=1) >= 200.0).all()
        assert ((ic.target_pos_m >= 0) & (ic.target_pos_m <= 1000)).all()
        r = np.linalg.norm(ic.robot_pos_m, axis=1)
        assert ((r >= 20.0 - 1e-9) & (r <= 120.0 + 1e-9)).all()
        s = np.linalg.norm(ic.robot_vel_mps, axis=1)
        assert ((s >= 1.0) & (s <= 5.0)).all()
