"""The robot's sans-IO state machine with a fake clock: every transition, command retries and timeouts,
the operator override, link loss and recovery, stopping, and bad peer data."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from swarmctl.config import ConfigError, RuntimeSettings, SensorSource, scenario
from swarmctl.protocol.ardupilot import CopterMode
from swarmctl.protocol.mavlink import CommandResult, LandedState
from swarmctl.protocol.mission_log import LogEvent
from swarmctl.protocol.sensor import STEP_EPOCH_UNIX_S
from swarmctl.protocol.state import SearchMode, StateRecord
from swarmctl.runtime.events import (
    CommandAck,
    Exit,
    Follow,
    Log,
    ParamValue,
    PeerBad,
    PeerJoined,
    PeerLeft,
    PeerState,
    Publish,
    Request,
    RouterStatus,
    SendCommand,
    SendHeartbeat,
    SendSetpoint,
    SensorBad,
    SensorReading,
    SensorSample,
    SetParam,
    StopRequested,
    SystemTime,
    VehicleHeartbeat,
    VehicleLanded,
    VehiclePosition,
)
from swarmctl.runtime.machine import UTC_WAIT_S, Phase, RobotIdentity, RobotMachine

SC = scenario(robots=4, targets=((300.0, 300.0),), area_width_m=600.0, area_height_m=600.0)
RT = RuntimeSettings(sensor=SensorSource.SIM)  # most tests step on our simulator's samples; see the clock tests
GUIDED, BRAKE, LAND = CopterMode.GUIDED, CopterMode.BRAKE, CopterMode.LAND


class Rig:
    """A machine, a fake wall clock and a fake vehicle clock; every action it returned is kept."""

    def __init__(self, runtime: RuntimeSettings = RT):
        self.m = RobotMachine(SC.robot_config(), runtime, RobotIdentity(0, "udpout:test:1", "tcp/test:1", seed=3))
        self.now = 100.0
        self.vt = 0.0
        self.actions: list = []

    def step(self, *events, dt: float = 0.0) -> list:
        self.now += dt
        out = self.m.step(list(events), self.now)
        self.actions += out
        return out

    def logs(self, out=None) -> list[str]:
        return [a.event for a in (self.actions if out is None else out) if isinstance(a, Log)]

    def hb(self, mode: int = GUIDED, armed: bool = True, failsafe: bool = False) -> VehicleHeartbeat:
        return VehicleHeartbeat(int(mode), armed, failsafe)

    def pos(self, x: float = 50.0, y: float = 60.0) -> VehiclePosition:
        return VehiclePosition(x, y, 10.0, self.vt)

    def commands(self, out) -> list[SendCommand]:
        return [a for a in out if isinstance(a, SendCommand)]

    def ack(self, request: Request, result: int = CommandResult.ACCEPTED) -> list:
        return self.step(CommandAck(request, int(result)), dt=0.01)

    def fly(self) -> None:
        """Router, a grounded vehicle, then the whole take-off sequence: SEARCHING. The take-off's
        telemetry is stamped a vehicle second before 0, where the tests' samples begin: the robot's
        clock then runs with the fake wall clock from the first sample on (it learns the vehicle's time
        from messages newer than the last)."""
        self.vt = -1.0
        self.step(RouterStatus(True), self.hb(STABILIZE := CopterMode.STABILIZE, armed=False),
                  VehicleLanded(LandedState.ON_GROUND), self.pos())  # fmt: skip
        assert STABILIZE == 0 and self.m.phase == Phase.TAKING_OFF
        self.ack(Request.SET_POSITION_RATE)
        self.ack(Request.SET_GUIDED)
        self.step(self.hb(GUIDED, armed=False))  # the heartbeat that shows GUIDED
        self.ack(Request.ARM)
        self.step(self.hb(GUIDED, armed=True))
        self.ack(Request.TAKEOFF)
        out = self.step(VehicleLanded(LandedState.IN_AIR), self.pos(), dt=0.5)
        assert LogEvent.AIRBORNE in self.logs(out) and self.m.phase == Phase.SEARCHING
        self.vt = 0.0

    def sample(self, seq: int, readings: dict[int, float] | None = None, dt: float = 0.05) -> list:
        self.vt = float(seq)
        return self.step(self.hb(), self.pos(), SensorSample(seq, readings or {}, self.vt), dt=dt)


def test_it_waits_for_the_router_and_gives_up_in_one_line_after_router_wait():
    r = Rig()
    assert r.step(RouterStatus(False)) == []
    out = r.step(RouterStatus(False), dt=RT.router_wait_s + 0.1)
    assert r.m.phase == Phase.DONE and r.m.exit_code == 1
    assert out[-1] == Exit(1, "no Zenoh router at tcp/test:1 (or it refused this robot's user and password)")
    assert LogEvent.ERROR in r.logs(out)


def test_it_heartbeats_until_the_vehicle_answers_and_gives_up_after_vehicle_wait():
    r = Rig()
    first = r.step(RouterStatus(True))
    assert first == [SendHeartbeat()]  # udpout links must speak first
    assert r.step(dt=RT.idle_heartbeat_period_s * 0.4) == []
    assert r.step(dt=RT.idle_heartbeat_period_s * 0.7) == [SendHeartbeat()]
    out = r.step(dt=RT.vehicle_wait_s)
    assert isinstance(out[-1], Exit) and out[-1].code == 1 and "no heartbeat from vehicle 1" in out[-1].reason


def test_the_take_off_sequence_sets_the_rate_guided_arms_takes_off_and_waits_to_be_airborne():
    r = Rig()
    out = r.step(RouterStatus(True), r.hb(CopterMode.STABILIZE, armed=False), VehicleLanded(LandedState.ON_GROUND))
    assert r.commands(out) == [SendCommand(Request.SET_POSITION_RATE, 0, RT.position_interval_s)]
    assert r.commands(r.ack(Request.SET_POSITION_RATE)) == [SendCommand(Request.SET_GUIDED, 0)]
    assert r.commands(r.ack(Request.SET_GUIDED)) == []  # accepted: wait for a heartbeat that shows it
    assert r.commands(r.step(r.hb(GUIDED, armed=False))) == []  # no position yet (no GPS fix): no arming
    assert r.commands(r.step(r.pos(12.0, 34.0))) == [SendCommand(Request.ARM, 0)]
    assert r.commands(r.ack(Request.ARM)) == [SendCommand(Request.TAKEOFF, 0, RT.altitude_m)]
    assert r.commands(r.ack(Request.TAKEOFF)) == []
    assert r.m.phase == Phase.TAKING_OFF
    out = r.step(r.hb(GUIDED, armed=True), VehicleLanded(LandedState.IN_AIR), r.pos(12.0, 34.0), dt=1.0)
    assert r.m.phase == Phase.SEARCHING and r.m.core is not None
    (air,) = [a for a in out if isinstance(a, Log) and a.event == LogEvent.AIRBORNE]
    assert air.fields == {"alt_m": 10.0, "x_m": 12.0, "y_m": 34.0}
    assert r.m.core.spiral_center_m.tolist() == [[12.0, 34.0]]


def test_an_already_armed_vehicle_answering_temporarily_rejected_to_arm_still_takes_off():
    r = Rig()
    r.step(RouterStatus(True), r.hb(GUIDED, armed=False), VehicleLanded(LandedState.ON_GROUND), r.pos())
    r.ack(Request.SET_POSITION_RATE)
    r.ack(Request.SET_GUIDED)
    r.step(r.hb(GUIDED, armed=False))
    assert r.commands(r.ack(Request.ARM, CommandResult.TEMPORARILY_REJECTED))[0].request == Request.TAKEOFF


def test_a_vehicle_already_in_the_air_in_guided_is_not_armed_or_taken_off_again():
    r = Rig()
    r.step(RouterStatus(True), r.hb(GUIDED, armed=True), VehicleLanded(LandedState.IN_AIR), r.pos())
    r.ack(Request.SET_POSITION_RATE)
    assert r.m.phase == Phase.SEARCHING
    assert [c.request for c in r.commands(r.actions)] == [Request.SET_POSITION_RATE]


def test_unacknowledged_commands_are_retried_with_the_confirmation_counting_up_then_it_gives_up_and_lands():
    r = Rig()
    r.step(RouterStatus(True), r.hb(CopterMode.STABILIZE, armed=False), VehicleLanded(LandedState.ON_GROUND))
    r.ack(Request.SET_POSITION_RATE)  # -> SET_GUIDED attempt 0, never acknowledged
    sent = []
    for _ in range(RT.command_tries):
        out = r.step(r.hb(CopterMode.STABILIZE, armed=False), dt=RT.command_timeout_s)
        sent += [(c.request, c.attempt) for c in r.commands(out)]
        assert SendHeartbeat() in out  # each retry also reminds the vehicle its controller is there
    assert sent[: RT.command_tries - 1] == [(Request.SET_GUIDED, k) for k in range(1, RT.command_tries)]
    assert sent[RT.command_tries - 1] == (Request.LAND, 0)  # gave up: land on the way out
    assert r.m.stats.commands_retried == RT.command_tries
    assert r.m.phase == Phase.LANDING
    out = r.ack(Request.LAND)
    assert isinstance(out[-1], Exit) and out[-1].code == 1 and "did not acknowledge set_guided" in out[-1].reason


def test_a_vehicle_refusing_guided_makes_the_robot_give_up_with_the_result_named():
    r = Rig()
    r.step(RouterStatus(True), r.hb(CopterMode.STABILIZE, armed=False), VehicleLanded(LandedState.ON_GROUND))
    r.ack(Request.SET_POSITION_RATE)
    out = r.ack(Request.SET_GUIDED, CommandResult.DENIED)
    assert r.m.phase == Phase.LANDING and LogEvent.ERROR in r.logs(out)
    assert "refused GUIDED (result 2)" in next(a for a in out if isinstance(a, Log)).fields["error"]


def test_a_take_off_that_never_leaves_the_ground_gives_up_after_the_take_off_timeout():
    r = Rig()
    r.step(RouterStatus(True), r.hb(GUIDED, armed=True), VehicleLanded(LandedState.ON_GROUND), r.pos())
    r.ack(Request.SET_POSITION_RATE)
    # already in GUIDED (the heartbeat says so) and armed on the ground, nobody near: straight to NAV_TAKEOFF
    assert r.commands(r.ack(Request.SET_GUIDED)) == [SendCommand(Request.TAKEOFF, 0, RT.altitude_m)]
    r.ack(Request.TAKEOFF)
    r.step(r.hb(), dt=RT.takeoff_timeout_s - 1.0)
    assert r.m.phase == Phase.TAKING_OFF
    out = r.step(r.hb(), dt=2.0)
    assert r.m.phase == Phase.LANDING and "did not reach 10.0 m" in r.actions[-2].fields["reason"]
    assert r.commands(out) == [SendCommand(Request.LAND, 0)]


def test_a_sensor_sample_is_decided_on_setpoint_published_and_cells_followed():
    r = Rig()
    r.fly()
    out = r.sample(0)
    kinds = [type(a) for a in out]
    assert SendSetpoint in kinds and Publish in kinds and Follow in kinds
    hello, pub = (a for a in out if isinstance(a, Publish))  # the step clock is fixed on the first sample
    assert not hello.record.sensed and hello.record.step == -1  # where it hovers, before its first step
    assert pub.record.robot_id == 0 and pub.record.step == 0 and pub.record.mode == SearchMode.ROAMING
    sp = next(a for a in out if isinstance(a, SendSetpoint))
    assert math.hypot(sp.east_mps, sp.north_mps) <= SC.world.vmax_mps + 1e-9
    assert r.m.stats.steps == 1


def test_a_setpoint_is_resent_only_within_its_life_and_heartbeats_go_on_every_vehicle_second():
    r = Rig()
    r.fly()
    r.sample(10)  # (from here on the fake vehicle's clock runs with the fake wall clock)
    sent_at, heartbeats = [], 0
    for k in range(1, 41):  # 40 x 0.05 = 2 vehicle seconds without a new sample
        r.vt = 10 + 0.05 * k
        out = r.step(r.hb(), r.pos(), dt=0.05)
        sent_at += [round(r.vt - 10, 2) for a in out if isinstance(a, SendSetpoint)]
        heartbeats += sum(isinstance(a, SendHeartbeat) for a in out)
    # A life of 1.25 steps: sent in the step's first three quarters, GUID_TIMEOUT 0.5 s. A re-send at t
    # keeps the vehicle flying to t + 0.5, so the last one allowed is 0.75 s in; the vehicle stops by
    # itself 1.25 steps after the step began at the latest.
    g = RT.guided_timeout_s(SC.world.step_s)
    # (0.65: the window's last send, due a tenth of a step before it closes)
    assert RT.setpoint_life_steps == 1.25 and g == 0.5 and sent_at == [0.25, 0.5, 0.65, 0.75]
    assert all(t + g <= RT.setpoint_life_steps * SC.world.step_s for t in sent_at)
    assert heartbeats == 2


@pytest.mark.parametrize("lag", [0.0, 0.12, 0.3, 0.55])
def test_the_last_send_of_a_step_comes_late_in_its_window_whatever_the_decisions_own_lag(lag):
    """Re-sends on the period alone leave a decision made 0.55 into its step with no re-send at all (the
    next would fall past the window), so the vehicle would brake 1.05 steps in, on any later decision."""
    r = Rig()
    r.fly()
    r.sample(9)
    r.vt = 10.0 + lag  # the robot decides step 10 `lag` into it
    r.step(r.hb(), r.pos(), SensorSample(10, {}, 10.0), dt=0.05)
    sent_at = []
    for k in range(1, 30):
        r.vt = 10.0 + lag + 0.05 * k
        out = r.step(r.hb(), r.pos(), dt=0.05)
        sent_at += [round(r.vt - 10, 2) for a in out if isinstance(a, SendSetpoint)]
    g = RT.guided_timeout_s(SC.world.step_s)
    assert sent_at and 0.65 <= max(sent_at) <= 0.75  # flown to 1.15..1.25 steps: past the next decision
    assert max(sent_at) + g <= RT.setpoint_life_steps * SC.world.step_s + 1e-9


def test_without_a_setpoint_life_setpoints_are_resent_as_long_as_the_robot_runs():
    rt = RuntimeSettings(sensor=SensorSource.SIM, setpoint_life_steps=0, setpoint_period_s=0.5)
    r = Rig(rt)
    r.fly()
    assert not [a for a in r.actions if isinstance(a, SetParam)]  # the vehicle's own GUID_TIMEOUT is left
    r.sample(10)
    sent = 0
    for k in range(1, 41):
        r.vt = 10 + 0.05 * k
        sent += sum(isinstance(a, SendSetpoint) for a in r.step(r.hb(), r.pos(), dt=0.05))
    assert sent == 2 / rt.setpoint_period_s == 4


def test_the_take_off_sets_guid_timeout_until_the_vehicle_echoes_it():
    r = Rig()
    want = SetParam("GUID_TIMEOUT", RT.guided_timeout_s(SC.world.step_s))
    out = r.step(RouterStatus(True), r.hb(CopterMode.STABILIZE, armed=False), VehicleLanded(LandedState.ON_GROUND),
                 r.pos())  # fmt: skip
    assert want in out
    assert want in r.ack(Request.SET_POSITION_RATE)  # with the next command: no echo yet
    r.step(ParamValue("GUID_TIMEOUT", 3.0))  # another value (the default): not confirmed
    assert want in r.ack(Request.SET_GUIDED) + r.step(r.hb(GUIDED, armed=False))
    r.step(ParamValue("GUID_TIMEOUT", want.value + 1e-8))  # REAL32 on the wire
    assert LogEvent.PARAM_SET in r.logs()
    out = r.ack(Request.ARM) + r.step(r.hb(GUIDED, armed=True)) + r.ack(Request.TAKEOFF)
    out += r.step(VehicleLanded(LandedState.IN_AIR), r.pos(), dt=0.5)
    assert not [a for a in out if isinstance(a, SetParam)] and LogEvent.AIRBORNE in r.logs(out)
    assert LogEvent.PARAM_UNCONFIRMED not in r.logs()


def test_a_robot_taking_off_announces_itself_still_once_a_step_so_that_searching_robots_keep_clear():
    r = Rig()
    r.vt = 100.0
    out = r.step(RouterStatus(True), r.hb(CopterMode.STABILIZE, armed=False), VehicleLanded(LandedState.ON_GROUND),
                 r.pos())  # fmt: skip
    assert r.m.phase == Phase.TAKING_OFF and not [a for a in out if isinstance(a, Publish)]  # no swarm step yet
    published = []
    for k in range(1, 31):  # 3 vehicle seconds of take-off, UTC known
        r.vt = 100.0 + 0.1 * k
        utc = SystemTime(STEP_EPOCH_UNIX_S + 5000.0 + 0.1 * k, r.vt)
        armed = k > 10  # on the ground and disarmed it announces nothing: no ghost of a robot that never flies
        hb = r.hb(CopterMode.GUIDED if armed else CopterMode.STABILIZE, armed=armed)
        published += [a.record for a in r.step(hb, utc, r.pos(), dt=0.1) if isinstance(a, Publish)]
    assert [p.step for p in published] == [5001, 5002, 5003]  # once a step, on the swarm's steps
    assert all(p.vel_mps == (0.0, 0.0) and p.pos_next_m == p.pos_m == (50.0, 60.0) for p in published)
    assert r.m.core is None  # the search has not begun: nothing of it is announced


def test_a_vehicle_that_never_echoes_guid_timeout_still_flies_and_the_robot_says_so():
    r = Rig()
    r.fly()
    assert LogEvent.PARAM_UNCONFIRMED in r.logs() and r.m.phase == Phase.SEARCHING
    assert sum(isinstance(a, SetParam) for a in r.actions) == 4  # with each of the four take-off commands


def test_a_decision_whose_own_computing_takes_it_past_the_send_window_is_held():
    r = Rig()
    ticks = iter([0.0, 0.8, 1.0, 1.0])  # the decision's timer: it starts at 0 and ends 0.8 s later
    r.m.timer = lambda: next(ticks, 1.0)
    r.fly()
    r.sample(10)  # (from here on the fake vehicle's clock runs with the fake wall clock; speed-up 1)
    assert r.m.stats.late_holds == 1  # taken on time, but its setpoint would leave 0.8 into the step
    ticks = iter([0.0, 0.01])
    out = r.sample(11)  # a decision that takes 10 ms is flown
    assert r.m.stats.late_holds == 1 and any(isinstance(a, SendSetpoint) for a in out)


def test_a_step_decided_too_late_to_fly_is_held_and_said_so():
    r = Rig()
    r.fly()
    r.sample(10)  # (from here on the fake vehicle's clock runs with the fake wall clock)
    r.sample(11)
    # The robot fell behind: vehicle time is at 12.8 s when the sample of step 12 (taken at 12.0) is decided,
    # past the step's send window (0.75): sent now, it would be flown past the step's life (12.0 + 1.25 s).
    r.vt = 12.8
    out = r.step(r.hb(), r.pos(), SensorSample(12, {}, 12.0), dt=0.05)
    assert [a for a in out if isinstance(a, SendSetpoint)] == [SendSetpoint(0.0, 0.0)]
    rec = next(a.record for a in out if isinstance(a, Publish))
    assert rec.step == 12 and rec.vel_mps == (0.0, 0.0) and rec.pos_next_m == (50.0, 60.0)
    assert r.m.stats.late_holds == 1 and r.logs(out).count(LogEvent.LATE_HOLD) == 1
    assert float(np.abs(r.m.core.vel_mps).max()) == 0.0  # the core knows the vehicle was told to stop
    # Back on time: step 13's sample is decided as it comes, and flown.
    out = r.sample(13)
    assert r.m.stats.late_holds == 1 and any(isinstance(a, SendSetpoint) for a in out)


def test_only_the_newest_of_several_waiting_samples_is_decided_on_and_the_gap_counts_as_missed():
    r = Rig()
    r.fly()
    r.sample(0)
    r.vt = 3.0
    out = r.step(r.hb(), r.pos(), SensorSample(1, {}, 1.0), SensorSample(2, {}, 2.0), SensorSample(3, {}, 3.0))
    assert [a.record.step for a in out if isinstance(a, Publish)] == [3]
    assert r.m.stats.missed_samples == 2 and r.m.stats.steps == 2


def test_an_operators_mode_change_is_obeyed_and_the_robot_waits_to_be_handed_back():
    r = Rig()
    r.fly()
    r.sample(0)
    out = r.step(r.hb(BRAKE), dt=0.05)
    assert r.m.phase == Phase.OPERATOR_HOLD and LogEvent.OPERATOR_OVERRIDE in r.logs(out)
    held = []
    for seq in range(1, 20):  # samples keep coming: none is decided on, no setpoint, no command
        r.vt = float(seq)
        held += r.step(r.hb(BRAKE), r.pos(), SensorSample(seq, {}, r.vt), dt=0.1)
    assert not [a for a in held if isinstance(a, SendSetpoint | SendCommand | Publish)]
    assert sum(isinstance(a, SendHeartbeat) for a in held) >= 5  # still visible to the vehicle
    out = r.step(r.hb(GUIDED), dt=0.05)
    assert r.m.phase == Phase.SEARCHING and LogEvent.HANDED_BACK in r.logs(out)
    assert any(isinstance(a, Publish) for a in r.sample(25))


def test_an_operator_landing_is_not_undone():
    r = Rig()
    r.fly()
    r.step(r.hb(LAND), dt=0.05)
    r.step(r.hb(LAND, armed=False), VehicleLanded(LandedState.ON_GROUND), dt=30.0)
    assert r.m.phase == Phase.OPERATOR_HOLD and not r.commands(r.actions[-5:])


def test_a_failsafe_landing_is_recovered_by_taking_off_again():
    r = Rig()
    r.fly()
    out = r.step(r.hb(LAND, failsafe=True), dt=0.05)
    assert r.m.phase == Phase.RECOVERING and LogEvent.RECOVER in r.logs(out)
    assert r.commands(out) == [SendCommand(Request.SET_POSITION_RATE, 0, RT.position_interval_s)]
    r.step(r.hb(LAND, armed=False, failsafe=True), VehicleLanded(LandedState.ON_GROUND))
    r.ack(Request.SET_POSITION_RATE)
    r.ack(Request.SET_GUIDED)
    r.step(r.hb(GUIDED, armed=False))
    r.ack(Request.ARM)
    r.ack(Request.TAKEOFF)
    assert r.m.phase == Phase.RECOVERING  # NAV_TAKEOFF accepted: not airborne until reported in the air
    out = r.step(r.hb(), VehicleLanded(LandedState.IN_AIR), dt=1.0)
    assert r.m.phase == Phase.SEARCHING and LogEvent.RESUMED in r.logs(out) and LogEvent.AIRBORNE not in r.logs(out)


def test_a_failed_recovery_is_logged_and_tried_again_after_the_retry_delay():
    r = Rig()
    r.fly()
    r.step(r.hb(LAND, armed=False, failsafe=True), VehicleLanded(LandedState.ON_GROUND), dt=0.05)
    r.ack(Request.SET_POSITION_RATE)
    out = r.ack(Request.SET_GUIDED, CommandResult.FAILED)
    assert r.m.phase == Phase.RECOVERING and LogEvent.RECOVER_FAILED in r.logs(out)
    assert r.commands(r.step(r.hb(LAND, armed=False), dt=RT.recover_retry_s / 2)) == []
    out = r.step(r.hb(LAND, armed=False), dt=RT.recover_retry_s)
    assert LogEvent.RECOVER in r.logs(out) and r.commands(out)[0].request == Request.SET_POSITION_RATE


def test_a_silent_vehicle_is_a_lost_link_the_robot_sends_nothing_and_resumes_when_it_speaks():
    r = Rig()
    r.fly()
    r.sample(0)
    r.step(dt=RT.vehicle_link_lost_after_s - 0.5)
    assert r.m.phase == Phase.SEARCHING
    out = r.step(dt=1.0)
    assert r.m.phase == Phase.LINK_LOST and LogEvent.LINK_LOST in r.logs(out) and r.m.stats.link_losses == 1
    quiet = [a for k in range(50) for a in r.step(dt=0.2) if not isinstance(a, Log)]
    assert quiet == []  # no heartbeat: a vehicle that still hears a blind robot falls back on its failsafe
    out = r.step(r.hb(), dt=0.1)
    assert r.m.phase == Phase.SEARCHING and LogEvent.LINK_RESTORED in r.logs(out)
    assert any(isinstance(a, Publish) for a in r.sample(30))


def test_a_link_lost_during_take_off_starts_the_take_off_over_when_the_vehicle_returns():
    r = Rig()
    r.step(RouterStatus(True), r.hb(CopterMode.STABILIZE, armed=False), VehicleLanded(LandedState.ON_GROUND))
    r.ack(Request.SET_POSITION_RATE)
    r.step(dt=RT.vehicle_link_lost_after_s + 0.1)
    assert r.m.phase == Phase.LINK_LOST
    out = r.step(r.hb(CopterMode.STABILIZE, armed=False), dt=0.1)
    assert r.m.phase == Phase.TAKING_OFF and r.commands(out)[0].request == Request.SET_POSITION_RATE


def test_a_stop_request_lands_the_vehicle_and_exits_cleanly_once_acknowledged():
    r = Rig()
    r.fly()
    out = r.step(StopRequested("signal SIGINT"), dt=0.05)
    assert r.m.phase == Phase.LANDING and r.commands(out) == [SendCommand(Request.LAND, 0)]
    out = r.ack(Request.LAND)
    assert out[-1] == Exit(0) and r.m.finished and r.m.exit_code == 0
    assert r.step(r.hb(), dt=1.0) == []  # done: nothing more


def test_a_stop_before_any_vehicle_answered_exits_at_once():
    r = Rig()
    out = r.step(StopRequested())
    assert out[-1] == Exit(0) and not r.commands(out)


def test_a_landing_nobody_acknowledges_is_given_up_quickly():
    r = Rig()
    r.fly()
    r.step(StopRequested(), dt=0.05)
    r.step(dt=0.6)
    out = r.step(dt=0.6)
    assert out[-1] == Exit(0)


def _record(rid: int, step: int, x: float = 80.0) -> StateRecord:
    return StateRecord(rid, step, (x, 60.0), (0.0, 0.0), SearchMode.ROAMING, None, (None,), (None,), (None,), (None,),
                       (-(10**9),), (False,))  # fmt: skip


def test_bad_peer_data_is_counted_and_logged_and_good_data_kept_newest_first():
    r = Rig()
    r.fly()
    for k in range(25):
        r.step(PeerBad("swarmctl/s/state/0/0/9", f"junk {k}"))
    assert r.m.stats.bad_messages == 25
    assert sum(1 for e in r.logs() if e == LogEvent.BAD_MESSAGE) == 20  # the first 20; all are counted
    r.step(PeerState(_record(2, 5)), PeerState(_record(2, 4, x=999.0)), PeerState(_record(0, 9)))
    assert set(r.m.neighbours) == {2} and r.m.neighbours[2].step == 5  # older ignored, own echo ignored
    out = r.step(PeerJoined(3), PeerLeft(2), PeerLeft(0))
    assert 2 not in r.m.neighbours
    assert [(a.event, a.fields) for a in out if isinstance(a, Log)] == [
        (LogEvent.PEER_JOINED, {"peer": 3}), (LogEvent.PEER_LEFT, {"peer": 2})]  # fmt: skip


def test_neighbours_heard_are_used_while_fresh_and_logged_when_the_set_changes():
    r = Rig()
    r.fly()
    r.step(PeerState(_record(2, 0)))
    out = r.sample(1)
    (nb,) = [a for a in out if isinstance(a, Log) and a.event == LogEvent.NEIGHBOURS]
    assert nb.fields == {"ids": [2]} and nb.step == 1
    out = r.sample(1 + RT.neighbour_fresh_steps + 1)  # the record of step 0 is now stale
    (nb,) = [a for a in out if isinstance(a, Log) and a.event == LogEvent.NEIGHBOURS]
    assert nb.fields == {"ids": []}


@pytest.mark.parametrize("phase_events", ["searching", "holding"])
def test_a_failsafe_during_an_operator_hold_is_recovered_too(phase_events):
    r = Rig()
    r.fly()
    if phase_events == "holding":
        r.step(r.hb(BRAKE), dt=0.05)
        assert r.m.phase == Phase.OPERATOR_HOLD
    r.step(r.hb(LAND, failsafe=True), dt=0.05)
    assert r.m.phase == Phase.RECOVERING


def test_a_brake_failsafe_in_the_air_is_recovered_by_guided_alone_once_a_heartbeat_shows_it():
    r = Rig()
    r.fly()
    r.step(r.hb(BRAKE, failsafe=True), dt=0.05)  # still flying: the vehicle braked and holds
    assert r.m.phase == Phase.RECOVERING
    r.ack(Request.SET_POSITION_RATE)
    out = r.ack(Request.SET_GUIDED)
    assert r.m.phase == Phase.RECOVERING and not r.commands(out)  # the last heartbeat still says BRAKE
    out = r.step(r.hb(BRAKE, failsafe=True), dt=0.1)  # a stale one: nothing is decided on it
    assert r.m.phase == Phase.RECOVERING and LogEvent.RECOVER not in r.logs(out) and not r.commands(out)
    out = r.step(r.hb(GUIDED), dt=0.1)
    assert r.m.phase == Phase.SEARCHING and LogEvent.RESUMED in r.logs(out)
    assert [c.request for c in r.commands(r.actions)].count(Request.ARM) == 1  # only the first take-off armed


def test_guided_accepted_but_never_reported_is_a_failed_recovery():
    r = Rig()
    r.fly()
    r.step(r.hb(BRAKE, failsafe=True), dt=0.05)
    r.ack(Request.SET_POSITION_RATE)
    r.ack(Request.SET_GUIDED)
    out = r.step(r.hb(BRAKE), dt=RT.command_timeout_s * RT.command_tries + 0.1)
    assert LogEvent.RECOVER_FAILED in r.logs(out) and r.m.phase == Phase.RECOVERING


def test_a_climb_that_times_out_during_a_recovery_is_retried_not_fatal():
    r = Rig()
    r.fly()
    r.step(r.hb(LAND, armed=False, failsafe=True), VehicleLanded(LandedState.ON_GROUND), dt=0.05)
    r.ack(Request.SET_POSITION_RATE)
    r.ack(Request.SET_GUIDED)
    r.step(r.hb(GUIDED, armed=False))
    r.ack(Request.ARM)
    r.ack(Request.TAKEOFF)
    out = r.step(r.hb(GUIDED), dt=RT.takeoff_timeout_s + 1.0)
    assert r.m.phase == Phase.RECOVERING and LogEvent.RECOVER_FAILED in r.logs(out) and r.m.exit_code is None


@pytest.mark.parametrize("where", ["recovering", "holding"])
def test_a_link_lost_while_recovering_or_holding_is_held_and_resumed(where):
    r = Rig()
    r.fly()
    r.step(r.hb(LAND, failsafe=True) if where == "recovering" else r.hb(BRAKE), dt=0.05)
    lost_in = r.m.phase
    out = r.step(dt=RT.vehicle_link_lost_after_s + 0.1)
    assert r.m.phase == Phase.LINK_LOST and LogEvent.LINK_LOST in r.logs(out)
    out = r.step(r.hb(LAND, failsafe=True) if where == "recovering" else r.hb(BRAKE), dt=0.1)
    if lost_in == Phase.RECOVERING:  # the recovery starts over
        assert r.m.phase == Phase.RECOVERING and r.commands(out)[0].request == Request.SET_POSITION_RATE
    else:  # back to searching, where the mode check finds the operator still holding
        assert r.m.phase == Phase.OPERATOR_HOLD


@pytest.mark.parametrize("where", ["link_lost", "taking_off"])
def test_a_stop_request_lands_from_any_phase(where):
    r = Rig()
    if where == "taking_off":
        r.step(RouterStatus(True), r.hb(CopterMode.STABILIZE, armed=False), VehicleLanded(LandedState.ON_GROUND))
    else:
        r.fly()
        r.step(dt=RT.vehicle_link_lost_after_s + 0.1)
    assert r.m.phase == (Phase.TAKING_OFF if where == "taking_off" else Phase.LINK_LOST)
    out = r.step(StopRequested(), dt=0.05)
    assert r.m.phase == Phase.LANDING and SendCommand(Request.LAND, 0) in out
    assert r.ack(Request.LAND)[-1] == Exit(0)


def test_a_peer_whose_token_went_is_not_brought_back_by_a_late_message_until_it_joins_again():
    r = Rig()
    r.fly()
    r.step(PeerState(_record(2, 5)))
    r.step(PeerLeft(2), PeerState(_record(2, 6)))  # its last message was still in flight
    assert 2 not in r.m.neighbours
    r.step(PeerJoined(2), PeerState(_record(2, 40)))
    assert r.m.neighbours[2].step == 40


# ---------------------------------------------------------------- the robot's own step clock


class ClockRig(Rig):
    """A vehicle whose clock runs `speedup` times the robot's, with or without UTC; no SIGSEQ."""

    def __init__(self, runtime: RuntimeSettings, speedup: float = 20.0, utc: bool = True):
        super().__init__(runtime)
        self.speedup, self.utc = speedup, utc
        self.boot_now = self.now

    def tick(self, dt: float, *events) -> list:
        """dt robot seconds pass; the vehicle reports its position (and UTC) at the end."""
        self.vt = (self.now + dt - self.boot_now) * self.speedup
        extra = [SystemTime(STEP_EPOCH_UNIX_S + 1000.0 + self.vt, self.vt)] if self.utc else []
        return self.step(self.hb(), VehiclePosition(50.0, 60.0, 10.0, self.vt, 1.0, 0.0), *extra, *events, dt=dt)

    def decisions(self, out=None) -> list[int]:
        return [a.record.step for a in (self.actions if out is None else out)
                if isinstance(a, Publish) and a.record.sensed is not None and a.record.step >= 0
                and a.record.sensed]  # fmt: skip

    def published(self) -> list[StateRecord]:
        return [a.record for a in self.actions if isinstance(a, Publish)]


def _fly_on_clock(r: ClockRig) -> None:
    r.step(RouterStatus(True), r.hb(CopterMode.STABILIZE, armed=False), VehicleLanded(LandedState.ON_GROUND))
    r.tick(0.01)
    r.ack(Request.SET_POSITION_RATE)
    r.ack(Request.SET_GUIDED)
    r.step(r.hb(GUIDED, armed=False))
    r.ack(Request.ARM)
    r.step(r.hb(GUIDED, armed=True))
    r.ack(Request.TAKEOFF)
    for _ in range(40):  # a second of the robot's clock: the rate is learnt
        r.tick(0.025)
    r.tick(0.001, VehicleLanded(LandedState.IN_AIR))
    assert r.m.phase == Phase.SEARCHING


def test_without_sigseq_the_robot_steps_on_its_own_clock_at_the_vehicles_pace_on_utc_steps():
    r = ClockRig(RuntimeSettings(sensor=SensorSource.MAVLINK), speedup=20.0)
    _fly_on_clock(r)
    assert r.m.clock.rate == pytest.approx(20.0, rel=0.01)
    start = len(r.actions)
    for _ in range(200):  # 2 robot s = 40 vehicle s = 40 steps; readings every 10 ms of robot time
        r.tick(0.01, SensorReading({0: 0.2}))
    steps = [a.record.step for a in r.actions[start:] if isinstance(a, Publish)]
    assert len(steps) in (39, 40, 41) and steps == sorted(set(steps))  # one decision per step, none twice
    assert steps == list(range(steps[0], steps[0] + len(steps)))  # consecutive: none skipped
    mission_s = 1000.0 + r.vt  # UTC since STEP_EPOCH_UNIX_S: every robot on UTC numbers steps alike
    assert steps[-1] == math.floor((mission_s - RuntimeSettings().sensor_latency_s) / SC.world.step_s)
    assert r.m.stats.stale_steps == 0 and r.m.stats.steps == len(steps)
    clock = next(a for a in r.actions if isinstance(a, Log) and a.event == LogEvent.STEP_CLOCK)
    assert clock.fields["basis"] == "utc" and clock.fields["first_step"] == steps[0]


def test_a_silent_sensor_is_coasted_on_counted_logged_and_survived():
    r = ClockRig(RuntimeSettings(sensor=SensorSource.MAVLINK, sensor_silent_after_steps=3), speedup=10.0)
    _fly_on_clock(r)
    for _ in range(50):  # 5 steps with readings
        r.tick(0.01, SensorReading({0: 0.2}))
    assert r.m.stats.stale_steps == 0
    for _ in range(100):  # 10 steps of silence
        r.tick(0.01)
    assert r.m.phase == Phase.SEARCHING  # still flying, still deciding
    assert 9 <= r.m.stats.stale_steps <= 11 and r.m.stats.sensor_silences == 1
    assert r.logs().count(LogEvent.SENSOR_SILENT) == 1
    silent = [p for p in r.published()[-5:]]
    assert all(not p.sensed for p in silent)  # nothing read: neighbours take no negative information from it
    assert r.m.core is not None and bool(r.m.core.kf_on[0, 0])  # the filter coasts on its prediction
    for _ in range(20):
        r.tick(0.01, SensorReading({0: 0.21}))
    assert r.logs().count(LogEvent.SENSOR_BACK) == 1 and r.published()[-1].sensed


def test_with_the_sim_source_a_missing_sigseq_is_coasted_on_one_step_late():
    r = ClockRig(RuntimeSettings(sensor=SensorSource.SIM), speedup=10.0)
    _fly_on_clock(r)
    for _ in range(60):  # no SensorSample at all: steps still come, a step late, all stale
        r.tick(0.01)
    assert r.m.stats.steps >= 4 and r.m.stats.stale_steps == r.m.stats.steps
    # a step late is past its setpoint's send window: the robot holds on each, and says so
    assert r.m.stats.late_holds == r.m.stats.steps
    assert all(p.vel_mps == (0.0, 0.0) for p in r.published() if p.step >= 0)


def test_without_utc_the_boot_clock_numbers_the_steps():
    r = ClockRig(RuntimeSettings(sensor=SensorSource.MAVLINK), speedup=5.0, utc=False)
    _fly_on_clock(r)
    for _ in range(int(UTC_WAIT_S / 0.01) - 5):  # it hovers, waiting for the vehicle's UTC
        r.tick(0.01, SensorReading({}))
    assert r.m.stats.steps == 0 and LogEvent.STEP_CLOCK not in r.logs()
    for _ in range(100):
        r.tick(0.01, SensorReading({}))
    clock = next(a for a in r.actions if isinstance(a, Log) and a.event == LogEvent.STEP_CLOCK)
    assert clock.fields["basis"] == "boot" and r.m.stats.steps > 0
    assert r.published()[-1].step == math.floor((r.vt - RuntimeSettings().sensor_latency_s) / SC.world.step_s)


def test_a_vehicle_far_from_the_swarm_origin_is_refused_in_one_line():
    r = Rig()
    out = r.step(RouterStatus(True), r.hb(CopterMode.STABILIZE, armed=False), VehiclePosition(2.5e6, -1e5, 0.0, 1.0))
    assert r.m.phase == Phase.LANDING and LogEvent.ERROR in r.logs(out)  # no take-off: a landing, to be sure
    out = r.ack(Request.LAND)
    assert r.m.phase == Phase.DONE and r.m.exit_code == 1
    (ex,) = [a for a in out if isinstance(a, Exit)]
    assert "km from the swarm's area" in ex.reason and "\n" not in ex.reason and "--origin" in ex.reason


def test_bad_sensor_readings_are_counted_and_the_first_logged():
    r = Rig()
    r.fly()
    for k in range(25):
        r.step(SensorBad("mavlink 1/158", f"SIG0 = nan ({k})"))
    assert r.m.stats.bad_readings == 25 and r.logs().count(LogEvent.BAD_READING) == 20
    assert r.m.phase == Phase.SEARCHING


def test_a_peer_numbering_steps_on_another_clock_is_dropped_counted_and_logged_once():
    r = Rig()
    r.fly()
    r.sample(5000)
    for _ in range(3):
        r.step(PeerState(_record(2, 12)))  # a boot-clock peer among UTC-clock robots
    assert 2 not in r.m.neighbours and r.m.stats.bad_messages == 3
    bad = [a for a in r.actions if isinstance(a, Log) and a.event == LogEvent.BAD_MESSAGE]
    assert len(bad) == 1 and "another step clock" in bad[0].fields["error"]
    r.step(PeerState(_record(3, 5000)))
    assert 3 in r.m.neighbours


def test_a_later_nothing_detected_overrides_an_earlier_detection_of_the_same_step():
    r = ClockRig(RuntimeSettings(sensor=SensorSource.MAVLINK), speedup=10.0)
    _fly_on_clock(r)
    for _ in range(30):
        r.tick(0.01, SensorReading({0: 0.2}))
    assert r.m.core is not None and bool(r.m.core.kf_on[0, 0])
    for _ in range(30):  # a detection early in each step, then the same frequency reported empty
        r.tick(0.005, SensorReading({0: 0.2}))
        r.tick(0.005, SensorReading({0: math.nan}))
    assert not bool(r.m.core.kf_on[0, 0]) and r.m.stats.stale_steps == 0


def test_no_arming_before_the_vehicle_reports_a_position_and_a_clear_error_if_it_never_does():
    rt = RuntimeSettings(sensor=SensorSource.SIM, vehicle_wait_s=2.0)
    r = Rig(rt)
    r.step(RouterStatus(True), r.hb(CopterMode.STABILIZE, armed=False), VehicleLanded(LandedState.ON_GROUND))
    r.ack(Request.SET_POSITION_RATE)
    r.ack(Request.SET_GUIDED)
    assert r.commands(r.step(r.hb(GUIDED, armed=False))) == []
    r.step(r.hb(GUIDED, armed=False), dt=1.0)
    assert r.m.phase == Phase.TAKING_OFF and not any(c.request == Request.ARM for c in r.commands(r.actions))
    r.step(r.hb(GUIDED, armed=False), dt=1.5)
    out = r.ack(Request.LAND)
    (ex,) = [a for a in out if isinstance(a, Exit)]
    assert ex.code == 1 and ex.reason == "no position (GPS fix) from vehicle 1 within 2 s"


def _published(out) -> list[StateRecord]:
    return [a.record for a in out if isinstance(a, Publish)]


def test_a_close_neighbour_falling_silent_makes_the_robot_hold_still_until_it_is_heard_again():
    """A partition (or a dead radio): separation cannot see a neighbour it no longer hears, so a robot
    that was close holds still, says so in its own message, and moves again once it is heard."""
    r = Rig()
    r.fly()
    r.step(PeerState(_record(2, 0, x=60.0)))  # 10 m away
    r.step(PeerState(_record(3, 0, x=500.0)))  # 450 m away: its silence holds nobody
    out = r.sample(1)
    assert LogEvent.NEIGHBOUR_LOST not in r.logs(out)
    r.sample(2)
    out = r.sample(3)  # nothing from robot 2 since step 0: lost_neighbour_after_steps (2) have passed
    (lost,) = [a for a in out if isinstance(a, Log) and a.event == LogEvent.NEIGHBOUR_LOST]
    assert lost.fields["peer"] == 2
    sp = [a for a in out if isinstance(a, SendSetpoint)]
    assert sp and sp[-1].east_mps == 0.0 and sp[-1].north_mps == 0.0
    (rec,) = _published(out)
    assert rec.vel_mps == (0.0, 0.0) and rec.pos_next_m == rec.pos_m  # neighbours must not expect it to move
    r.sample(4)
    assert r.m.stats.lost_neighbour_holds == 2
    out = r.step(PeerState(_record(2, 4, x=60.0)))  # heard again
    assert [a.fields for a in out if isinstance(a, Log) and a.event == LogEvent.NEIGHBOUR_BACK] == [
        {"peer": 2, "steps": 4}]  # fmt: skip
    r.sample(5)
    assert r.m.stats.lost_neighbour_holds == 2  # free again


def test_a_close_neighbour_whose_token_goes_is_held_for_too():
    r = Rig()
    r.fly()
    r.step(PeerState(_record(2, 0, x=70.0)))
    r.sample(1)
    r.step(PeerLeft(2))  # a partition also takes the liveliness token away
    out = r.sample(2)
    assert LogEvent.NEIGHBOUR_LOST in r.logs(out) and r.m.stats.lost_neighbour_holds == 1
    assert r.m.lost_hold_m == 2 * (RT.lost_neighbour_after_steps + 1) * 5.0 * 1.0 + SC.model.separation_margin_m


def _armed_awaiting_take_off() -> Rig:
    """A rig whose vehicle is in GUIDED and armed, its NAV_TAKEOFF just sent (attempt 0)."""
    r = Rig()
    r.step(RouterStatus(True), r.hb(CopterMode.STABILIZE, armed=False), VehicleLanded(LandedState.ON_GROUND), r.pos())
    r.ack(Request.SET_POSITION_RATE)
    r.ack(Request.SET_GUIDED)
    r.step(r.hb(GUIDED, armed=False))
    r.ack(Request.ARM)
    return r


def test_a_take_off_whose_ack_was_lost_is_not_undone_by_the_retry_being_refused():
    """The first NAV_TAKEOFF was taken but its ACK lost; the retry is refused (already taking off):
    the climb decides, not the refusal (found by the fault suite's ACK-dropping proxy)."""
    r = _armed_awaiting_take_off()
    out = r.step(r.hb(GUIDED, armed=True), dt=RT.command_timeout_s)  # the take-off's ACK never came: retried
    assert [(c.request, c.attempt) for c in r.commands(out)] == [(Request.TAKEOFF, 1)]
    r.ack(Request.TAKEOFF, CommandResult.FAILED)
    assert r.m.phase == Phase.TAKING_OFF
    out = r.step(VehicleLanded(LandedState.IN_AIR), r.pos(), dt=0.5)
    assert LogEvent.AIRBORNE in r.logs(out) and r.m.phase == Phase.SEARCHING


def _error(out: list) -> str:
    (error,) = [a.fields["error"] for a in out if isinstance(a, Log) and a.event == LogEvent.ERROR]
    return error


def _take_off_refused_on_a_retry(armed_for_s: float) -> Rig:
    """Every NAV_TAKEOFF lost (a lossy radio): retried, and the retry refused. The last heartbeat that
    showed the vehicle armed came `armed_for_s` vehicle seconds after the arm, and the robot's telemetry
    still shows it armed (heartbeats come at 1 Hz: a disarm is not heard yet). This is the fault
    suite's lossy-radio failure."""
    r = _armed_awaiting_take_off()
    r.vt = armed_for_s
    out = r.step(r.pos(), r.hb(GUIDED, armed=True), dt=RT.command_timeout_s)
    assert [(c.request, c.attempt) for c in r.commands(out)] == [(Request.TAKEOFF, 1)]  # retried
    out = r.ack(Request.TAKEOFF, CommandResult.FAILED)
    assert r.commands(out) == [] and r.m.phase == Phase.TAKING_OFF  # no evidence yet either way
    return r


def test_a_take_off_lost_until_the_vehicle_disarmed_itself_is_armed_again():
    """It used to wait for a climb that never came, give up after takeoff_timeout_s and exit. Now two
    heartbeats in a row after the refusal show the vehicle disarmed on the ground in GUIDED, armed
    about as long as its auto-disarm takes: it is armed again."""
    r = _take_off_refused_on_a_retry(RT.auto_disarm_s - 0.5)
    out = r.step(r.hb(GUIDED, armed=True), dt=0.1)  # sent before the refusal, held back by the radio
    out += r.step(r.hb(GUIDED, armed=False), dt=0.5)  # the disarm, heard at last: one is not enough
    assert r.commands(out) == [] and LogEvent.REARM not in r.logs(out)
    out = r.step(r.hb(GUIDED, armed=False), dt=0.5)
    assert r.commands(out) == [SendCommand(Request.ARM, 0)] and r.m.phase == Phase.TAKING_OFF
    (rearm,) = [a for a in out if isinstance(a, Log) and a.event == LogEvent.REARM]
    # armed 9.5 s to the last armed heartbeat; measured from the ARM's ACK, a lower bound (9.47 s here)
    assert rearm.fields["rearms"] == 1 and RT.auto_disarm_s - 0.6 < rearm.fields["armed_s"] <= RT.auto_disarm_s - 0.5
    assert r.commands(r.ack(Request.ARM)) == [SendCommand(Request.TAKEOFF, 0, RT.altitude_m)]
    r.step(r.hb(GUIDED, armed=True))
    r.ack(Request.TAKEOFF)
    out = r.step(VehicleLanded(LandedState.IN_AIR), r.pos(), dt=0.5)
    assert LogEvent.AIRBORNE in r.logs(out) and r.m.phase == Phase.SEARCHING


def test_the_heartbeats_that_show_the_disarm_may_come_in_one_batch():
    """A stall (or a loaded robot) can deliver the refusal's heartbeats at once, beyond the judging
    window: the verdict, reached on the second, stands."""
    r = _take_off_refused_on_a_retry(RT.auto_disarm_s)
    out = r.step(*[r.hb(GUIDED, armed=False) for _ in range(5)], dt=0.5)
    assert r.commands(out) == [SendCommand(Request.ARM, 0)] and LogEvent.REARM in r.logs(out)


def test_a_vehicle_a_failsafe_disarmed_is_not_re_armed():
    """A GCS or battery failsafe disarms a landed vehicle without a mode change: not an auto-disarm
    before a take-off, and not the robot's to undo."""
    r = _take_off_refused_on_a_retry(RT.auto_disarm_s)
    out = [a for _ in range(3) for a in r.step(r.hb(GUIDED, armed=False, failsafe=True), dt=0.5)]
    assert Request.ARM not in [c.request for c in r.commands(out)] and LogEvent.REARM not in r.logs()


def test_an_armed_heartbeat_held_back_past_the_refusal_does_not_lengthen_the_time_armed():
    """Armed 6 s (then disarmed by someone), one armed heartbeat arriving late: still too short."""
    r = _take_off_refused_on_a_retry(RT.auto_disarm_s - 4.0)
    r.vt += 3.0  # taken as the time armed, it would pass for an auto-disarm (6 + 3 >= 10 - 2.5)
    on_ground = VehiclePosition(50.0, 60.0, 0.0, r.vt)
    out = r.step(on_ground, r.hb(GUIDED, armed=True), dt=3.0)  # held back: it counts for nothing now
    out += r.step(r.hb(GUIDED, armed=False), dt=0.5) + r.step(r.hb(GUIDED, armed=False), dt=0.5)
    assert Request.ARM not in [c.request for c in r.commands(out)] and r.m.phase == Phase.LANDING


def test_a_vehicle_disarmed_sooner_than_its_auto_disarm_is_left_on_the_ground():
    """Disarmed well before DISARM_DELAY: someone else did it (an operator, a check). Not re-armed."""
    r = _take_off_refused_on_a_retry(RT.auto_disarm_s - 4.0)
    out = r.step(r.hb(GUIDED, armed=False), dt=0.5) + r.step(r.hb(GUIDED, armed=False), dt=0.5)
    assert Request.ARM not in [c.request for c in r.commands(out)] and LogEvent.REARM not in r.logs(out)
    assert r.m.phase == Phase.LANDING and "sooner than its auto-disarm (10 s), so by someone else" in _error(out)


def test_re_arming_is_off_with_auto_disarm_0():
    r = _take_off_refused_on_a_retry(60.0)
    r.m.runtime = dataclasses.replace(RT, auto_disarm_s=0.0)
    out = r.step(r.hb(GUIDED, armed=False), dt=0.5) + r.step(r.hb(GUIDED, armed=False), dt=0.5)
    assert r.m.phase == Phase.LANDING and LogEvent.REARM not in r.logs() and "auto_disarm_s = 0" in _error(out)


def test_a_take_off_re_arms_at_most_twice_then_gives_up():
    r = _take_off_refused_on_a_retry(RT.auto_disarm_s)
    for n in (1, 2, 3):
        out = r.step(r.hb(GUIDED, armed=False), dt=0.5) + r.step(r.hb(GUIDED, armed=False), dt=0.5)
        if n == 3:
            break
        assert r.commands(out) == [SendCommand(Request.ARM, 0)]
        r.ack(Request.ARM)
        r.vt += RT.auto_disarm_s
        out = r.step(r.pos(), r.hb(GUIDED, armed=True), dt=RT.command_timeout_s)  # every take-off lost again
        assert [(c.request, c.attempt) for c in r.commands(out)] == [(Request.TAKEOFF, 1)]
        r.ack(Request.TAKEOFF, CommandResult.FAILED)
    assert r.logs().count(LogEvent.REARM) == 2 and r.m.phase == Phase.LANDING
    assert "disarmed itself before taking off 3 times" in _error(out)


def test_a_lost_link_restarts_the_take_off_but_not_its_re_arm_budget():
    """A link lost and found again mid take-off starts the sequence over; the re-arms it already used
    still count (else a link that keeps dropping would re-arm without end)."""
    r = _take_off_refused_on_a_retry(RT.auto_disarm_s)
    r.step(r.hb(GUIDED, armed=False), dt=0.5)
    r.step(r.hb(GUIDED, armed=False), dt=0.5)
    assert r.logs().count(LogEvent.REARM) == 1
    r.step(dt=RT.vehicle_link_lost_after_s + 0.1)
    assert r.m.phase == Phase.LINK_LOST
    out = r.step(r.hb(GUIDED, armed=False), dt=0.1)
    assert LogEvent.LINK_RESTORED in r.logs(out) and r.m.phase == Phase.TAKING_OFF
    assert r.m._rearms == 1  # noqa: SLF001 (the budget itself: the sequence's commands start over)


def test_a_vehicle_an_operator_took_to_another_mode_is_not_re_armed():
    """The retry was refused because an operator took the vehicle out of GUIDED (LOITER), and it then
    disarmed on the ground (by the operator, or by its own DISARM_DELAY, which changes no mode). An
    operator's mode change is obeyed: the robot does not arm it."""
    r = _take_off_refused_on_a_retry(RT.auto_disarm_s)
    loiter = CopterMode.LOITER
    out = [a for _ in range(5) for a in r.step(r.hb(loiter, armed=False), dt=0.5)]
    assert Request.ARM not in [c.request for c in r.commands(out)] and LogEvent.REARM not in r.logs()


def test_a_vehicle_seen_up_after_the_refusal_and_then_disarmed_is_not_re_armed():
    """The refused retry's first attempt was taken (the vehicle climbs); it is then landed and disarmed
    (an operator, a crash check). That is no auto-disarm before a take-off: it is not armed again."""
    r = _take_off_refused_on_a_retry(RT.auto_disarm_s)
    r.step(r.hb(GUIDED, armed=True), VehicleLanded(LandedState.TAKEOFF), dt=0.5)
    out = r.step(VehicleLanded(LandedState.ON_GROUND), r.hb(GUIDED, armed=False), dt=0.5)
    out += r.step(r.hb(GUIDED, armed=False), dt=0.5)
    assert Request.ARM not in [c.request for c in r.commands(out)] and LogEvent.REARM not in r.logs()


def test_a_vehicle_seen_above_the_ground_after_the_refusal_is_not_re_armed_when_it_lands():
    """The same, told by the vehicle's altitude (its 4 Hz positions) before its landed state."""
    r = _take_off_refused_on_a_retry(RT.auto_disarm_s)
    r.step(r.hb(GUIDED, armed=True), VehiclePosition(50.0, 60.0, 4.0, r.vt + 1.0), dt=0.5)
    out = r.step(VehiclePosition(50.0, 60.0, 0.0, r.vt + 5.0), r.hb(GUIDED, armed=False), dt=0.5)
    out += r.step(r.hb(GUIDED, armed=False), dt=0.5)
    assert Request.ARM not in [c.request for c in r.commands(out)] and LogEvent.REARM not in r.logs()


def test_a_disarm_heard_only_after_the_first_heartbeats_after_the_refusal_is_not_re_armed():
    """An auto-disarm before the refusal shows in the heartbeats right after it. Armed in the first
    REFUSAL_HEARTBEATS (the vehicle climbing, or armed by someone), a disarm later is no auto-disarm
    that explains the refusal: the climb decides (and its timeout gives up)."""
    r = _take_off_refused_on_a_retry(RT.auto_disarm_s)
    for _ in range(3):
        r.step(r.hb(GUIDED, armed=True), dt=0.5)
    out = r.step(r.hb(GUIDED, armed=False), dt=0.5) + r.step(r.hb(GUIDED, armed=False), dt=0.5)
    assert Request.ARM not in [c.request for c in r.commands(out)] and r.m.phase == Phase.TAKING_OFF


def test_a_disarm_after_an_accepted_take_off_is_not_re_armed():
    """Only a refused retry can mean "never taken": a vehicle disarmed after an accepted NAV_TAKEOFF
    (an operator on the ground) is not armed again; the climb's timeout gives up."""
    r = _armed_awaiting_take_off()
    r.step(r.hb(GUIDED, armed=True))
    r.ack(Request.TAKEOFF)
    r.vt = 30.0
    out = r.step(r.pos(), r.hb(GUIDED, armed=False), dt=0.5) + r.step(r.hb(GUIDED, armed=False), dt=0.5)
    assert r.commands(out) == [] and r.m.phase == Phase.TAKING_OFF
    r.step(r.hb(GUIDED, armed=False), dt=RT.takeoff_timeout_s)
    assert r.m.phase == Phase.LANDING and LogEvent.REARM not in r.logs()


def test_a_retry_refused_before_any_heartbeat_showed_the_arm_waits_for_the_climb():
    """The last heartbeat the robot has predates its arm (the radio lost those after it); the first
    NAV_TAKEOFF was taken, its ACK lost, the retry refused. Telemetry from before the refusal shows
    "disarmed": it must not read as the vehicle disarming itself, which would land a vehicle taking off."""
    r = _armed_awaiting_take_off()
    out = r.step(dt=RT.command_timeout_s)
    assert [(c.request, c.attempt) for c in r.commands(out)] == [(Request.TAKEOFF, 1)]
    assert not r.m.telemetry.armed
    out = r.ack(Request.TAKEOFF, CommandResult.FAILED) + r.step(dt=0.5)
    assert r.m.phase == Phase.TAKING_OFF and r.commands(out) == []
    out = r.step(r.hb(GUIDED, armed=True), VehicleLanded(LandedState.IN_AIR), r.pos(), dt=0.5)
    assert LogEvent.AIRBORNE in r.logs(out) and r.m.phase == Phase.SEARCHING


def test_auto_disarm_below_the_slack_is_refused_in_one_line():
    with pytest.raises(ConfigError, match="auto_disarm_s must be 0 .never re-arm. or at least 5 s"):
        RuntimeSettings(auto_disarm_s=3.0)
    assert RuntimeSettings(auto_disarm_s=0.0).auto_disarm_s == 0.0


def test_a_robot_restarted_over_a_flying_vehicle_before_its_landed_state_takes_it_back():
    """Restarted mid-flight (the fault suite's same-id restart): the 1 Hz landed state not heard yet,
    the vehicle armed and 10 m up by its positions. No take-off is sent, and one refused would not
    fail the robot: the climb decides."""
    r = Rig()
    r.step(RouterStatus(True), r.hb(GUIDED, armed=True), r.pos())  # no VehicleLanded yet
    r.ack(Request.SET_POSITION_RATE)
    r.ack(Request.SET_GUIDED)
    out = r.step(r.hb(GUIDED, armed=True))
    assert Request.TAKEOFF not in [c.request for c in r.commands(out)] and r.m.phase == Phase.TAKING_OFF
    r.ack(Request.TAKEOFF, CommandResult.FAILED)  # even so: a refusal while up is not a failure
    assert r.m.phase == Phase.TAKING_OFF
    out = r.step(VehicleLanded(LandedState.IN_AIR), r.pos(), dt=0.5)
    assert LogEvent.AIRBORNE in r.logs(out) and r.m.phase == Phase.SEARCHING


def test_a_first_take_off_refused_is_still_a_clear_failure():
    r = _armed_awaiting_take_off()
    r.ack(Request.TAKEOFF, CommandResult.FAILED)
    assert r.m.phase == Phase.LANDING


def test_a_neighbour_silent_beyond_the_hold_limit_is_forgotten_and_the_robot_moves_again():
    rt = RuntimeSettings(sensor=SensorSource.SIM, lost_neighbour_hold_max_steps=5)
    r = Rig(rt)
    r.fly()
    r.step(PeerState(_record(2, 0, x=60.0)))
    for seq in range(1, 10):
        out = r.sample(seq)
    # held at steps 3, 4, 5 (the limit counts from the step it was last heard, 0); forgotten at 6, for good
    assert r.m.stats.lost_neighbour_holds == 3
    assert [a.fields for a in r.actions if isinstance(a, Log) and a.event == LogEvent.NEIGHBOUR_FORGOTTEN] == [
        {"peer": 2, "steps": 6}]  # fmt: skip
    assert LogEvent.NEIGHBOUR_LOST not in r.logs(out) and 2 not in r.m.neighbours


def test_a_grounded_robot_arms_only_once_no_neighbour_is_over_it():
    """A vehicle on the ground is announced only once armed, so a searching robot may be flying over it:
    it must not climb into it. Arming waits (logged as the neighbour it waits for changes) while a
    neighbour heard lately is predicted within the take-off clearance, and goes ahead once it has flown on."""
    r = Rig()
    _on_the_ground_in_guided(r)
    w = SC.world
    assert r.m.takeoff_clearance_m(0.0) == 2 * w.robot_radius_m + SC.model.separation_margin_m + w.vmax_mps * w.step_s
    assert r.m.takeoff_clearance_m(0.0) < w.release_min_spacing_m  # a neighbour climbing beside us is no bar
    clear = r.m.takeoff_clearance_m(w.vmax_mps)
    assert clear == r.m.takeoff_clearance_m(0.0) + w.vmax_mps * w.step_s
    # flying our way at Vmax, announced where it is now (its next position: the record's own step)
    fast = dataclasses.replace(_record(2, 7, x=50.0 + clear - 0.5), vel_mps=(-w.vmax_mps, 0.0))
    fast = dataclasses.replace(fast, pos_next_m=fast.pos_m)
    out = r.step(PeerState(fast), r.pos(50.0, 60.0))  # nearly within reach of our ground
    assert r.commands(out) == [] and r.m.phase == Phase.TAKING_OFF
    (wait,) = [a for a in out if isinstance(a, Log) and a.event == LogEvent.TAKEOFF_WAIT]
    assert wait.fields == {"peer": 2, "distance_m": round(clear - 0.5, 2)}
    later = dataclasses.replace(fast, step=8, pos_m=(50.0 + clear - 0.2, 60.0), pos_next_m=(50.0 + clear - 0.2, 60.0))
    out = r.step(PeerState(later), dt=0.1)
    assert r.commands(out) == [] and LogEvent.TAKEOFF_WAIT not in r.logs(out)  # still waiting, logged once
    out = r.step(PeerState(_record(2, 9, x=50.0 + r.m.takeoff_clearance_m(0.0) + 0.5)), dt=0.1)  # stopped, further
    assert r.commands(out) == [SendCommand(Request.ARM, 0)]


def _on_the_ground_in_guided(r: Rig, armed: bool = False) -> None:
    r.step(RouterStatus(True), r.hb(CopterMode.STABILIZE, armed=False), VehicleLanded(LandedState.ON_GROUND))
    r.ack(Request.SET_POSITION_RATE)
    r.ack(Request.SET_GUIDED)
    r.step(r.hb(GUIDED, armed=armed))


def test_a_neighbour_heard_long_ago_does_not_keep_a_robot_on_the_ground():
    """Records age by when they came, on the vehicle's clock (with or without UTC): one heard over it
    neighbour_fresh_steps ago no longer counts, though nothing newer came from anyone."""
    r = Rig()
    _on_the_ground_in_guided(r)
    assert r.commands(r.step(PeerState(_record(2, 7, x=51.0)), r.pos(50.0, 60.0))) == []  # over us: wait
    r.vt = (RT.neighbour_fresh_steps - 0.5) * SC.world.step_s
    assert r.commands(r.step(r.pos(50.0, 60.0), dt=0.1)) == []  # still fresh
    r.vt = (RT.neighbour_fresh_steps + 1.0) * SC.world.step_s
    assert r.commands(r.step(r.pos(50.0, 60.0), dt=0.1)) == [SendCommand(Request.ARM, 0)]


def test_a_silent_neighbour_over_a_robot_keeps_it_down_as_long_as_separation_would_hold_for_it():
    """A neighbour whose liveliness went (a partition, not only a landing) is a ghost: it counts for
    lost_neighbour_hold_max_steps, predicted to stop within its setpoint's life, then no longer."""
    r = Rig()
    _on_the_ground_in_guided(r)
    moving = dataclasses.replace(_record(2, 7, x=40.0), vel_mps=(3.0, 0.0))  # coming our way, then silent
    r.step(PeerState(moving), PeerLeft(2), r.pos(50.0, 60.0))
    assert 2 not in r.m.neighbours and r.m.phase == Phase.TAKING_OFF
    for k in (1, RT.neighbour_fresh_steps + 2, RT.lost_neighbour_hold_max_steps - 1):
        r.vt = k * SC.world.step_s
        assert r.commands(r.step(r.pos(50.0, 60.0), dt=0.1)) == [], k
    r.vt = (RT.lost_neighbour_hold_max_steps + 1) * SC.world.step_s
    assert r.commands(r.step(r.pos(50.0, 60.0), dt=0.1)) == [SendCommand(Request.ARM, 0)]


def test_a_vehicle_armed_on_the_ground_waits_too_then_takes_off_without_arming_again():
    r = Rig()
    _on_the_ground_in_guided(r, armed=True)
    coming = dataclasses.replace(_record(2, 7, x=58.0), vel_mps=(-2.0, 0.0))  # flying our way
    r.step(PeerState(coming), r.pos(50.0, 60.0))
    assert r.commands(r.actions) == [SendCommand(Request.SET_POSITION_RATE, 0, RT.position_interval_s),
                                     SendCommand(Request.SET_GUIDED, 0)]  # fmt: skip
    out = r.step(PeerState(_record(2, 8, x=50.0 + r.m.takeoff_clearance_m(0.0) + 1.0)), dt=0.1)
    assert r.commands(out) == [SendCommand(Request.TAKEOFF, 0, RT.altitude_m)]


def test_a_vehicle_an_operator_takes_out_of_guided_while_it_waits_to_arm_is_not_armed():
    """The wait for a clear sky has no deadline; GUIDED was confirmed before it. An operator who takes
    the vehicle to another mode meanwhile is obeyed: no ARM in their mode (the robot gives up)."""
    r = Rig()
    _on_the_ground_in_guided(r)
    assert r.commands(r.step(PeerState(_record(2, 7, x=51.0)), r.pos(50.0, 60.0))) == []  # over us: wait
    r.step(r.hb(CopterMode.LOITER, armed=False), dt=0.1)
    out = r.step(PeerState(_record(2, 8, x=50.0 + r.m.takeoff_clearance_m(0.0) + 1.0)), dt=0.1)  # gone
    assert Request.ARM not in [c.request for c in r.commands(out)] and r.m.phase == Phase.LANDING
    assert "left GUIDED before taking off" in _error(out)


def test_of_two_vehicles_armed_on_the_ground_side_by_side_the_lower_id_climbs_first():
    """Both armed, both announcing themselves still: each would wait for the other. A still neighbour
    with a higher id does not hold us (robot 0 here); one with a lower id does (seen as robot 2)."""
    r = Rig()
    _on_the_ground_in_guided(r, armed=True)
    out = r.step(PeerState(_record(2, 7, x=53.0)), r.pos(50.0, 60.0))
    assert r.commands(out) == [SendCommand(Request.TAKEOFF, 0, RT.altitude_m)]
    other = RobotMachine(SC.robot_config(), RT, RobotIdentity(2, "udpout:test:3", "tcp/test:1", seed=3))
    q = Rig()
    q.m = other
    _on_the_ground_in_guided(q, armed=True)
    out = q.step(PeerState(_record(0, 7, x=53.0)), q.pos(50.0, 60.0))
    assert q.commands(out) == [] and LogEvent.TAKEOFF_WAIT in q.logs(out)
