"""The one perception loop: depth frames in; per frame, every person's estimates and the participant.

``pipeline.step`` is the one pure function from a frame to its estimates; ``ReadLoop`` carries
its state from frame to frame, gives it each frame's gaze targets and says who the participant
is. Everything that reads depth through the pipeline goes through it: the console
(``woz.perception.ReadPipeline``, one frame at a time as the sensor delivers them), the coding
prefill (``pipelines.read.prefill``), ``hye estimate`` and ``batch estimate``
(``pipelines.read.estimates``), ``hye debug`` / ``batch debug`` (``debug_frames``) and ``hye
collect`` (``pipelines.read.training``). So live and offline cannot compute different things.

**The participant** of a frame is the person nearest the robot: the least distance on the floor
from the robot (the origin of its base frame) to the person, ties going to the lower track id.
Everyone tracked counts, whether or not the camera sees their head whole: a participant whose
head leaves the image stays the participant, with Looking unknown, rather than handing the role
(what the gate watches, what the prefill proposes from) to someone behind them. The console's
ground-truth perception picks its participant by the same rule (``participant``).

Positions are in the sensor frame (``s1_points``); the base frame is where the camera pose puts
the sensor (``T_base_sensor``), or, without a pose, a level sensor above the base (``LEVEL_SENSOR``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, TypeVar

import numpy as np

if TYPE_CHECKING:
    from pipelines.messages import DepthFrame
    from pipelines.read.pipeline import Estimate, Models
    from pipelines.session import Session
    from pipelines.session.metadata import SceneLayout

LEVEL_SENSOR = np.eye(4)
LEVEL_SENSOR[2, 3] = 1.25
"""T_base_sensor without a camera pose: a level camera at the simulated head's height."""

Landmarks = dict[str, tuple[float, float, float]]


def T_base_sensor(T_base_optical: np.ndarray | None) -> np.ndarray:
    """Where the sensor frame lies in the robot's base frame."""
    from pipelines.robot_model import sensor_frame

    return sensor_frame(T_base_optical) if T_base_optical is not None else LEVEL_SENSOR


class Placed(Protocol):
    """Anything with a track id and a sensor-frame position on the floor (an ``Estimate``, a ground truth)."""

    @property
    def person(self) -> int: ...
    @property
    def x_m(self) -> float: ...
    @property
    def y_m(self) -> float: ...


P = TypeVar("P", bound=Placed)


def participant(people: Sequence[P], T_base_optical: np.ndarray | None) -> P | None:
    """The participant among ``people`` (see the module docstring); None when nobody is there."""
    if not people:
        return None
    T = T_base_sensor(T_base_optical)

    def key(p: P) -> tuple[float, int]:
        base = T @ np.array([p.x_m, p.y_m, 0.0, 1.0])
        return math.hypot(float(base[0]), float(base[1])), int(p.person)

    return min(people, key=key)


def landmarks(layout: SceneLayout, T_base_optical: np.ndarray | None) -> Landmarks:
    """The gaze targets (the robot, or the arrows device, and the objects) in a frame's sensor frame."""
    inv = np.linalg.inv(T_base_sensor(T_base_optical))
    pts = {"robot": layout.device_m or layout.robot_head_m, **layout.objects}
    out = {}
    for name, xyz in pts.items():
        p = inv @ np.array([*xyz, 1.0])
        out[name] = (float(p[0]), float(p[1]), float(p[2]))
    return out


@dataclass(frozen=True, eq=False)
class Reading:
    """One depth frame as Read saw it: everyone in it, and which of them is the participant."""

    t_ns: int
    frame: int
    """The frame's index in the stream the loop was fed."""
    T_base_optical: np.ndarray | None
    estimates: tuple[Estimate, ...]
    participant: Estimate | None
    landmarks_m: Landmarks = dataclasses.field(default_factory=dict)
    """The gaze targets the frame was read with (sensor frame)."""


class ReadLoop:
    """The Read pipeline over a stream of depth frames, one frame per call.

    ``models`` may be replaced between frames (the console loads a model that appears later);
    the people's tracks, the learned background and the temporal filter carry on. ``targets``
    gives a frame's gaze targets from its camera pose (a moving camera sees them move); without
    it the targets are the models' fixed ``landmarks_m``."""

    def __init__(self, models: Models, targets: Callable[[np.ndarray | None], Landmarks] | None = None) -> None:
        # here, not at the top: the participant rule and the targets need none of the estimators' imports
        from pipelines.read.pipeline import State, step

        self.models, self.targets = models, targets
        self.state, self._step = State(), step

    def __call__(self, depth: DepthFrame, T_base_optical: np.ndarray | None = None) -> Reading:
        models = self.models
        if self.targets is not None:
            models = dataclasses.replace(models, landmarks_m=self.targets(T_base_optical))
        frame = self.state.frame
        self.state, estimates = self._step(models, self.state, depth, T_base_optical)
        who = participant(estimates, T_base_optical)
        return Reading(depth.t_ns, frame, T_base_optical, tuple(estimates), who, models.landmarks_m)


def read(
    frames: Iterable[tuple[DepthFrame, Any]],
    models: Models,
    targets: Callable[[np.ndarray | None], Landmarks] | None = None,
) -> Iterator[Reading]:
    """``ReadLoop`` over a stream of (depth frame, camera pose): a ``Transform``, a 4x4 matrix or None."""
    loop = ReadLoop(models, targets)
    for depth, pose in frames:
        yield loop(depth, getattr(pose, "T_parent_child", pose))


def debug_frames(session: Session, camera: str, models: Models, max_frames: int | None = None) -> Iterator[Any]:
    """(depth, scene points, estimates, truths) per frame, for ``viewer.rerun_log.log_debug``
    (``hye debug``, ``batch debug``): the scene points are the whole frame, every 4th pixel."""
    from pipelines.read.s1_points import to_sensor
    from pipelines.read.training import session_frames

    loop = ReadLoop(models)
    for i, (depth, pose, truths) in enumerate(session_frames(session, [camera])):
        if max_frames is not None and i >= max_frames:
            return
        r = loop(depth, pose)
        # the view's own sample: the pipeline drops the learned static scene before deprojecting
        yield depth, to_sensor(depth, pose, stride=4).xyz_m, list(r.estimates), truths


@dataclass(frozen=True, eq=False)
class ParticipantRows:
    """The participant's estimate in every depth frame it was in, with its features: what the coding
    prefill proposes from and an adaptation learns on, so that proposing again with an adapted model
    needs no second pass over the depth. θ is NaN where the head was not seen whole (``known``)."""

    t_ns: np.ndarray  # (N,) int64, increasing
    X: np.ndarray  # (N, 25) the fusion's features (``s5_fusion.FEATURES_25``); NaN rows where unknown
    yaw_rad: np.ndarray
    std_rad: np.ndarray
    p_looking: np.ndarray
    target: tuple[str, ...]
    landmark_names: tuple[str, ...]
    landmark_yaw_rad: np.ndarray
    """(N, K) θ of a head facing each landmark squarely (NaN where a frame had no such landmark)."""

    def __len__(self) -> int:
        return len(self.t_ns)

    @property
    def known(self) -> np.ndarray:
        """The rows with θ (and so with all the features)."""
        return np.isfinite(self.yaw_rad)


def facing_yaw_rad(head_m: Sequence[float], point_m: Sequence[float]) -> float:
    """θ of a head at ``head_m`` facing ``point_m`` squarely (sensor frame; 0 = facing the sensor,
    + = to its left), as ``s6_look.gaze_target`` measures facing."""
    to_sensor = math.atan2(-head_m[1], -head_m[0])
    d = math.atan2(point_m[1] - head_m[1], point_m[0] - head_m[0]) - to_sensor
    return (d + math.pi) % (2 * math.pi) - math.pi


def participant_rows(
    frames: Iterable[tuple[DepthFrame, Any]],
    models: Models,
    targets: Callable[[np.ndarray | None], Landmarks] | None = None,
    on_frame: Callable[[Reading], None] | None = None,
) -> ParticipantRows:
    """``read`` the frames and keep the participant's estimate in each; ``on_frame`` sees every ``Reading``."""
    from pipelines.read.s5_fusion import FEATURES_25, features

    nan_row = np.full(len(FEATURES_25), np.nan)
    rows: list[tuple[Any, ...]] = []
    names: dict[str, int] = {}
    for r in read(frames, models, targets):
        if on_frame is not None:
            on_frame(r)
        e = r.participant
        if e is None:
            continue
        known = e.yaw_rad is not None and e.head_m is not None and e.hss is not None and e.fpye_rad is not None
        facing: dict[str, float] = {}
        g = nan_row
        if known:
            assert e.head_m is not None and e.fpye_rad is not None and e.hss is not None
            facing = {n: facing_yaw_rad(e.head_m, xyz) for n, xyz in r.landmarks_m.items()}
            g = features(e.fine_rad, e.fpye_rad, e.x_m, e.y_m, np.array(e.hss))
        for n in facing:
            names.setdefault(n, len(names))
        nan = float("nan")
        yaw, std, p = (nan, nan, nan) if not known else (e.yaw_rad, e.yaw_std_rad, e.p_looking)
        rows.append((r.t_ns, g, yaw, std, p, e.target if known else "", facing))
    marks_yaw = np.full((len(rows), len(names)), np.nan)
    for i, row in enumerate(rows):
        for n, v in row[6].items():
            marks_yaw[i, names[n]] = v
    col = list(zip(*rows, strict=True)) if rows else [()] * 7
    return ParticipantRows(
        np.array(col[0], np.int64),
        np.stack(col[1]) if rows else np.zeros((0, len(FEATURES_25))),
        np.array(col[2], float),
        np.array(col[3], float),
        np.array(col[4], float),
        tuple(col[5]),
        tuple(names),
        marks_yaw,
    )
