"""Training data for the fusion: pipeline features paired with ground truth, and fitting.

A sample is one detected person in one frame of a session whose ground truth is known (the
simulator's ``/gazewoz/sim/truth``): the 24-D feature vector of ``s5_fusion.features``, the
true θ to that camera, and the person's identity, so that cross-validation can be grouped
by person and evaluation kept to people the model never saw.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .messages import DepthFrame, PersonTruth
from .pipeline import Models, State, step
from .s5_fusion import FEATURES_24, GPFusion, features
from .session import Session

MATCH_GATE_M = 0.35


@dataclass(frozen=True, eq=False)
class Dataset:
    """Features and ground truth, one row per detected person per frame."""

    X: NDArray[np.float64]  # (N, 24), columns FEATURES_24
    yaw_rad: NDArray[np.float64]  # true θ to the camera
    identity: NDArray[np.int64]
    x_m: NDArray[np.float64]  # true position (sensor frame)
    y_m: NDArray[np.float64]
    beta_rad: NDArray[np.float64]
    pitch_rad: NDArray[np.float64]
    looking: NDArray[np.bool_]
    feature_names: tuple[str, ...] = tuple(FEATURES_24)

    def __len__(self) -> int:
        return len(self.yaw_rad)

    @classmethod
    def concat(cls, parts: list[Dataset]) -> Dataset:
        if not parts:
            raise ValueError("no samples")
        return cls(
            *(
                np.concatenate([getattr(p, f) for p in parts])
                for f in ("X", "yaw_rad", "identity", "x_m", "y_m", "beta_rad", "pitch_rad", "looking")
            )
        )


Frame = tuple[DepthFrame, "NDArray[np.float64] | None", list[PersonTruth]]


def session_frames(session: Session, cameras: list[str] | None = None) -> Iterator[Frame]:
    """(depth frame, camera pose, ground truth of that frame and camera) for every camera
    (or the ones named); the ground truth is empty for sessions without it."""
    truths: dict[tuple[int, str], list[PersonTruth]] = {}
    if "/gazewoz/sim/truth" in session.topics:
        for m in session.messages(["/gazewoz/sim/truth"]):
            assert isinstance(m, PersonTruth)
            truths.setdefault((m.t_ns, m.camera), []).append(m)
    for cam in cameras or session.cameras():
        for depth, pose in session.depth_with_pose(cam):
            yield depth, None if pose is None else pose.T_parent_child, truths.get((depth.t_ns, cam), [])


def samples(frames: Iterable[Frame]) -> Iterator[tuple[NDArray[np.float64], PersonTruth]]:
    """(features, truth) for every detected person that matches a ground-truth person."""
    models = Models()
    states: dict[str, State] = {}
    for depth, pose, truths in frames:
        state, estimates = step(models, states.get(depth.camera, State()), depth, pose)
        states[depth.camera] = state
        here = [t for t in truths if t.in_view]
        for e in estimates:
            if e.fpye_rad is None or e.hss is None or not here:
                continue
            t = min(here, key=lambda t: np.hypot(t.x_m - e.x_m, t.y_m - e.y_m))
            if np.hypot(t.x_m - e.x_m, t.y_m - e.y_m) <= MATCH_GATE_M:
                yield features(e.fpye_rad, e.x_m, e.y_m, np.array(e.hss)), t


def collect(frames: Iterable[Frame]) -> Dataset:
    """A dataset from frames with ground truth (``session_frames``, or a running simulation)."""
    rows = list(samples(frames))
    if not rows:
        raise ValueError("no detected person matched a ground-truth person")
    t = [r[1] for r in rows]
    return Dataset(
        np.stack([r[0] for r in rows]),
        np.array([u.yaw_rad for u in t]),
        np.array([u.identity for u in t]),
        np.array([u.x_m for u in t]),
        np.array([u.y_m for u in t]),
        np.array([u.beta_rad for u in t]),
        np.array([u.pitch_rad for u in t]),
        np.array([u.looking for u in t]),
    )


def fit_fusion(data: Dataset, **params: object) -> GPFusion:
    return GPFusion(**params).fit(data.X, data.yaw_rad)  # type: ignore[arg-type]
