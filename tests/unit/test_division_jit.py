"""The compiled divide stage (swarmctl.core.division_jit) decides as the numpy code does, exactly.

Built inputs reach every transition of the mode machine: joins with and without room, exits, the
punishment, displacement by the ranking (ties in intensity broken by id), gossip and own captures,
the end of the search, and -0.0, NaN and tied stimuli. Whole batch episodes are compared in
tests/unit/test_separation_jit.py (the engine runs every kernel at once).
"""

from types import SimpleNamespace

import numpy as np
import pytest

import swarmctl.core.division_jit as division_jit
from swarmctl.config import scenario
from swarmctl.core.stages.divide import divide
from swarmctl.core.stages.hear import Neighbourhood
from swarmctl.core.state import NO_TARGET, Inbox, Observation, SearchMode
from tests.helpers import count_calls

pytestmark = pytest.mark.unit


def _case(rng: np.random.Generator, cfg, b: int, k: int, step: int):
    m = cfg.n_targets
    mission, model = cfg.mission, cfg.model
    mode = rng.choice([int(x) for x in SearchMode], b, p=[0.45, 0.4, 0.1, 0.05])
    target = np.where(mode == SearchMode.SEARCH, rng.integers(0, m, b), NO_TARGET)
    target = np.where(mode == SearchMode.CAPTURE, rng.integers(0, m, b), target)
    levels = np.array([np.nan, -np.inf, np.inf, -0.0, 0.0, 0.5, 1.0, 2.0]) * mission.detect_threshold  # ties
    own = rng.choice(levels, (b, m))
    nb_i = rng.choice(levels, (b, k, m))
    st = SimpleNamespace(
        seed=np.full(b, 7, np.int64),
        robot_id=rng.integers(0, 40, b),
        mode=mode,
        target=target,
        captured=rng.random((b, m)) < 0.15,
        punished_until=step + rng.integers(-3, 3, (b, m)),
    )
    per = SimpleNamespace(own_i=own, last_improve_step=step - rng.integers(0, 2 * model.exit_patience_steps, (b, m)))
    msg = SimpleNamespace(
        captured=rng.random((b, k, m)) < 0.03,
        intensity=nb_i,
        mode=rng.choice([int(x) for x in SearchMode], (b, k), p=[0.3, 0.6, 0.05, 0.05]),
        target=rng.integers(-1, m, (b, k)),
        robot_id=rng.integers(0, 40, (b, k)),
    )
    valid = rng.random((b, k)) < 0.8
    hood = Neighbourhood(Inbox(valid=valid, msg=msg), np.zeros((b, k, 2)), np.zeros((b, k)))  # type: ignore[arg-type]
    cap = mission.capture_intensity
    readings = np.where(rng.random((b, m)) < 0.05, cap * 1.01, rng.choice(levels, (b, m)))
    return st, per, hood, Observation(np.zeros((b, 2)), readings, step)


@pytest.mark.parametrize(("targets", "k", "alliance_max"), [(1, 0, 6), (3, 5, 2), (3, 30, 6), (12, 12, 1)])
def test_compiled_division_is_numpys(targets, k, alliance_max, monkeypatch):
    calls = count_calls(monkeypatch, division_jit, "divide_rows")
    cfg = scenario(robots=2, targets_count=targets, alliance_max=alliance_max).robot_config()
    rng = np.random.default_rng(targets * 100 + k)
    seen = {"joined": 0, "exited": 0, "displaced": 0, "captured": 0, "done": 0}
    for step in (3, 40, 41):
        st, per, hood, obs = _case(rng, cfg, 2000, k, step)
        want = divide(cfg, st, per, hood, obs)
        got = divide(cfg, st, per, hood, obs, compiled=True)
        assert np.array_equal(got.captured, want.captured)
        for name in ("mode", "target", "last_improve_step", "punished_until"):
            assert np.array_equal(getattr(got.modes, name), getattr(want.modes, name)), name
        for name in ("mode_before", "joined", "exited", "displaced", "captured_now"):
            assert np.array_equal(getattr(got.modes.events, name), getattr(want.modes.events, name)), name
        ev = want.modes.events
        for name in ("joined", "exited", "displaced"):
            seen[name] += int((getattr(ev, name) != NO_TARGET).sum())
        seen["captured"] += int(ev.captured_now.any(axis=1).sum())
        seen["done"] += int((want.modes.mode == SearchMode.DONE).sum())
    assert len(calls) == 3
    if k == 0:
        del seen["displaced"]  # nobody to be displaced by
    assert all(seen.values()), f"a transition went untested: {seen}"


def test_the_kernels_response_draws_are_numpys_for_any_seed_id_and_step():
    """The kernel draws a roaming robot's response itself (rng_jit.lane_uniform): the same as numpy's
    (B, M) draw for negative and 64-bit seeds, negative robot ids, negative and large steps, and a
    step given as a numpy integer."""
    cfg = scenario(robots=2, targets_count=3).robot_config()
    rng = np.random.default_rng(1)
    joined = 0
    for step in (-7, 5, 2**40, np.int64(3)):
        st, per, hood, obs = _case(rng, cfg, 3000, 5, int(step))
        st.seed = rng.integers(-(2**63), 2**63 - 1, 3000, dtype=np.int64)
        st.robot_id = rng.integers(-50, 50, 3000)
        obs = Observation(obs.pos_m, obs.readings, step)  # type: ignore[arg-type]
        want = divide(cfg, st, per, hood, obs)
        got = divide(cfg, st, per, hood, obs, compiled=True)
        for name in ("mode", "target", "last_improve_step", "punished_until"):
            assert np.array_equal(getattr(got.modes, name), getattr(want.modes, name)), (step, name)
        joined += int((want.modes.events.joined != NO_TARGET).sum())
    assert joined  # responses were drawn and acted on


@pytest.mark.parametrize("k", [1, 5, 17])
def test_compiled_division_is_numpys_for_robots_whose_neighbours_tell_nothing(k, monkeypatch):
    """The kernel skips the slots of a robot whose messages tell of no capture and no finite intensity
    (every robot of an episode before its first detection): where half the robots hear only such
    messages (intensities NaN or +-inf), it decides as numpy does, and some of them still join a
    search on their own reading or capture their own target; a capture heard alone is news."""
    calls = count_calls(monkeypatch, division_jit, "divide_rows")
    cfg = scenario(robots=2, targets_count=3).robot_config()
    rng = np.random.default_rng(k)
    quiet_joined = quiet_captured = 0
    for step in (3, 40):
        st, per, hood, obs = _case(rng, cfg, 2000, k, step)
        quiet = rng.random(2000) < 0.5
        msg = hood.inbox.msg
        msg.intensity[quiet] = rng.choice([np.nan, np.inf, -np.inf], (int(quiet.sum()), k, 3))
        msg.captured[quiet] = False
        # and about a fifth of those hear one capture alone (no finite intensity): news all the same
        told = quiet & (rng.random(2000) < 0.2) & hood.inbox.valid[:, 0] & ~st.captured[:, 0]
        msg.captured[told, 0, 0] = True
        want = divide(cfg, st, per, hood, obs)
        got = divide(cfg, st, per, hood, obs, compiled=True)
        assert np.array_equal(got.captured, want.captured)
        for name in ("mode", "target", "last_improve_step", "punished_until"):
            assert np.array_equal(getattr(got.modes, name), getattr(want.modes, name)), name
        for name in ("joined", "exited", "displaced", "captured_now"):
            assert np.array_equal(getattr(got.modes.events, name), getattr(want.modes.events, name)), name
        quiet_joined += int((want.modes.events.joined[quiet] != NO_TARGET).sum())
        quiet_captured += int(want.modes.events.captured_now[quiet].any(axis=1).sum())
        assert want.captured[told, 0].all() and told.sum() > 20  # the gossip was heard
    assert len(calls) == 2 and quiet_joined and quiet_captured
