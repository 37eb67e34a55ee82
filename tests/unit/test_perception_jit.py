"""The compiled perceive stage (swarmctl.core.perception_jit) gives the numpy code's perception bit for
bit: filters starting, running, reset and coasting on a silent sensor, personal bests, ring buffers
that wrap, estimates solved, kept, expired and ruled out, and NaN and infinite readings."""

import dataclasses

import numpy as np
import pytest

import swarmctl.core.perception_jit as perception_jit
from swarmctl.config import scenario
from swarmctl.core.jit_numpy import np_norm2
from swarmctl.core.stages.hear import hear
from swarmctl.core.stages.perceive import Perception, perceive
from swarmctl.core.state import Inbox, Observation, RobotState, initial_state
from tests.helpers import count_calls

pytestmark = pytest.mark.unit

_TARGETS = ((150.0, 150.0), (60.0, 230.0), (250.0, 40.0))


def _cfg(history: bool, negative: bool, noise: float):
    return scenario(
        robots=6, targets=_TARGETS, area_width_m=300.0, area_height_m=300.0, noise_sigma=noise,
        ao_history=history, negative_information=negative,
    ).robot_config()  # fmt: skip


def _same(got: Perception, want: Perception) -> None:
    for f in dataclasses.fields(Perception):
        a, b = getattr(got, f.name), getattr(want, f.name)
        assert a.shape == b.shape and a.dtype == b.dtype, f.name
        assert np.array_equal(a, b, equal_nan=True), f.name
        if a.dtype.kind == "f":
            assert np.array_equal(np.signbit(a), np.signbit(b)), f"{f.name}: signs of zeros"


def _advance(st: RobotState, per: Perception, pos: np.ndarray) -> RobotState:
    return dataclasses.replace(
        st, kf_x=per.kf_x, kf_p=per.kf_p, kf_on=per.kf_on, best_intensity=per.best_intensity,
        best_pos_m=per.best_pos_m, last_improve_step=per.last_improve_step, hist_pos_m=per.hist_pos_m,
        hist_intensity=per.hist_intensity, hist_var=per.hist_var, hist_count=per.hist_count,
        estimate_m=per.estimate_m, estimate_step=per.estimate_step, prev_pos_m=pos,
    )  # fmt: skip


@pytest.mark.parametrize(
    ("history", "negative", "noise", "silent", "odd"),
    [
        (True, True, 0.3, False, False),
        (True, True, 0.3, True, False),
        (True, False, 0.0, True, True),
        (False, True, 0.3, False, True),
    ],
)
def test_compiled_perception_is_numpys_bit_for_bit(history, negative, noise, silent, odd, monkeypatch):
    """Robots circling and crossing three sources for 60 steps, each step perceived both ways from
    the same state (the numpy result carried on), with neighbours' messages for negative information."""
    calls = count_calls(monkeypatch, perception_jit, "perceive_rows")
    ruled_calls = count_calls(monkeypatch, perception_jit, "drop_ruled_out")
    cfg = _cfg(history, negative, noise)
    rng = np.random.default_rng(7 + 2 * history + negative)
    b, k, m, power = 240, 5, len(_TARGETS), cfg.mission.signal_power
    targets = np.array(_TARGETS)
    centre = targets[rng.integers(0, m, b)] + rng.normal(0.0, 30.0, (b, 2))
    radius, phase = rng.uniform(5.0, 60.0, b), rng.uniform(0.0, 2 * np.pi, b)
    st = initial_state(np.arange(b) % 6, np.arange(b) // 6, centre, np.zeros((b, 2)), m, cfg.model.history_len)
    steps = 60
    solved = coasted = dropped = expired = 0
    for step in range(steps):
        ang = phase + 0.15 * step
        pos = centre + radius[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
        if step % 17 == 5:
            pos[: b // 8] = pos[: b // 8, :1]  # some robots hover on a line: a straight track
        d = np.hypot(*(pos[:, None, :] - targets[None]).transpose(2, 0, 1))
        readings = power / d**2 + noise * rng.standard_normal((b, m))
        readings = np.where(d <= cfg.mission.detect_range_m, readings, np.nan)
        if odd:
            readings[rng.random((b, m)) < 0.03] = rng.choice([np.inf, -np.inf, -1.0, 0.0, 1e300])
        fresh = rng.random(b) > 0.15 if silent else None
        nb_pos = pos[(np.arange(b)[:, None] + np.arange(1, k + 1)) % b]  # the next k robots
        nb_i = readings[(np.arange(b)[:, None] + np.arange(1, k + 1)) % b]
        msg = dataclasses.make_dataclass("M", ["pos_m", "pos_next_m", "intensity", "sensed"])(
            nb_pos, nb_pos, nb_i, rng.random((b, k)) > 0.1
        )
        obs = Observation(pos, readings, step, fresh)
        hood = hear(cfg, obs, Inbox(valid=rng.random((b, k)) > 0.2, msg=msg))  # type: ignore[arg-type]
        with np.errstate(all="ignore"):
            want = perceive(cfg, st, obs, hood)
            got = perceive(cfg, st, obs, hood, compiled=True)
            mine = st.copy()  # handed over (the batch engine's consume): private arrays reused
            shared = {
                f: getattr(mine, f).copy() for f in ("best_pos_m", "best_intensity", "estimate_m", "estimate_step")
            }
            handed = perceive(cfg, mine, obs, hood, compiled=True, consume=True)
        _same(got, want)
        _same(handed, want)
        assert (
            handed.hist_pos_m is mine.hist_pos_m and handed.kf_x is mine.kf_x and handed.hist_count is mine.hist_count
        )
        for f, before in shared.items():  # what a message shares is never written in place
            assert np.array_equal(getattr(mine, f), before, equal_nan=True), f
        solved += int((want.estimate_step == step).sum())
        if fresh is not None:
            coasted += int((want.kf_on & ~fresh[:, None] & st.kf_on).sum())
        had = np.isfinite(st.estimate_m[..., 0])
        gone = had & ~np.isfinite(want.estimate_m[..., 0])
        dropped += int(gone.sum())
        expired += int((gone & (step - want.estimate_step > cfg.model.ao_estimate_ttl_steps)).sum())
        st = _advance(st, want, pos)
    assert len(calls) == 2 * steps and len(ruled_calls) == (2 * steps if negative else 0)
    assert int(st.hist_count.max()) > cfg.model.history_len, "no ring buffer wrapped"
    assert not history or solved > 50, "few single-robot estimates were solved"
    assert not silent or coasted, "no filter coasted on a silent sensor"
    assert not history or dropped > expired, "no estimate was dropped as implausible or ruled out"
    assert not history or expired, "no estimate expired"


def test_the_pair_norm_is_numpys_not_hypot():
    """Plausibility compares a norm with a tolerance, so a last-bit difference seldom shows in a whole
    perception: the norm is checked on its own, on pairs where hypot would differ."""
    rng = np.random.default_rng(3)
    xy = rng.normal(0.0, 100.0, (5000, 2)) * np.exp(rng.uniform(-5.0, 5.0, (5000, 1)))
    want = np.linalg.norm(xy, axis=-1)
    got = np.array([np_norm2(x, y) for x, y in xy])
    assert np.array_equal(got, want)
    assert (np.hypot(xy[:, 0], xy[:, 1]) != want).any(), "no pair tells the two apart"
