"""What a robot may know: its search model and the facts of the mission, never the world's truth.

`RobotConfig` is the only configuration the core and a robot process receive. It has no field that
could carry a target position; the launcher derives it from a scenario (`Scenario.robot_config()`) and
hands each robot process a robot file with [mission], [model] and [runtime] sections only.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from swarmctl.geo import Home

from .fields import ConfigError, bounded, integer, real, spec, validate
from .model import SearchModel
from .world import WorldConfig

_W = WorldConfig()


@dataclass(frozen=True)
class MissionFacts:
    """The facts of the mission a robot is told: the area it may fly, its step, its speed limit, its
    sensor (range, noise), the sources' power, the capture standard and how many frequencies to listen to."""

    area_width_m: float = spec(_W.area_width_m, real(0, strict=True), "the search area: the swarm's geofence")
    area_height_m: float = spec(_W.area_height_m, real(0, strict=True), "the search area: the swarm's geofence")
    step_s: float = spec(_W.step_s, real(0, strict=True), "control period (one paper step)")
    vmax_mps: float = spec(_W.vmax_mps, real(0, strict=True), "the robot's speed limit (Table 1: Vmax)")
    signal_power: float = spec(_W.signal_power, real(0, strict=True), "the sources' power P, for Eq. 7")
    detect_range_m: float = spec(_W.detect_range_m, real(0, strict=True), "the detector's range Rmax")
    noise_sigma: float = spec(_W.noise_sigma, real(0), "the detector's noise (the Kalman filter's R)")
    capture_gain: float = spec(_W.capture_gain, real(0, strict=True), "capture standard: I >= P / lambda^2")
    robot_radius_m: float = spec(_W.robot_radius_m, real(0, strict=True), "keeps the robot this far inside the fence")
    target_radius_m: float = spec(_W.target_radius_m, real(0, strict=True), "targets are bodies: kept clear of")
    max_accel_mps2: float = spec(_W.max_accel_mps2, real(0, strict=True), "the vehicle's acceleration limit (braking)")
    release_x_m: float = spec(_W.start_x_m, real(), "where the swarm is released: the sector sweep's centre")
    release_y_m: float = spec(_W.start_y_m, real(), "where the swarm is released: the sector sweep's centre")
    swarm_size: int = spec(_W.robots, integer(0), "robots in the swarm (the sweep waits to hear them; 0: unknown)")
    frequencies: int = spec(_W.n_targets, integer(1), "how many target frequencies there are (M)")
    origin_lat_deg: float = spec(_W.origin_lat_deg, bounded(-85.0, 85.0), "swarm origin: GLOBAL_POSITION_INT -> x, y")
    origin_lon_deg: float = spec(_W.origin_lon_deg, bounded(-180.0, 180.0), "swarm origin (the area's corner)")
    origin_alt_m: float = spec(_W.origin_alt_m, real(), "the ground's altitude AMSL at the origin")

    def __post_init__(self) -> None:
        validate(self)
        if self.max_accel_mps2 * self.step_s < 2.0 * self.vmax_mps:
            raise ConfigError(
                "max_accel_mps2 x step_s must be at least 2 x vmax_mps: the separation layer assumes a vehicle "
                "reaches any setpoint within one step"
            )

    @classmethod
    def of(cls, world: WorldConfig) -> MissionFacts:
        return cls(
            area_width_m=world.area_width_m,
            area_height_m=world.area_height_m,
            step_s=world.step_s,
            vmax_mps=world.vmax_mps,
            signal_power=world.signal_power,
            detect_range_m=world.detect_range_m,
            noise_sigma=world.noise_sigma,
            capture_gain=world.capture_gain,
            robot_radius_m=world.robot_radius_m,
            target_radius_m=world.target_radius_m,
            max_accel_mps2=world.max_accel_mps2,
            release_x_m=world.start_x_m,
            release_y_m=world.start_y_m,
            swarm_size=world.robots,
            frequencies=world.n_targets,
            origin_lat_deg=world.origin_lat_deg,
            origin_lon_deg=world.origin_lon_deg,
            origin_alt_m=world.origin_alt_m,
        )

    @property
    def origin(self) -> Home:
        """The swarm frame's origin: every robot converts its vehicle's GLOBAL_POSITION_INT around it."""
        return Home(self.origin_lat_deg, self.origin_lon_deg, self.origin_alt_m)

    @property
    def area_m(self) -> tuple[float, float]:
        return self.area_width_m, self.area_height_m

    @property
    def detect_threshold(self) -> float:
        """I_m = I(Rmax) (§2.4): the weakest intensity the detector reports."""
        return self.signal_power / self.detect_range_m**2

    @property
    def capture_intensity(self) -> float:
        """P / lambda^2: the intensity of 'reaching the standard' (§2.2)."""
        return self.signal_power / self.capture_gain**2


@dataclass(frozen=True)
class RobotConfig:
    """Everything the search core is given: the model and the mission's facts."""

    model: SearchModel = field(default_factory=SearchModel)
    mission: MissionFacts = field(default_factory=MissionFacts)

    @property
    def n_targets(self) -> int:
        return self.mission.frequencies

    @property
    def spiral_pitch_m(self) -> float:
        """Gap between spiral turns: 2 Rmax x pitch fraction, so detection discs of turns touch (Eq. 2)."""
        return 2.0 * self.mission.detect_range_m * self.model.spiral_pitch_fraction
