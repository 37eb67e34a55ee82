"""The compiled avoid stage (swarmctl.core.avoid_jit) gives the numpy code's setpoints bit for bit:
crowds inside the avoidance range, robots in every mode, neighbours heard and not, speeds above Vmax
for the clamp, the fence, and NaN and infinite neighbour records."""

from types import SimpleNamespace

import numpy as np
import pytest

import swarmctl.core.avoid_jit as avoid_jit
from swarmctl.config import scenario
from swarmctl.core.stages.avoid import avoid
from swarmctl.core.stages.hear import Neighbourhood
from swarmctl.core.state import Inbox, Observation, SearchMode
from tests.helpers import count_calls

pytestmark = pytest.mark.unit

CFG = scenario(robots=2, area_width_m=300.0, area_height_m=300.0).robot_config()


@pytest.mark.parametrize(
    ("k", "crowd_m", "odd"), [(0, 10.0, False), (3, 6.0, False), (20, 15.0, False), (20, 8.0, True)]
)
def test_compiled_avoidance_is_numpys_bit_for_bit(k, crowd_m, odd, monkeypatch):
    calls = count_calls(monkeypatch, avoid_jit, "avoid_rows")
    rng = np.random.default_rng(k)
    b, vmax = 1500, CFG.mission.vmax_mps
    pushed = clamped = fenced = 0
    for _ in range(3):
        pos = rng.uniform(0.0, crowd_m, (b, 2))
        pos[: b // 10, 1] = CFG.mission.robot_radius_m  # on the fence
        nb_pos = pos[:, None, :] + rng.normal(0.0, crowd_m / 4, (b, k, 2))
        nb_vel = rng.normal(0.0, vmax / 2, (b, k, 2))
        heard = rng.random((b, k)) < 0.8
        if odd:
            nb_pos[rng.random((b, k)) < 0.05] = np.nan
            nb_vel[rng.random((b, k)) < 0.02] = np.inf
        dist = np.where(heard, np.hypot(*(pos[:, None, :] - nb_pos).transpose(2, 0, 1)), np.inf)
        dist = np.where(np.isnan(dist), np.inf, dist)
        msg = SimpleNamespace(pos_m=nb_pos, vel_mps=nb_vel)
        hood = Neighbourhood(Inbox(valid=heard, msg=msg), pos[:, None, :] - nb_pos, dist)  # type: ignore[arg-type]
        command = rng.uniform(-2 * vmax, 2 * vmax, (b, 2))  # some beyond Vmax: the clamp
        command[rng.random((b, 2)) < 0.05] = -0.0
        mode = rng.choice([int(x) for x in SearchMode], b)
        obs = Observation(pos, np.full((b, 1), np.nan), 5)
        with np.errstate(invalid="ignore", over="ignore"):
            want = avoid(CFG, command, mode, hood, obs)
            got = avoid(CFG, command, mode, hood, obs, compiled=True)
        assert np.array_equal(got, want, equal_nan=True)
        assert np.array_equal(np.signbit(got), np.signbit(want))
        pred = nb_pos + nb_vel * CFG.mission.step_s  # where the kernel measures the push from
        near = heard & (np.hypot(*(pos[:, None, :] - pred).transpose(2, 0, 1)) < CFG.model.avoid_range_m)
        pushed += int(near.any(axis=1).sum())
        clamped += int((np.abs(np.hypot(want[:, 0], want[:, 1]) - vmax) < 1e-9).sum())
        fenced += int((np.abs(pos + want * CFG.mission.step_s - CFG.mission.robot_radius_m) < 1e-9).any(axis=1).sum())
    assert len(calls) == 3
    assert k == 0 or pushed, "nobody was within the avoidance range"
    assert clamped and fenced, "neither the Vmax clamp nor the fence bound"


def test_pairs_at_the_edge_of_the_avoidance_range_are_numpys():
    """The kernel decides by the squares that a neighbour is out of range, falling back to its length
    within rounding of the range: neighbours just inside it, one rounding either side of it and
    exactly at it, in every direction, against numpy."""
    rng = np.random.default_rng(9)
    b, reach = 400, CFG.model.avoid_range_m
    pos = rng.uniform(100.0, 200.0, (b, 2))
    ang = rng.uniform(0.0, 2 * np.pi, b)
    radii = np.array([reach * (1 - 2e-4), np.nextafter(reach, 0.0), reach, np.nextafter(reach, np.inf), reach * 1.01])
    nb_pos = np.empty((b, radii.size, 2))
    nb_pos[:, :, 0] = pos[:, None, 0] + radii[None, :] * np.cos(ang)[:, None]
    nb_pos[:, :, 1] = pos[:, None, 1] + radii[None, :] * np.sin(ang)[:, None]
    nb_pos[: b // 4, 1:4, 1] = pos[: b // 4, None, 1]  # along an axis: the exact radii, not rounded by a sine
    nb_pos[: b // 4, 1:4, 0] = pos[: b // 4, None, 0] + radii[1:4]
    heard = np.ones((b, radii.size), bool)
    dist = np.hypot(*(pos[:, None, :] - nb_pos).transpose(2, 0, 1))
    msg = SimpleNamespace(pos_m=nb_pos, vel_mps=np.zeros_like(nb_pos))  # they stay where they are
    hood = Neighbourhood(Inbox(valid=heard, msg=msg), pos[:, None, :] - nb_pos, dist)  # type: ignore[arg-type]
    obs = Observation(pos, np.full((b, 1), np.nan), 5)
    command = np.zeros((b, 2))
    mode = np.full(b, int(SearchMode.ROAMING))
    want = avoid(CFG, command, mode, hood, obs)
    got = avoid(CFG, command, mode, hood, obs, compiled=True)
    assert np.array_equal(got, want) and np.array_equal(np.signbit(got), np.signbit(want))
    assert (np.hypot(want[:, 0], want[:, 1]) > 0).all()  # the neighbours just inside do push
