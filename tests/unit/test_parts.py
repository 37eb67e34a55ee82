"""Contacts between robots of different hosts (simulated_vehicles.parts.MergedTruth), counted from the
hosts' truth samples by the rule each host's world counts by: in the plane, except a robot two radii or
more over one parked on the ground (disarmed)."""

from __future__ import annotations

from simulated_vehicles.parts import MergedTruth, PartSpec
from swarmctl.protocol.truth import TruthSample


def _sample(x: float, alt: float, armed: bool) -> TruthSample:
    return TruthSample(t_s=1.0, seq=1, pos_m=[[x, 50.0, alt]], target_distance_m=[[100.0]], sensed=[[]],
                       robot_contacts=0, target_contacts=0, modes=[4], armed=[armed])  # fmt: skip


def _cross(a: TruthSample, b: TruthSample) -> int:
    merged = MergedTruth(PartSpec(1, 2, 2), local=None, robot_radius_m=0.5, publish=None, drain=None)
    merged._cross_contacts(1, [a, b])
    return merged.cross_contacts


def test_a_robot_of_one_host_over_one_parked_on_another_does_not_touch_it_and_every_other_pair_does():
    assert _cross(_sample(50.0, 10.0, True), _sample(50.3, 0.0, False)) == 0  # over a parked one
    assert _cross(_sample(50.3, 0.0, False), _sample(50.0, 10.0, True)) == 0  # either way round
    assert _cross(_sample(50.0, 0.9, True), _sample(50.3, 0.0, False)) == 1  # less than two radii over it
    assert _cross(_sample(50.0, 10.0, True), _sample(50.3, 0.0, True)) == 1  # armed: about to climb
    assert _cross(_sample(50.0, 10.0, True), _sample(50.3, 5.0, True)) == 1  # climbing under it: in the plane
    assert _cross(_sample(50.0, 10.0, True), _sample(52.0, 10.0, True)) == 0  # apart
