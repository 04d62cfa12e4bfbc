"""What the 3D views show, as plain data, and how it is made from a depth frame or a recording
(no viser here: producers need not import it).

Everything is in the robot's base frame (REP-103: x ahead, y left, z up, floor at z = 0).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from pipelines.session.metadata import SceneLayout

if TYPE_CHECKING:
    from pipelines.messages import DepthFrame

__all__ = ["LEVEL_SENSOR", "PersonView", "SceneFrame", "SceneLayout", "layout_of", "session_layout", "view_cloud"]

LEVEL_SENSOR = np.eye(4)
LEVEL_SENSOR[2, 3] = 1.25
"""T_base_sensor without a camera pose: a level camera at the simulated head's height."""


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


def view_cloud(depth: DepthFrame, T_base_optical: np.ndarray | None, stride: int = 4) -> np.ndarray:
    """A depth frame as base-frame points (every ``stride``-th pixel): what the 3D views show."""
    from pipelines.read.s1_points import to_sensor  # here: importing this module stays as light as its data
    from pipelines.robot_model import sensor_frame

    cloud = to_sensor(depth, T_base_optical, stride=stride, rng=np.random.default_rng(0))
    if T_base_optical is not None:
        T = sensor_frame(T_base_optical)
    else:
        T = np.eye(4)
        T[2, 3] = cloud.camera_height_m or LEVEL_SENSOR[2, 3]
    return (cloud.xyz_m.astype(np.float64) @ T[:3, :3].T + T[:3, 3]).astype(np.float32)


def layout_of(scn: Any) -> SceneLayout:
    """The objects and robot of a scenario of the synthetic world (``pipelines.sim.scenarios``)."""
    return scn.layout()


def session_layout(session: Any) -> tuple[SceneLayout, str | None]:
    """The scene (objects, robot) and condition of a recording: its ``landmarks`` where the session
    holds them; an empty layout for other recordings (their objects are not known)."""
    cfg = (session.config or {}).get("sim")
    sim = cfg if isinstance(cfg, dict) and "scenario" in cfg else None
    if session.metadata.landmarks is not None:
        return session.metadata.landmarks, None if sim is None else sim.get("condition")
    if sim is None:
        return SceneLayout(), None
    return _rebuilt_sim_layout(sim)


def _rebuilt_sim_layout(cfg: dict[str, Any]) -> tuple[SceneLayout, str | None]:
    """Fallback for simulated sessions recorded before sessions held their landmarks: rebuild the
    scenario from the recorded configuration (same scenario, seed and people: same places)."""
    from pipelines.sim.people import population
    from pipelines.sim.scenarios import SCENARIOS

    try:
        cls = SCENARIOS[cfg["scenario"]]
        scn = cls(population(cfg.get("population", "test")), int(cfg.get("seed", 0)), 1.0, cfg.get("people"))
    except (KeyError, ValueError, TypeError):
        return SceneLayout(), None
    return scn.layout(), cfg.get("condition")
