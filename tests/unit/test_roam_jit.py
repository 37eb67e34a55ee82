"""The compiled spiral roaming (swarmctl.core.roam_jit) gives the numpy code's carrots, centres and
phases bit for bit: APF and plain spirals, both readings of Eq. 6, fixed and random start angles,
robots that start roaming this step, spirals running out of the area (the skip, the restart) and
crowds inside the APF rings."""

from types import SimpleNamespace

import numpy as np
import pytest

import swarmctl.core.roam_jit as roam_jit
from swarmctl.config import scenario
from swarmctl.core.stages.hear import Neighbourhood
from swarmctl.core.stages.steer import _roam
from swarmctl.core.state import Inbox, SearchMode
from tests.helpers import count_calls

pytestmark = pytest.mark.unit


@pytest.mark.parametrize("k", [0, 3, 8, 20])
@pytest.mark.parametrize("roaming", ["apf-spiral", "spiral"])
@pytest.mark.parametrize("eq6", ["centre", "velocity"])
@pytest.mark.parametrize("heading", ["fixed", "random"])
def test_compiled_roaming_is_numpys_bit_for_bit(roaming, eq6, heading, k, monkeypatch):
    calls = count_calls(monkeypatch, roam_jit, "roam_rows")
    sc = scenario(robots=2, roaming=roaming, apf_eq6=eq6, spiral_heading=heading, area_width_m=400.0,
                  area_height_m=300.0)  # fmt: skip
    cfg = sc.robot_config()
    rng = np.random.default_rng(7)
    b = 1200
    w, h = cfg.mission.area_m
    restarted = skipped = field = 0
    for _ in range(3):
        pos = rng.uniform(0.0, 1.0, (b, 2)) * (w, h)
        pos[: b // 5] = rng.choice([0.5, w - 0.5], (b // 5, 2))  # corners: the spiral leaves the area
        nb = pos[:, None, :] + rng.normal(0.0, 2.0 * cfg.model.apf_r1_m, (b, k, 2))
        nb[rng.random((b, k)) < 0.03] = np.nan  # slots that hold nothing
        delta = pos[:, None, :] - nb
        dist = np.where(rng.random((b, k)) < 0.8, np.hypot(delta[..., 0], delta[..., 1]), np.inf)
        dist = np.where(np.isnan(dist), np.inf, dist)
        field += int((dist < cfg.model.apf_r1_m).any(axis=1).sum())
        st = SimpleNamespace(
            seed=np.full(b, 3, np.int64),
            robot_id=np.arange(b, dtype=np.int64),
            mode=rng.choice([int(x) for x in SearchMode], b, p=[0.7, 0.2, 0.05, 0.05]),
            spiral_center_m=np.where(rng.random((b, 2)) < 0.02, -0.0, pos + rng.normal(0.0, 30.0, (b, 2))),
            spiral_phi=rng.choice([0.0, 1.0, 7.5, 60.0, 400.0], b),  # 400: beyond the diagonal
            plan=np.zeros((b, 0)), plan_n=np.zeros(b, np.int64), plan_sector_rad=np.zeros(b),
            plan_reach_m=np.zeros(b), plan_ring=np.zeros(b, np.int64), plan_idx=np.zeros(b, np.int64),
            goal_m=np.zeros((b, 2)), swept=np.zeros((b, 0), np.uint8),
        )  # fmt: skip
        mode = rng.choice([int(x) for x in SearchMode], b, p=[0.8, 0.1, 0.05, 0.05])
        hood = Neighbourhood(Inbox(valid=np.isfinite(dist), msg=None), delta, dist)  # type: ignore[arg-type]
        want = _roam(cfg, st, mode, pos, hood, False)
        got = _roam(cfg, st, mode, pos, hood, True)
        for name in ("command_mps", "spiral_center_m", "spiral_phi"):
            a, g = getattr(want, name), getattr(got, name)
            assert np.array_equal(a, g, equal_nan=True), name
            assert np.array_equal(np.signbit(a), np.signbit(g)), name
        roaming_now = mode == SearchMode.ROAMING
        restarted += int((roaming_now & (want.spiral_phi == 0.0)).sum())
        skipped += int((roaming_now & (want.spiral_phi > st.spiral_phi + 0.5)).sum())
    assert len(calls) == 3
    assert restarted and skipped, "no spiral restarted or skipped outside arcs"
    assert k == 0 or field, "no neighbour inside the APF rings"
