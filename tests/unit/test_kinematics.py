"""The world's flight, compiled (simulated_vehicles.kinematics.fly_step, the batch engine's) and in numpy
(flight_numpy.fly_step, the vehicle host's), each against the model written out in plain Python,
vehicle by vehicle and segment by segment, bit for bit, and against each other; and contacts counted
when bodies do touch (every other test asserts there are none, which a world that never counted would
pass)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from simulated_vehicles import flight_numpy, kinematics
from simulated_vehicles.bodies import Bodies, Limits

FlyStep = Callable[[Bodies, np.ndarray, np.ndarray, Limits, int], None]
KERNELS = pytest.mark.parametrize("fly_step", [kinematics.fly_step, flight_numpy.fly_step], ids=["numba", "numpy"])

LIM = Limits(dt=0.1, vmax=5.0, amax=4.0, lo_x=0.5, lo_y=0.5, hi_x=99.5, hi_y=99.5, robot_r=0.5, target_r=1.0)


def _bodies(pos: np.ndarray, m: int) -> Bodies:
    e, n, _ = pos.shape
    return Bodies(pos.copy(), np.zeros_like(pos), np.zeros((e, n)), np.zeros((e, n, n), bool),
                  np.zeros((e, n, m), bool), np.zeros(e, np.int64), np.zeros(e, np.int64),
                  np.zeros((e, n)), np.zeros((e, n), bool))  # fmt: skip


def _reference(b: Bodies, cmd: np.ndarray, targets: np.ndarray, lim: Limits, segments: int) -> None:
    """The model, one vehicle and one segment at a time (kinematics' docstring), in place."""
    e_n, n, _ = b.pos.shape
    dvmax = lim.amax * lim.dt
    for e in range(e_n):
        c = []
        for i in range(n):
            c0, c1 = float(cmd[e, i, 0]), float(cmd[e, i, 1])
            if not (math.isfinite(c0) and math.isfinite(c1)):
                c0 = c1 = 0.0
            s = math.sqrt(c0 * c0 + c1 * c1)
            if s > lim.vmax:
                c0, c1 = c0 * (lim.vmax / s), c1 * (lim.vmax / s)
            c.append((c0, c1))
        for _ in range(segments):
            for i in range(n):
                u0, u1 = b.vel[e, i]
                d0, d1 = c[i][0] - u0, c[i][1] - u1
                dn = math.sqrt(d0 * d0 + d1 * d1)
                f = 1.0
                if dn > dvmax:
                    d0, d1 = d0 * (dvmax / dn), d1 * (dvmax / dn)
                elif dvmax > 0.0:
                    f = dn / dvmax
                v0, v1 = u0 + d0, u1 + d1
                x0, y0 = b.pos[e, i]
                x = x0 + ((u0 + v0) * 0.5 * f + v0 * (1.0 - f)) * lim.dt
                y = y0 + ((u1 + v1) * 0.5 * f + v1 * (1.0 - f)) * lim.dt
                if x < lim.lo_x or x > lim.hi_x:
                    x, v0 = min(max(x, lim.lo_x), lim.hi_x), 0.0
                if y < lim.lo_y or y > lim.hi_y:
                    y, v1 = min(max(y, lim.lo_y), lim.hi_y), 0.0
                b.path[e, i] += math.sqrt((x - x0) ** 2 + (y - y0) ** 2)
                b.pos[e, i], b.vel[e, i] = (x, y), (v0, v1)
            for i in range(n):
                for j in range(i + 1, n):
                    dx, dy = b.pos[e, i] - b.pos[e, j]
                    t = dx * dx + dy * dy < (2.0 * lim.robot_r) ** 2
                    b.robot_contacts[e] += t and not b.rr_touch[e, i, j]
                    b.rr_touch[e, i, j] = t
                for j in range(targets.shape[1]):
                    dx, dy = b.pos[e, i] - targets[e, j]
                    t = dx * dx + dy * dy < (lim.robot_r + lim.target_r) ** 2
                    b.target_contacts[e] += t and not b.rt_touch[e, i, j]
                    b.rt_touch[e, i, j] = t


@KERNELS
def test_flight_is_the_model_bit_for_bit(fly_step: FlyStep) -> None:
    g = np.random.default_rng(5)
    pos = g.uniform(0.0, 100.0, (3, 6, 2))
    for e in (0, 2):  # a close pair and one by the fence, in the first episode and the last
        pos[e, :3] = [[50.0, 50.0], [51.5, 50.0], [50.0, 98.0]]
    pos[2, 3:5] = [[20.0, 20.0], [20.8, 20.0]]  # and a pair there whose flat rows are not its slots
    targets = g.uniform(0.0, 100.0, (3, 2, 2))
    targets[0, 0] = targets[2, 1] = [53.0, 50.0]
    fast, slow = _bodies(pos, 2), _bodies(pos, 2)
    for step in range(40):
        cmd = g.normal(0.0, 4.0, pos.shape)
        for e in (0, 2):
            cmd[e, 0], cmd[e, 1], cmd[e, 2] = [3.0, 0.0], [-3.0, 0.0], [0.0, 6.0]  # head-on; into the fence
        cmd[2, 3], cmd[2, 4] = [0.5, 0.0], [-0.5, 0.0]
        if step == 3:
            cmd[1, 0] = [np.nan, 1.0]  # a bad setpoint is a stop
        fly_step(fast, cmd, targets, LIM, 10)
        _reference(slow, cmd, targets, LIM, 10)
        for a, b in zip(fast, slow, strict=True):
            assert np.array_equal(a, b) and np.array_equal(np.signbit(a), np.signbit(b)), step
        if step == 0:  # the pair of the last episode whose flat rows are not its slots is in contact
            assert fast.rr_touch[2, 3, 4] and fast.robot_contacts[2] >= 1
    assert (fast.robot_contacts[[0, 2]] >= 1).all() and (fast.target_contacts[[0, 2]] >= 1).all()  # seen


@KERNELS
def test_a_contact_counts_once_until_the_bodies_part(fly_step: FlyStep) -> None:
    b = _bodies(np.array([[[40.0, 50.0], [42.0, 50.0]]]), 1)
    far_target = np.array([[[90.0, 90.0]]])
    towards, stop = np.array([[[1.0, 0.0], [-1.0, 0.0]]]), np.zeros((1, 2, 2))
    fly_step(b, towards, far_target, LIM, 10)  # 2 m apart, closing at up to 2 m/s: they meet
    for _ in range(3):  # and stay in contact, stopped: still one contact
        fly_step(b, stop, far_target, LIM, 10)
    assert b.robot_contacts[0] == 1 and b.rr_touch[0, 0, 1]
    for _ in range(3):
        fly_step(b, -towards, far_target, LIM, 10)
    assert not b.rr_touch[0, 0, 1] and b.robot_contacts[0] == 1
    for _ in range(3):
        fly_step(b, towards, far_target, LIM, 10)
    assert b.robot_contacts[0] == 2 and b.target_contacts[0] == 0


@KERNELS
def test_the_fence_stops_a_vehicle_and_vmax_holds(fly_step: FlyStep) -> None:
    b = _bodies(np.array([[[50.0, 98.0]]]), 1)
    for _ in range(5):
        fly_step(b, np.array([[[30.0, 30.0]]]), np.array([[[10.0, 10.0]]]), LIM, 10)
        assert np.hypot(*b.vel[0, 0]) <= LIM.vmax
    assert b.pos[0, 0, 1] == LIM.hi_y and b.vel[0, 0, 1] == 0.0 and b.vel[0, 0, 0] > 0.0


@KERNELS
def test_fast_pairs_are_checked_at_every_segment_they_can_touch(fly_step: FlyStep) -> None:
    """fly_step checks a pair only where it can touch (its distance less what the two can close since
    it was last checked). Head-on at full speed and faster (a vehicle may start above Vmax) from
    every distance up to the step's reach, and grazes that touch for a single segment, against the
    reference that checks every pair at every segment."""
    e_n = 48
    d0 = np.linspace(1.05, 12.0, e_n)  # apart along x; the last ones beyond the step's reach
    off = np.tile([0.0, 0.6, 0.95, 0.99], e_n // 4)  # across: 0.99 m grazes (contact below 1 m)
    pos = np.zeros((e_n, 3, 2))
    pos[:, 0] = np.stack([50.0 - d0 / 2, 50.0 + off / 2], axis=1)
    pos[:, 1] = np.stack([50.0 + d0 / 2, 50.0 - off / 2], axis=1)
    pos[:, 2] = [20.0, 20.0]
    speed = np.where(np.arange(e_n) % 3 == 0, 7.0, 5.0)  # faster than Vmax in a third of them
    fast, slow = _bodies(pos, 1), _bodies(pos, 1)
    for b in (fast, slow):
        b.vel[:, 0, 0], b.vel[:, 1, 0] = speed, -speed
        b.vel[:, 2, 0] = speed  # and one flying at a target
    targets = np.tile(np.array([[20.0, 20.0]]), (e_n, 1, 1))
    targets[:, 0, 0] += np.linspace(1.6, 9.0, e_n)
    cmd = np.zeros((e_n, 3, 2))
    cmd[:, 0, 0], cmd[:, 1, 0], cmd[:, 2, 0] = 5.0, -5.0, 5.0
    lim = LIM._replace(amax=0.5)  # they keep their speed through the step
    fly_step(fast, cmd, targets, lim, 10)
    _reference(slow, cmd, targets, lim, 10)
    for a, b in zip(fast, slow, strict=True):
        assert np.array_equal(a, b) and np.array_equal(np.signbit(a), np.signbit(b))
    # some met within the step, some did not (the test's range of distances spans the reach)
    assert 0 < (fast.robot_contacts > 0).sum() < e_n and 0 < (fast.target_contacts > 0).sum() < e_n


@KERNELS
def test_a_vehicle_outside_the_fence_is_checked_against_every_body(fly_step: FlyStep) -> None:
    """A vehicle placed outside the fence (a vehicle host may) is moved onto it by the fence in one
    segment, further than it flies: every pair is then checked at every segment, as the reference does."""
    pos = np.array([[[-20.0, 50.0], [0.5, 50.3], [30.0, -20.0]]])
    targets = np.array([[[30.5, 1.2]]])  # the third vehicle lands on the fence beside it
    fast, slow = _bodies(pos, 1), _bodies(pos, 1)
    fly_step(fast, np.zeros((1, 3, 2)), targets, LIM, 10)
    _reference(slow, np.zeros((1, 3, 2)), targets, LIM, 10)
    for a, b in zip(fast, slow, strict=True):
        assert np.array_equal(a, b) and np.array_equal(np.signbit(a), np.signbit(b))
    assert fast.robot_contacts[0] == 1 and fast.target_contacts[0] == 1


@KERNELS
def test_a_robot_flying_over_one_parked_on_the_ground_does_not_touch_it_and_every_other_pair_does(
    fly_step: FlyStep,
) -> None:
    """A launch's vehicles have altitudes: one flying at 10 m over one parked (on the ground, disarmed:
    its robot not yet started) is no contact; one lower than two radii over it, or over one that is not
    parked (armed, climbing), is; a NaN altitude is; and a target is one whatever the altitude."""
    pos = np.array([[[40.0, 50.0], [46.0, 50.0], [43.0, 50.0]]])  # the first two fly over the third
    target = np.array([[[43.0, 50.0]]])  # under the still one
    cmd = np.array([[[5.0, 0.0], [-5.0, 0.0], [0.0, 0.0]]])
    cases = (  # altitudes, the third parked, robot contacts: pairs (0, 1), (0, 2), (1, 2)
        ([10.0, 10.0, 0.0], True, 1),
        ([10.0, 1.0, 0.0], True, 1),  # exactly two radii over it: no contact
        ([10.0, 0.99, 0.0], True, 2),
        ([10.0, math.nan, 0.0], True, 2),
        ([10.0, 10.0, 0.0], False, 3),
        ([10.0, 10.0, 5.0], False, 3),  # climbing under them: counted, as in the plane
    )
    for alt, parked, robot_contacts in cases:
        b = _bodies(pos, 1)
        b.alt[0] = alt
        b.parked[0, 2] = parked
        b.vel[0] = cmd[0]
        for _ in range(2):
            fly_step(b, cmd, target, LIM, 10)
        assert b.robot_contacts[0] == robot_contacts, (alt, parked)
        assert b.target_contacts[0] == 3, alt  # each of them over the target, in the plane


@pytest.mark.parametrize(("e_n", "n", "segments"), [(1, 100, 1), (1, 12, 1), (4, 8, 10)])
def test_the_numpy_flight_is_the_compiled_flight_bit_for_bit_with_parked_robots_and_altitudes(
    e_n: int, n: int, segments: int
) -> None:
    """Crowded worlds (a vehicle host's: one world, one segment a tick; and the batch engine's shape),
    with robots parked under others, NaN altitudes, setpoints beyond Vmax and bad ones, vehicles
    placed outside the fence: the two kernels agree on every array after every step, contacts too."""
    g = np.random.default_rng(11)
    side = 3.0 * math.sqrt(n)  # dense enough that many pairs touch
    pos = g.uniform(-2.0, side + 2.0, (e_n, n, 2))
    m = 3
    targets = g.uniform(0.0, side, (e_n, m, 2))
    lim = LIM._replace(hi_x=side - 0.5, hi_y=side - 0.5)
    numba_b, numpy_b = _bodies(pos, m), _bodies(pos, m)
    for b in (numba_b, numpy_b):
        b.vel[:] = np.random.default_rng(1).normal(0.0, 3.0, pos.shape)
    for step in range(60):
        alt = g.choice([0.0, 0.5, 1.0, 10.0, math.nan], (e_n, n))
        parked = g.random((e_n, n)) < 0.3
        cmd = g.normal(0.0, 5.0, pos.shape)
        cmd[g.random((e_n, n)) < 0.05, 0] = np.nan
        for b in (numba_b, numpy_b):
            b.alt[:], b.parked[:] = alt, parked
        kinematics.fly_step(numba_b, cmd, targets, lim, segments)
        flight_numpy.fly_step(numpy_b, cmd, targets, lim, segments)
        for name, a, b in zip(Bodies._fields, numba_b, numpy_b, strict=True):
            assert np.array_equal(a, b, equal_nan=True) and np.array_equal(np.signbit(a), np.signbit(b)), (step, name)
    assert numba_b.robot_contacts.min() > 0 and numba_b.target_contacts.min() > 0  # the counts were exercised


@KERNELS
def test_bodies_exactly_the_sum_of_their_radii_apart_do_not_touch(fly_step: FlyStep) -> None:
    """Contact is closer than the sum of the radii (kinematics' docstring): at exactly that distance,
    robots 1 m apart and a robot 1.5 m from a target, at rest, count nothing; a hair closer, they do."""
    for gap, touching in ((1.0, False), (1.0 - 2.0**-20, True)):
        pos = np.array([[[10.0, 10.0], [10.0 + gap, 10.0]]])
        b = _bodies(pos, 1)
        fly_step(b, np.zeros((1, 2, 2)), np.array([[[10.0, 10.0 + 0.5 + gap]]]), LIM, 1)
        assert b.robot_contacts[0] == touching and b.target_contacts[0] == touching, gap


@KERNELS
def test_pairs_exactly_the_steps_reach_apart_are_checked(fly_step: FlyStep) -> None:
    """Bodies exactly a step's reach apart, flying head-on (two robots; a robot at a target), close a
    few ulps more than their speed allows through rounding and touch at the step's end: the compiled
    kernel's pre-filter counts them as the reference does (without its margin it dropped them: found in
    review, 476 of 3,000 such ties)."""
    lim = LIM._replace(dt=0.05 / 3, amax=10.0, hi_x=299.5, hi_y=299.5)
    pos = np.array([[[188.03776884495826, 178.84629721808236], [189.5377688449583, 178.84629721808236]],
                    [[228.09206750629036, 120.83554046378886], [20.0, 20.0]]])  # fmt: skip
    vel = np.array([[[5.0, 0.0], [-5.0, 0.0]], [[5.0, 0.0], [0.0, 0.0]]])
    targets = np.array([[[100.0, 100.0]], [[229.84206750629036, 120.83554046378886]]])
    b, ref = _bodies(pos, 1), _bodies(pos, 1)
    b.vel[:], ref.vel[:] = vel, vel
    fly_step(b, vel.copy(), targets, lim, 3)
    _reference(ref, vel.copy(), targets, lim, 3)
    assert list(ref.robot_contacts) == [1, 0] and list(ref.target_contacts) == [0, 1]  # the ties touch
    for a, r in zip(b, ref, strict=True):
        assert np.array_equal(a, r)


def test_the_numpy_flight_takes_at_least_one_segment_and_leaves_the_lower_touch_slots_alone() -> None:
    """The twin keeps only the slots i < j of the pairs' touch matrix, as the compiled kernel does, and
    a step of no segments is refused rather than flown as nothing."""
    b = _bodies(np.array([[[10.0, 10.0], [10.5, 10.0]]]), 1)
    b.rr_touch[0, 1, 0] = True  # not a slot either kernel keeps: left as it was
    flight_numpy.fly_step(b, np.zeros((1, 2, 2)), np.array([[[50.0, 50.0]]]), LIM, 1)
    assert b.rr_touch[0, 0, 1] and b.rr_touch[0, 1, 0] and b.robot_contacts[0] == 1
    with pytest.raises(ValueError, match="at least one segment"):
        flight_numpy.fly_step(b, np.zeros((1, 2, 2)), np.array([[[50.0, 50.0]]]), LIM, 0)
