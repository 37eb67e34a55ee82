"""The protocol vocabulary: every number equals the MAVLink dialect's, and every schema round-trips."""

import json
import math
import re

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from swarmctl.protocol import ardupilot, keys, mavlink, sensor
from swarmctl.protocol.mission_log import BadLog, LogEvent, LogRecord, decode_lines, encode_record
from swarmctl.protocol.state import BadMessage, SearchMode, StateRecord, decode, encode
from swarmctl.protocol.truth import BadTruthRecord, TruthHeader, TruthSample, decode_line


def test_mavlink_numbers_are_the_dialects():
    assert mavlink.AUTOPILOT_COMPONENT == mav.MAV_COMP_ID_AUTOPILOT1
    assert mavlink.COMPANION_COMPONENT == mav.MAV_COMP_ID_ONBOARD_COMPUTER
    assert mavlink.GCS_COMPONENT == mav.MAV_COMP_ID_MISSIONPLANNER
    assert mavlink.FRAME_LOCAL_NED == mav.MAV_FRAME_LOCAL_NED
    for flag in mavlink.ModeFlag:
        assert flag == getattr(mav, f"MAV_MODE_FLAG_{flag.name}")
    for status in mavlink.SystemStatus:
        assert status == getattr(mav, f"MAV_STATE_{status.name}")
    for state in mavlink.LandedState:
        assert state == getattr(mav, f"MAV_LANDED_STATE_{state.name}")
    for result in mavlink.CommandResult:
        assert result == getattr(mav, f"MAV_RESULT_{result.name}")
    bits = {
        "X": "X_IGNORE", "Y": "Y_IGNORE", "Z": "Z_IGNORE", "VX": "VX_IGNORE", "VY": "VY_IGNORE",
        "VZ": "VZ_IGNORE", "AX": "AX_IGNORE", "AY": "AY_IGNORE", "AZ": "AZ_IGNORE", "YAW": "YAW_IGNORE",
        "YAW_RATE": "YAW_RATE_IGNORE",
    }  # fmt: skip
    for ours, theirs in bits.items():
        assert getattr(mavlink, f"IGNORE_{ours}") == getattr(mav, f"POSITION_TARGET_TYPEMASK_{theirs}")


def test_the_type_masks_are_ardupilots_use_velocity_and_use_position_values():
    assert mavlink.VELOCITY_ONLY == 0b110111000111 == 3527
    assert mavlink.POSITION_ONLY == 0b110111111000 == 3576


def test_system_ids_follow_robot_ids_and_ardupilot_versions_encode_as_ardupilot_does():
    assert [mavlink.vehicle_system_id(i) for i in range(3)] == [1, 2, 3]
    assert mavlink.robot_id_of(mavlink.vehicle_system_id(41)) == 41
    assert ardupilot.flight_sw_version(4, 5, 7) == 0x040507FF
    assert ardupilot.mode_name(4) == "GUIDED" and ardupilot.mode_name(99) == "99"
    assert mavlink.result_name(0) == "ACCEPTED" and mavlink.result_name(42) == "42"


def test_sensor_names_round_trip_and_the_sequence_name_is_not_a_frequency():
    assert sensor.signal_name(3) == "SIG3" and sensor.frequency_of("SIG3") == 3
    assert sensor.frequency_of(sensor.SAMPLE_SEQ_NAME) is None and sensor.frequency_of("RPM1") is None
    with pytest.raises(ValueError):
        sensor.signal_name(10**9)  # would not fit NAMED_VALUE's 10 characters


def test_zenoh_keys_put_state_under_cells_and_name_the_robot_last():
    assert keys.state_key("s1", (2, -1), 7) == "swarmctl/s1/state/2/-1/7"
    assert keys.cell_states("s1", (2, -1)) == "swarmctl/s1/state/2/-1/*"
    assert keys.all_states() == "swarmctl/*/state/**" and keys.alive_key("s1", 7) == "swarmctl/s1/alive/7"
    assert keys.robot_id_in(keys.state_key("s1", (0, 0), 12)) == 12 and keys.robot_id_in("swarmctl/s1/alive/x") is None


def _record(**over) -> StateRecord:
    base = dict(
        robot_id=3, step=120, pos_m=(100.25, 200.5), vel_mps=(1.5, -2.0), mode=SearchMode.SEARCH, target=1,
        intensity=(None, 0.123456789), best_pos_m=(None, (101.0, 202.0)), best_intensity=(None, 0.2),
        estimate_m=((5.0, 6.0), None), estimate_step=(-(10**9), 99), captured=(True, False),
    )  # fmt: skip
    base.update(over)
    return StateRecord(**base)


def test_a_state_record_round_trips_through_schema_v1_at_the_documented_precision():
    r = _record()
    wire = json.loads(encode(r))
    assert wire["v"] == 1 and wire["mode"] == 1 and wire["target"] == 1 and wire["I"] == [None, 0.123457]
    back = decode(encode(r))
    assert back == _record(intensity=(None, 0.123457))
    assert decode(encode(_record(target=None))).target is None
    assert back.estimate_for_target() is None and _record(target=0).estimate_for_target() == (5.0, 6.0)


def test_the_optional_next_position_and_swept_grid_round_trip_and_default_to_none():
    r = _record(pos_next_m=(103.5, 198.25), swept=bytes([0b1010_0001, 0, 255]))
    wire = json.loads(encode(r))
    assert wire["next"] == [103.5, 198.25] and isinstance(wire["swept"], str)
    assert decode(encode(r)) == _record(intensity=(None, 0.123457), pos_next_m=(103.5, 198.25),
                                        swept=bytes([0b1010_0001, 0, 255]))  # fmt: skip
    plain = json.loads(encode(_record()))
    assert "next" not in plain and "swept" not in plain
    assert decode(encode(_record())).pos_next_m is None and decode(encode(_record())).swept == b""


def test_a_neighbour_is_predicted_where_its_record_says_it_will_be_by_the_records_age():
    from swarmctl.runtime.neighbours import predicted_position, stack

    r = _record(step=10, pos_m=(100.0, 100.0), vel_mps=(2.0, 0.0), pos_next_m=(101.5, 100.0))
    assert predicted_position(r, 10, 1.0) == (100.0, 100.0)  # a record of this very step
    assert predicted_position(r, 11, 1.0) == (101.5, 100.0)  # one step late: its announced next position
    assert predicted_position(r, 13, 1.0) == (105.5, 100.0)  # late or lost: carried on at its velocity
    no_next = _record(step=10, pos_m=(100.0, 100.0), vel_mps=(2.0, 0.0))
    assert predicted_position(no_next, 11, 1.0) == (102.0, 100.0)
    # With a setpoint life of 2 steps its vehicle stops by itself: flown to step 12, then braking
    # (2 m/s at 10 m/s^2: 0.2 m), and no farther however old the record.
    assert predicted_position(r, 12, 1.0, 2.0, 10.0) == (103.5, 100.0)
    assert predicted_position(r, 13, 1.0, 2.0, 10.0) == predicted_position(r, 30, 1.0, 2.0, 10.0)
    assert predicted_position(r, 13, 1.0, 2.0, 10.0) == pytest.approx((103.7, 100.0))
    box = stack([r], 2, 11, 1.0, grid_bytes=3)
    assert box.msg.pos_next_m.tolist() == [[[101.5, 100.0]]] and box.msg.swept.shape == (1, 1, 3)


def test_nan_and_infinity_travel_as_null():
    r = decode(encode(_record(pos_m=(1.0, 2.0), intensity=(math.nan, math.inf))))
    assert r.intensity == (None, None)


def test_overflowing_numbers_and_deep_nesting_are_bad_messages_not_crashes():
    good = encode(_record())
    with pytest.raises(BadMessage, match="not JSON"):
        decode(good.replace(b'"pos":[', b'"pos":[1e400,', 1), 2)
    with pytest.raises(BadMessage):  # the standard library raised RecursionError here, which no caller caught
        decode(b'{"v":1,"x":' + b"[" * 5000 + b"]" * 5000 + b"}", 2)


def test_nan_and_infinity_literals_are_not_json():
    good = encode(_record())
    for literal in (b"NaN", b"Infinity", b"-Infinity"):
        with pytest.raises(BadMessage, match="not JSON"):
            decode(good.replace(b'"pos":[', b'"pos":[' + literal + b",", 1), 2)  # valid JSON would fail on pos


@pytest.mark.parametrize(
    "mutate, needle",
    [
        (lambda o: o.update(v=2), "schema version"),
        (lambda o: o.update(I=[0.1]), "I must list 2 targets"),
        (lambda o: o.update(id=-1), "id must be an integer"),
        (lambda o: o.update(mode=7), "mode must be"),
        (lambda o: o.update(target=5), "target must be"),
        (lambda o: o.update(pos=None), "pos is required"),
        (lambda o: o.update(pos=[1, "x"]), "pos is not a finite number"),
        (lambda o: o.update(captured=[1, 0]), "captured must be booleans"),
        (lambda o: o.update(est=[[1, 2, 3], None]), "est is not [x, y]"),
        (lambda o: o.update(next=[1.0]), "next is not [x, y]"),
        (lambda o: o.update(swept="%%%"), "swept is not base64"),
        (lambda o: o.update(swept=[1, 2]), "swept must be a base64 string"),
        (lambda o: o.update(I=[True, None]), "I is not a finite number"),  # a bool is no number
        (lambda o: o.update(best_I=[1e8, None]), "best_I is not a finite number"),
        (lambda o: o.update(best_pos=[[1.0, None], None]), "best_pos is not [x, y]"),
        (lambda o: o.update(best_pos=[["x", None], None]), "best_pos is not a finite number"),
        (lambda o: o.update(est_step=[True, 0]), "est_step must be an integer"),
        (lambda o: o.update(est_step=[1.0, 0]), "est_step must be an integer"),
        (lambda o: o.update(captured=[0, False]), "captured must be booleans"),
        (lambda o: o.update(step=True), "step must be an integer"),
    ],
)
def test_malformed_messages_raise_bad_message_naming_the_field(mutate, needle):
    obj = json.loads(encode(_record()))
    mutate(obj)
    with pytest.raises(BadMessage, match=re.escape(needle)):
        decode(json.dumps(obj).encode(), 2)
    with pytest.raises(BadMessage, match="not JSON"):
        decode(b"\xff\x00", 2)


def test_truth_records_round_trip_and_a_bad_line_is_refused():
    h = TruthHeader([[1.0, 2.0]], [[3.0, 4.0]], 7, [500.0, 500.0], 120.0, 1000.0, [47.0, 8.0, 488.0])
    s = TruthSample(1.0, 0, [[1.0, 2.0, 10.0]], [[3.5]], [[(0, 0.25)]], 0, 0, [4], [True])
    assert decode_line(h.to_line()) == h and decode_line(s.to_line()) == s
    assert json.loads(h.to_line())["v"] == 1
    for bad in ('{"kind": "header", "v": 9}', '{"kind": "sample"}', "[]", "{", '{"kind": "x"}'):
        with pytest.raises(BadTruthRecord):
            decode_line(bad)


def test_mission_log_records_round_trip_and_torn_lines_are_skipped():
    recs = [LogRecord(1.5, LogEvent.START, None, {"v": 1, "pid": 9}), LogRecord(2.0, LogEvent.JOIN, 4, {"target": 0})]
    lines = [encode_record(r) for r in recs] + ['{"t_wall": 3.0, "event": "jo']
    back = decode_lines(lines)
    assert [(r.event, r.step) for r in back] == [("start", None), ("join", 4)]
    assert back[1]["target"] == 0 and back[0]["pid"] == 9 and back[0].get("nothing", 5) == 5
    with pytest.raises(BadLog, match="schema 2"):
        decode_lines([encode_record(LogRecord(1.0, LogEvent.START, None, {"v": 2}))])
