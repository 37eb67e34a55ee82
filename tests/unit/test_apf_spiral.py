import math

import numpy as np
import pytest

from swarmctl.core.apf import avoidance_force, clamp_speed, pair_geometry, ring_factor, roaming_force
from swarmctl.core.spiral import advance, spiral_point

R1, R2, R3, K, GM2 = 300.0, 280.0, 180.0, 1.0, 50000.0


def _force_from_neighbour_at(distance_m: float) -> np.ndarray:
    pos = np.array([[0.0, 0.0]])
    other = np.array([[[distance_m, 0.0]]])
    delta, r = pair_geometry(pos, other, np.array([[True]]))
    return roaming_force(delta, r, gm2=GM2, r1=R1, r2=R2, r3=R3, k=K)[0]


@pytest.mark.parametrize("r, sign", [(100.0, -1), (179.0, -1), (200.0, 0), (279.0, 0), (290.0, +1), (310.0, 0)])
def test_apf_rings_repel_inside_r3_ignore_between_r3_and_r2_attract_between_r2_and_r1(r, sign):
    f = _force_from_neighbour_at(r)  # neighbour on +x: repulsion pushes to -x
    assert f[1] == 0.0
    assert np.sign(f[0]) == sign
    if sign:
        assert math.isclose(abs(f[0]), GM2 / r**2 * (K if sign > 0 else 1.0), rel_tol=1e-12)


def test_ring_factor_weights_attraction_by_k():
    np.testing.assert_array_equal(
        ring_factor(np.array([10.0, 200.0, 290.0, 400.0]), R1, R2, R3, 0.5), [1.0, 0.0, -0.5, 0.0]
    )


def test_forces_of_several_neighbours_add_up_eq5_and_invalid_slots_count_nothing():
    pos = np.array([[0.0, 0.0]])
    other = np.array([[[100.0, 0.0], [0.0, 100.0], [-100.0, 0.0]]])
    delta, r = pair_geometry(pos, other, np.array([[True, True, False]]))
    f = roaming_force(delta, r, gm2=GM2, r1=R1, r2=R2, r3=R3, k=K)[0]
    np.testing.assert_allclose(f, [-5.0, -5.0])


def test_collision_avoidance_pushes_apart_only_at_short_range():
    pos = np.array([[0.0, 0.0], [0.0, 0.0]])
    other = np.array([[[2.0, 0.0]], [[20.0, 0.0]]])
    delta, r = pair_geometry(pos, other, np.ones((2, 1), bool))
    f = avoidance_force(delta, r, 20.0, 8.0)
    np.testing.assert_allclose(f[0], [-5.0, 0.0])
    np.testing.assert_array_equal(f[1], [0.0, 0.0])


def test_speed_clamp_keeps_direction_and_caps_at_vmax():
    v = clamp_speed(np.array([[30.0, 40.0], [1.0, 1.0]]), 5.0)
    np.testing.assert_allclose(v, [[3.0, 4.0], [1.0, 1.0]])


def test_spiral_pitch_is_the_gap_between_turns_and_starts_at_pi_over_4():
    c = np.array([[0.0, 0.0]])
    p1 = spiral_point(c, np.array([2 * np.pi]), 200.0, np.pi / 4)
    p2 = spiral_point(c, np.array([4 * np.pi]), 200.0, np.pi / 4)
    assert math.isclose(np.linalg.norm(p2) - np.linalg.norm(p1), 200.0)
    assert math.isclose(math.atan2(p1[0, 1], p1[0, 0]), np.pi / 4)


def test_the_spiral_carrot_is_one_vmax_step_ahead_while_the_spiral_lies_in_the_area():
    area = (1000.0, 1000.0)
    center = np.array([[500.0, 500.0]])
    phi = np.zeros(1)
    pos = center.copy()
    for _ in range(700):  # radius ~ sqrt(700*5*200/pi) ~ 470 m < 500 m: no arc is skipped
        center, phi, carrot = advance(center, phi, pos, pitch_m=200.0, start_angle=np.pi / 4, step_m=5.0, area=area)
        assert np.linalg.norm(carrot - pos) <= 5.0 * 1.1  # chords cut the tight first turns
        pos = pos + clamp_speed(carrot - pos, 5.0)


def test_a_spiral_from_the_corner_skips_the_arcs_outside_the_area():
    area = (1000.0, 1000.0)
    center = np.array([[30.0, 40.0]])
    phi = np.zeros(1)
    pos = center.copy()
    for _ in range(1500):
        center, phi, carrot = advance(center, phi, pos, pitch_m=200.0, start_angle=np.pi / 4, step_m=5.0, area=area)
        assert ((carrot >= 0) & (carrot <= 1000)).all()
        pos = pos + clamp_speed(carrot - pos, 5.0)
    # 1500 steps cover ~1500*5*200 m^2 of quarter-annuli: the robot reaches ~ 1000 m out
    assert np.linalg.norm(pos - [30.0, 40.0]) > 600.0


def test_a_robot_following_the_spiral_at_vmax_covers_ever_wider_turns():
    area = (2000.0, 2000.0)
    center = np.array([[1000.0, 1000.0]])
    phi = np.zeros(1)
    pos = center.copy()
    radii = []
    for _ in range(800):
        center, phi, carrot = advance(center, phi, pos, pitch_m=200.0, start_angle=np.pi / 4, step_m=5.0, area=area)
        pos = pos + clamp_speed(carrot - pos, 5.0)
        radii.append(np.linalg.norm(pos - 1000.0))
    # area swept ~ pitch * path: after 800 steps (4000 m) the radius is ~ sqrt(4000*200/pi) ~ 505 m
    assert 400.0 < radii[-1] < 600.0
