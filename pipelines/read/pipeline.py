"""The Read pipeline spelled out once: depth frame -> people -> head -> features -> fusion -> L/!L.

``step(models, state, frame)`` is pure; the one loop around it, which the live console and all
offline processing share, is ``pipelines.read.perception``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pipelines.messages import DepthFrame
from pipelines.read.adapt import AdaptedFusion
from pipelines.read.s1_points import Background, learn_background, pose_key, static_pixels, to_sensor
from pipelines.read.s2_people import SegmentConfig, Tracks, find_people, track
from pipelines.read.s3_head import head, sensor_field, unseen
from pipelines.read.s4_fine import FineConfig, FineForest, FineResult, fine_yaw
from pipelines.read.s5_fusion import HyeFusion, YawTrack, features, filter_yaw
from pipelines.read.s6_look import LookConfig, gaze_target, p_looking


@dataclass(frozen=True)
class Models:
    """What the pipeline needs besides the frames: the fitted estimators and their configuration."""

    fusion: HyeFusion | AdaptedFusion | None = None
    """The fusion, or one adapted to a lab's coders (``adapt``: its own θ correction and P(Looking))."""
    fine: FineForest | None = None
    fine_cfg: FineConfig = field(default_factory=FineConfig)
    segment: SegmentConfig = field(default_factory=SegmentConfig)
    look: LookConfig = field(default_factory=LookConfig)
    landmarks_m: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    """Known gaze targets in the sensor frame (the robot, when its camera is the sensor, is at 0)."""
    stride: int = 2
    """Depth pixels used: every stride-th row and column."""
    temporal_filter: bool = False
    """Smooth each track's θ with a constant-rate Kalman filter (no added lag on steady turns)."""
    background: bool = True
    """Learn the static scene online and drop it before looking for people (a still camera's walls)."""


@dataclass(frozen=True)
class State:
    tracks: Tracks = field(default_factory=Tracks)
    frame: int = 0
    yaw_tracks: dict[int, YawTrack] = field(default_factory=dict)
    background: Background | None = None


@dataclass(frozen=True, eq=False)
class Estimate:
    """One person in one frame: position, θ ± std, its components, Looking and the target
    (and, for visual debugging, the person's and head's points: references, not copies)."""

    t_ns: int
    frame: int
    person: int
    x_m: float
    y_m: float
    yaw_rad: float | None
    yaw_std_rad: float | None
    looking: bool | None
    p_looking: float | None
    target: str
    fine_rad: float | None
    fpye_rad: float | None
    fpye_prime_rad: float | None
    head_m: tuple[float, float, float] | None
    hss: tuple[float, ...] | None
    fine_status: str = ""
    """Why θ_fine is missing ("" when it operated or no fine estimator is loaded)."""
    head_status: str = ""
    """Why the head is not seen whole ("" when it is): it or its shoulders cut by the edge of the
    image, or too few points. Such a head is unknown: no θ, no Looking decision, no target (its
    features are kept)."""
    top_z_m: float = 0.0
    person_cloud: np.ndarray | None = None  # (N, 3) sensor frame
    person_pixel: np.ndarray | None = None  # (N,) flat pixel index of each point
    head_cloud: np.ndarray | None = None


def step(
    models: Models, state: State, depth: DepthFrame, T_base_optical: np.ndarray | None = None
) -> tuple[State, list[Estimate]]:
    """Process one depth frame (with the camera pose when known)."""
    key = pose_key(T_base_optical)
    static = static_pixels(state.background, depth, key, models.stride) if models.background else None
    rng = np.random.default_rng(state.frame)
    cloud = to_sensor(depth, T_base_optical, stride=models.stride, rng=rng, drop=static)
    tracks, people = track(state.tracks, find_people(cloud, models.segment), models.segment)
    background = (
        learn_background(state.background, depth, models.stride, [p.pixel for p in people], key)
        if models.background
        else None
    )
    yaw_tracks = {tid: yt for tid, yt in state.yaw_tracks.items() if tid in tracks.positions}
    field = sensor_field(depth.depth_mm, models.stride) if people else None
    out = []
    for p in people:
        h = head(p)
        why = unseen(p, h, depth.intrinsics, models.stride, field)
        yaw = std = pl = None
        looking = None
        target = ""
        fine = FineResult(None, None, 0)
        if h is not None and models.fine is not None:
            fine = fine_yaw(models.fine, depth, p.cloud, p.pixel, p.top_z_m, h.centre_m, models.fine_cfg)
        if h is not None and not why and models.fusion is not None:
            g = features(fine.yaw_rad, h.fpye_rad, p.x_m, p.y_m, h.hss)[None, :]
            calibrated = None  # an adapted model's P(Looking), from its lab's coders
            if isinstance(models.fusion, AdaptedFusion):
                mean, sd, calibrated = models.fusion.estimate(g)
            else:
                mean, sd = models.fusion.predict(g, return_std=True)
            yaw, std = float(mean[0]), float(sd[0])
            if models.temporal_filter:
                yt = filter_yaw(yaw_tracks.get(p.track_id), depth.t_ns, yaw, std)
                yaw_tracks[p.track_id] = yt
                yaw, std = yt.yaw_rad, yt.std_rad
            pl = p_looking(yaw, std, models.look) if calibrated is None else float(calibrated[0])
            looking = pl >= models.look.threshold
            target = gaze_target(h.centre_m, yaw, models.landmarks_m, models.look)
        out.append(
            Estimate(
                depth.t_ns,
                state.frame,
                p.track_id,
                p.x_m,
                p.y_m,
                yaw,
                std,
                looking,
                pl,
                target,
                fine.yaw_rad,
                h.fpye_rad if h else None,
                h.fpye_prime_rad if h else None,
                tuple(float(v) for v in h.centre_m) if h else None,
                tuple(float(v) for v in h.hss) if h else None,
                fine.reason,
                why,
                p.top_z_m,
                p.cloud,
                p.pixel,
                h.cloud if h else None,
            )
        )
    return State(tracks, state.frame + 1, yaw_tracks, background), out
