"""The compiled particle swarm search (swarmctl.core.search_jit) gives the numpy code's velocities and
adopted estimates bit for bit. Inputs are whole batch episodes: at every step the numpy steer stage runs
and the compiled one is run beside it on copies of the same inputs, for standard PSO and AO-PSO with
each of its parts (Eq. 10, negative information, the lone detector's orbit) on and off. Homing search
stays numpy in both runtimes."""

import dataclasses

import numpy as np
import pytest

import simulated_vehicles.batch.engine as engine
import swarmctl.core.controller as controller
import swarmctl.core.search_jit as search_jit
import swarmctl.core.stages.steer as steer_module
from simulated_vehicles.batch.engine import run_episodes
from swarmctl.config import scenario
from swarmctl.core.modes import ModeUpdate
from swarmctl.core.stages.hear import Neighbourhood
from swarmctl.core.stages.perceive import Perception
from swarmctl.core.stages.steer import steer as steer_stage
from swarmctl.core.state import Events, Inbox, IndexedMessages, Observation, SearchMode, StateMessage, initial_state
from tests.helpers import count_calls

pytestmark = pytest.mark.unit

VARIANTS = {
    "AO-PSO": {"search": "ao-pso"},
    "standard PSO": {"search": "pso"},
    "no Eq. 10": {"search": "ao-pso", "ao_eq10": False},
    "no negative information": {"search": "ao-pso", "negative_information": False},
    "no orbit": {"search": "ao-pso", "lone_detector_orbit": False},
    "no history": {"search": "ao-pso", "ao_history": False},
    "homing (numpy)": {"search": "homing"},
}


@pytest.mark.parametrize("name", VARIANTS)
def test_compiled_search_is_numpys_bit_for_bit(name, monkeypatch):
    calls = count_calls(monkeypatch, search_jit, "search_rows")
    sc = scenario(robots=12, targets_count=3, area_width_m=400.0, area_height_m=400.0, max_steps=220, **VARIANTS[name])
    steer = controller.steer
    seen = {"searchers": 0, "from_three": 0, "fallback": 0, "orbit": 0, "ruled_out": 0}
    pull, ruled_out = steer_module.social_pull, steer_module.ruled_out

    def counting_pull(cfg, sub, step):  # what the numpy side's social pull chose
        out = pull(cfg, sub, step)
        seen["from_three"] += int(out.from_three.sum())
        seen["fallback"] += int((np.isfinite(out.estimate_m[:, 0]) & ~out.from_three).sum())
        seen["orbit"] += int(out.orbit.sum())
        return out

    def counting_ruled_out(*a, **kw):
        out = ruled_out(*a, **kw)
        seen["ruled_out"] += int(out.sum())
        return out

    monkeypatch.setattr(steer_module, "social_pull", counting_pull)
    monkeypatch.setattr(steer_module, "ruled_out", counting_ruled_out)

    def both(cfg, st, modes, per, hood, obs, *, compiled=False):
        mine = dataclasses.replace(per, estimate_m=per.estimate_m.copy(), estimate_step=per.estimate_step.copy())
        with np.errstate(all="ignore"):
            want = steer(cfg, st, modes, per, hood, obs, compiled=False)  # numpy first: the reference is clean
            got = steer(cfg, st, modes, mine, hood, obs, compiled=True)
        for a, b in ((got.command_mps, want.command_mps), (mine.estimate_m, per.estimate_m)):
            assert np.array_equal(a, b, equal_nan=True) and np.array_equal(np.signbit(a), np.signbit(b))
        assert np.array_equal(mine.estimate_step, per.estimate_step)
        seen["searchers"] += int((modes.mode == SearchMode.SEARCH).sum())
        return want

    monkeypatch.setattr(controller, "steer", both)
    decide = engine.decide
    monkeypatch.setattr(engine, "decide", lambda *a, compiled=True, **kw: decide(*a, compiled=False, **kw))
    run_episodes(sc, [11, 12, 13, 14])
    assert bool(calls) == (name != "homing (numpy)"), f"the kernel ran {len(calls)} times: {seen}"
    assert seen["searchers"] > 500, f"few robots searched: {seen}"
    if name != "standard PSO":
        assert seen["fallback"], f"no single-robot estimate was used: {seen}"
    if name != "no orbit":
        assert seen["orbit"], f"no lone detector orbited: {seen}"
    if name in ("AO-PSO", "no orbit", "no history", "homing (numpy)"):
        assert seen["from_three"] and seen["ruled_out"], f"a branch of the social pull never ran: {seen}"


def _tied_inputs(rng: np.random.Generator, cfg, b: int, k: int, m: int, step: int):
    """Searchers whose values come from small sets, so that numpy's tie rules decide: equal best and
    current intensities, neighbours' estimates of equal weight, positions on a 5 m grid (equal ranges,
    tangent circles), estimates exactly at their expiry, robots standing still."""

    def grid(*shape):
        return rng.integers(0, 12, shape) * 5.0

    def pick(values, *shape):
        return rng.choice(np.array(values, float), shape)

    levels = [np.nan, np.nan, -0.5, 0.0, 0.04, 0.25, 0.25, 1.0, 1.0, 4.0]
    pos = grid(b, 2)
    st = initial_state(np.arange(b) % 7, np.arange(b) // 7, pos, np.zeros((b, 2)), m, 4)
    st = dataclasses.replace(st, vel_mps=pick([0.0, -0.0, 1.0, -3.0, 5.0], b, 2))
    mode = np.where(rng.random(b) < 0.9, SearchMode.SEARCH, SearchMode.ROAMING).astype(np.int64)
    target = rng.integers(0, m, b)
    none = np.full(b, -1, np.int64)
    events = Events(mode.copy(), none, none, none, np.zeros((b, m), bool))
    modes = ModeUpdate(mode, target, np.zeros((b, m), np.int64), np.zeros((b, m), np.int64), events)
    own_i = pick(levels, b, m)
    kf_p = np.stack([pick([0.0, 0.01, 1.0], b, m), np.zeros((b, m)), np.zeros((b, m))], axis=-1)
    own_est = np.where(rng.random((b, m, 1)) < 0.3, grid(b, m, 2), np.nan)
    per = Perception(
        kf_x=np.zeros((b, m, 2)), kf_p=kf_p, kf_on=np.isfinite(own_i), own_i=own_i,
        best_intensity=pick(levels, b, m), best_pos_m=grid(b, m, 2), last_improve_step=np.zeros((b, m), np.int64),
        hist_pos_m=np.zeros((b, m, 4, 2)), hist_intensity=np.zeros((b, m, 4)), hist_var=np.zeros((b, m, 4)),
        hist_count=np.zeros((b, m), np.int64), estimate_m=own_est,
        estimate_step=step - rng.integers(0, 40, (b, m)),
    )  # fmt: skip
    ttl = cfg.model.ao_estimate_ttl_steps
    nb_pos = pos[:, None, :] + pick([-10.0, -5.0, 0.0, 5.0, 10.0], b, k, 2)
    msg = StateMessage(
        robot_id=rng.integers(0, 9, (b, k)), pos_m=nb_pos, vel_mps=np.zeros((b, k, 2)), pos_next_m=nb_pos,
        mode=np.full((b, k), int(SearchMode.SEARCH)), target=rng.integers(0, m, (b, k)),
        intensity=pick(levels, b, k, m), best_pos_m=grid(b, k, m, 2), best_intensity=pick(levels, b, k, m),
        estimate_m=np.where(rng.random((b, k, m, 1)) < 0.5, grid(b, k, m, 2), np.nan),
        estimate_step=step - rng.choice([0, ttl, ttl + 1], (b, k, m)), captured=np.zeros((b, k, m), bool),
        swept=np.zeros((b, k, 0), np.uint8), sensed=rng.random((b, k)) < 0.8,
    )  # fmt: skip
    valid = rng.random((b, k)) < 0.85
    delta = pos[:, None, :] - nb_pos
    hood = Neighbourhood(Inbox(valid, msg), delta, np.where(valid, np.hypot(delta[..., 0], delta[..., 1]), np.inf))
    return st, modes, per, hood, Observation(pos, own_i, step)


def _indexed(msg, rng: np.random.Generator) -> IndexedMessages:
    """The same neighbour table as an index into a flat message table (the batch engine's form), the
    slots shuffled through it."""
    b, k = msg.robot_id.shape
    order = rng.permutation(b * k)
    flat = {f.name: getattr(msg, f.name).reshape((b * k, *getattr(msg, f.name).shape[2:])) for f in
            dataclasses.fields(msg)}  # fmt: skip
    source = type(msg)(**{n: np.empty_like(a) for n, a in flat.items()})
    for n, a in flat.items():
        getattr(source, n)[order] = a
    return IndexedMessages(source, order.reshape(b, k))


@pytest.mark.parametrize("indexed", [False, True])
@pytest.mark.parametrize("k", [0, 1, 2, 8, 30])
def test_compiled_search_keeps_numpys_tie_rules(k, indexed, monkeypatch):
    calls = count_calls(monkeypatch, search_jit, "search_rows")
    cfg = scenario(robots=2, targets_count=2, search="ao-pso", noise_sigma=0.2).robot_config()
    rng = np.random.default_rng(k)
    written = 0
    for step in (50, 51, 52):
        st, modes, per, hood, obs = _tied_inputs(rng, cfg, 3000, k, 2, step)
        if indexed:
            msg = _indexed(hood.inbox.msg, rng)
            assert all(np.array_equal(getattr(msg, f.name), getattr(hood.inbox.msg, f.name), equal_nan=True)
                       for f in dataclasses.fields(hood.inbox.msg))  # fmt: skip
            hood = Neighbourhood(Inbox(hood.inbox.valid, msg), hood.delta_m, hood.dist_m)
        mine = dataclasses.replace(per, estimate_m=per.estimate_m.copy(), estimate_step=per.estimate_step.copy())
        before = per.estimate_step.copy()
        with np.errstate(all="ignore"):
            want = steer_stage(cfg, st, modes, per, hood, obs, compiled=False)  # numpy first: a clean reference
            got = steer_stage(cfg, st, modes, mine, hood, obs, compiled=True)
        for a, b in ((got.command_mps, want.command_mps), (mine.estimate_m, per.estimate_m)):
            assert np.array_equal(a, b, equal_nan=True) and np.array_equal(np.signbit(a), np.signbit(b))
        assert np.array_equal(mine.estimate_step, per.estimate_step)
        written += int((per.estimate_step != before).sum())
    assert len(calls) == 3
    assert k < 2 or written, "no Eq. 10 estimate was adopted: its step was never written"


def test_the_kernels_pso_draws_are_numpys_for_any_seed_id_and_step(monkeypatch):
    """The kernel draws Eq. 11's rand() terms itself (rng_jit.lane_uniform): the same velocities as
    numpy's rng.uniform draw for negative and 64-bit seeds, negative robot ids, and negative, large and
    numpy-integer steps, at every step of whole episodes that have searchers."""
    calls = count_calls(monkeypatch, search_jit, "search_rows")
    sc = scenario(robots=12, targets_count=3, area_width_m=400.0, area_height_m=400.0, max_steps=160, search="pso")
    steer = controller.steer
    g = np.random.default_rng(3)
    compared = [0]

    def both(cfg, st, modes, per, hood, obs, *, compiled=False):
        searching = int((modes.mode == SearchMode.SEARCH).sum())
        for step in (-7, 2**40, np.int64(3)):
            b = st.seed.shape[0]
            st2 = dataclasses.replace(
                st, seed=g.integers(-(2**63), 2**63 - 1, b, dtype=np.int64), robot_id=g.integers(-50, 50, b)
            )
            obs2 = dataclasses.replace(obs, step=step)
            outs = []
            for flag in (False, True):
                est, est_step = per.estimate_m.copy(), per.estimate_step.copy()
                mine = dataclasses.replace(per, estimate_m=est, estimate_step=est_step)
                with np.errstate(all="ignore"):
                    outs.append(steer(cfg, st2, modes, mine, hood, obs2, compiled=flag).command_mps)
            assert np.array_equal(outs[0], outs[1], equal_nan=True), step
            compared[0] += searching
        return steer(cfg, st, modes, per, hood, obs, compiled=compiled)

    monkeypatch.setattr(controller, "steer", both)
    run_episodes(sc, [21, 22])
    assert calls and compared[0] > 200, f"few searchers compared: {compared[0]}"
