"""The compiled separation filter (swarmctl.core.separation_jit) gives the numpy code's setpoints bit for bit.

A near-tie between candidates makes any last-bit difference a different setpoint, and an episode then
goes elsewhere: so the comparison is exact, on inputs built to reach every branch (crowds wider than
numpy's 8-way summation and its 128-element recursion, silent slots, targets placed by two ranges or
known by one, none near, robots boxed in until only the ring of headings is left, the fence, NaN and
infinite inputs), and on whole batch episodes.
"""

import dataclasses
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

import simulated_vehicles.batch.engine as engine
import swarmctl.core.separation_jit as separation_jit
import swarmctl.core.stages.separate as separate_stage
from simulated_vehicles.batch.engine import run_episodes
from swarmctl.config import scenario
from swarmctl.core.jit_numpy import np_sum
from swarmctl.core.stages.hear import Neighbourhood
from swarmctl.core.state import Inbox, Observation
from tests.helpers import count_calls

pytestmark = pytest.mark.unit


def _cfg(targets: int):
    return scenario(robots=2, targets_count=targets, area_width_m=400.0, area_height_m=400.0).robot_config()


CFG = _cfg(3)


@pytest.fixture
def kernel_calls(monkeypatch) -> list[int]:
    return count_calls(monkeypatch, separation_jit, "separate_rows")


@pytest.mark.parametrize("n", [*range(0, 140), 250, 511, 1000, 4099])
def test_the_sum_is_numpys_pairwise_sum(n):
    rng = np.random.default_rng(n)
    x = rng.standard_normal(n) * 10.0 ** rng.integers(-8, 8, n)  # wide range and both signs: order shows
    assert np_sum(x, 0, n) == x.sum()
    z = np.full(n, -0.0)  # a sum of -0s is numpy's start, +0
    assert np.signbit(np_sum(z, 0, n)) == np.signbit(z.sum())


def _case(rng: np.random.Generator, cfg, b: int, k: int, crowd_m: float, *, dense: bool = False, odd: bool = False):
    """A batch of b robots, each with k neighbour slots, packed into a square of crowd_m metres. dense:
    every slot valid and none empty; odd: a few NaN and infinite positions, velocities and setpoints."""
    mission = cfg.mission
    m = cfg.n_targets
    pos = rng.uniform(0.0, crowd_m, (b, 2))
    pos[: b // 10, 0] = mission.robot_radius_m  # some on the fence
    nb = pos[:, None, :] + rng.normal(0.0, crowd_m / 6, (b, k, 2))  # where the neighbours will be
    # where they spoke from (hear's distances are to there): up to a step's flight away, some still
    spoke = nb - rng.uniform(-1.0, 1.0, (b, k, 2)) * mission.vmax_mps * mission.step_s * (rng.random((b, k, 1)) < 0.8)
    valid = rng.random((b, k)) < (1.0 if dense else 0.8)
    if not dense:
        empty = rng.random((b, k)) < 0.05  # slots that hold nothing
        nb[empty] = np.nan
        spoke[empty] = np.nan
    dist = np.where(valid, np.hypot(*(pos[:, None, :] - spoke).transpose(2, 0, 1)), np.inf)
    dist = np.where(np.isnan(dist), np.inf, dist)
    if odd:  # heard at +inf: what hear gives a slot it did not measure when Rcom is infinite
        dist[valid & (rng.random((b, k)) < 0.1)] = np.inf
    speed = rng.uniform(0.0, mission.vmax_mps, (b, 1))
    ang = rng.uniform(0.0, 2 * np.pi, (b, 1))
    v0 = speed * np.hstack([np.cos(ang), np.sin(ang)])
    desired = mission.vmax_mps * rng.uniform(-1.0, 1.0, (b, 2))
    # ranges to the targets: most undetected, some within a few steps' flight of the keep-out distance
    rng_m = np.where(rng.random((b, m)) < 0.3, rng.uniform(1.0, 12.0, (b, m)), np.nan)
    readings = mission.signal_power / rng_m**2
    prev_range = np.where(rng.random((b, m)) < 0.7, rng_m + rng.normal(0.0, 2.0, (b, m)), np.nan)
    prev_pos = pos - np.where(rng.random((b, 1)) < 0.8, v0 * mission.step_s, 0.0)  # some did not move
    if odd:
        for a in (pos, v0, desired, prev_pos):
            a[rng.integers(0, b, 3), rng.integers(0, 2, 3)] = rng.choice([np.nan, np.inf, -np.inf], 3)
    msg = SimpleNamespace(pos_m=spoke, pos_next_m=nb)
    hood = Neighbourhood(Inbox(valid=valid, msg=msg), pos[:, None, :] - spoke, dist)  # type: ignore[arg-type]
    return desired, v0, hood, Observation(pos, readings, 7), prev_pos, prev_range


CASES = {
    "alone": dict(k=0, crowd_m=50.0),
    "one slot": dict(k=1, crowd_m=10.0),
    "few": dict(k=5, crowd_m=12.0),
    "a dozen": dict(k=12, crowd_m=8.0),
    "forty": dict(k=40, crowd_m=6.0),
    "crowd": dict(k=150, crowd_m=5.0),
    "beyond 128 near": dict(k=300, crowd_m=4.0, dense=True),
    "12 targets": dict(k=12, crowd_m=8.0, targets=12),
    "no target near": dict(k=12, crowd_m=8.0, far=True),
    "NaN and inf": dict(k=12, crowd_m=8.0, odd=True),
}


@pytest.mark.parametrize("name", CASES)
def test_compiled_setpoints_are_numpys_bit_for_bit(name, monkeypatch, kernel_calls):
    case = dict(CASES[name])
    k, crowd_m = case.pop("k"), case.pop("crowd_m")
    cfg = _cfg(case.pop("targets", 3))
    far = case.pop("far", False)
    widths: list[int] = []
    pick = separate_stage.pick

    def counting_pick(desired, cand, viol):
        widths.append(cand.shape[1])
        return pick(desired, cand, viol)

    monkeypatch.setattr(separate_stage, "pick", counting_pick)
    rng = np.random.default_rng(k)
    for _ in range(4):
        desired, v0, hood, obs, prev_pos, prev_range = _case(rng, cfg, 300, k, crowd_m, **case)
        if far:
            obs = Observation(obs.pos_m, np.full_like(obs.readings, np.nan), obs.step)
        args = (cfg, desired, v0, hood, obs)
        kw = {"prev_pos_m": prev_pos, "prev_range_m": prev_range}
        with np.errstate(invalid="ignore", over="ignore"):  # the NaN and infinite inputs
            want = separate_stage.separate(*args, **kw, compiled=False)
            got = separate_stage.separate(*args, **kw, compiled=True)
        for name in ("command_mps", "pos_next_m", "range_m"):
            a, b = getattr(want, name), getattr(got, name)
            assert np.array_equal(a, b, equal_nan=True), name
            assert np.array_equal(np.signbit(a), np.signbit(b)), name  # even the zeros' signs
    assert len(kernel_calls) == 4
    if k >= 5:
        assert 39 in widths, "no robot was boxed in: the ring of headings went untested"
    if k or not far:
        assert 7 in widths, "no desired setpoint broke a rule"


def test_batch_episodes_are_the_same_with_and_without_the_kernel(monkeypatch, kernel_calls):
    """Whole episodes, crowded (18 robots on 300 m), trajectories included: identical floats."""
    sc = scenario(robots=18, targets_count=2, area_width_m=300.0, area_height_m=300.0, max_steps=150)
    seeds = [1, 2, 3]
    compiled = run_episodes(sc, seeds, record=True)
    assert kernel_calls, "the batch engine did not run the kernel"
    kernel_calls.clear()
    decide = engine.decide
    monkeypatch.setattr(engine, "decide", lambda *a, compiled=True, **kw: decide(*a, compiled=False, **kw))
    plain = run_episodes(sc, seeds, record=True)
    assert not kernel_calls
    for a, b in zip(compiled, plain, strict=True):
        da, db = dataclasses.asdict(a), dataclasses.asdict(b)
        da.pop("wall_s"), db.pop("wall_s")
        assert da == db


def test_a_robots_decision_never_loads_numba():
    """The robot runtime's decide (compiled=False, as swarmctl.runtime.machine calls it) imports nothing
    of numba, even near a neighbour and a target, where the filter runs."""
    code = """
import sys
import numpy as np
from swarmctl.config import scenario
from swarmctl.core.controller import decide
from swarmctl.core.state import initial_state
from tests.helpers import inbox
cfg = scenario(robots=2, targets=((103.0, 100.0),), noise_sigma=0.0).robot_config()
st = initial_state(np.array([0]), np.array([1]), np.array([[100.0, 100.0]]), np.array([[5.0, 0.0]]), 1, 12)
reading = np.array([[cfg.mission.signal_power / 9.0]])  # the target 3 m away
dec = decide(cfg, st, np.array([[100.0, 100.0]]), reading, inbox([[102.0, 100.0]]), 3)
print(np.isfinite(dec.command_mps).all(), sorted(m for m in sys.modules if m.split(".")[0] == "numba"))
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert r.stdout.split() == ["True", "[]"], r.stdout + r.stderr


def test_a_nan_violation_from_finite_inputs_is_picked_as_numpy_picks_it(kernel_calls):
    """Velocities near overflow are finite, yet make a candidate's violation inf / inf = NaN. numpy's
    argmin then takes the first NaN candidate; the kernel, which tries candidates nearest first, must
    fall back to evaluating all seven and pick the same one (it took the nearest before the fix)."""
    cfg = _cfg(3)
    differing_rows = 0
    for seed in (21, 3, 8):
        rng = np.random.default_rng(seed)
        desired, v0, hood, obs, prev_pos, prev_range = _case(rng, cfg, 300, 12, 8.0)
        rows = rng.integers(0, 300, 60)
        v0[rows] = rng.choice([-1, 1], (60, 2)) * rng.uniform(0.9, 1.0, (60, 2)) * 1.7e308  # finite, near overflow
        kw = {"prev_pos_m": prev_pos, "prev_range_m": prev_range}
        with np.errstate(all="ignore"):
            want = separate_stage.separate(cfg, desired, v0, hood, obs, **kw)
            got = separate_stage.separate(cfg, desired, v0, hood, obs, **kw, compiled=True)
        assert np.array_equal(got.command_mps, want.command_mps, equal_nan=True), seed
        differing_rows += int((want.command_mps != desired).any(axis=1).sum())
    assert differing_rows and len(kernel_calls) == 3


def test_candidates_are_tried_in_the_order_of_numpys_lengths_even_where_their_squares_tie():
    """The kernel orders the seven candidates by their squared costs where those tell, else by numpy's
    lengths. Lengths within an ulp of each other are common (a slide as long as a shortened setpoint;
    the fence), and there the squares can order them otherwise than the lengths (about one pair in 700
    of equal length): the order must still be numpy's stable argsort of np.hypot."""
    rng = np.random.default_rng(5)
    order, cost, planted = np.zeros(7, np.int64), np.empty(7), 0
    for n in range(20_000):
        desired = rng.uniform(-5.0, 5.0, 2) if n % 10 else np.zeros(2)
        # every tenth set near underflow (squares subnormal: coarse), every twentieth with a NaN or inf
        off = rng.uniform(-5.0, 5.0, (7, 2)) * (1e-160 if n % 10 == 0 else 1.0)
        a, b = rng.choice(7, 2, replace=False)  # two of them equally far (up to rounding): a near-tie
        r, ang = np.hypot(*off[a]), rng.uniform(0.0, 2 * np.pi)
        off[b] = r * np.cos(ang), r * np.sin(ang)
        if rng.random() < 0.1:
            off[rng.choice(7, 2, replace=False)] = 0.0  # exactly the desired setpoint, twice
        if n % 20 == 5:
            off[rng.integers(7), rng.integers(2)] = rng.choice([np.nan, np.inf, -np.inf])
        cand = desired + off
        below = separation_jit._cost_order(cand, desired[0], desired[1], cost, order)
        with np.errstate(invalid="ignore"):
            lengths = np.hypot(cand[:, 0] - desired[0], cand[:, 1] - desired[1])
        want = np.argsort(lengths, kind="stable")
        assert below == bool((lengths < 1e6).all())
        # the order is read only where every cost is below 1e6 (else all seven are evaluated)
        assert not below or np.array_equal(order, want), (cand, desired)
        planted += int(np.sign(np.hypot(*(cand[a] - desired)) - np.hypot(*(cand[b] - desired)))
                       != np.sign(np.sum((cand[a] - desired) ** 2) - np.sum((cand[b] - desired) ** 2)))  # fmt: skip
    assert planted > 5, "no pair whose squares and lengths disagree: the test did not test the fallback"
    big = np.array([[1e7, 0.0], *[[0.0, 0.0]] * 6])  # a cost beyond 1e6: not "below"
    assert not separation_jit._cost_order(big, 0.0, 0.0, cost, order) and order[-1] == 0


def test_the_ramp_time_is_numpys_at_the_edge_of_a_whole_step():
    """The kernel takes a whole step's ramp from the square of |c - v0| where that tells, and numpy's
    min(dt, hypot / a) otherwise: the same value on either side of a * dt, to the last bit."""
    rng = np.random.default_rng(9)
    accel, dt = 2.5, 1.0
    far2 = separation_jit.ramp_far_squared(accel, dt)
    length = accel * dt * (1.0 + rng.choice([-1.0, 1.0], 4000) * 10.0 ** rng.uniform(-16.0, -7.0, 4000))
    ang = rng.uniform(0.0, 2 * np.pi, 4000)
    ex, ey = length * np.cos(ang), length * np.sin(ang)
    ex = np.concatenate([ex, [np.nan, np.inf, 1e300, 0.0]])
    ey = np.concatenate([ey, [1.0, 1.0, 1e300, 0.0]])
    with np.errstate(over="ignore"):
        want = np.minimum(dt, np.hypot(ex, ey) / accel)
    got = np.array([separation_jit._ramp(x, y, accel, dt, far2) for x, y in zip(ex, ey, strict=True)])
    assert np.array_equal(got, want, equal_nan=True)
    assert (want < dt).sum() > 1000 and (want == dt).sum() > 1000  # both sides of the edge
    # a dt so small that its square is subnormal (1e-4 relative rounding), or an acceleration that
    # is not positive: no square decides there
    for accel_, dt_ in ((1e-160, 1.0), (-1.0, 0.1)):
        far2_ = separation_jit.ramp_far_squared(accel_, dt_)
        ex_ = abs(accel_ * dt_) * (1.0 + rng.uniform(-3e-4, 3e-4, 500)) * np.cos(ang[:500])
        ey_ = abs(accel_ * dt_) * (1.0 + rng.uniform(-3e-4, 3e-4, 500)) * np.sin(ang[:500])
        ex_ = np.concatenate([ex_, [9.966559234535467e-161, 1.0]])
        ey_ = np.concatenate([ey_, [8.16770626006253e-162, 0.0]])
        want_ = np.minimum(dt_, np.hypot(ex_, ey_) / accel_)
        got_ = np.array([separation_jit._ramp(x, y, accel_, dt_, far2_) for x, y in zip(ex_, ey_, strict=True)])
        assert np.array_equal(got_, want_) and np.array_equal(np.signbit(got_), np.signbit(want_)), (accel_, dt_)


def test_the_near_neighbours_are_numpys_at_the_edge_of_the_reach():
    """The filter's near pass decides "within pair_reach" by the squares and, where they cannot tell (a
    neighbour within rounding of the reach, or a NaN), the row again by the length: the same set as
    numpy's hypot(dx, dy) < pair_reach, slot for slot."""
    rng = np.random.default_rng(12)
    b, k, reach = 400, 9, 17.29
    pos = rng.uniform(0.0, 300.0, (b, 2))
    ang = rng.uniform(0.0, 2 * np.pi, (b, k))
    d = reach * (1.0 + rng.integers(-4, 5, (b, k)) * 1.1e-16)  # within a few ulps of the reach
    d[:, ::3] = rng.uniform(0.0, 2.5 * reach, (b, (k + 2) // 3))  # and some anywhere
    nb = pos[:, None, :] + d[..., None] * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    nb[rng.random((b, k)) < 0.03] = np.nan
    nb[rng.random((b, k)) < 0.01] = np.inf
    valid = rng.random((b, k)) < 0.9
    rows = np.sort(rng.choice(b, 300, replace=False)).astype(np.int64)
    slot = np.arange(b * k, dtype=np.int64).reshape(b, k)
    got = np.empty((rows.size, k), bool)
    most = separation_jit.near_neighbours(rows, pos, nb.reshape(-1, 2), slot, valid, reach, got)
    with np.errstate(invalid="ignore"):
        want = valid[rows] & (
            np.hypot(nb[rows, :, 0] - pos[rows, None, 0], nb[rows, :, 1] - pos[rows, None, 1]) < reach
        )
    assert np.array_equal(got, want) and most == want.sum(axis=1).max()
    assert 0 < want[:, 1::3].sum() < want[:, 1::3].size  # the edge cases fall on both sides
