"""[model]: the search every robot runs (the paper's algorithms and our readings of what it leaves open).

A robot knows all of this; none of it is ground truth. Defaults cite the paper's equation or table, or
the reading documented in docs/model.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from .fields import ConfigError, boolean, choice, integer, real, spec, validate


class Roaming(StrEnum):
    """How a robot roams before it senses anything (§3)."""

    SPIRAL = "spiral"  # Eq. 2 alone: "algorithm 1" (Liu 2010)
    APF_SPIRAL = "apf-spiral"  # Eq. 2 with the APF rings of Eq. 3-6: the paper's M1
    SECTOR = "sector-sweep"  # beyond the paper: equal-area sectors swept outward, swept ground shared


class Eq6Reading(StrEnum):
    """How the APF field's velocity increment of Eq. 6 enters a spiralling robot (docs/model.md)."""

    CENTRE = "centre"  # it displaces the spiral's centre: the whole spiral moves away (our default)
    VELOCITY = "velocity"  # literally v(t+1) = v(t) + v_APF on top of the spiral's own velocity


class SpiralHeading(StrEnum):
    """Where on its first turn each robot's spiral starts (Eq. 2)."""

    FIXED = "fixed"  # Eq. 2's pi/4 for every robot, as printed
    RANDOM = "random"  # a per-robot random phase (sensitivity check: spirals out of step)


class Search(StrEnum):
    """How an alliance closes in on its target (§4)."""

    PSO = "pso"  # standard PSO: "algorithm 2" (Zhang 2014)
    AO_PSO = "ao-pso"  # PSO with auxiliary orientation, Eq. 7-11 and §4.3: the paper's M2
    HOMING = "homing"  # beyond the paper: fly straight at the AO estimate, else follow the range rate


class Stack(StrEnum):
    """A named roaming + search pair: the paper's baseline and proposal, and ours beyond the paper."""

    PAPER_BASELINE = "paper-baseline"  # algorithm 1 + algorithm 2: spiral, standard PSO
    PAPER = "paper"  # M1 + M2: APF-spiral, AO-PSO
    SWEEP = "sweep"  # beyond the paper: sector sweep, homing search

    @property
    def parts(self) -> tuple[Roaming, Search]:
        return {
            Stack.PAPER_BASELINE: (Roaming.SPIRAL, Search.PSO),
            Stack.PAPER: (Roaming.APF_SPIRAL, Search.AO_PSO),
            Stack.SWEEP: (Roaming.SECTOR, Search.HOMING),
        }[self]


@dataclass(frozen=True)
class SearchModel:
    roaming: Roaming = spec(
        Roaming.SECTOR, choice(Roaming), "the sweep stack: nearest the travel bound (docs/results.md)"
    )
    search: Search = spec(Search.HOMING, choice(Search), "the sweep stack: nearest the travel bound (docs/results.md)")
    comm_range_m: float = spec(300.0, real(0, strict=True), "Table 1: Rcom = 300")

    # --- roaming: spiral (Eq. 2) ---
    spiral_pitch_fraction: float = spec(
        1.0, real(0, strict=True), "pitch as a fraction of 2 Rmax: detection discs of successive turns touch"
    )
    spiral_start_angle_rad: float = spec(math.pi / 4, real(), "Eq. 2's initial angle pi/4")
    spiral_heading: SpiralHeading = spec(SpiralHeading.FIXED, choice(SpiralHeading), "Eq. 2 as printed")

    # --- roaming: APF rings (Eq. 3-5, Table 2: R1 = 300, R2 = 280, R3 = 180) ---
    apf_r1_m: float = spec(300.0, real(0, strict=True), "Table 2: attraction out to R1")
    apf_r2_m: float = spec(280.0, real(0, strict=True), "Table 2: attraction from R2 out")
    apf_r3_m: float = spec(180.0, real(0, strict=True), "Table 2: repulsion inside R3")
    apf_gravity: float = spec(50000.0, real(0), "G of Eq. 3: G m^2 / r^2 = Vmax at r = 100 m")
    apf_mass: float = spec(1.0, real(0), "Eq. 3's m1 = m2: every robot equally reliable")
    apf_attraction_k: float = spec(1.0, real(0), "Eq. 3's adjustment factor k on the attraction ring")
    apf_eq6: Eq6Reading = spec(
        Eq6Reading.CENTRE, choice(Eq6Reading), "the field moves the spiral, not just the robot (docs/model.md)"
    )

    # --- collision avoidance (§2.5, after Hoang 2016) in every moving mode ---
    avoid_range_m: float = spec(
        15.0, real(0, strict=True), "two robots close at 10 m/step and hear each other a step late: reach past one step"
    )
    avoid_gain: float = spec(250.0, real(0), "inverse-square gain: gain / r^2 = Vmax at r = 7 m")

    # --- guaranteed separation (swarmctl.core.separation), applied last in every mode and stack ---
    separation_margin_m: float = spec(
        1.0, real(0), "kept beyond touching (2 robot radii, or robot + target radius): covers timing and fence error"
    )
    separation_gamma: float = spec(
        0.7, real(0, strict=True), "share of a pair's spare gap each may close per step; braking keeps a stop feasible"
    )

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
    ao_choice_tolerance_m: float = spec(
        10.0, real(0, strict=True), "Eq. 10's h = 10: the floor of Eq. 10's tolerance and of the range check"
    )
    ao_choice_sigmas: float = spec(
        3.0, real(0, strict=True), "Eq. 10 picks an intersection only if the other is this many range sigmas worse"
    )
    ao_eq10: bool = spec(True, boolean(), "Eq. 7-10: the three-robot estimate (M2; off only for the ablation)")
    ao_history: bool = spec(True, boolean(), "§4.3: the single-robot estimate (M2; off only for the ablation)")
    negative_information: bool = spec(
        True, boolean(), "drop an estimate within Rmax of a robot that reads nothing there (both PSO stacks)"
    )
    negative_information_slack_m: float = spec(
        10.0, real(0), "... within Rmax minus this: an estimate is uncertain by about ao_estimate_max_sigma_m"
    )
    ao_min_baseline_m: float = spec(20.0, real(0), "Eq. 11's L = 20")
    history_len: int = spec(12, integer(1), "§4.3: readings kept per frequency for the single-robot estimate")
    ao_estimate_max_sigma_m: float = spec(
        10.0, real(0, strict=True), "an estimate is used only if its standard deviation is at most this (~lambda)"
    )
    ao_estimate_ttl_steps: int = spec(30, integer(0), "estimates older than this are dropped: stale ones mislead")
    lone_detector_orbit: bool = spec(
        True, boolean(), "a lone detector with no estimate orbits to scatter its readings (both PSO stacks)"
    )
    sweep_wait_steps: int = spec(
        30, integer(0), "the sweep waits at most this long to hear the whole swarm before cutting sectors"
    )
    homing_turn_rad: float = spec(
        math.pi / 3, real(0), "homing search: turn per step while the range rate says the source is not closing"
    )
    ao_probe_turn_rad: float = spec(math.pi / 8, real(0), "the orbit's turn per step (radius ~13 m at Vmax 5)")

    # --- Kalman filter over each (robot, frequency) reading (state [I, dI/dt]) ---
    kalman_process_var_abs: float = spec(1e-8, real(0, strict=True), "white-noise acceleration variance, floor")
    kalman_process_var_rel: float = spec(
        2e-3, real(0, strict=True), "... plus this x I^2: the ramp curves faster the closer the robot"
    )
    kalman_init_rate_var: float = spec(1e-2, real(0, strict=True), "initial variance of dI/dt")

    def __post_init__(self) -> None:
        validate(self)
        if not self.separation_gamma < 1.0:
            raise ConfigError("separation_gamma must be below 1 (at 1 no robot may move near another)")
        if not self.apf_r3_m < self.apf_r2_m < self.apf_r1_m:
            raise ConfigError("APF rings must satisfy apf_r3_m < apf_r2_m < apf_r1_m (Eq. 3)")
