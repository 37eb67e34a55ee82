"""Guaranteed separation (swarmctl.core.separation and the separate stage) and negative information."""

import numpy as np

from swarmctl.config import scenario
from swarmctl.core.controller import decide
from swarmctl.core.negative import ruled_out
from swarmctl.core.separation import braking_m, displacement, peak_closing
from swarmctl.core.stages.hear import hear
from swarmctl.core.stages.separate import separate
from swarmctl.core.state import Observation, SearchMode, initial_state
from tests.helpers import inbox

CFG = scenario(robots=2, targets=((900.0, 900.0),), noise_sigma=0.0).robot_config()
A, DT = CFG.mission.max_accel_mps2, CFG.mission.step_s


def _fly(v0, c, steps=200):
    """The vehicles' own model (kinematics.fly_step): velocity ramps at <= a towards the setpoint."""
    v, x, xs = np.array(v0, float), np.zeros(2), []
    dt = DT / steps
    for _ in range(steps):
        d = np.array(c, float) - v
        n = np.linalg.norm(d)
        if n > A * dt:
            d *= A * dt / n
        v = v + d
        x = x + v * dt
        xs.append(x.copy())
    return np.array(xs)


def test_displacement_and_peak_closing_match_the_vehicle_model():
    u = np.array([1.0, 0.0])
    for v0, c in [((5, 0), (-5, 0)), ((0, 0), (5, 0)), ((3, 4), (0, -5)), ((-2, 1), (4, 3)), ((5, 0), (5, 0))]:
        xs = _fly(v0, c)
        got = displacement(np.array([v0], float), np.array([c], float), A, DT)[0]
        np.testing.assert_allclose(got, xs[-1], atol=0.05)
        peak = peak_closing(np.array([v0], float), np.array([c], float), u[None], A, DT)[0]
        assert abs(peak - max(0.0, (xs @ u).max())) < 0.05


def _pair(gap_m: float, v0: float):
    """Robot 0 at the origin flying +x at v0 towards robot 1, which is `gap_m` ahead and still."""
    st = initial_state(np.array([0]), np.array([1]), np.array([[100.0, 100.0]]), np.array([[v0, 0.0]]), 1, 12)
    st.vel_mps[:] = [v0, 0.0]
    box = inbox([[100.0 + gap_m, 100.0]])
    return st, box


def test_a_robot_never_closes_more_than_its_share_of_the_gap():
    # desired: straight at the other robot at Vmax, from a few gaps and speeds
    d_min = 2 * CFG.mission.robot_radius_m + CFG.model.separation_margin_m
    g = CFG.model.separation_gamma
    for gap in (2.5, 4.0, 8.0, 15.0, 30.0):
        for v0 in (0.0, 2.5, 5.0):
            st, box = _pair(gap, v0)
            st.vel_mps[:] = [v0, 0.0]
            dec = decide(CFG, st, np.array([[100.0, 100.0]]), np.full((1, 1), np.nan), box, 0)
            c = dec.command_mps
            h = gap - d_min
            peak = peak_closing(st.vel_mps, c, np.array([[1.0, 0.0]]), A, DT)[0]
            if h > 0 and braking_m(st.vel_mps, A)[0] <= g * h / 2:  # the invariant holds: the rules can be met
                assert peak <= g * h / 2 + 1e-9, (gap, v0, c)
                assert braking_m(c, A)[0] <= g * (1 - g) * h / 2 + 1e-9
    # far apart: the setpoint is left alone
    st, box = _pair(200.0, 5.0)
    dec = decide(CFG, st, np.array([[100.0, 100.0]]), np.full((1, 1), np.nan), box, 0)
    assert np.linalg.norm(dec.command_mps) > 4.9


def _separate(desired, v0, pos, readings, box, prev_pos, prev_range):
    obs = Observation(np.array([pos], float), np.array([readings], float), 5)
    hood = hear(CFG, obs, box)
    return separate(CFG, np.array([desired], float), np.array([v0], float), hood, obs,
                    prev_pos_m=np.array([prev_pos], float), prev_range_m=np.array([prev_range], float))  # fmt: skip


def test_a_robot_flying_at_a_target_it_can_only_range_stops_short_of_it():
    # At 12 m from a target 1 m in radius, flying straight at it at Vmax and told to keep going.
    keep = CFG.mission.robot_radius_m + CFG.mission.target_radius_m
    p, target = np.array([100.0, 100.0]), np.array([112.0, 100.0])
    prev, v0 = p - [5.0, 0.0], np.array([5.0, 0.0])
    for _ in range(6):
        d_now, d_prev = np.linalg.norm(target - p), np.linalg.norm(target - prev)
        sep = _separate([5.0, 0.0], v0, p, [CFG.mission.signal_power / d_now**2], inbox([]), prev, [d_prev])
        c = sep.command_mps[0]
        moved = displacement(v0[None], sep.command_mps, A, DT)[0]
        assert np.linalg.norm(target - (p + moved)) - braking_m(sep.command_mps, A)[0] > keep, (p, c)
        prev, p, v0 = p, p + moved, c
    assert np.linalg.norm(target - p) > keep


def test_a_robot_that_hears_nobody_still_keeps_clear_of_a_target():
    # Regression: the slide candidate needs a nearest neighbour; with none it must not fail.
    sep = _separate([5.0, 0.0], [5.0, 0.0], [100.0, 100.0], [CFG.mission.signal_power / 6.0**2], inbox([]),
                    [95.0, 100.0], [11.0])  # fmt: skip
    assert np.all(np.isfinite(sep.command_mps))


def test_the_announced_next_position_stays_inside_the_fence():
    w = CFG.mission.area_width_m
    sep = _separate([0.0, 0.0], [5.0, 0.0], [w - 1.0, 500.0], [np.nan], inbox([]), [w - 6.0, 500.0], [np.nan])
    assert sep.pos_next_m[0, 0] <= w - CFG.mission.robot_radius_m


def test_negative_information_rules_out_an_estimate_inside_a_silent_robots_disc():
    est = np.array([[500.0, 500.0], [500.0, 500.0]])
    observers = np.array([[[560.0, 500.0]], [[700.0, 500.0]]])  # 60 m and 200 m away, Rmax 100
    silent = np.array([[True], [True]])
    assert ruled_out(est, observers, silent, 90.0).tolist() == [True, False]
    assert not ruled_out(est, observers, ~silent, 90.0).any()


def test_a_planted_mirror_estimate_is_dropped_when_a_neighbour_reads_nothing_there():
    # The robot detects the target and holds an estimate at the mirror point of its track; a
    # neighbour 40 m from that point reads nothing on the frequency: the estimate must go.
    st = initial_state(np.array([0]), np.array([1]), np.array([[400.0, 400.0]]), np.zeros((1, 2)), 1, 12)
    st.mode[:] = SearchMode.SEARCH
    st.target[:] = 0
    mirror = np.array([400.0, 330.0])
    st.estimate_m[0, 0] = mirror
    st.estimate_step[:] = 0
    reading = np.array([[CFG.mission.signal_power / 70.0**2]])  # 70 m from the true source and the mirror
    silent = inbox([[430.0, 300.0]], intensities=[[np.nan]])
    dec = decide(CFG, st, np.array([[400.0, 400.0]]), reading, silent, 1)
    assert np.isnan(dec.state.estimate_m[0, 0]).all()
    # the same neighbour reading something: nothing rules the estimate out
    heard = inbox([[430.0, 300.0]], intensities=[[0.2]])
    st.estimate_m[0, 0] = mirror
    dec = decide(CFG, st, np.array([[400.0, 400.0]]), reading, heard, 1)
    np.testing.assert_allclose(dec.state.estimate_m[0, 0], mirror)


def test_a_heard_estimate_is_not_followed_when_a_silent_neighbour_rules_it_out():
    # The robot detects its target but has no estimate; a neighbour gossips one at E. A second
    # neighbour 40 m from E reads nothing there: AO-PSO must not adopt E.
    st = initial_state(np.array([0]), np.array([1]), np.array([[400.0, 400.0]]), np.zeros((1, 2)), 1, 12)
    st.mode[:] = SearchMode.SEARCH
    st.target[:] = 0
    e = [400.0, 330.0]
    reading = np.array([[CFG.mission.signal_power / 70.0**2]])
    cfg = scenario(robots=3, targets=((900.0, 900.0),), noise_sigma=0.0, search="ao-pso").robot_config()

    def adopted(silent_i):
        box = inbox([[420.0, 420.0], [430.0, 300.0]], modes=[SearchMode.SEARCH] * 2, targets=[0, 0],
                    intensities=[[0.3], [silent_i]], estimates=[[e], [[np.nan, np.nan]]])  # fmt: skip
        return decide(cfg, st.copy(), np.array([[400.0, 400.0]]), reading, box, 1).state.estimate_m[0, 0]

    assert np.isnan(adopted(np.nan)).all()
    np.testing.assert_allclose(adopted(0.3), e)
