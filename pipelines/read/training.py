"""Training data for the fusion: pipeline features paired with ground truth, and fitting.

A sample is one detected person in one frame of a session whose ground truth is known (the
simulator's ``/gazewoz/sim/truth``): the 25-D feature vector of ``s5_fusion.features`` (θ_fine
from the fine forest the frames were run with, NaN where it did not operate or none was
given), the true θ to that camera, and the person's identity, so that cross-validation can be
grouped by person and evaluation kept to people the model never saw. Each person-frame also
gives a few labelled depth patches for training the fine forest itself (``s4_fine``).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pipelines.messages import DepthFrame, PersonTruth
from pipelines.read.perception import ReadLoop
from pipelines.read.pipeline import Models
from pipelines.read.s4_fine import N_FEATURES, FineForest, training_patches
from pipelines.read.s5_fusion import FEATURES_25, HyeFusion, features
from pipelines.session import Session

MATCH_GATE_M = 0.35
PATCHES_PER_PERSON_FRAME = 24


@dataclass(frozen=True, eq=False)
class Dataset:
    """Features and ground truth, one row per detected person per frame."""

    X: NDArray[np.float64]  # (N, 25), columns FEATURES_25
    yaw_rad: NDArray[np.float64]  # true θ to the camera
    identity: NDArray[np.int64]
    x_m: NDArray[np.float64]  # true position (sensor frame)
    y_m: NDArray[np.float64]
    beta_rad: NDArray[np.float64]
    pitch_rad: NDArray[np.float64]
    looking: NDArray[np.bool_]
    patch_X: NDArray[np.float32]  # (M, N_FEATURES) depth-patch features for the fine forest
    patch_Y: NDArray[np.float64]  # (M, 5) [is_head, dx, dy, dz, yaw_rad], as FineForest.fit takes
    patch_identity: NDArray[np.int64]
    fine_model: str = ""
    """sha256 of the fine forest θ_fine was computed with ("" = none)."""
    feature_names: tuple[str, ...] = tuple(FEATURES_25)

    def __len__(self) -> int:
        return len(self.yaw_rad)

    @classmethod
    def concat(cls, parts: list[Dataset]) -> Dataset:
        if not parts:
            raise ValueError("no samples")
        if len({p.fine_model for p in parts}) > 1:
            raise ValueError("parts computed with different fine forests")
        arrays = ("X", "yaw_rad", "identity", "x_m", "y_m", "beta_rad", "pitch_rad", "looking")
        arrays += ("patch_X", "patch_Y", "patch_identity")
        return cls(*(np.concatenate([getattr(p, f) for p in parts]) for f in arrays), parts[0].fine_model)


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


Sample = tuple[NDArray[np.float64], PersonTruth, NDArray[np.float32], NDArray[np.float64]]


def samples(frames: Iterable[Frame], fine: FineForest | None = None, seed: int = 0) -> Iterator[Sample]:
    """(features, truth, patch features, patch labels) for every detected person that matches a
    ground-truth person, with θ_fine from ``fine`` when given."""
    models = Models(fine=fine)
    loops: dict[str, ReadLoop] = {}  # one per camera: each has its own tracks and background
    rng = np.random.default_rng(seed)
    for depth, pose, truths in frames:
        if depth.camera not in loops:
            loops[depth.camera] = ReadLoop(models)
        reading = loops[depth.camera](depth, pose)
        here = [t for t in truths if t.in_view]
        for e in reading.estimates:
            if e.fpye_rad is None or e.hss is None or not here:
                continue
            t = min(here, key=lambda t: np.hypot(t.x_m - e.x_m, t.y_m - e.y_m))
            if np.hypot(t.x_m - e.x_m, t.y_m - e.y_m) > MATCH_GATE_M:
                continue
            assert e.person_cloud is not None and e.person_pixel is not None
            truth_head = np.array([t.head_x_m, t.head_y_m, t.head_z_m])
            px, py = training_patches(
                depth, e.person_cloud, e.person_pixel, e.top_z_m, truth_head, t.yaw_rad, rng, PATCHES_PER_PERSON_FRAME
            )
            yield features(e.fine_rad, e.fpye_rad, e.x_m, e.y_m, np.array(e.hss)), t, px, py


def collect(frames: Iterable[Frame], fine: FineForest | None = None, fine_model: str = "", seed: int = 0) -> Dataset:
    """A dataset from frames with ground truth (``session_frames``, or a running simulation);
    ``fine_model`` names the forest ``fine`` (its sha256) for the record."""
    rows = list(samples(frames, fine, seed))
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
        np.concatenate([r[2] for r in rows]).reshape(-1, N_FEATURES),
        np.concatenate([r[3] for r in rows]).reshape(-1, 5),
        np.concatenate([np.full(len(r[2]), u.identity) for r, u in zip(rows, t, strict=True)]).astype(np.int64),
        fine_model,
    )


def fit_fusion(data: Dataset, **params: object) -> HyeFusion:
    return HyeFusion(**params).fit(data.X, data.yaw_rad)  # type: ignore[arg-type]


def fit_fine(parts: Sequence[Dataset], **params: object) -> FineForest:
    """The fine forest on the depth patches of all ``parts``. Unlike the fusion's features, the
    patches do not depend on the forest a dataset was collected with, so any datasets mix."""
    X = np.concatenate([p.patch_X for p in parts]) if parts else np.zeros((0, N_FEATURES), np.float32)
    if len(X) == 0:
        raise ValueError("the datasets hold no depth patches")
    return FineForest(**params).fit(X, np.concatenate([p.patch_Y for p in parts]))  # type: ignore[arg-type]
