"""What the live 3D view shows, as plain data (no viser here: producers need not import it).

Everything is in the robot's base frame (REP-103: x ahead, y left, z up, floor at z = 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class PersonView:
    """One tracked person: where, which way the head faces (± σ), and Looking."""

    person_id: int
    x_m: float
    y_m: float
    head_m: tuple[float, float, float] | None
    facing_rad: float | None
    """Direction the head faces in the base frame (None: no estimate)."""
    sigma_rad: float | None
    p_looking: float | None
    looking: bool | None
    zone: str | None = None
    """"near" / "far" interaction zone, or None."""
    participant: bool = False
    """The person the console treats as the participant (cues look at them, the gate watches them)."""


@dataclass(frozen=True)
class SceneLayout:
    """The fixed part of the scene."""

    objects: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    """The objects of the study (``left_object``, ``right_object``), base frame."""
    robot_head_m: tuple[float, float, float] = (0.0, 0.0, 1.25)
    robot_body: bool = True
    """Draw the robot's body (False for a sensor on a pole, as in ch.7)."""
    device_m: tuple[float, float, float] | None = None
    """Where the passenger-information arrows are (None: on the robot)."""


@dataclass(frozen=True, eq=False)
class SceneFrame:
    """One update of the live view."""

    t_ns: int
    """Capture time of the sensor frame shown."""
    frame: int
    points_m: NDArray[np.float32]  # (N, 3)
    people: tuple[PersonView, ...] = ()
    head_pan_rad: float = 0.0
    head_tilt_rad: float = 0.0
    display_mode: str = "off"
    display_lit: bool = False
    lights: str = "off"
    image: NDArray[np.uint8] | None = None
    """The colour camera image (H, W, 3), downscaled for the browser."""
