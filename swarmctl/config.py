"""One frozen configuration object for a whole search scenario.

Every tunable of the paper's model lives here as a named default whose comment says where it comes
from (the paper's Table 1-3, an equation, or ../shared/DESIGN.md's reading of what the paper leaves
open). A scenario file (TOML) may set any field; the command line may override a few. Misuse raises
`ConfigError` with a one-line message naming the offending key.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any


class ConfigError(ValueError):
    """Our user's mistake (bad scenario file, bad CLI value): reported in one line, never a traceback."""


ROAMING_CHOICES = ("spiral", "apf-spiral")
SEARCH_CHOICES = ("pso", "ao-pso")


@dataclass(frozen=True)
class SwarmConfig:
    # --- environment (Table 1: E = 1000*1000 .. 2000*2000; DESIGN: origin at a corner) ---
    area_width_m: float = 1000.0
    area_height_m: float = 1000.0
    # Where the swarm is released (DESIGN: "near the origin"); robots start 20-120 m from it (§5.1).
    start_x_m: float = 0.0
    start_y_m: float = 0.0
    start_radius_min_m: float = 20.0
    start_radius_max_m: float = 120.0
    start_speed_min_mps: float = 1.0  # §5.1: initial speed random in 1..5, random heading
    start_speed_max_mps: float = 5.0

    # --- swarm (Table 1) ---
    robots: int = 12
    # Targets: explicit positions, or `targets_count` placed uniformly at random (see world.py).
    targets: tuple[tuple[float, float], ...] = ()
    targets_count: int = 3
    # Random targets keep this far from the release point, so the swarm does not start on one.
    target_min_start_distance_m: float = 200.0

    # --- time (Table 1: T = 2000; DESIGN: one step = one control period = 1 s) ---
    max_steps: int = 2000
    step_s: float = 1.0
    # DESIGN "motion": the vehicle integrates >= 10 Hz inside a step (paper §2.5: "segments").
    physics_substeps: int = 10
    # Point-mass acceleration limit of the vehicles; a multirotor manages ~1 g.
    max_accel_mps2: float = 10.0

    # --- motion limits (Table 1: Vmax = 5 per step) ---
    vmax_mps: float = 5.0

    # --- signal (Eq. 1, Table 1: P = 1000, Rmax = 100..200) ---
    signal_power: float = 1000.0
    detect_range_m: float = 100.0
    # sigma of eta in Eq. 1; 5 % of the weakest detectable reading at Rmax = 100 (P/Rmax^2 = 0.1).
    noise_sigma: float = 0.005
    # Table 1 "lambda gain 10": capture when I >= P / lambda^2, i.e. within 10 m (DESIGN).
    capture_gain: float = 10.0

    # --- Kalman filter over each (robot, frequency) reading ---
    # State [I, dI/dt]; white-noise acceleration of the intensity, variance abs + rel * I^2 (see
    # core/kalman.py): readings ramp as the robot moves and curve faster the closer it is.
    kalman_process_var_abs: float = 1e-8
    kalman_process_var_rel: float = 2e-3
    kalman_init_rate_var: float = 1e-2

    # --- communication (Table 1: Rcom = 300) ---
    comm_range_m: float = 300.0

    # --- roaming: spiral (Eq. 2) ---
    roaming: str = "apf-spiral"
    # Pitch of the Archimedean spiral as a fraction of 2*Rmax (DESIGN: pitch <= 2*Rmax, no gaps).
    spiral_pitch_fraction: float = 1.0
    spiral_start_angle_rad: float = math.pi / 4  # Eq. 2's initial angle

    # --- roaming: APF rings (Eq. 3-5, Table 2: R1 = 300, R2 = 280, R3 = 180) ---
    apf_r1_m: float = 300.0  # attraction out to here
    apf_r2_m: float = 280.0  # attraction from here out
    apf_r3_m: float = 180.0  # repulsion inside here
    # G*m1*m2 sets the force scale: G*m^2/r^2 = Vmax at r = 100 m.
    apf_gravity: float = 50000.0
    apf_mass: float = 1.0  # "reliability value" of every robot (Eq. 3's m1, m2)
    apf_attraction_k: float = 1.0  # Eq. 3's adjustment factor k for the attraction ring

    # --- collision avoidance (paper §2.5, Hoang 2016's APF) in every mode ---
    robot_radius_m: float = 0.5
    target_radius_m: float = 1.0
    # Inverse-square repulsion from neighbours' predicted positions within avoid_range_m:
    # avoid_gain / r^2 = Vmax at r = 7 m. Two robots close at up to 10 m/step and hear each other
    # one step late, so the field must reach beyond one step: at 8 m / gain 20 an 18-robot exp2
    # episode had ~70 contacts, at 15 m / 250 it has ~3 (40 seeds, 600,600, Rmax 250).
    avoid_range_m: float = 15.0
    avoid_gain: float = 250.0

    # --- task division (§2.6-2.7; DESIGN reading) ---
    alliance_max: int = 6  # Table 1: Nmax
    # Response threshold theta in s^2/(s^2+theta^2), as a multiple of the detection threshold
    # I_m = P/Rmax^2 (Eq. 1): a robot at the edge of detection responds with probability 1/2.
    response_threshold_factor: float = 1.0
    # Stimulus from a neighbour's reading, relative to sensing it oneself (indirect detection).
    indirect_stimulus_gain: float = 0.5
    exit_patience_steps: int = 40  # K: leave when the best reading has not improved for K steps
    punishment_steps: int = 60  # T: after leaving, may not rejoin that target for T steps

    # --- particle swarm (Eq. 11, 13) ---
    search: str = "ao-pso"
    # Clerc & Kennedy (2002) constriction coefficients, the canonical "standard PSO" weights.
    pso_inertia: float = 0.7298  # w
    pso_personal_weight: float = 1.49618  # w_p
    pso_social_weight: float = 1.49618  # w_n
    # Eq. 10: tolerance for choosing the intersection the third robot agrees with (paper: h = 10)
    ao_choice_tolerance_m: float = 10.0
    # Eq. 11: minimum first-to-second distance for the estimate to be trusted (paper: L = 20)
    ao_min_baseline_m: float = 20.0
    # §4.3 single-robot direction finding: readings kept per frequency and their minimum spread
    history_len: int = 12
    # An estimate is used only if its standard deviation (from the readings' Kalman variances, see
    # orientation.history_estimate) is at most this: about the capture distance.
    ao_estimate_max_sigma_m: float = 10.0
    # Estimates older than this are dropped (own and heard): a stale estimate only misleads.
    ao_estimate_ttl_steps: int = 30
    # §4.3 needs readings from "scattered positions": a lone detector with no estimate yet flies a
    # tight orbit (turning this much per step at Vmax: radius ~13 m) to gather them, as a
    # direction-finding antenna is swung.
    ao_probe_turn_rad: float = math.pi / 8

    def __post_init__(self) -> None:
        _validate(self)

    # ---- derived quantities (never stored twice) ----
    @property
    def detect_threshold(self) -> float:
        """I_m = I(Rmax) (§2.4): weakest intensity the detector reports."""
        return self.signal_power / self.detect_range_m**2

    @property
    def capture_intensity(self) -> float:
        """P / lambda^2: the intensity of 'reaching the standard' (§2.2)."""
        return self.signal_power / self.capture_gain**2

    @property
    def spiral_pitch_m(self) -> float:
        return 2.0 * self.detect_range_m * self.spiral_pitch_fraction

    @property
    def n_targets(self) -> int:
        return len(self.targets) if self.targets else self.targets_count

    def replace(self, **changes: Any) -> SwarmConfig:
        try:
            return dataclasses.replace(self, **changes)
        except TypeError as exc:  # unknown field name
            raise ConfigError(str(exc)) from None


_POSITIVE = {
    "area_width_m",
    "area_height_m",
    "vmax_mps",
    "signal_power",
    "detect_range_m",
    "capture_gain",
    "comm_range_m",
    "step_s",
    "max_accel_mps2",
    "apf_r1_m",
    "apf_r2_m",
    "apf_r3_m",
    "avoid_range_m",
    "robot_radius_m",
    "target_radius_m",
    "spiral_pitch_fraction",
    "kalman_process_var_abs",
    "kalman_process_var_rel",
    "kalman_init_rate_var",
    "response_threshold_factor",
    "ao_choice_tolerance_m",
    "ao_estimate_max_sigma_m",
}
_NON_NEGATIVE = {
    "noise_sigma",
    "apf_gravity",
    "apf_mass",
    "apf_attraction_k",
    "avoid_gain",
    "pso_inertia",
    "pso_personal_weight",
    "pso_social_weight",
    "indirect_stimulus_gain",
    "start_radius_min_m",
    "ao_min_baseline_m",
    "ao_probe_turn_rad",
    "target_min_start_distance_m",
    "start_speed_min_mps",
}
_POSITIVE_INT = {"robots", "max_steps", "physics_substeps", "alliance_max", "history_len"}
_NON_NEGATIVE_INT = {"targets_count", "exit_patience_steps", "punishment_steps", "ao_estimate_ttl_steps"}


def _validate(cfg: SwarmConfig) -> None:
    for f in fields(cfg):
        value = getattr(cfg, f.name)
        if f.name in _POSITIVE_INT | _NON_NEGATIVE_INT:
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(f"{f.name} must be an integer, got {value!r}")
            if f.name in _POSITIVE_INT and value < 1:
                raise ConfigError(f"{f.name} must be >= 1, got {value}")
            if value < 0:
                raise ConfigError(f"{f.name} must be >= 0, got {value}")
        elif f.type == "float" or f.name in _POSITIVE | _NON_NEGATIVE:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ConfigError(f"{f.name} must be a finite number, got {value!r}")
            if f.name in _POSITIVE and value <= 0:
                raise ConfigError(f"{f.name} must be > 0, got {value}")
            if f.name in _NON_NEGATIVE and value < 0:
                raise ConfigError(f"{f.name} must be >= 0, got {value}")
    if cfg.roaming not in ROAMING_CHOICES:
        raise ConfigError(f"roaming must be one of {', '.join(ROAMING_CHOICES)}, got {cfg.roaming!r}")
    if cfg.search not in SEARCH_CHOICES:
        raise ConfigError(f"search must be one of {', '.join(SEARCH_CHOICES)}, got {cfg.search!r}")
    if not cfg.apf_r3_m < cfg.apf_r2_m < cfg.apf_r1_m:
        raise ConfigError("APF rings must satisfy apf_r3_m < apf_r2_m < apf_r1_m (Eq. 3)")
    if cfg.start_radius_min_m > cfg.start_radius_max_m:
        raise ConfigError("start_radius_min_m must not exceed start_radius_max_m")
    if cfg.start_speed_min_mps > cfg.start_speed_max_mps or cfg.start_speed_max_mps > cfg.vmax_mps:
        raise ConfigError("start speeds must satisfy start_speed_min_mps <= start_speed_max_mps <= vmax_mps")
    if cfg.capture_gain >= cfg.detect_range_m:
        raise ConfigError("capture_gain (capture distance) must be smaller than detect_range_m")
    if cfg.n_targets < 1:
        raise ConfigError("a scenario needs at least one target (targets or targets_count)")
    if cfg.robots > 250:
        raise ConfigError("robots must be <= 250 (MAVLink system ids 1-250)")
    for i, t in enumerate(cfg.targets):
        if len(t) != 2 or not all(isinstance(c, (int, float)) and math.isfinite(c) for c in t):
            raise ConfigError(f"targets[{i}] must be [x_m, y_m], got {t!r}")
        if not (0 <= t[0] <= cfg.area_width_m and 0 <= t[1] <= cfg.area_height_m):
            raise ConfigError(f"targets[{i}] = {list(t)} lies outside the area")


_FIELD_NAMES = {f.name for f in fields(SwarmConfig)}


def config_from_mapping(data: Mapping[str, Any], base: SwarmConfig | None = None) -> SwarmConfig:
    """Build a config from a flat mapping (a TOML file's top level); unknown keys are errors."""
    base = base or SwarmConfig()
    changes: dict[str, Any] = {}
    for key, value in data.items():
        if key not in _FIELD_NAMES:
            raise ConfigError(f"unknown scenario key {key!r}")
        if key == "targets":
            if not isinstance(value, list):
                raise ConfigError("targets must be a list of [x_m, y_m] pairs")
            value = tuple(tuple(t) if isinstance(t, list) else t for t in value)
        elif isinstance(getattr(base, key), float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        changes[key] = value
    return base.replace(**changes)


def load_scenario(path: str | Path, base: SwarmConfig | None = None) -> SwarmConfig:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read scenario {p}: {exc.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"scenario {p} is not valid TOML: {exc}") from None
    return config_from_mapping(data, base)


def config_to_mapping(cfg: SwarmConfig) -> dict[str, Any]:
    out = dataclasses.asdict(cfg)
    out["targets"] = [list(t) for t in cfg.targets]
    return out


__all__ = [
    "ConfigError",
    "SwarmConfig",
    "ROAMING_CHOICES",
    "SEARCH_CHOICES",
    "config_from_mapping",
    "load_scenario",
    "config_to_mapping",
]
