import numpy as np

from swarmctl.core import rng
from tests.helpers import count_calls


def test_a_draw_depends_only_on_its_coordinates_not_on_the_batch_it_is_drawn_in():
    batch = rng.uniform(np.array([7, 7, 9]), np.array([0, 5, 5]), 120, rng.STREAM_PSO, (2, 2))
    alone = rng.uniform(7, 5, 120, rng.STREAM_PSO, (2, 2))
    np.testing.assert_array_equal(batch[1], alone)
    assert not np.array_equal(batch[1], batch[2])  # another seed, another draw


def test_streams_steps_and_robots_are_independent():
    a = rng.uniform(1, np.arange(20000), 3, rng.STREAM_RESPONSE)
    b = rng.uniform(1, np.arange(20000), 3, rng.STREAM_PSO)
    c = rng.uniform(1, np.arange(20000), 4, rng.STREAM_RESPONSE)
    for x in (a, b, c):
        assert abs(x.mean() - 0.5) < 0.01 and abs(x.var() - 1 / 12) < 0.005
        assert x.min() >= 0.0 and x.max() < 1.0
    assert abs(np.corrcoef(a, b)[0, 1]) < 0.03 and abs(np.corrcoef(a, c)[0, 1]) < 0.03


def test_normal_draws_are_standard_normal_and_accept_negative_seeds():
    z = rng.normal(-12345, np.arange(50000), 9)
    assert abs(z.mean()) < 0.02 and abs(z.std() - 1.0) < 0.02


def test_the_compiled_draws_are_numpys_bit_for_bit(monkeypatch):
    """rng_jit (the batch engine's and the world's) against the numpy code (the robots'), over negative
    and 64-bit seeds, negative robots and steps, every stream, no lanes and 2-D lanes, scalars and
    broadcasting; and the kernel really ran."""
    import swarmctl.core.rng_jit as rng_jit

    calls = count_calls(monkeypatch, rng_jit, "uniform_rows")
    pairs = count_calls(monkeypatch, rng_jit, "uniform_pair_rows")
    g = np.random.default_rng(0)
    seed = g.integers(-(2**63), 2**63 - 1, 40, dtype=np.int64)
    robot = g.integers(-5, 1000, 40)
    for step in (0, 7, -3, 2**40):
        for stream in (rng.STREAM_RESPONSE, rng.STREAM_PSO, rng.STREAM_NOISE, rng.STREAM_NOISE2, rng.STREAM_SPIRAL):
            for lanes in ((), (3,), (2, 2)):
                want = rng.uniform(seed, robot, step, stream, lanes)
                got = rng.uniform(seed, robot, step, stream, lanes, compiled=True)
                assert got.shape == want.shape and np.array_equal(got, want)
    one = rng.uniform(5, 3, 9, 2, compiled=True)
    assert type(one) is type(rng.uniform(5, 3, 9, 2)) and one == rng.uniform(5, 3, 9, 2)  # a scalar, as numpy's
    big = 2**64 - 5  # a Python int beyond int64, and uint64 arrays
    assert rng.uniform(big, 3, 9, 2, compiled=True) == rng.uniform(big, 3, 9, 2)
    u = seed.view(np.uint64)
    assert np.array_equal(rng.uniform(u, robot, 4, 1, (2,), compiled=True), rng.uniform(u, robot, 4, 1, (2,)))
    assert rng.uniform(seed, robot, 4, 1, (0,), compiled=True).shape == rng.uniform(seed, robot, 4, 1, (0,)).shape
    s, r = np.arange(4)[:, None], np.arange(3)[None, :]
    assert np.array_equal(rng.normal(s, r, 11, (2,), compiled=True), rng.normal(s, r, 11, (2,)))
    assert np.array_equal(rng.normal(seed, robot, -3, compiled=True), rng.normal(seed, robot, -3))
    assert rng.normal(7, 2, 5, compiled=True) == rng.normal(7, 2, 5)  # 0-d: every coordinate broadcast
    assert rng.normal(seed, robot, 4, (0,), compiled=True).shape == (40, 0)
    assert len(calls) == 4 * 5 * 3 + 1 + 1 + 1 and len(pairs) == 3  # no call for empty lanes


def test_one_lane_is_that_lane_of_every_lane_bit_for_bit():
    """normal_at (the world's draws where a sensor detects something) against normal's lanes, numpy
    and compiled, over negative and 64-bit seeds and steps; and numpy's transforms give an element the
    same bits alone as among others (the reason the world may draw only the lanes it needs)."""
    g = np.random.default_rng(3)
    seed = g.integers(-(2**63), 2**63 - 1, 3000, dtype=np.int64)
    robot, lane = g.integers(-5, 1000, 3000), g.integers(0, 5, 3000)
    for step in (0, 7, -3, 2**40):
        want = rng.normal(seed, robot, step, (5,))[np.arange(3000), lane]
        for compiled in (False, True):
            got = rng.normal_at(seed, robot, step, lane, compiled=compiled)
            assert got.shape == want.shape and np.array_equal(got.view(np.int64), want.view(np.int64))
        few = g.random(3000) < 0.02  # a sparse subset, as the world draws
        alone = rng.normal_at(seed[few], robot[few], step, lane[few], compiled=True)
        assert np.array_equal(alone.view(np.int64), want[few].view(np.int64))
    assert rng.normal_at(5, 3, 9, 1, compiled=True) == rng.normal(5, 3, 9, (2,))[1] == rng.normal_at(5, 3, 9, 1)


def test_a_kernels_single_draw_is_that_lane_of_numpys():
    """rng_jit.lane_uniform (the divide kernel draws a roaming robot's response with it, where it reads
    one) against numpy's lanes, over negative and 64-bit seeds, robots and steps."""
    import swarmctl.core.rng_jit as rng_jit

    g = np.random.default_rng(4)
    seed = g.integers(-(2**63), 2**63 - 1, 200, dtype=np.int64)
    robot = g.integers(-5, 1000, 200)
    for step in (0, 7, -3, 2**40):
        want = rng.uniform(seed, robot, step, rng.STREAM_RESPONSE, (3,))
        key = np.uint64(step & 0xFFFFFFFFFFFFFFFF)
        for i in range(200):
            for lane in range(3):
                got = rng_jit.lane_uniform(
                    seed[i].view(np.uint64), robot[i].view(np.uint64), key, np.uint64(rng.STREAM_RESPONSE), lane
                )
                assert got == want[i, lane]
