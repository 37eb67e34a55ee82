"""The core's data: a robot's own state, the message it shares, and what it heard.

Every array has a leading batch shape: (B,) robots for state and outbound messages, (B, K) for the
K neighbour slots a robot heard from. The batch engine decides for thousands of robots at once
(B = episodes x robots); a robot process decides for B = 1 with its own neighbour table. M is the
number of target frequencies, H the length of the §4.3 reading history.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from swarmctl.protocol.state import NO_TARGET, SearchMode

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
B8 = NDArray[np.bool_]

# Robot modes (§2.2) are the protocol's SearchMode: the transitions between them live in modes.py and
# nowhere else. In the core's arrays "no target" is NO_TARGET (-1), as on the wire.
ROAMING, SEARCH, CAPTURE, DONE = SearchMode.ROAMING, SearchMode.SEARCH, SearchMode.CAPTURE, SearchMode.DONE

T = TypeVar("T")


class _Batch:
    """Row selection shared by the state and message records."""

    def take(self: T, idx: NDArray[np.intp] | B8) -> T:
        return type(self)(**{f.name: getattr(self, f.name)[idx] for f in fields(self)})  # type: ignore[arg-type]

    def copy(self: T) -> T:
        return type(self)(**{f.name: getattr(self, f.name).copy() for f in fields(self)})  # type: ignore[arg-type]


@dataclass
class RobotState(_Batch):
    robot_id: I64  # (B,) unique id in the swarm; keys the robot's random stream
    seed: I64  # (B,) episode seed; keys the random stream
    mode: I64  # (B,)
    target: I64  # (B,) chosen target frequency index or NO_TARGET
    vel_mps: F64  # (B, 2) last commanded velocity: v(t) of Eq. 6 and Eq. 11
    spiral_center_m: F64  # (B, 2)
    spiral_phi: F64  # (B,)
    kf_x: F64  # (B, M, 2) Kalman state [I, dI/dt]
    kf_p: F64  # (B, M, 3) covariance [p00, p01, p11]
    kf_on: B8  # (B, M) a reading arrived this step (direct detection)
    best_pos_m: F64  # (B, M, 2) personal best x* (Eq. 11)
    best_intensity: F64  # (B, M) filtered intensity there; NaN until the first detection
    last_improve_step: I64  # (B, M)
    punished_until: I64  # (B, M) may not (re)join this target before this step
    captured: B8  # (B, M) captured as far as this robot knows (own capture or gossip)
    estimate_m: F64  # (B, M, 2) latest target estimate (Eq. 10 or §4.3), NaN if none
    estimate_step: I64  # (B, M) step at which it was made (estimates expire)
    hist_pos_m: F64  # (B, M, H, 2) ring buffer of positions with a direct reading
    hist_intensity: F64  # (B, M, H) filtered intensity
    hist_var: F64  # (B, M, H) its Kalman variance
    hist_count: I64  # (B, M) readings ever stored (ring index = count % H)


@dataclass
class StateMessage(_Batch):
    """What a robot tells its neighbours each step (paper §2.3: position and sensed intensity; plus
    what PSO needs and the captured set that spreads by gossip). Leading shape (B,) or (B, K)."""

    robot_id: I64
    pos_m: F64  # (..., 2)
    vel_mps: F64  # (..., 2) the velocity it commanded: lets a listener predict where it is now
    mode: I64
    target: I64
    intensity: F64  # (..., M) filtered intensity, NaN where not detected directly
    best_pos_m: F64  # (..., M, 2)
    best_intensity: F64  # (..., M)
    estimate_m: F64  # (..., M, 2)
    estimate_step: I64  # (..., M)
    captured: B8  # (..., M)


@dataclass
class Inbox:
    """Neighbour slots of each robot: `valid` (B, K) marks a message within range; `msg` (B, K, ...)."""

    valid: B8
    msg: StateMessage


@dataclass
class Events:
    """What happened this step, for mission logs and scoring; one row per robot."""

    mode_before: I64
    joined: I64  # target joined this step or NO_TARGET
    exited: I64  # target left by the exit rule (and now punished) or NO_TARGET
    displaced: I64  # target left because >= alliance_max better robots were on it, or NO_TARGET
    captured_now: B8  # (B, M) this robot's own capture this step


def initial_state(robot_id: I64, seed: I64, pos_m: F64, vel_mps: F64, n_targets: int, history_len: int) -> RobotState:
    b = robot_id.shape[0]
    m, h = n_targets, history_len
    return RobotState(
        robot_id=robot_id.astype(np.int64),
        seed=seed.astype(np.int64),
        mode=np.full(b, ROAMING, np.int64),
        target=np.full(b, NO_TARGET, np.int64),
        vel_mps=vel_mps.astype(np.float64).copy(),
        spiral_center_m=pos_m.astype(np.float64).copy(),
        spiral_phi=np.zeros(b),
        kf_x=np.zeros((b, m, 2)),
        kf_p=np.zeros((b, m, 3)),
        kf_on=np.zeros((b, m), bool),
        best_pos_m=np.full((b, m, 2), np.nan),
        best_intensity=np.full((b, m), np.nan),
        last_improve_step=np.zeros((b, m), np.int64),
        punished_until=np.zeros((b, m), np.int64),
        captured=np.zeros((b, m), bool),
        estimate_m=np.full((b, m, 2), np.nan),
        estimate_step=np.full((b, m), -(10**9), np.int64),
        hist_pos_m=np.zeros((b, m, h, 2)),
        hist_intensity=np.zeros((b, m, h)),
        hist_var=np.zeros((b, m, h)),
        hist_count=np.zeros((b, m), np.int64),
    )


def empty_inbox(b: int, m: int) -> Inbox:
    """No neighbour heard yet: a (B, 0) table."""

    def z(*s: int, dt: type = np.float64) -> NDArray[np.generic]:
        return np.zeros((b, 0) + s, dt)

    msg = StateMessage(
        robot_id=z(dt=np.int64),
        pos_m=z(2),
        vel_mps=z(2),
        mode=z(dt=np.int64),
        target=z(dt=np.int64),
        intensity=z(m),
        best_pos_m=z(m, 2),
        best_intensity=z(m),
        estimate_m=z(m, 2),
        estimate_step=z(m, dt=np.int64),
        captured=z(m, dt=bool),
    )
    return Inbox(valid=np.zeros((b, 0), bool), msg=msg)
