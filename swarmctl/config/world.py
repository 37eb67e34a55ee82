"""[world]: ground truth. Only the simulator (world, vehicles, batch engine) and the referee read it.

Targets live here and nowhere else; a robot is told only the facts of the world it may know
(`MissionFacts`: the area, its sensor's range and noise, the source power, the capture standard, the
number of frequencies), never where a target is.
"""

from __future__ import annotations

from dataclasses import dataclass

from swarmctl.geo import DEFAULT_HOME, Home
from swarmctl.protocol.mavlink import MAX_VEHICLE_SYSTEM_ID

from .fields import ConfigError, bounded, integer, points, real, spec, validate


@dataclass(frozen=True)
class WorldConfig:
    # --- environment (Table 1: E = 1000 x 1000 .. 2000 x 2000; origin at a corner) ---
    area_width_m: float = spec(1000.0, real(0, strict=True), "Table 1, smallest environment")
    area_height_m: float = spec(1000.0, real(0, strict=True), "Table 1, smallest environment")
    # --- the swarm frame: x east, y north in metres from the area's corner, at this point on Earth ---
    origin_lat_deg: float = spec(
        DEFAULT_HOME.lat_deg, bounded(-85.0, 85.0), "swarm origin (the area's corner); SITL's home"
    )
    origin_lon_deg: float = spec(DEFAULT_HOME.lon_deg, bounded(-180.0, 180.0), "swarm origin (the area's corner)")
    origin_alt_m: float = spec(DEFAULT_HOME.alt_m, real(), "the ground's altitude AMSL at the origin")
    robots: int = spec(12, integer(1, MAX_VEHICLE_SYSTEM_ID), "Table 1: 6-100 robots (MAVLink system ids 1-250)")

    # --- targets: explicit positions, or `targets_count` placed uniformly at random ---
    targets: tuple[tuple[float, float], ...] = spec((), points(), "[[x_m, y_m], ...]; empty: place targets_count")
    targets_count: int = spec(3, integer(0), "Table 1: 1-12 targets")
    target_min_start_distance_m: float = spec(200.0, real(0), "random targets keep this far from the release point")

    # --- release (§5.1: 20-120 m from the start point, speed 1-5, random heading) ---
    start_x_m: float = spec(0.0, real(), "the swarm is released near the origin corner")
    start_y_m: float = spec(0.0, real(), "the swarm is released near the origin corner")
    start_radius_min_m: float = spec(20.0, real(0), "§5.1")
    start_radius_max_m: float = spec(120.0, real(0), "§5.1")
    release_min_spacing_m: float = spec(
        8.0, real(0), "no two robots are released closer: each can still stop short of the other (separation)"
    )
    start_speed_min_mps: float = spec(1.0, real(0), "§5.1")
    start_speed_max_mps: float = spec(5.0, real(0), "§5.1")

    # --- signal (Eq. 1, Table 1) ---
    signal_power: float = spec(1000.0, real(0, strict=True), "Table 1: P = 1000")
    detect_range_m: float = spec(100.0, real(0, strict=True), "Table 1: Rmax = 100-200; nothing is sensed beyond it")
    noise_sigma: float = spec(0.005, real(0), "sigma of Eq. 1's eta: 5 % of the weakest reading at Rmax = 100")
    capture_gain: float = spec(10.0, real(0, strict=True), "Table 1 'lambda gain 10': capture within 10 m")

    # --- bodies and motion (§2.5; Table 1: Vmax = 5 per step; one step = one control period = 1 s) ---
    robot_radius_m: float = spec(0.5, real(0, strict=True), "a small multirotor")
    target_radius_m: float = spec(1.0, real(0, strict=True), "targets have size (§2.5)")
    vmax_mps: float = spec(5.0, real(0, strict=True), "Table 1: Vmax = 5")
    max_accel_mps2: float = spec(10.0, real(0, strict=True), "a multirotor manages about 1 g")
    step_s: float = spec(1.0, real(0, strict=True), "one paper step = one control period = 1 s")
    physics_substeps: int = spec(10, integer(1), "§2.5 'segments': the vehicle integrates at >= 10 Hz")
    max_steps: int = spec(2000, integer(1), "Table 1: T = 2000")

    def __post_init__(self) -> None:
        validate(self)
        if self.start_radius_min_m > self.start_radius_max_m:
            raise ConfigError("start_radius_min_m must not exceed start_radius_max_m")
        if self.start_speed_min_mps > self.start_speed_max_mps or self.start_speed_max_mps > self.vmax_mps:
            raise ConfigError("start speeds must satisfy start_speed_min_mps <= start_speed_max_mps <= vmax_mps")
        if self.max_accel_mps2 * self.step_s < 2.0 * self.vmax_mps:
            raise ConfigError(
                "max_accel_mps2 x step_s must be at least 2 x vmax_mps: the separation layer assumes a vehicle "
                "reaches any setpoint within one step"
            )
        if self.capture_gain >= self.detect_range_m:
            raise ConfigError("capture_gain (capture distance) must be smaller than detect_range_m")
        if self.n_targets < 1:
            raise ConfigError("a scenario needs at least one target (targets or targets_count)")
        for i, t in enumerate(self.targets):
            if not (0 <= t[0] <= self.area_width_m and 0 <= t[1] <= self.area_height_m):
                raise ConfigError(f"targets[{i}] = {list(t)} lies outside the area")

    @property
    def origin(self) -> Home:
        return Home(self.origin_lat_deg, self.origin_lon_deg, self.origin_alt_m)

    @property
    def n_targets(self) -> int:
        return len(self.targets) if self.targets else self.targets_count
