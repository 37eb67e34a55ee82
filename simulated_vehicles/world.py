"""The world: the only place that knows where the targets are.

Vectorised over E episodes x N vehicles so the batch engine can run many at once; the MAVLink vehicle
host runs one episode (E = 1) of the same class. It owns
* targets (position, frequency index, power) and the signal the vehicles' sensors read (Eq. 1);
* point-mass kinematics: velocity setpoints followed under an acceleration limit, integrated in
  `physics_substeps` segments per step (paper §2.5 "segments"; DESIGN: >= 10 Hz), speed <= Vmax;
* the geofence (vehicles never leave the area) and contact counting between bodies with size;
* ground truth for scoring: paths travelled, contacts, the true distance at every claimed capture.
Random draws come from per-episode seeds (initial conditions) and the counter-based stream
(`swarmctl.core.rng`) for sensor noise, so an episode is the same however episodes are batched.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from swarmctl.config import SwarmConfig
from swarmctl.core import rng
from swarmctl.core.signal import expected_intensity

F64 = NDArray[np.float64]


@dataclass
class InitialConditions:
    robot_pos_m: F64  # (N, 2)
    robot_vel_mps: F64  # (N, 2)
    target_pos_m: F64  # (M, 2)


def initial_conditions(cfg: SwarmConfig, seed: int) -> InitialConditions:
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
    speed = g.uniform(cfg.start_speed_min_mps, cfg.start_speed_max_mps, n)
    heading = g.uniform(0.0, 2.0 * np.pi, n)
    vel = np.stack([speed * np.cos(heading), speed * np.sin(heading)], axis=1)
    if cfg.targets:
        tgt = np.array(cfg.targets, dtype=np.float64)
    else:
        tgt = _random_targets(cfg, g, start, size)
    return InitialConditions(pos, vel, tgt)


def _random_targets(cfg: SwarmConfig, g: np.random.Generator, start: F64, size: F64) -> F64:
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


class World:
    """E episodes x N vehicles x M targets."""

    def __init__(self, cfg: SwarmConfig, seeds: list[int], inits: list[InitialConditions] | None = None):
        self.cfg = cfg
        inits = inits if inits is not None else [initial_conditions(cfg, s) for s in seeds]
        self.seeds = np.array(seeds, dtype=np.int64)
        self.pos_m = np.stack([ic.robot_pos_m for ic in inits])  # (E, N, 2)
        self.vel_mps = np.stack([ic.robot_vel_mps for ic in inits])
        self.start_pos_m = self.pos_m.copy()
        self.target_pos_m = np.stack([ic.target_pos_m for ic in inits])  # (E, M, 2)
        e, n, _ = self.pos_m.shape
        m = self.target_pos_m.shape[1]
        self.path_m = np.zeros((e, n))
        self.robot_contacts = np.zeros(e, np.int64)
        self.target_contacts = np.zeros(e, np.int64)
        self._rr_touch = np.zeros((e, n, n), bool)
        self._rt_touch = np.zeros((e, n, m), bool)
        self.robot_index = np.broadcast_to(np.arange(n), (e, n))
        self._size = np.array([cfg.area_width_m, cfg.area_height_m])

    @property
    def shape(self) -> tuple[int, int, int]:
        e, n, _ = self.pos_m.shape
        return e, n, self.target_pos_m.shape[1]

    def take(self, idx: NDArray[np.intp]) -> None:
        """Keep only the episodes `idx` (the engine drops finished episodes to save work)."""
        for name in ("seeds", "pos_m", "vel_mps", "start_pos_m", "target_pos_m", "path_m", "robot_contacts",
                     "target_contacts", "_rr_touch", "_rt_touch"):
            setattr(self, name, getattr(self, name)[idx])
        self.robot_index = self.robot_index[idx]

    def target_distance_m(self) -> F64:
        """(E, N, M) true distances. Ground truth: the controllers never see this."""
        d = self.pos_m[:, :, None, :] - self.target_pos_m[:, None, :, :]
        return np.hypot(d[..., 0], d[..., 1])

    def sense(self, step: int) -> F64:
        """(E, N, M) sensor readings I = P/d^2 + eta (Eq. 1); NaN beyond Rmax (no detection)."""
        cfg = self.cfg
        d = self.target_distance_m()
        e, n, m = d.shape
        eta = cfg.noise_sigma * rng.normal(self.seeds[:, None], self.robot_index, step, (m,))
        reading = expected_intensity(cfg.signal_power, d, cfg.target_radius_m) + eta
        return np.where(d <= cfg.detect_range_m, reading, np.nan)

    def advance(self, cmd_mps: F64) -> None:
        """Fly one step under velocity setpoints (E, N, 2)."""
        cfg = self.cfg
        sub = cfg.physics_substeps
        dt = cfg.step_s / sub
        dv_max = cfg.max_accel_mps2 * dt
        lo = cfg.robot_radius_m
        hi = self._size - cfg.robot_radius_m
        cmd = np.where(np.isfinite(cmd_mps), cmd_mps, 0.0)
        pairs, tpairs = self._contact_candidates()
        vmax2 = cfg.vmax_mps**2
        for _ in range(sub):
            dv = cmd - self.vel_mps
            dvn = np.sqrt(np.einsum("...i,...i->...", dv, dv))[..., None]
            v = self.vel_mps + dv * np.minimum(1.0, dv_max / np.maximum(dvn, 1e-12))
            sp2 = np.einsum("...i,...i->...", v, v)[..., None]
            v = np.where(sp2 > vmax2, v * (cfg.vmax_mps / np.sqrt(np.maximum(sp2, 1e-24))), v)
            free = self.pos_m + v * dt
            new = np.clip(free, lo, hi)
            v[new != free] = 0.0  # the geofence stops motion across the edge
            step = new - self.pos_m
            self.path_m += np.sqrt(np.einsum("...i,...i->...", step, step))
            self.pos_m = new
            self.vel_mps = v
            self._count_contacts(pairs, tpairs)

    def _contact_candidates(self) -> tuple[tuple[NDArray[np.intp], ...], tuple[NDArray[np.intp], ...]]:
        """Pairs that could touch within this step (closer than contact + 2 Vmax steps): only these
        are checked at every substep, which keeps contact counting off the hot path."""
        cfg = self.cfg
        reach = 2.0 * cfg.vmax_mps * cfg.step_s
        p = self.pos_m
        n = p.shape[1]
        d = p[:, :, None, :] - p[:, None, :, :]
        rr2 = np.einsum("...i,...i->...", d, d)
        near = (rr2 < (2 * cfg.robot_radius_m + reach) ** 2) & np.triu(np.ones((n, n), bool), 1)[None]
        self._rr_touch &= near
        tnear = self.target_distance_m() < cfg.robot_radius_m + cfg.target_radius_m + reach
        self._rt_touch &= tnear
        return np.nonzero(near), np.nonzero(tnear)

    def _count_contacts(self, pairs: tuple[NDArray[np.intp], ...], tpairs: tuple[NDArray[np.intp], ...]) -> None:
        cfg = self.cfg
        if pairs[0].size:
            e, i, j = pairs
            d = self.pos_m[e, i] - self.pos_m[e, j]
            touch = (d * d).sum(axis=-1) < (2 * cfg.robot_radius_m) ** 2
            new = touch & ~self._rr_touch[e, i, j]
            np.add.at(self.robot_contacts, e[new], 1)
            self._rr_touch[e, i, j] = touch
        if tpairs[0].size:
            e, i, j = tpairs
            d = self.pos_m[e, i] - self.target_pos_m[e, j]
            touch = (d * d).sum(axis=-1) < (cfg.robot_radius_m + cfg.target_radius_m) ** 2
            new = touch & ~self._rt_touch[e, i, j]
            np.add.at(self.target_contacts, e[new], 1)
            self._rt_touch[e, i, j] = touch
