"""The core's data: a robot's own state, the message it shares, and what it heard.

Every array has a leading batch shape: (B,) robots for state and outbound messages, (B, K) for the
K neighbour slots a robot heard from. The batch engine decides for thousands of robots at once
(B = episodes x robots); a robot process decides for B = 1 with its own neighbour table. M is the
number of target frequencies, H the length of the §4.3 reading history.

Robot modes are the protocol's `SearchMode` (the transitions live in modes.py and nowhere else); in
the core's arrays "no target" is NO_TARGET (-1), as on the wire.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields
from enum import IntEnum
from functools import cached_property
from typing import Any, ClassVar, Protocol, Self

import numpy as np
from numpy.typing import NDArray

from swarmctl.protocol.state import NO_TARGET, SearchMode

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
B8 = NDArray[np.bool_]
U8 = NDArray[np.uint8]
Rows = NDArray[np.intp] | B8

__all__ = [
    "B8", "F64", "I64", "NO_TARGET", "U8", "Events", "IndexedMessages", "Inbox", "MessageTable", "MessageView",
    "Observation", "RobotState", "SearchMode", "StateMessage", "SweepPlan", "empty_inbox", "hello_message",
    "initial_state", "message_rows", "select_rows",
]  # fmt: skip


class _Rows:
    """Row selection shared by the state and message records (both are dataclasses of arrays)."""

    __dataclass_fields__: ClassVar[dict[str, Any]]

    def take(self, rows: Rows) -> Self:
        return type(self)(**{f.name: getattr(self, f.name)[rows] for f in fields(self)})

    def copy(self) -> Self:
        return type(self)(**{f.name: getattr(self, f.name).copy() for f in fields(self)})


@dataclass
class RobotState(_Rows):
    robot_id: I64  # (B,) unique id in the swarm; keys the robot's random stream
    seed: I64  # (B,) episode seed; keys the random stream
    mode: I64  # (B,) SearchMode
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
    prev_pos_m: F64  # (B, 2) position at the last step (separation: a second range to a target)
    prev_range_m: F64  # (B, M) raw range sqrt(P / I) to each source at the last step, NaN if none
    # sector sweep (roaming = sector-sweep; swarmctl.core.sweep); unused by the paper's stacks
    plan: I64  # (B,) SweepPlan
    plan_n: I64  # (B,) how many robots the sectors were cut for
    plan_sector_rad: F64  # (B, 2) this robot's sector [theta_a, theta_b]
    plan_reach_m: F64  # (B,) how far the area extends within it
    plan_ring: I64  # (B,) the ring being flown
    plan_idx: I64  # (B,) the point of that ring being flown to
    goal_m: F64  # (B, 2) where the robot is flying (a sweep point or an unswept cell), NaN if none
    swept: U8  # (B, G8) the swept-ground grid, one bit per cell (empty for the paper's stacks)


class SweepPlan(IntEnum):
    """Where a sector-sweeping robot is in its plan."""

    UNPLANNED = 0  # not roamed yet: the sectors are cut at the first roaming step
    SWEEPING = 1  # flying its sector's rings outward
    FRONTIER = 2  # its sector is done: heading for the nearest unswept cell


class MessageTable(Protocol):
    """What a robot reads of its neighbours' messages: leading shape (B, K). `StateMessage` is one;
    `MessageView` gathers the same fields lazily from another table."""

    @property
    def robot_id(self) -> I64: ...
    @property
    def pos_m(self) -> F64: ...  # (..., 2)
    @property
    def vel_mps(self) -> F64: ...  # (..., 2)
    @property
    def pos_next_m(self) -> F64: ...  # (..., 2)
    @property
    def mode(self) -> I64: ...
    @property
    def target(self) -> I64: ...
    @property
    def intensity(self) -> F64: ...  # (..., M)
    @property
    def best_pos_m(self) -> F64: ...  # (..., M, 2)
    @property
    def best_intensity(self) -> F64: ...  # (..., M)
    @property
    def estimate_m(self) -> F64: ...  # (..., M, 2)
    @property
    def estimate_step(self) -> I64: ...  # (..., M)
    @property
    def captured(self) -> B8: ...  # (..., M)
    @property
    def swept(self) -> U8: ...  # (..., G8)
    @property
    def sensed(self) -> B8: ...  # (...,)


@dataclass
class StateMessage(_Rows):
    """What a robot tells its neighbours each step (paper §2.3: position and sensed intensity; plus
    what PSO needs and the captured set that spreads by gossip). Leading shape (B,) or (B, K)."""

    robot_id: I64
    pos_m: F64  # (..., 2)
    vel_mps: F64  # (..., 2) the velocity it commanded
    pos_next_m: F64  # (..., 2) where that setpoint takes it by the next step: where a listener will find it
    mode: I64
    target: I64
    intensity: F64  # (..., M) filtered intensity, NaN where not detected directly
    best_pos_m: F64  # (..., M, 2)
    best_intensity: F64  # (..., M)
    estimate_m: F64  # (..., M, 2)
    estimate_step: I64  # (..., M)
    captured: B8  # (..., M)
    swept: U8  # (..., G8) the sender's swept-ground grid (sector sweep only; G8 = 0 otherwise)
    sensed: B8  # (...,) its intensities are last step's readings (False: a hello, or a late message)


class MessageView:
    """A message table gathered from another one field by field, on first use: a stage that never
    reads a field (roaming reads no personal bests) never pays for gathering it. `gather` maps a
    source array to the view's (the batch engine broadcasts an episode's messages to every robot of
    it; the PSO stage takes the rows of the searching robots)."""

    def __init__(self, source: MessageTable, gather: Callable[[NDArray[Any]], NDArray[Any]]):
        self._source, self._gather = source, gather

    @cached_property
    def robot_id(self) -> I64:
        return self._gather(self._source.robot_id)

    @cached_property
    def pos_m(self) -> F64:
        return self._gather(self._source.pos_m)

    @cached_property
    def vel_mps(self) -> F64:
        return self._gather(self._source.vel_mps)

    @cached_property
    def pos_next_m(self) -> F64:
        return self._gather(self._source.pos_next_m)

    @cached_property
    def mode(self) -> I64:
        return self._gather(self._source.mode)

    @cached_property
    def target(self) -> I64:
        return self._gather(self._source.target)

    @cached_property
    def intensity(self) -> F64:
        return self._gather(self._source.intensity)

    @cached_property
    def best_pos_m(self) -> F64:
        return self._gather(self._source.best_pos_m)

    @cached_property
    def best_intensity(self) -> F64:
        return self._gather(self._source.best_intensity)

    @cached_property
    def estimate_m(self) -> F64:
        return self._gather(self._source.estimate_m)

    @cached_property
    def estimate_step(self) -> I64:
        return self._gather(self._source.estimate_step)

    @cached_property
    def captured(self) -> B8:
        return self._gather(self._source.captured)

    @cached_property
    def swept(self) -> U8:
        return self._gather(self._source.swept)

    @cached_property
    def sensed(self) -> B8:
        return self._gather(self._source.sensed)


class IndexedMessages(MessageView):
    """Slot (b, k) is row `index[b, k]` of a flat message table (the batch engine's: every robot of an
    episode hears every other's message). Numpy stages gather fields lazily, as from any view; the
    compiled kernels read `source` through `index` (message_rows), so no (B, K, ...) copy is made."""

    def __init__(
        self, source: MessageTable, index: NDArray[np.integer[Any]], *, span: tuple[int, int] | None = None
    ) -> None:
        """`span`: the index's (min, max), from a caller that measured them once for a read-only index
        it reuses (the batch engine's, the same for every step of a batch shape), so that they are not
        measured again at every step: two passes over (B, K), ~1 % of an experiment. The span is the
        caller's word, not verified here (only checked against the table): a caller passes the span of
        an index it built and holds read-only itself. A writeable index is copied and measured."""
        idx: I64 = np.ascontiguousarray(index, np.int64)
        if idx.flags.writeable:  # a copy of the caller's array, so it cannot change after the check
            idx = idx.copy() if idx is index else idx
            idx.flags.writeable = False
            span = None  # measured on this copy, not taken from the caller
        n = source.robot_id.shape[0]
        # checked once here: the kernels index with it unchecked
        lo, hi = span if span is not None else ((int(idx.min()), int(idx.max())) if idx.size else (0, -1))
        if idx.ndim != 2 or (idx.size and not (0 <= lo and hi < n)):
            raise ValueError(f"message index of shape {idx.shape} outside a table of {n} rows")
        super().__init__(source, lambda a: np.take(a, idx, axis=0))
        self.source, self.index = source, idx

    def rows(self, sel: NDArray[np.intp]) -> IndexedMessages:
        """The slots of robots `sel` only."""
        return IndexedMessages(self.source, self.index[sel])


def message_rows(msg: MessageTable, name: str) -> tuple[NDArray[Any], I64]:
    """A (B, K, ...) message field as a flat (R, ...) C-ordered table and the (B, K) row of each slot in
    it, for a kernel: an IndexedMessages' own source and index, else the field itself, slot by slot."""
    if isinstance(msg, IndexedMessages):
        src = getattr(msg.source, name)
        if src.shape[0] != msg.source.robot_id.shape[0]:  # the index was checked against robot_id's rows
            raise ValueError(f"message field {name} has {src.shape[0]} rows, robot_id {msg.source.robot_id.shape[0]}")
        return np.ascontiguousarray(src), msg.index
    a = getattr(msg, name)
    b, k = a.shape[:2]
    return np.ascontiguousarray(a).reshape((b * k, *a.shape[2:])), np.arange(b * k, dtype=np.int64).reshape(b, k)


def select_rows(msg: MessageTable, sel: NDArray[np.intp]) -> MessageTable:
    """The neighbour slots of robots `sel` (rows of the (B, K, ...) table), gathered lazily."""
    if isinstance(msg, IndexedMessages):
        return msg.rows(sel)
    return MessageView(msg, lambda a: a[sel])


@dataclass
class Inbox:
    """Neighbour slots of each robot: `valid` (B, K) marks a message within range; `msg` (B, K, ...)."""

    valid: B8
    msg: MessageTable


@dataclass(frozen=True)
class Observation:
    """What a robot observes at one step: its own position (telemetry), its sensor readings, the step."""

    pos_m: F64  # (B, 2)
    readings: F64  # (B, M) raw intensities, NaN where nothing is detected
    step: int
    # (B,) the sensor gave a reading this step; False: it was silent (no sample arrived in time), so
    # the robot knows nothing new. None: every robot sensed (the batch engine's world always answers).
    fresh: B8 | None = None

    @cached_property
    def sensed(self) -> B8:
        """(B,) whether each robot's readings are this step's (a NaN then means 'nothing detected')."""
        if self.fresh is not None:
            return self.fresh
        every: B8 = np.ones(self.pos_m.shape[0], bool)
        every.flags.writeable = False  # made once per observation and shared by the stages
        return every


@dataclass
class Events:
    """What happened this step, for mission logs and scoring; one row per robot."""

    mode_before: I64
    joined: I64  # target joined this step or NO_TARGET
    exited: I64  # target left by the exit rule (and now punished) or NO_TARGET
    displaced: I64  # target left because >= alliance_max better robots were on it, or NO_TARGET
    captured_now: B8  # (B, M) this robot's own capture this step


def initial_state(
    robot_id: I64, seed: I64, pos_m: F64, vel_mps: F64, n_targets: int, history_len: int, grid_bytes: int = 0
) -> RobotState:
    """A robot at release; `grid_bytes` sizes the swept-ground grid (sweep.grid_bytes; 0 when unused)."""
    b = robot_id.shape[0]
    m, h = n_targets, history_len
    return RobotState(
        robot_id=robot_id.astype(np.int64),
        seed=seed.astype(np.int64),
        mode=np.full(b, SearchMode.ROAMING, np.int64),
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
        prev_pos_m=pos_m.astype(np.float64).copy(),
        prev_range_m=np.full((b, m), np.nan),
        plan=np.full(b, SweepPlan.UNPLANNED, np.int64),
        plan_n=np.zeros(b, np.int64),
        plan_sector_rad=np.zeros((b, 2)),
        plan_reach_m=np.zeros(b),
        plan_ring=np.zeros(b, np.int64),
        plan_idx=np.zeros(b, np.int64),
        goal_m=np.full((b, 2), np.nan),
        swept=np.zeros((b, grid_bytes), np.uint8),
    )


def hello_message(st: RobotState, pos_m: F64) -> StateMessage:
    """What a robot announces before its first step: where it is and how it moves, nothing sensed.
    Its neighbours' first step then already keeps clear of it (separation needs a position)."""
    b, m = st.best_intensity.shape
    return StateMessage(
        robot_id=st.robot_id.copy(),
        pos_m=pos_m.astype(np.float64).copy(),
        vel_mps=st.vel_mps.copy(),
        pos_next_m=pos_m.astype(np.float64).copy(),
        mode=st.mode.copy(),
        target=st.target.copy(),
        intensity=np.full((b, m), np.nan),
        best_pos_m=np.full((b, m, 2), np.nan),
        best_intensity=np.full((b, m), np.nan),
        estimate_m=np.full((b, m, 2), np.nan),
        estimate_step=np.full((b, m), -(10**9), np.int64),
        captured=np.zeros((b, m), bool),
        swept=st.swept.copy(),
        sensed=np.zeros(b, bool),  # it has read nothing yet: no negative information in it
    )


def empty_inbox(b: int, m: int) -> Inbox:
    """No neighbour heard yet: a (B, 0) table."""

    def z(*shape: int, dtype: type = np.float64) -> NDArray[Any]:
        return np.zeros((b, 0, *shape), dtype)

    msg = StateMessage(
        robot_id=z(dtype=np.int64),
        pos_m=z(2),
        vel_mps=z(2),
        pos_next_m=z(2),
        mode=z(dtype=np.int64),
        target=z(dtype=np.int64),
        intensity=z(m),
        best_pos_m=z(m, 2),
        best_intensity=z(m),
        estimate_m=z(m, 2),
        estimate_step=z(m, dtype=np.int64),
        captured=z(m, dtype=bool),
        swept=z(0, dtype=np.uint8),
        sensed=z(dtype=bool),
    )
    return Inbox(valid=np.zeros((b, 0), bool), msg=msg)
