"""The compiled hear stage (swarmctl.core.hearing_jit) gives the numpy code's neighbourhood bit for bit:
pairs near and far, exactly at Rcom and one rounding either side of it, slots not valid, and NaN and
infinite positions."""

from types import SimpleNamespace

import numpy as np
import pytest

import swarmctl.core.hearing_jit as hearing_jit
from swarmctl.config import Roaming, scenario
from swarmctl.core.stages.hear import hear
from swarmctl.core.state import Inbox, IndexedMessages, Observation
from tests.helpers import count_calls

pytestmark = pytest.mark.unit

CFG = scenario(robots=2).robot_config()
APF = scenario(robots=2, roaming=Roaming.APF_SPIRAL).robot_config()  # the kernel writes the vectors then


@pytest.mark.parametrize("cfg", [CFG, APF], ids=["spiral", "apf"])
@pytest.mark.parametrize("indexed", [False, True])
@pytest.mark.parametrize("k", [0, 1, 7, 40])
def test_compiled_hearing_is_numpys_bit_for_bit(k, indexed, cfg, monkeypatch):
    """Without APF roaming the compiled neighbourhood works its vectors out on first use instead: the
    same numbers either way."""
    calls = count_calls(monkeypatch, hearing_jit, "hear_rows")
    rng = np.random.default_rng(k)
    b, rcom = 2000, CFG.model.comm_range_m
    pos = rng.uniform(0.0, 1000.0, (b, 2))
    ang = rng.uniform(0.0, 2 * np.pi, (b, k))
    reach = rcom * rng.choice([0.3, 1.0, 2.0], (b, k))
    other = pos[:, None, :] + reach[..., None] * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    # on the boundary: exactly Rcom along an axis, and one rounding either side of it
    edge = rng.random((b, k)) < 0.1
    other[edge, 0] = pos[np.nonzero(edge)[0], 0] + rng.choice([-1.0, 1.0], int(edge.sum())) * np.nextafter(
        rcom, rng.choice([0.0, np.inf], int(edge.sum()))
    )
    other[edge, 1] = pos[np.nonzero(edge)[0], 1]
    exact = rng.random((b, k)) < 0.05
    other[exact] = pos[np.nonzero(exact)[0]] + np.array([rcom, 0.0])
    odd = rng.random((b, k)) < 0.02
    other[odd] = rng.choice([np.nan, np.inf, -np.inf], (int(odd.sum()), 2))
    pos[:20] = -0.0  # robots at -0 and neighbours at +0: -0.0 deltas
    other[:20, : max(k // 2, 1)] = 0.0
    valid = rng.random((b, k)) < 0.8
    if indexed:  # the batch engine's form: slots are rows of a flat table, shuffled
        order = rng.permutation(b * k)
        flat = np.empty((b * k, 2))
        flat[order] = other.reshape(b * k, 2)
        msg = IndexedMessages(SimpleNamespace(robot_id=np.zeros(b * k), pos_m=flat), order.reshape(b, k))
        assert np.array_equal(msg.pos_m, other, equal_nan=True)
    else:
        msg = SimpleNamespace(pos_m=other)
    obs = Observation(pos, np.full((b, 1), np.nan), 3)
    inbox = Inbox(valid=valid, msg=msg)  # type: ignore[arg-type]
    with np.errstate(invalid="ignore"):
        want = hear(cfg, obs, inbox)
        got = hear(cfg, obs, inbox, compiled=True)
    assert got.inbox.msg is msg
    assert np.array_equal(got.inbox.valid, want.inbox.valid)
    for a, w in ((got.delta_m, want.delta_m), (got.dist_m, want.dist_m)):
        assert a.shape == w.shape and np.array_equal(a, w, equal_nan=True)
        assert np.array_equal(np.signbit(a), np.signbit(w))
    assert len(calls) == 1
    if k:
        heard, far = want.inbox.valid, valid & ~want.inbox.valid
        assert heard.any() and far.any()
        assert (want.dist_m == rcom).any(), "no pair at exactly Rcom"
        assert ((want.delta_m == 0) & np.signbit(want.delta_m)).any(), "no -0.0 delta"


def test_an_infinite_range_hears_as_numpy_does():
    """With Rcom = inf numpy's `dist <= Rcom` holds for unheard slots too (their distance is +inf); the
    kernel gives the same neighbourhood. (A configuration cannot ask for it: ranges must be finite.)"""
    cfg = SimpleNamespace(model=SimpleNamespace(comm_range_m=np.inf, roaming=Roaming.SPIRAL))
    rng = np.random.default_rng(3)
    b, k = 300, 9
    pos, other = rng.uniform(0.0, 1000.0, (b, 2)), rng.uniform(0.0, 1000.0, (b, k, 2))
    inbox = Inbox(valid=rng.random((b, k)) < 0.7, msg=SimpleNamespace(pos_m=other))  # type: ignore[arg-type]
    obs = Observation(pos, np.full((b, 1), np.nan), 3)
    want, got = hear(cfg, obs, inbox), hear(cfg, obs, inbox, compiled=True)  # type: ignore[arg-type]
    assert np.array_equal(got.inbox.valid, want.inbox.valid) and want.inbox.valid.all()
    assert np.array_equal(got.dist_m, want.dist_m)
