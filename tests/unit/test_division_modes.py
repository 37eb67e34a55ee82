"""Task division (§2.6-2.7) and the mode machine, driven through the core's single step."""

import numpy as np

from swarmctl.config import scenario
from swarmctl.core.controller import decide
from swarmctl.core.division import outranked_by, response_probability
from swarmctl.core.state import NO_TARGET, SearchMode, initial_state
from tests.helpers import inbox

SCENARIO = scenario(robots=12, targets=((500.0, 500.0),), noise_sigma=0.0)
CFG = SCENARIO.robot_config()
POS = np.array([[400.0, 420.0]])


def _robot(m: int = 1):
    return initial_state(np.array([0]), np.array([5]), POS, np.zeros((1, 2)), m, CFG.model.history_len)


def _reading(d_m: float) -> np.ndarray:
    return np.array([[1000.0 / d_m**2]])


def test_response_threshold_is_one_half_at_the_threshold_and_grows_with_the_stimulus():
    s = np.array([0.0, 0.1, 0.3, 1.0])
    p = response_probability(s, 0.1)
    assert p[0] == 0.0 and p[1] == 0.5 and p[2] > 0.85 and p[3] > 0.99


def test_a_robot_outranked_by_six_alliance_members_stays_out():
    six = inbox(
        [[410.0 + i, 420.0] for i in range(6)], modes=[SearchMode.SEARCH] * 6, targets=[0] * 6, intensities=[[0.5]] * 6
    )
    five = inbox(
        [[410.0 + i, 420.0] for i in range(6)],
        modes=[SearchMode.SEARCH] * 5 + [SearchMode.ROAMING],
        targets=[0] * 5 + [-1],
        intensities=[[0.5]] * 6,
    )
    me = _robot()
    strong = _reading(20.0)  # 2.5: detects directly and certainly responds
    weak = _reading(90.0)  # 0.12 < 0.5: ranks below all six
    assert decide(CFG, me, POS, weak, six, 0).state.mode[0] == SearchMode.ROAMING
    assert decide(CFG, me, POS, weak, five, 0).state.mode[0] == SearchMode.SEARCH
    # a stronger reading outranks them all: it joins (and the weakest member will leave)
    assert decide(CFG, me, POS, strong, six, 0).state.mode[0] == SearchMode.SEARCH


def test_the_seventh_member_of_an_alliance_leaves_when_six_outrank_it():
    nb = inbox(
        [[410.0 + i, 420.0] for i in range(6)], modes=[SearchMode.SEARCH] * 6, targets=[0] * 6, intensities=[[0.5]] * 6
    )
    me = _robot()
    me.mode[:] = SearchMode.SEARCH
    me.target[:] = 0
    d = decide(CFG, me, POS, _reading(90.0), nb, 3)
    assert d.state.mode[0] == SearchMode.ROAMING and d.events.displaced[0] == 0
    assert d.state.punished_until[0, 0] == 0  # displaced, not punished


def test_ranking_ties_go_to_the_lower_robot_id():
    nb = inbox([[0.0, 0.0]], modes=[SearchMode.SEARCH], targets=[0], intensities=[[0.3]], ids=[2])
    assert outranked_by(np.array([0.3]), np.array([5]), np.array([0]), nb)[0] == 1
    assert outranked_by(np.array([0.3]), np.array([1]), np.array([0]), nb)[0] == 0


def test_a_member_whose_best_reading_stalls_for_k_steps_exits_and_is_punished_for_t_steps():
    cfg = SCENARIO.replace(exit_patience_steps=5, punishment_steps=20).robot_config()
    me = _robot()
    empty = inbox([])
    r = _reading(80.0)
    st, joined = me, None
    for step in range(10):  # joins within a few steps (the response is random)
        d = decide(cfg, st, POS, r, empty, step)
        st = d.state
        if d.events.joined[0] == 0:
            joined = step
            break
    assert joined is not None and st.mode[0] == SearchMode.SEARCH
    exit_step = None
    for step in range(joined + 1, joined + 12):
        d = decide(cfg, st, POS, r, empty, step)  # same place, same reading: no improvement
        st = d.state
        if d.events.exited[0] == 0:
            exit_step = step
            break
    assert exit_step is not None and exit_step - joined >= 5
    assert st.mode[0] == SearchMode.ROAMING and st.punished_until[0, 0] == exit_step + 20
    for step in range(exit_step + 1, exit_step + 20):
        st = decide(cfg, st, POS, r, empty, step).state
        assert st.mode[0] == SearchMode.ROAMING  # may not rejoin while punished


def test_reaching_the_standard_captures_announces_and_then_moves_on():
    cfg = SCENARIO.replace(targets=((500.0, 500.0), (900.0, 100.0))).robot_config()
    me = _robot(m=2)
    d = decide(cfg, me, POS, np.array([[1000.0 / 9.0**2, np.nan]]), inbox([], m=2), 0)
    assert d.state.mode[0] == SearchMode.CAPTURE and d.state.target[0] == 0
    assert d.events.captured_now[0].tolist() == [True, False]
    assert d.message.captured[0].tolist() == [True, False]  # the announcement travels in every message
    d = decide(cfg, d.state, POS, np.array([[np.nan, np.nan]]), inbox([], m=2), 1)
    assert d.state.mode[0] == SearchMode.ROAMING and d.state.target[0] == NO_TARGET


def test_a_capture_heard_by_gossip_ends_the_alliance_and_the_last_one_ends_the_search():
    me = _robot()
    me.mode[:] = SearchMode.SEARCH
    me.target[:] = 0
    told = inbox([[420.0, 420.0]], captured=[[True]])
    d = decide(CFG, me, POS, _reading(60.0), told, 7)
    assert d.state.captured[0, 0] and d.state.mode[0] == SearchMode.DONE
    np.testing.assert_array_equal(d.command_mps, [[0.0, 0.0]])


def test_an_indirect_stimulus_recruits_a_robot_that_detects_nothing_itself():
    heard = inbox([[450.0, 420.0]], intensities=[[0.9]])
    st = _robot()
    for step in range(10):
        d = decide(CFG, st, POS, np.array([[np.nan]]), heard, step)
        st = d.state
        if st.mode[0] == SearchMode.SEARCH:
            break
    assert st.mode[0] == SearchMode.SEARCH and st.target[0] == 0
    # and it heads for the neighbour's best position (PSO social term; it has no personal best)
    assert d.command_mps[0, 0] > 0 and abs(d.command_mps[0, 1]) < 1e-9
