"""The world: the only place that knows where the targets are.

Vectorised over E episodes x N vehicles so the batch engine can run many at once; the MAVLink vehicle
host runs one episode (E = 1) of the same class. It owns
* targets (position, frequency index, power) and the signal the vehicles' sensors read (Eq. 1);
* point-mass kinematics: velocity setpoints followed under an acceleration limit, integrated in
  `physics_substeps` segments per step (paper §2.5 "segments"; at least 10 Hz), speed <= Vmax;
* the geofence (vehicles never leave the area) and contact counting between bodies with size;
* ground truth for scoring: paths travelled, contacts, the true distance at every claimed capture.
Random draws come from per-episode seeds (initial conditions) and the counter-based stream
(`swarmctl.core.rng`) for sensor noise, so an episode is the same however episodes are batched.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from swarmctl.config import WorldConfig
from swarmctl.core import rng
from swarmctl.core.signal import expected_intensity

from . import flight_numpy
from .bodies import F64, Bodies, Limits


@dataclass
class InitialConditions:
    robot_pos_m: F64  # (N, 2)
    robot_vel_mps: F64  # (N, 2)
    target_pos_m: F64  # (M, 2)


def initial_conditions(cfg: WorldConfig, seed: int) -> InitialConditions:
    """Release the swarm 20-120 m from the start point with speed 1-5 and random heading (§5.1);
    place targets (fixed by the scenario, or uniformly at random away from the start)."""
    g = np.random.default_rng(seed)
    n = cfg.robots
    start = np.array([cfg.start_x_m, cfg.start_y_m])
    radius = g.uniform(cfg.start_radius_min_m, cfg.start_radius_max_m, n)
    ang = g.uniform(0.0, 2.0 * np.pi, n)
    pos = start + np.stack([radius * np.cos(ang), radius * np.sin(ang)], axis=1)
    # Reflect into the area: from a corner this is a uniform quarter-annulus.
    size = np.array([cfg.area_width_m, cfg.area_height_m])
    pos = np.abs(pos)
    pos = np.where(pos > size, 2 * size - pos, pos)
    pos = np.clip(pos, cfg.robot_radius_m, size - cfg.robot_radius_m)
    pos = _spread(cfg, pos, seed, start, size)
    speed = g.uniform(cfg.start_speed_min_mps, cfg.start_speed_max_mps, n)
    heading = g.uniform(0.0, 2.0 * np.pi, n)
    vel = np.stack([speed * np.cos(heading), speed * np.sin(heading)], axis=1)
    if cfg.targets:
        tgt = np.array(cfg.targets, dtype=np.float64)
    else:
        tgt = _random_targets(cfg, g, start, size)
    return InitialConditions(pos, vel, tgt)


def _spread(cfg: WorldConfig, pos: F64, seed: int, start: F64, size: F64) -> F64:
    """Re-draw, from a stream of their own (so every other draw of the episode stays as it was), the
    release positions of robots closer than `release_min_spacing_m` to an earlier one."""
    gap = cfg.release_min_spacing_m
    if gap <= 0 or pos.shape[0] < 2:
        return pos
    g = np.random.default_rng([seed, 0x5E9A])
    lo, hi = cfg.robot_radius_m, size - cfg.robot_radius_m
    out = pos.copy()
    for k in range(1, out.shape[0]):
        for _ in range(10000):
            if np.hypot(*(out[:k] - out[k]).T).min() >= gap:
                break
            r = g.uniform(cfg.start_radius_min_m, cfg.start_radius_max_m)
            a = g.uniform(0.0, 2.0 * np.pi)
            p = np.abs(start + r * np.array([np.cos(a), np.sin(a)]))
            out[k] = np.clip(np.where(p > size, 2 * size - p, p), lo, hi)
        else:
            raise ValueError("cannot release the robots release_min_spacing_m apart: widen the start annulus")
    return out


def _random_targets(cfg: WorldConfig, g: np.random.Generator, start: F64, size: F64) -> F64:
    margin = cfg.capture_gain
    min_sep = 4.0 * cfg.capture_gain
    out: list[F64] = []
    for _ in range(100000):
        p = g.uniform(margin, size - margin)
        if np.linalg.norm(p - start) < cfg.target_min_start_distance_m:
            continue
        if any(np.linalg.norm(p - q) < min_sep for q in out):
            continue
        out.append(p)
        if len(out) == cfg.n_targets:
            return np.array(out)
    raise ValueError("cannot place the targets: area too small for targets_count and target_min_start_distance_m")


@functools.cache
def _hypot_many() -> Callable[[F64, F64, F64], None]:
    """swarmctl.core.jit_numpy.np_hypot_many (np.hypot's lengths bit for bit, in SIMD lanes: 3.5x
    faster at the paper's batch sizes), imported at the first range measured: its import checks the
    port against np.hypot with numba (~0.6 s on a new process), which an experiment's parent process,
    forking its workers, need not pay. A numpy world (a vehicle host's) uses np.hypot itself."""
    from swarmctl.core.jit_numpy import np_hypot_many

    return np_hypot_many


@functools.cache
def _compiled_flight() -> Callable[[Bodies, F64, F64, Limits, int], None]:
    """kinematics.fly_step, imported at the first compiled flight: a numpy world (a vehicle host's)
    never loads numba."""
    from .kinematics import fly_step

    return fly_step


class World:
    """E episodes x N vehicles x M targets."""

    def __init__(self, cfg: WorldConfig, seeds: list[int], inits: list[InitialConditions] | None = None,
                 compiled: bool = True) -> None:  # fmt: skip
        """`compiled`: flight, ranges and noise by numba kernels (the batch engine's thousands of
        episodes) or by numpy (a vehicle host's one world, which then never loads numba: its start
        is ~0.9 s sooner). The same numbers bit for bit either way."""
        self.cfg = cfg
        self.compiled = compiled
        inits = inits if inits is not None else [initial_conditions(cfg, s) for s in seeds]
        self.seeds = np.array(seeds, dtype=np.int64)
        self.pos_m = np.stack([ic.robot_pos_m for ic in inits])  # (E, N, 2)
        self.vel_mps = np.stack([ic.robot_vel_mps for ic in inits])
        self.target_pos_m = np.stack([ic.target_pos_m for ic in inits])  # (E, M, 2)
        e, n, _ = self.pos_m.shape
        m = self.target_pos_m.shape[1]
        self.path_m = np.zeros((e, n))
        # the vehicle host sets these: a robot flying over one parked on the ground does not touch it
        self.alt_m = np.zeros((e, n))
        self.parked = np.zeros((e, n), bool)
        self.robot_contacts = np.zeros(e, np.int64)
        self.target_contacts = np.zeros(e, np.int64)
        self._rr_touch = np.zeros((e, n, n), bool)
        self._rt_touch = np.zeros((e, n, m), bool)
        self._size = np.array([cfg.area_width_m, cfg.area_height_m])

    @property
    def shape(self) -> tuple[int, int, int]:
        e, n, _ = self.pos_m.shape
        return e, n, self.target_pos_m.shape[1]

    def take(self, idx: NDArray[np.intp]) -> None:
        """Keep only the episodes `idx` (the engine drops finished episodes to save work)."""
        for name in (
            "seeds",
            "pos_m",
            "vel_mps",
            "target_pos_m",
            "path_m",
            "alt_m",
            "parked",
            "robot_contacts",
            "target_contacts",
            "_rr_touch",
            "_rt_touch",
        ):
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[idx]))

    def target_distance_m(self) -> F64:
        """(E, N, M) true distances. Ground truth: the controllers never see this."""
        p, t = self.pos_m, self.target_pos_m
        dx, dy = p[:, :, None, 0] - t[:, None, :, 0], p[:, :, None, 1] - t[:, None, :, 1]
        if not self.compiled:
            return np.hypot(dx, dy)  # what np_hypot_many gives, bit for bit
        out = np.empty(dx.shape)
        _hypot_many()(dx.ravel(), dy.ravel(), out.ravel())
        return out

    def sense(self, step: int) -> F64:
        """(E, N, M) sensor readings I = P/d^2 + eta (Eq. 1); NaN beyond Rmax (no detection)."""
        cfg = self.cfg
        d = self.target_distance_m()
        _, n, m = d.shape
        out = np.full(d.shape, np.nan)
        # Noise only where a target is within Rmax (a few percent of the (vehicle, target) pairs in the
        # paper's experiments): draw k of a vehicle's step is lane k of its (seed, vehicle, step) key, the
        # same number as drawing every lane (rng.normal_at); compiled (numba) as the flight is, or not.
        hit = np.flatnonzero(d <= cfg.detect_range_m)
        if hit.size:
            ep, rest = np.divmod(hit, n * m)
            vehicle, target = np.divmod(rest, m)
            eta = cfg.noise_sigma * rng.normal_at(self.seeds[ep], vehicle, step, target, compiled=self.compiled)
            out.flat[hit] = expected_intensity(cfg.signal_power, d.flat[hit], cfg.target_radius_m) + eta
        return out

    def advance(self, cmd_mps: F64, dt_s: float | None = None, segments: int | None = None) -> None:
        """Fly under velocity setpoints (E, N, 2) for one control step in `physics_substeps` segments,
        or for dt_s in `segments` (the vehicle host's physics tick). Model: kinematics.fly_step (compiled)
        or its numpy twin flight_numpy.fly_step."""
        cfg = self.cfg
        seg = cfg.physics_substeps if segments is None else segments
        dt = (cfg.step_s if dt_s is None else dt_s) / seg
        lo = cfg.robot_radius_m
        hi = self._size - cfg.robot_radius_m
        bodies = Bodies(self.pos_m, self.vel_mps, self.path_m, self._rr_touch, self._rt_touch, self.robot_contacts,
                        self.target_contacts, self.alt_m, self.parked)  # fmt: skip
        lim = Limits(dt, cfg.vmax_mps, cfg.max_accel_mps2, lo, lo, float(hi[0]), float(hi[1]), cfg.robot_radius_m,
                     cfg.target_radius_m)  # fmt: skip
        if self.compiled:
            _compiled_flight()(bodies, np.ascontiguousarray(cmd_mps, dtype=np.float64), self.target_pos_m, lim, seg)
        else:
            flight_numpy.fly_step(bodies, np.asarray(cmd_mps, dtype=np.float64), self.target_pos_m, lim, seg)
