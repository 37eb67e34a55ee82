"""The compiled separation filter (swarmctl.core.separation_jit) gives the numpy code's setpoints bit for bit.

A near-tie between candidates makes any last-bit difference a different setpoint, and an episode then
goes elsewhere: so the comparison is exact, on inputs built to reach every branch (crowds wider than
numpy's 8-way summation and its 128-element recursion, silent slots, targets placed by two ranges or
known by one, robots boxed in until only the ring of headings is left, the fence), and on whole batch
episodes.
"""

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

import simulated_vehicles.batch.engine as engine
import swarmctl.core.stages.separate as separate_stage
from simulated_vehicles.batch.engine import run_episodes
from swarmctl.config import scenario
from swarmctl.core.separation_jit import _np_sum
from swarmctl.core.stages.hear import Neighbourhood
from swarmctl.core.state import Inbox, Observation

pytestmark = pytest.mark.unit

CFG = scenario(robots=2, targets_count=3, area_width_m=400.0, area_height_m=400.0).robot_config()


@pytest.mark.parametrize("n", [*range(0, 140), 250, 511, 1000, 4099])
def test_the_sum_is_numpys_pairwise_sum(n):
    rng = np.random.default_rng(n)
    x = np.abs(rng.standard_normal(n) * 10.0 ** rng.integers(-8, 8, n))  # wide range: order shows
    assert _np_sum(x, 0, n) == x.sum()


def _case(rng: np.random.Generator, b: int, k: int, crowd_m: float):
    """A batch of b robots, each with k neighbour slots, packed into a square of crowd_m metres."""
    mission = CFG.mission
    m = CFG.n_targets
    pos = rng.uniform(0.0, crowd_m, (b, 2))
    pos[: b // 10, 0] = mission.robot_radius_m  # some on the fence
    nb = pos[:, None, :] + rng.normal(0.0, crowd_m / 6, (b, k, 2))
    valid = rng.random((b, k)) < 0.8
    nb[rng.random((b, k)) < 0.05] = np.nan  # slots that hold nothing
    dist = np.where(valid, np.hypot(*(pos[:, None, :] - nb).transpose(2, 0, 1)), np.inf)
    dist = np.where(np.isnan(dist), np.inf, dist)
    speed = rng.uniform(0.0, mission.vmax_mps, (b, 1))
    ang = rng.uniform(0.0, 2 * np.pi, (b, 1))
    v0 = speed * np.hstack([np.cos(ang), np.sin(ang)])
    desired = mission.vmax_mps * rng.uniform(-1.0, 1.0, (b, 2))
    # ranges to the targets: most undetected, some within a few steps' flight of the keep-out distance
    rng_m = np.where(rng.random((b, m)) < 0.3, rng.uniform(1.0, 12.0, (b, m)), np.nan)
    readings = mission.signal_power / rng_m**2
    prev_range = np.where(rng.random((b, m)) < 0.7, rng_m + rng.normal(0.0, 2.0, (b, m)), np.nan)
    prev_pos = pos - np.where(rng.random((b, 1)) < 0.8, v0 * mission.step_s, 0.0)  # some did not move
    hood = Neighbourhood(Inbox(valid=valid, msg=SimpleNamespace(pos_next_m=nb)), pos[:, None, :] - nb, dist)  # type: ignore[arg-type]
    return desired, v0, hood, Observation(pos, readings, 7), prev_pos, prev_range


@pytest.mark.parametrize(("k", "crowd_m"), [(0, 50.0), (1, 10.0), (5, 12.0), (12, 8.0), (40, 6.0), (150, 5.0)])
def test_compiled_setpoints_are_numpys_bit_for_bit(k, crowd_m, monkeypatch):
    widths: list[int] = []
    pick = separate_stage.pick

    def counting_pick(desired, cand, viol):
        widths.append(cand.shape[1])
        return pick(desired, cand, viol)

    monkeypatch.setattr(separate_stage, "pick", counting_pick)
    rng = np.random.default_rng(k)
    for _ in range(4):
        desired, v0, hood, obs, prev_pos, prev_range = _case(rng, 300, k, crowd_m)
        args = (CFG, desired, v0, hood, obs)
        kw = {"prev_pos_m": prev_pos, "prev_range_m": prev_range}
        want = separate_stage.separate(*args, **kw, compiled=False)
        got = separate_stage.separate(*args, **kw, compiled=True)
        for name in ("command_mps", "pos_next_m", "range_m"):
            a, b = getattr(want, name), getattr(got, name)
            assert np.array_equal(a, b, equal_nan=True), name
            assert np.array_equal(np.signbit(a), np.signbit(b)), name  # even the zeros' signs
    if k >= 5:
        assert 39 in widths, "no robot was boxed in: the ring of headings went untested"
    assert 7 in widths, "no desired setpoint broke a rule"


def test_batch_episodes_are_the_same_with_and_without_the_kernel(monkeypatch):
    """Whole episodes, crowded (18 robots on 300 m), trajectories included: identical floats."""
    sc = scenario(robots=18, targets_count=2, area_width_m=300.0, area_height_m=300.0, max_steps=150)
    seeds = [1, 2, 3]
    compiled = run_episodes(sc, seeds, record=True)
    decide = engine.decide
    monkeypatch.setattr(engine, "decide", lambda *a, compiled=True, **kw: decide(*a, compiled=False, **kw))
    plain = run_episodes(sc, seeds, record=True)
    for a, b in zip(compiled, plain, strict=True):
        da, db = dataclasses.asdict(a), dataclasses.asdict(b)
        da.pop("wall_s"), db.pop("wall_s")
        assert da == db
