"""Stage 6: Looking (L) or not (!L), and the gaze target among known landmarks.

Mutual gaze is θ inside a band around 0 (default ±10°, as in the thesis); with θ ~ N(μ, σ²)
the probability of Looking is the Gaussian mass inside the band. The gaze target is the
landmark whose direction from the head is nearest the head's facing direction (within a
tolerance), else "other".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipelines.angles import circular_error_rad


@dataclass(frozen=True)
class LookConfig:
    band_deg: float = 10.0
    """|θ| within this band counts as Looking (mutual gaze with a sensor in the robot's head)."""
    threshold: float = 0.5
    """p_looking at or above this is reported as Looking."""
    target_tolerance_deg: float = 20.0
    """A landmark is the target when within this of the facing direction."""


def p_looking(yaw_rad: float, std_rad: float, cfg: LookConfig = LookConfig()) -> float:
    """P(|θ| <= band) for θ ~ N(yaw, std^2)."""
    b = np.radians(cfg.band_deg)
    s = max(float(std_rad), 1e-4) * math.sqrt(2)
    return 0.5 * (math.erf((b - yaw_rad) / s) - math.erf((-b - yaw_rad) / s))


def gaze_target(
    head_m: np.ndarray,
    yaw_rad: float,
    landmarks_m: dict[str, tuple[float, float, float]],
    cfg: LookConfig = LookConfig(),
) -> str:
    """Nearest landmark to the facing direction (sensor frame; the sensor, i.e. the robot, is at 0)."""
    if not landmarks_m:
        return ""
    to_sensor = np.arctan2(-head_m[1], -head_m[0])
    facing = to_sensor + yaw_rad
    d = np.array([xyz[:2] for xyz in landmarks_m.values()], np.float64) - head_m[:2]
    return nearest_target(tuple(landmarks_m), circular_error_rad(np.arctan2(d[:, 1], d[:, 0]), facing), cfg)


def nearest_target(names: tuple[str, ...], off_rad: np.ndarray, cfg: LookConfig = LookConfig()) -> str:
    """The landmark nearest the facing direction (``off_rad``: each one's angle from it, NaN where it
    is not placed) when within ``target_tolerance_deg``, else "other"."""
    off = np.where(np.isfinite(off_rad), np.abs(off_rad), np.inf)
    best = int(np.argmin(off))
    return names[best] if off[best] < np.radians(cfg.target_tolerance_deg) else "other"
