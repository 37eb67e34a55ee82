"""The signal model of Eq. 1 and its inverse, Eq. 7. Shared by the world (which adds the noise eta and
knows where targets are) and the controllers (which only ever see readings)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def expected_intensity(power: float, distance_m: NDArray[np.float64], floor_m: float) -> NDArray[np.float64]:
    """Noise-free I = P / d^2 (Eq. 1). `floor_m` (the target's radius) keeps it finite at d -> 0."""
    d = np.maximum(distance_m, floor_m)
    return power / (d * d)


def distance_from_intensity(power: float, intensity: NDArray[np.float64]) -> NDArray[np.float64]:
    """d = |sqrt(P / I)| (Eq. 7). Non-positive readings (noise at the edge) map to +inf."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(intensity > 0, np.sqrt(power / np.where(intensity > 0, intensity, 1.0)), np.inf)
