"""The one capture referee: a robot's claim counts only if the ground truth agrees.

A robot captures by its own reading reaching P/lambda^2 (§2.2). A noisy reading can cross that
standard a hair outside lambda; a claim from farther than lambda x CAPTURE_TRUTH_SLACK is a false
capture. The batch engine (every episode of a batch) and `swarmctl launch` (one episode, claims read
from the robots' state messages) both score through `CaptureBook`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

CAPTURE_TRUTH_SLACK = 1.05


@dataclass
class CaptureBook:
    """Captures of every (episode, target) as the ground truth confirms them."""

    capture_m: float  # lambda: the capture distance
    capture_step: NDArray[np.int64]  # (E, M) step of the confirmed capture, -1 while none
    capture_dist_m: NDArray[np.float64]  # (E, M) the capturing robot's true distance then
    false_captures: NDArray[np.int64]  # (E,) claims the truth refuted

    @classmethod
    def empty(cls, episodes: int, targets: int, capture_m: float) -> CaptureBook:
        return cls(
            capture_m,
            np.full((episodes, targets), -1, np.int64),
            np.full((episodes, targets), np.nan),
            np.zeros(episodes, np.int64),
        )

    def judge(self, episode: int, target: int, step: int, true_distance_m: float) -> bool:
        """A robot of `episode` claimed `target` at `step` while truly `true_distance_m` away: True when
        this confirms the target's capture. Claims on a target already captured are ignored."""
        if self.capture_step[episode, target] >= 0:
            return False
        if true_distance_m <= self.capture_m * CAPTURE_TRUTH_SLACK:
            self.capture_step[episode, target] = step
            self.capture_dist_m[episode, target] = true_distance_m
            return True
        self.false_captures[episode] += 1
        return False

    @property
    def captured(self) -> NDArray[np.bool_]:
        """(E, M) confirmed captures."""
        return self.capture_step >= 0

    def capture_steps(self, episode: int) -> list[int | None]:
        return [int(c) if c >= 0 else None for c in self.capture_step[episode]]

    def capture_distances_m(self, episode: int) -> list[float | None]:
        return [None if np.isnan(x) else float(x) for x in self.capture_dist_m[episode]]
