"""The batch engine: many episodes in one process, every robot of every episode decided by one call of
the core per step (`swarmctl.core.controller.decide` over B = episodes x robots).

It is a simulator: it owns the world (ground truth) and scores captures through the referee. The
robots' core sees only what a robot may know (`Scenario.robot_config()`), its telemetry, readings and
neighbours' messages. Messages travel with one step of latency, as over a real network: what robot k
published at step t-1 is what robot i hears at step t, if k was within Rcom of i's current position
(the core checks). Finished episodes are dropped from the batch so the last slow episodes do not pay
for the rest.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields
from enum import StrEnum
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from swarmctl.config import Scenario
from swarmctl.core.controller import decide, swept_grid_bytes
from swarmctl.core.state import (
    Inbox,
    IndexedMessages,
    RobotState,
    StateMessage,
    empty_inbox,
    hello_message,
    initial_state,
)

from ..referee import CaptureBook
from ..world import InitialConditions, World, initial_conditions

Rows = TypeVar("Rows", RobotState, StateMessage)


class StopRule(StrEnum):
    ALL = "all"  # every target captured (a whole mission)
    DETECT = "detect"  # the first detection of any target (exp1: the roaming stage alone)
    CAPTURE = "capture"  # the first capture (exp2)


@dataclass
class EpisodeResult:
    seed: int
    completed: bool
    steps: int
    first_detection_step: int | None
    capture_steps: list[int | None]
    targets_total: int
    targets_captured: int
    path_length_mean: float
    collisions: int  # robot_contacts + target_contacts
    robots: int
    wall_s: float
    false_captures: int = 0
    capture_distance_m: list[float | None] = field(default_factory=list)
    trajectory_m: list[list[list[float]]] | None = None  # (steps+1, N, 2) when recorded
    travel_bound_steps: float = 0.0  # no swarm can stop sooner: see travel_bound_steps()
    robot_contacts: int = 0  # two robots closer than twice the robot radius
    target_contacts: int = 0  # a robot closer than robot + target radius to a target

    def to_json(self) -> dict[str, object]:
        d = asdict(self)
        if self.trajectory_m is None:
            d.pop("trajectory_m")
        return d


def travel_bound_steps(sc: Scenario, ic: InitialConditions, stop: StopRule) -> float:
    """The physical limit of an episode: steps a swarm flying straight at Vmax from its releases needs
    at least, knowing where the targets are. A target is detected within Rmax and captured within
    lambda (the capture gain), so with D_t the distance from target t to its nearest release:
    first detection (D - Rmax) / Vmax, first capture (D - lambda) / Vmax (D the smallest D_t), all
    captured max_t (D_t - lambda) / Vmax."""
    w = sc.world
    d = np.hypot(*(ic.robot_pos_m[:, None, :] - ic.target_pos_m[None, :, :]).transpose(2, 0, 1)).min(axis=0)
    per_step = w.vmax_mps * w.step_s
    if stop == StopRule.DETECT:
        return float(max(d.min() - w.detect_range_m, 0.0) / per_step)
    reach = np.maximum(d - w.capture_gain, 0.0) / per_step
    return float(reach.min() if stop == StopRule.CAPTURE else reach.max())


def _keep_episodes(obj: Rows, idx: NDArray[np.intp], n: int) -> Rows:
    """Keep episodes `idx` of a record whose rows are episode-major (E*N, ...)."""
    out: dict[str, Any] = {}
    for f in fields(obj):
        a = getattr(obj, f.name)
        e = a.shape[0] // n  # explicit: -1 cannot be inferred for zero-width fields (an unused grid)
        out[f.name] = a.reshape((e, n) + a.shape[1:])[idx].reshape((idx.size * n,) + a.shape[1:])
    return type(obj)(**out)


@functools.lru_cache(maxsize=64)
def _slots(e: int, n: int) -> tuple[NDArray[np.int64], NDArray[np.bool_], tuple[int, int]]:
    """(E*N, N): the message row of each robot's slot k (robot k of its episode), which slots are
    another robot's, and the rows' span. Built once per batch shape (it changes only when episodes
    finish); read-only."""
    rows = np.arange(e * n, dtype=np.int64).reshape(e, 1, n)  # slot k of a robot: robot k of its episode
    index = np.ascontiguousarray(np.broadcast_to(rows, (e, n, n)).reshape(e * n, n))
    valid = np.ascontiguousarray(np.broadcast_to(~np.eye(n, dtype=bool)[None], (e, n, n)).reshape(e * n, n))
    index.flags.writeable = valid.flags.writeable = False
    return index, valid, (int(index.min(initial=0)), int(index.max(initial=-1)))


def build_inbox(msg: StateMessage | None, e: int, n: int, m: int) -> Inbox:
    """Every robot's neighbour slots: all other robots of its episode, each episode's messages seen by
    each of its robots through one lazy, indexed view (the kernels read the messages in place). The
    exact Rcom check is the receiving robot's (core), as it is over a real network."""
    if msg is None:
        return empty_inbox(e * n, m)

    if msg.robot_id.shape != (e * n,):
        raise ValueError(f"a message table of {msg.robot_id.shape[0]} rows for {e} episodes of {n} robots")
    index, valid, span = _slots(e, n)
    return Inbox(valid=valid, msg=IndexedMessages(msg, index, span=span))


def run_episodes(
    sc: Scenario,
    seeds: Sequence[int],
    *,
    stop: StopRule = StopRule.ALL,
    record: bool = False,
    inits: list[InitialConditions] | None = None,
    on_step: Callable[[int, World], None] | None = None,
) -> list[EpisodeResult]:
    """Run one episode per seed, all in one batch; results in seed order. `on_step(step, world)` is
    called after every step's motion (tests watch the ground truth through it)."""
    t0 = time.perf_counter()
    seeds = list(seeds)
    inits = inits if inits is not None else [initial_conditions(sc.world, s) for s in seeds]
    world = World(sc.world, seeds, inits)
    robot_cfg = sc.robot_config()  # what the robots may know: never the targets
    e, n, m = world.shape
    ids = np.tile(np.arange(n, dtype=np.int64), e)
    seed_rows = np.repeat(np.array(seeds, dtype=np.int64), n)
    state = initial_state(
        ids, seed_rows, world.pos_m.reshape(-1, 2), world.vel_mps.reshape(-1, 2), m, sc.model.history_len,
        swept_grid_bytes(robot_cfg),
    )  # fmt: skip
    msg: StateMessage | None = hello_message(state, world.pos_m.reshape(-1, 2))

    alive = np.arange(e)  # original episode index of each row block
    first_detect = np.full(e, -1, np.int64)
    book = CaptureBook.empty(e, m, sc.world.capture_gain)
    results: list[EpisodeResult | None] = [None] * e
    traj: list[list[NDArray[np.float64]]] = [[world.pos_m[i].copy()] for i in range(e)] if record else []

    def finish(rows: NDArray[np.intp], steps: int, completed: NDArray[np.bool_]) -> None:
        for r in rows:
            k = int(alive[r])
            caps = book.capture_steps(k)
            results[k] = EpisodeResult(
                seed=int(seeds[k]),
                completed=bool(completed[r]),
                steps=steps,
                first_detection_step=int(first_detect[k]) if first_detect[k] >= 0 else None,
                capture_steps=caps,
                targets_total=m,
                targets_captured=sum(c is not None for c in caps),
                path_length_mean=float(world.path_m[r].mean()),
                collisions=int(world.robot_contacts[r] + world.target_contacts[r]),
                robots=n,
                wall_s=0.0,
                false_captures=int(book.false_captures[k]),
                capture_distance_m=book.capture_distances_m(k),
                trajectory_m=[p.tolist() for p in traj[k]] if record else None,
                travel_bound_steps=travel_bound_steps(sc, inits[k], stop),
                robot_contacts=int(world.robot_contacts[r]),
                target_contacts=int(world.target_contacts[r]),
            )

    finished = np.zeros(e, bool)  # per current row block: result recorded, awaiting compaction
    for step in range(sc.world.max_steps + 1):
        ea = alive.size
        readings = world.sense(step)  # (E, N, M)
        detected = np.isfinite(readings).any(axis=(1, 2))
        newly = detected & (first_detect[alive] < 0)
        first_detect[alive[newly]] = step
        if step == sc.world.max_steps:
            break
        pos = world.pos_m.reshape(-1, 2)
        inbox = build_inbox(msg, ea, n, m)
        # compiled: the stages with a numba kernel run it (bit for bit the numpy code the robots run);
        # consume: this state is replaced by the decision's, so its private arrays may be reused
        dec = decide(robot_cfg, state, pos, readings.reshape(ea * n, m), inbox, step, compiled=True, consume=True)
        # Score claimed captures against the truth.
        claims = dec.events.captured_now.reshape(ea, n, m) & ~finished[:, None, None]
        if claims.any():
            true_d = world.target_distance_m()
            for r, i, j in zip(*np.nonzero(claims), strict=True):
                book.judge(int(alive[r]), int(j), step, float(true_d[r, i, j]))
        caps = book.captured[alive]
        done: NDArray[np.bool_]
        if stop == StopRule.DETECT:
            done = first_detect[alive] >= 0
        elif stop == StopRule.CAPTURE:
            done = np.asarray(caps.any(axis=1))
        else:
            done = np.asarray(caps.all(axis=1))
        new_done = done & ~finished
        if new_done.any():
            finish(np.nonzero(new_done)[0], step, new_done)
            finished |= new_done
        if finished.all():
            alive = alive[:0]
            break
        state, msg = dec.state, dec.message
        cmd = dec.command_mps.reshape(ea, n, 2)
        # Drop finished episodes once they are a tenth of the batch: copying every array at every
        # finish would cost more than carrying a few idle episodes along.
        if finished.sum() >= max(1, ea // 10):
            keep = np.nonzero(~finished)[0]
            alive = alive[keep]
            world.take(keep)
            state = _keep_episodes(state, keep, n)
            msg = _keep_episodes(msg, keep, n)
            cmd = cmd[keep]
            finished = finished[keep]
        world.advance(cmd)
        if record:
            for r, k in enumerate(alive):
                traj[k].append(world.pos_m[r].copy())
        if on_step is not None:
            on_step(step, world)
    if alive.size:
        rest = np.nonzero(~finished)[0]
        finish(rest, sc.world.max_steps, np.zeros(alive.size, bool))
    wall = time.perf_counter() - t0
    out = [r for r in results if r is not None]
    for r in out:
        r.wall_s = wall / len(out)
    return out
