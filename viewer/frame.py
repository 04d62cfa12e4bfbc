"""What the 3D views show, as plain data, and how it is made from a depth frame or a recording
(no viser here: producers need not import it).

Everything is in the robot's base frame (REP-103: x ahead, y left, z up, floor at z = 0).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from pipelines.read.perception import LEVEL_SENSOR, T_base_sensor

if TYPE_CHECKING:
    from pipelines.messages import DepthFrame

__all__ = ["PersonView", "SceneFrame", "person_views", "view_cloud"]

FLOOR_M = 0.03
"""Points lower than this (m above the floor) are the floor itself, which the views draw as a grid: a
browser without a GPU would draw them at every render for nothing."""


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
    head_status: str = ""
    """Why Looking is unknown although the person is seen ("head cut by the image's left edge"; "": it is not)."""
    theta_rad: float | None = None
    """θ, the head's yaw from the line to the sensor (0: faces the sensor; None: no estimate)."""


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


def view_cloud(
    depth: DepthFrame, T_base_optical: np.ndarray | None, stride: int = 4, floor_m: float = FLOOR_M
) -> np.ndarray:
    """A depth frame as base-frame points (every ``stride``-th pixel) above ``floor_m``: what the 3D
    views show."""
    from pipelines.read.s1_points import to_sensor  # here: importing this module stays as light as its data
    from pipelines.robot_model import sensor_frame

    cloud = to_sensor(depth, T_base_optical, stride=stride, rng=np.random.default_rng(0))
    if T_base_optical is not None:
        T = sensor_frame(T_base_optical)
    else:
        T = np.eye(4)
        T[2, 3] = cloud.camera_height_m or LEVEL_SENSOR[2, 3]
    pts = (cloud.xyz_m.astype(np.float64) @ T[:3, :3].T + T[:3, 3]).astype(np.float32)
    return pts[pts[:, 2] >= floor_m]


def person_views(
    people: Sequence[Any], T_base_optical: np.ndarray | None, participant: int | None
) -> tuple[PersonView, ...]:
    """A frame's people as the views draw them, in the base frame. ``people`` are in the sensor frame
    (``pipelines.read.pipeline.Estimate``, or anything with its fields); ``participant`` is the track id
    ``pipelines.read.perception.participant`` chose."""
    from pipelines.study.zones import interaction_zone

    T = T_base_sensor(T_base_optical)
    psi = math.atan2(T[1, 0], T[0, 0])  # the sensor frame's heading in the base frame
    out = []
    for e in people:
        base = T @ np.array([e.x_m, e.y_m, 0.0, 1.0])
        head = facing = None
        if e.head_m is not None:
            h = T @ np.array([*e.head_m, 1.0])
            head = (float(h[0]), float(h[1]), float(h[2]))
        if e.yaw_rad is not None:
            hx, hy = (e.head_m[0], e.head_m[1]) if e.head_m is not None else (e.x_m, e.y_m)
            facing = math.atan2(-hy, -hx) + e.yaw_rad + psi  # θ = 0 faces the sensor
        x, y = float(base[0]), float(base[1])
        out.append(
            PersonView(
                int(e.person),
                x,
                y,
                head,
                facing,
                e.yaw_std_rad,
                e.p_looking,
                e.looking,
                interaction_zone(x, y),
                participant=int(e.person) == participant,
                head_status=getattr(e, "head_status", ""),  # a head cut by the image's edge: Looking unknown
                theta_rad=e.yaw_rad,
            )
        )
    return tuple(out)
