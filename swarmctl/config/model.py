"""[model]: the search every robot runs (the paper's algorithms and our readings of what it leaves open).

A robot knows all of this; none of it is ground truth. Defaults cite the paper's equation or table, or
the reading documented in docs/model.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from .fields import ConfigError, choice, integer, real, spec, validate


class Roaming(StrEnum):
    """How a robot roams before it senses anything (§3)."""

    SPIRAL = "spiral"  # Eq. 2 alone: "algorithm 1" (Liu 2010)
    APF_SPIRAL = "apf-spiral"  # Eq. 2 with the APF rings of Eq. 3-6: the paper's M1


class Search(StrEnum):
    """How an alliance closes in on its target (§4)."""

    PSO = "pso"  # standard PSO: "algorithm 2" (Zhang 2014)
    AO_PSO = "ao-pso"  # PSO with auxiliary orientation, Eq. 7-11 and §4.3: the paper's M2


@dataclass(frozen=True)
class SearchModel:
    roaming: Roaming = spec(Roaming.APF_SPIRAL, choice(Roaming), "the paper's proposal (M1)")
    search: Search = spec(Search.AO_PSO, choice(Search), "the paper's proposal (M2)")
    comm_range_m: float = spec(300.0, real(0, strict=True), "Table 1: Rcom = 300")

    # --- roaming: spiral (Eq. 2) ---
    spiral_pitch_fraction: float = spec(
        1.0, real(0, strict=True), "pitch as a fraction of 2 Rmax: detection discs of successive turns touch"
    )
    spiral_start_angle_rad: float = spec(math.pi / 4, real(), "Eq. 2's initial angle pi/4")

    # --- roaming: APF rings (Eq. 3-5, Table 2: R1 = 300, R2 = 280, R3 = 180) ---
    apf_r1_m: float = spec(300.0, real(0, strict=True), "Table 2: attraction out to R1")
    apf_r2_m: float = spec(280.0, real(0, strict=True), "Table 2: attraction from R2 out")
    apf_r3_m: float = spec(180.0, real(0, strict=True), "Table 2: repulsion inside R3")
    apf_gravity: float = spec(50000.0, real(0), "G of Eq. 3: G m^2 / r^2 = Vmax at r = 100 m")
    apf_mass: float = spec(1.0, real(0), "Eq. 3's m1 = m2: every robot equally reliable")
    apf_attraction_k: float = spec(1.0, real(0), "Eq. 3's adjustment factor k on the attraction ring")

    # --- collision avoidance (§2.5, after Hoang 2016) in every moving mode ---
    avoid_range_m: float = spec(
        15.0, real(0, strict=True), "two robots close at 10 m/step and hear each other a step late: reach past one step"
    )
    avoid_gain: float = spec(250.0, real(0), "inverse-square gain: gain / r^2 = Vmax at r = 7 m")

    # --- task division (§2.6-2.7) ---
    alliance_max: int = spec(6, integer(1), "Table 1: Nmax = 6 (Zhang 2014)")
    response_threshold_factor: float = spec(
        1.0, real(0, strict=True), "theta = this x I(Rmax): a robot at the edge of detection responds with p = 1/2"
    )
    indirect_stimulus_gain: float = spec(0.5, real(0), "a neighbour's reading counts half of sensing it oneself")
    exit_patience_steps: int = spec(40, integer(0), "K: leave when the best reading has not improved for K steps")
    punishment_steps: int = spec(60, integer(0), "T: after leaving, may not rejoin that target for T steps")

    # --- particle swarm (Eq. 11, 13) ---
    pso_inertia: float = spec(0.7298, real(0), "w: Clerc & Kennedy (2002) constriction, the standard PSO")
    pso_personal_weight: float = spec(1.49618, real(0), "w_p: Clerc & Kennedy (2002)")
    pso_social_weight: float = spec(1.49618, real(0), "w_n: Clerc & Kennedy (2002)")
    ao_choice_tolerance_m: float = spec(10.0, real(0, strict=True), "Eq. 10's h = 10")
    ao_min_baseline_m: float = spec(20.0, real(0), "Eq. 11's L = 20")
    history_len: int = spec(12, integer(1), "§4.3: readings kept per frequency for the single-robot estimate")
    ao_estimate_max_sigma_m: float = spec(
        10.0, real(0, strict=True), "an estimate is used only if its standard deviation is at most this (~lambda)"
    )
    ao_estimate_ttl_steps: int = spec(30, integer(0), "estimates older than this are dropped: stale ones mislead")
    ao_probe_turn_rad: float = spec(
        math.pi / 8, real(0), "§4.3: a lone detector with no estimate orbits (radius ~13 m) to scatter its readings"
    )

    # --- Kalman filter over each (robot, frequency) reading (state [I, dI/dt]) ---
    kalman_process_var_abs: float = spec(1e-8, real(0, strict=True), "white-noise acceleration variance, floor")
    kalman_process_var_rel: float = spec(
        2e-3, real(0, strict=True), "... plus this x I^2: the ramp curves faster the closer the robot"
    )
    kalman_init_rate_var: float = spec(1e-2, real(0, strict=True), "initial variance of dI/dt")

    def __post_init__(self) -> None:
        validate(self)
        if not self.apf_r3_m < self.apf_r2_m < self.apf_r1_m:
            raise ConfigError("APF rings must satisfy apf_r3_m < apf_r2_m < apf_r1_m (Eq. 3)")
