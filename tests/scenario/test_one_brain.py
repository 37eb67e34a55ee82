"""One brain, two runtimes: robots run by the runtime's own state machine, each deciding alone on its
telemetry, its readings and the records its neighbours published (stacked by the runtime's code),
fly exactly the trajectories the batch engine flies for them."""

import numpy as np

from simulated_vehicles.batch.engine import StopRule, run_episodes
from simulated_vehicles.world import InitialConditions, World, initial_conditions
from swarmctl.config import RuntimeSettings, Scenario, SensorSource, scenario
from swarmctl.protocol.ardupilot import CopterMode
from swarmctl.protocol.mavlink import LandedState
from swarmctl.protocol.sensor import STEP_EPOCH_UNIX_S
from swarmctl.runtime.events import (
    CommandAck,
    PeerState,
    Publish,
    Request,
    RouterStatus,
    SensorSample,
    SystemTime,
    VehicleHeartbeat,
    VehicleLanded,
    VehiclePosition,
)
from swarmctl.runtime.machine import Phase, RobotIdentity, RobotMachine


def _airborne_machine(sc: Scenario, robot_id: int, seed: int, pos: np.ndarray, hellos: list[PeerState]) -> RobotMachine:
    """A robot process's machine, brought up to SEARCHING over a vehicle already in the air; what it
    announces on getting there goes into `hellos`."""
    # decide on each sample the moment it is complete, as with our simulator's SIGSEQ (the clock-driven
    # robot is compared with the batch engine statistically: tests/integration/test_equivalence.py)
    rt = RuntimeSettings(sensor=SensorSource.SIM)
    m = RobotMachine(sc.robot_config(), rt, RobotIdentity(robot_id, "sim", "sim", seed=seed))
    x, y = float(pos[0]), float(pos[1])
    hb = VehicleHeartbeat(int(CopterMode.GUIDED), True, False)
    # the vehicle's UTC (SYSTEM_TIME) puts its time 0 on step 0, as our vehicle host's does
    utc = SystemTime(float(STEP_EPOCH_UNIX_S), 0.0)
    m.step([RouterStatus(True), hb, VehicleLanded(LandedState.IN_AIR), VehiclePosition(x, y, 10.0, 0.0), utc], 0.0)
    actions = m.step([CommandAck(Request.SET_POSITION_RATE, 0)], 0.0)
    hellos += [PeerState(a.record) for a in actions if isinstance(a, Publish)]
    assert m.phase == Phase.SEARCHING
    return m


def _hovering(sc: Scenario, seed: int) -> InitialConditions:
    """The episode's release, with every vehicle hovering (as launched vehicles start)."""
    ic = initial_conditions(sc.world, seed)
    return InitialConditions(ic.robot_pos_m, np.zeros_like(ic.robot_vel_mps), ic.target_pos_m)


def _machine_episode(sc: Scenario, seed: int, steps: int) -> np.ndarray:
    ic = _hovering(sc, seed)
    world = World(sc.world, [seed], [ic])
    n = sc.world.robots
    published: list[PeerState] = []
    robots = [_airborne_machine(sc, i, seed, ic.robot_pos_m[i], published) for i in range(n)]
    assert len(published) == n
    traj = [world.pos_m[0].copy()]
    hb = VehicleHeartbeat(int(CopterMode.GUIDED), True, False)
    for step in range(steps):
        readings = world.sense(step)[0]
        pos = world.pos_m[0]
        sent = []
        for i, m in enumerate(robots):
            sensed = {k: float(v) for k, v in enumerate(readings[i]) if np.isfinite(v)}
            t = float(step) * sc.world.step_s
            events = [hb, VehiclePosition(float(pos[i, 0]), float(pos[i, 1]), 10.0, t)]
            events += [
                p for p in published if p.record.robot_id != i
            ]  # Zenoh delivers everyone's (the core checks Rcom)
            events.append(SensorSample(step, sensed, t))
            actions = m.step(events, float(step))
            sent += [PeerState(a.record) for a in actions if isinstance(a, Publish)]
        published = sent
        world.advance(np.array([m.command_mps for m in robots])[None])
        traj.append(world.pos_m[0].copy())
    return np.array(traj)


def test_robots_run_by_the_runtimes_machine_fly_the_batch_engines_trajectories():
    sc = scenario(robots=6, targets=((330.0, 300.0),), area_width_m=600.0, area_height_m=600.0, detect_range_m=120.0)
    batch = run_episodes(sc, [4], stop=StopRule.CAPTURE, record=True, inits=[_hovering(sc, 4)])[0]
    assert batch.completed
    steps = batch.steps
    alone = _machine_episode(sc, 4, steps)
    np.testing.assert_allclose(alone, np.array(batch.trajectory_m)[: steps + 1], rtol=0, atol=1e-7)
