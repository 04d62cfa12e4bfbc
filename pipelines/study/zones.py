"""Proxemic and interaction zones of thesis §2.1.2, in one place (the gate tests them, the 3D view draws them).

Positions are a person's ``x_m, y_m`` in the sensor frame (REP-103: x ahead, y left), as everywhere
in gazewoz. Hall's proxemic zones go by distance; the *interaction zone* is the part of the social
zone inside the transactional segment in front of the robot, split into a far part (interaction
initiation) and a near part (situated interaction). The thesis gives all of these as approximate
("~") values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Zone:
    """A rectangle in front of the sensor: ``x_min_m <= x <= x_max_m`` and ``|y| <= half_width_m``."""

    name: str
    x_min_m: float
    x_max_m: float
    half_width_m: float

    def contains(self, x_m: float, y_m: float) -> bool:
        return self.x_min_m <= x_m <= self.x_max_m and abs(y_m) <= self.half_width_m


NEAR_INTERACTION_ZONE = Zone("near", 1.2, 2.0, 0.5)  # "~1.2-2 m in x, ±~0.5 m in y": situated interaction
FAR_INTERACTION_ZONE = Zone("far", 2.0, 3.0, 1.0)  # "~2-3 m in x, ±~1 m in y": interaction initiation
INTERACTION_ZONES = (NEAR_INTERACTION_ZONE, FAR_INTERACTION_ZONE)

PROXEMIC_ZONES: tuple[tuple[str, float, float], ...] = (
    ("intimate", 0.0, 0.5),
    ("personal", 0.5, 1.2),
    ("social", 1.2, 3.0),
    ("public", 3.0, math.inf),
)
"""Hall's zones as (name, from_m, to_m) of distance to the robot; each includes its lower bound."""

TRANSACTIONAL_SEGMENT_DEG = 30.0
"""Kendon's transactional segment: 30° wide, straight ahead of a person."""


def interaction_zone(x_m: float, y_m: float) -> str | None:
    """``"near"``, ``"far"`` or None. The shared boundary x = 2 m counts as near."""
    for zone in INTERACTION_ZONES:
        if zone.contains(x_m, y_m):
            return zone.name
    return None


def in_interaction_zone(x_m: float, y_m: float) -> bool:
    """Whether a person at (x, y) is in the interaction zone (near or far part)."""
    return interaction_zone(x_m, y_m) is not None


def proxemic_zone(x_m: float, y_m: float) -> str:
    """Hall's zone of a person at (x, y): intimate, personal, social or public."""
    d = math.hypot(x_m, y_m)
    if math.isnan(d):
        raise ValueError("proxemic_zone: position is NaN")
    return next(name for name, lo, hi in PROXEMIC_ZONES if lo <= d < hi or hi == math.inf)
