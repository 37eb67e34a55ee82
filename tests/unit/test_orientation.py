"""Eq. 7-10 and §4.3 against hand-worked cases."""

import numpy as np

from swarmctl.core.orientation import (
    choose_intersection,
    circle_intersections,
    history_estimate,
    three_robot_estimate,
)
from swarmctl.core.signal import distance_from_intensity


def test_eq7_recovers_the_distance_from_a_noise_free_reading():
    assert distance_from_intensity(1000.0, np.array([1000.0 / 50.0**2]))[0] == 50.0
    assert np.isinf(distance_from_intensity(1000.0, np.array([-0.01]))[0])


def test_eq8_two_circles_5_5_with_centres_8_apart_meet_at_4_plus_minus_3():
    s1, s2, ok = circle_intersections(np.array([0.0, 0.0]), np.array(5.0), np.array([8.0, 0.0]), np.array(5.0))
    assert ok
    np.testing.assert_allclose(sorted([tuple(s1), tuple(s2)]), [(4.0, -3.0), (4.0, 3.0)], atol=1e-12)


def test_eq8_circles_that_miss_fall_back_to_the_best_point_on_the_line_of_centres():
    s1, s2, ok = circle_intersections(np.array([0.0, 0.0]), np.array(3.0), np.array([10.0, 0.0]), np.array(5.0))
    assert ok
    np.testing.assert_allclose(s1, s2)
    assert abs(s1[1]) < 1e-12 and 3.0 <= s1[0] <= 5.0


def test_eq10_the_third_robot_picks_the_intersection_it_agrees_with():
    s1, s2 = np.array([4.0, 3.0]), np.array([4.0, -3.0])
    p3 = np.array([4.0, 40.0])  # 37 m from s1, 43 m from s2
    np.testing.assert_allclose(choose_intersection(s1, s2, p3, np.array(37.5), 10.0), s1)
    np.testing.assert_allclose(choose_intersection(s1, s2, p3, np.array(42.0), 10.0), s2)


def test_eq10_both_far_points_within_h_is_ambiguous_and_gives_no_estimate():
    s1, s2 = np.array([0.0, 30.0]), np.array([0.0, -30.0])
    p3 = np.array([100.0, 0.0])  # equidistant from both
    assert np.isnan(choose_intersection(s1, s2, p3, np.array(104.4), 10.0)).all()


def test_three_robots_with_exact_ranges_locate_the_source():
    src = np.array([130.0, 170.0])
    p = np.array([[0.0, 0.0], [60.0, 10.0], [20.0, 90.0]])
    d = np.linalg.norm(p - src, axis=1)
    np.testing.assert_allclose(three_robot_estimate(p, d, 10.0), src, atol=1e-9)


def _arc(n, radius=30.0, span=np.pi):
    a = np.linspace(0, span, n)
    return np.stack([200 + radius * np.cos(a), 200 + radius * np.sin(a)], axis=1)


def test_single_robot_history_from_scattered_positions_locates_the_source():
    src = np.array([260.0, 150.0])
    pos = _arc(12)
    inten = 1000.0 / np.sum((pos - src) ** 2, axis=1)
    var = np.full(12, 1e-6)
    est = history_estimate(pos, inten, var, np.ones(12, bool), power=1000.0, max_sigma_m=10.0, max_range_m=250.0)
    np.testing.assert_allclose(est, src, atol=1e-6)


def test_single_robot_history_on_a_straight_track_refuses_to_guess():
    src = np.array([260.0, 150.0])
    pos = np.stack([np.linspace(100, 160, 12), np.full(12, 100.0)], axis=1)
    inten = 1000.0 / np.sum((pos - src) ** 2, axis=1)
    est = history_estimate(
        pos, inten, np.full(12, 1e-6), np.ones(12, bool), power=1000.0, max_sigma_m=10.0, max_range_m=250.0
    )
    assert np.isnan(est).all()


def test_single_robot_history_with_noisy_weak_readings_is_gated_out():
    src = np.array([400.0, 200.0])  # ~200 m away: ranges ~20 % uncertain at this noise
    pos = _arc(12, radius=10.0)
    inten = 1000.0 / np.sum((pos - src) ** 2, axis=1)
    est = history_estimate(
        pos, inten, np.full(12, 0.005**2), np.ones(12, bool), power=1000.0, max_sigma_m=10.0, max_range_m=250.0
    )
    assert np.isnan(est).all()


def test_fewer_than_three_readings_give_no_estimate():
    pos = _arc(12)
    valid = np.zeros(12, bool)
    valid[:2] = True
    est = history_estimate(
        pos, np.full(12, 0.1), np.full(12, 1e-6), valid, power=1000.0, max_sigma_m=10.0, max_range_m=250.0
    )
    assert np.isnan(est).all()


def test_a_single_robot_estimate_farther_than_rmax_from_its_readings_is_impossible_and_dropped():
    src = np.array([260.0, 150.0])
    pos = _arc(12)
    inten = 1000.0 / np.sum((pos - src) ** 2, axis=1)
    est = history_estimate(
        pos, inten, np.full(12, 1e-6), np.ones(12, bool), power=1000.0, max_sigma_m=10.0, max_range_m=50.0
    )
    assert np.isnan(est).all()  # the source is ~80 m away but "Rmax" is 50 m
