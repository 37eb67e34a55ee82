"""The world's sensor (simulated_vehicles.world.World.sense): Eq. 1 with its noise, drawn only where a
target is within Rmax, against every reading computed and masked as the model states it."""

from __future__ import annotations

import numpy as np

from simulated_vehicles.world import InitialConditions, World
from swarmctl.config import scenario
from swarmctl.core import rng
from swarmctl.core.signal import expected_intensity


def test_readings_are_eq1_with_the_robots_noise_where_a_target_is_within_rmax() -> None:
    cfg = scenario(targets_count=3, robots=7).world
    g = np.random.default_rng(11)
    e = 9
    inits = [
        InitialConditions(g.uniform(0, 300, (7, 2)), np.zeros((7, 2)), g.uniform(0, 300, (3, 2))) for _ in range(e)
    ]
    seeds = [int(s) for s in g.integers(-(2**40), 2**40, e)]
    world = World(cfg, seeds, inits)
    seen = 0
    for step in (0, 1, 57):
        got = world.sense(step)
        p, t = world.pos_m[:, :, None, :], world.target_pos_m[:, None, :, :]
        d = np.hypot(p[..., 0] - t[..., 0], p[..., 1] - t[..., 1])
        keys = np.repeat(np.array(seeds), 7).reshape(e, 7), np.tile(np.arange(7), (e, 1))
        noise = rng.normal(*keys, step, (3,))  # every lane of every vehicle's key, drawn by numpy
        want = np.where(d <= cfg.detect_range_m, expected_intensity(cfg.signal_power, d, cfg.target_radius_m)
                        + cfg.noise_sigma * noise, np.nan)  # fmt: skip
        assert np.array_equal(got, want, equal_nan=True) and np.array_equal(np.signbit(got), np.signbit(want))
        seen += int(np.isfinite(got).sum())
        world.advance(g.normal(0.0, 3.0, world.pos_m.shape))
    assert 0 < seen < 3 * e * 7 * 3  # some detections, not all


def test_the_worlds_ranges_are_np_hypots_bit_for_bit() -> None:
    """The world measures ranges with the SIMD port of np.hypot (swarmctl.core.jit_numpy): the same
    lengths for 2,160 vehicle-target pairs, then 756 (a partial SIMD block) and none, as finished
    episodes are dropped."""
    cfg = scenario(targets_count=3, robots=18).world
    g = np.random.default_rng(5)
    e = 40
    inits = [
        InitialConditions(g.uniform(0, 1000, (18, 2)), np.zeros((18, 2)), g.uniform(0, 1000, (3, 2))) for _ in range(e)
    ]
    world = World(cfg, list(range(e)), inits)
    world.pos_m[0, 0] = world.target_pos_m[0, 1]  # a vehicle on a target: a zero length
    world.pos_m[1, 2, 0] = world.target_pos_m[1, 0, 0]  # one coordinate the same: an exact length
    for keep in (None, np.arange(0, e, 3), np.arange(0)):
        if keep is not None:
            world.take(keep)
        p, t = world.pos_m[:, :, None, :], world.target_pos_m[:, None, :, :]
        want = np.hypot(p[..., 0] - t[..., 0], p[..., 1] - t[..., 1])
        got = world.target_distance_m()
        assert got.shape == want.shape and np.array_equal(got, want)


def test_a_numpy_world_senses_and_flies_as_the_compiled_world_bit_for_bit() -> None:
    """The vehicle host's World(compiled=False) against the batch engine's: ranges (np.hypot against
    its numba port), readings with their noise (rng's numpy draws against its kernel) and flight."""
    cfg = scenario(robots=8, area_width_m=300.0, area_height_m=300.0, detect_range_m=150.0, targets_count=3).world
    fast, plain = World(cfg, [3]), World(cfg, [3], compiled=False)
    g = np.random.default_rng(2)
    fields = ("pos_m", "vel_mps", "path_m", "robot_contacts", "target_contacts", "_rr_touch", "_rt_touch")
    for step in range(80):
        cmd = g.normal(0.0, 6.0, fast.pos_m.shape)
        alt, parked = g.choice([0.0, 10.0], fast.alt_m.shape), g.random(fast.parked.shape) < 0.2  # as a host sets
        for w in (fast, plain):
            w.alt_m[:], w.parked[:] = alt, parked
        for w in (fast, plain):  # a control step in its segments, or a host's 50 ms physics tick
            if step % 2:
                w.advance(cmd)
            else:
                w.advance(cmd, dt_s=0.05, segments=1)
        a, b = fast.sense(step), plain.sense(step)
        assert np.array_equal(a, b, equal_nan=True), step
        assert np.array_equal(fast.target_distance_m(), plain.target_distance_m()), step
        for name in fields:
            assert np.array_equal(getattr(fast, name), getattr(plain, name)), (step, name)
    assert np.isfinite(a).any()  # some readings were drawn, noise and all
