"""Stage 4: the fine-feature estimator θ_fine, in the manner of Fanelli et al. (thesis §5.2.1).

A discriminative random regression forest on depth patches:

- **Patches**: square, ``patch_m`` = 16 cm on a side whatever the distance (so ~90 px at 1 m and
  ~45 px at 2 m), centred on pixels of the top ``region_m`` of a person (head, neck, shoulders:
  the classifier needs non-head patches to tell the head from).
- **Features**: a fixed bank of ``N_FEATURES`` difference-of-rectangle tests, each the mean depth
  of one sub-rectangle of the patch minus that of another (metres), read off an integral image
  of depth and one of valid pixels, so missing depth is left out of the means (an empty
  rectangle reads as background, 0.5 m behind the patch centre).
- **Forest** (``FineForest``): a scikit-learn random forest classifies head vs not-head patches;
  a second, fitted on head patches only, regresses the offset to the head centre (sensor frame)
  and θ as (sin θ, cos θ), so that its leaves average on the circle.
- **Votes**: head patches (P(head) >= ``p_head``) vote for the head centre; votes are clustered by
  a few mean-shift steps from the segmented head's centre, and θ_fine is the circular mean of
  the yaw votes of the cluster, weighted by P(head).

It **does not operate** (``FineResult.yaw_rad`` is None, with the reason) when the head is farther
than ``max_range_m``, when too few head pixels are seen, or when too few votes agree: the
thesis' Fanelli estimator covers only the near interaction zone (Figs. 5.13, 5.16).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray
from sklearn.base import BaseEstimator
from sklearn.ensemble import RandomForestClassifier, RandomForestRegressor
from sklearn.utils.validation import check_is_fitted

from pipelines.messages import DepthFrame

N_FEATURES = 128
EMPTY_BEHIND_M = 0.5


def _rect_bank(n: int, seed: int = 20110831) -> NDArray[np.float64]:
    """(n, 2, 4) rectangles (x0, y0, x1, y1) in patch units ([-0.5, 0.5]); fixed for the format."""
    rng = np.random.default_rng(seed)
    size = rng.uniform(0.08, 0.4, (n, 2, 2))
    lo = rng.uniform(-0.5, 0.5 - size)
    return np.concatenate([lo, lo + size], axis=-1)


RECTS = _rect_bank(N_FEATURES)
FEATURE_BANK = [f"depth-patch difference of rectangles: {N_FEATURES} tests, bank seed 20110831"]
"""What a model card lists as a fine forest's features: the bank above, which a forest must match."""


@dataclass(frozen=True)
class FineConfig:
    """Parameters of patch sampling, voting and the operating range (metres)."""

    patch_m: float = 0.16
    region_m: float = 0.35
    max_patches: int = 120
    p_head: float = 0.6
    cluster_m: float = 0.08
    min_votes: int = 10
    min_head_pixels: int = 150
    max_range_m: float = 2.2


@dataclass(frozen=True)
class FineResult:
    """θ_fine (None when not operating, with the reason), the voted head centre, the votes used."""

    yaw_rad: float | None
    centre_m: tuple[float, float, float] | None
    votes: int
    reason: str = ""


def candidates(
    cloud: NDArray[np.float32], pixel: NDArray[np.int32], top_z_m: float, cfg: FineConfig
) -> NDArray[np.intp]:
    """Indices into a person's cloud of the points in its top ``region_m`` (patch centres)."""
    return np.flatnonzero(cloud[:, 2] > top_z_m - cfg.region_m)


def _corner(at: NDArray[np.float64], rect: NDArray[np.float64], side: NDArray[np.float64], hi: int) -> NDArray[np.intp]:
    """Pixel coordinate of a rectangle edge, ``at + rect * side`` rounded into [0, hi] (in place)."""
    t = rect[None] * side
    t += at
    np.rint(t, out=t)
    np.clip(t, 0, hi, out=t)
    return t.astype(np.intp)


def patch_features(depth: DepthFrame, pixel: NDArray[np.int32], cfg: FineConfig = FineConfig()) -> NDArray[np.float32]:
    """Difference-of-rectangle features (N, N_FEATURES) of the patches centred on ``pixel``."""
    k = depth.intrinsics
    if len(pixel) == 0:
        return np.zeros((0, N_FEATURES), np.float32)
    u = (pixel % k.width).astype(np.float64)
    v = (pixel // k.width).astype(np.float64)
    z = depth.depth_mm.ravel()[pixel].astype(np.float64) * 1e-3
    side = k.fx * cfg.patch_m / np.maximum(z, 0.2)
    # integral images over the bounding box of all patches only: the rest of the frame is never read
    u0 = int(max(0, np.floor((u - side / 2).min())))
    v0 = int(max(0, np.floor((v - side / 2).min())))
    u1 = int(min(k.width, np.ceil((u + side / 2).max()) + 1))
    v1 = int(min(k.height, np.ceil((v + side / 2).max()) + 1))
    crop = np.ascontiguousarray(depth.depth_mm[v0:v1, u0:u1])
    h, w = crop.shape
    # rectangle corners of every patch: (N, K, 2) flat indices into the (h + 1, w + 1) integral images
    uu, vv, ss = (u - u0)[:, None, None], (v - v0)[:, None, None], side[:, None, None]
    x0, x1 = _corner(uu, RECTS[:, :, 0], ss, w), _corner(uu, RECTS[:, :, 2], ss, w)
    y0, y1 = _corner(vv, RECTS[:, :, 1], ss, h) * (w + 1), _corner(vv, RECTS[:, :, 3], ss, h) * (w + 1)
    a, b, c, d = y1 + x1, y0 + x1, y1 + x0, y0 + x0
    # exact integer sums of depth (mm) and of valid pixels; OpenCV's integral is 15x numpy's cumsums
    S = cv2.integral(crop, sdepth=cv2.CV_64F).ravel()
    C = cv2.integral((crop > 0).view(np.uint8), sdepth=cv2.CV_32S).ravel()
    total = (S[a] - S[b] - S[c] + S[d]) * 1e-3
    count = C[a] - C[b] - C[c] + C[d]
    mean = np.where(count > 0, total / np.maximum(count, 1), z[:, None, None] + EMPTY_BEHIND_M)
    return (mean[:, :, 0] - mean[:, :, 1]).astype(np.float32)


class FineForest(BaseEstimator):
    """Head-patch classifier and head-centre/θ regressor (two scikit-learn random forests).

    ``fit(X, Y)`` takes patch features X (N, N_FEATURES) and Y (N, 5) with columns
    [is_head (0/1), dx_m, dy_m, dz_m, yaw_rad]; the offset and yaw columns are read only on
    head rows. ``predict(X)`` gives (N, 6): [P(head), dx_m, dy_m, dz_m, sin θ, cos θ].

    Parameters
    ----------
    n_estimators : int
        Trees in each forest.
    max_depth : int or None
        Depth limit of the trees.
    min_samples_leaf : int
        Smallest leaf: larger leaves make a smaller model file and smoother votes.
    max_features : str or float
        Features tried at each split (Fanelli et al. draw random tests likewise).
    random_state : int
        Seed of the forests.
    """

    def __init__(
        self,
        n_estimators: int = 12,
        max_depth: int | None = 20,
        min_samples_leaf: int = 8,
        max_features: str | float = "sqrt",
        random_state: int = 0,
    ) -> None:
        self.n_estimators = n_estimators
        self.max_depth = max_depth
        self.min_samples_leaf = min_samples_leaf
        self.max_features = max_features
        self.random_state = random_state

    def _forest_params(self) -> dict[str, object]:
        return {
            "n_estimators": self.n_estimators,
            "max_depth": self.max_depth,
            "min_samples_leaf": self.min_samples_leaf,
            "max_features": self.max_features,
            "random_state": self.random_state,
        }

    def fit(self, X: NDArray[np.float32], Y: NDArray[np.float64]) -> FineForest:
        X, Y = np.asarray(X, np.float32), np.asarray(Y, np.float64)
        if X.ndim != 2 or Y.shape != (len(X), 5):
            raise ValueError(f"expected X (N, F) and Y (N, 5), got {X.shape} and {Y.shape}")
        is_head = Y[:, 0] > 0.5
        if is_head.all() or not is_head.any():
            raise ValueError("need both head and non-head patches")
        self.n_features_in_ = X.shape[1]
        self.classifier_ = RandomForestClassifier(**self._forest_params()).fit(X, is_head)  # type: ignore[arg-type]
        targets = np.column_stack([Y[is_head, 1:4], np.sin(Y[is_head, 4]), np.cos(Y[is_head, 4])])
        self.regressor_ = RandomForestRegressor(**self._forest_params()).fit(X[is_head], targets)  # type: ignore[arg-type]
        return self

    def predict(self, X: NDArray[np.float32], min_p_head: float = 0.0) -> NDArray[np.float64]:
        """(N, 6) as in the class docstring; the regression columns only of rows with P(head) >=
        ``min_p_head`` (NaN on the others, which are not regressed at all)."""
        check_is_fitted(self)
        X = np.ascontiguousarray(X, np.float32)
        out = np.full((len(X), 6), np.nan)
        if len(X) == 0:
            return out
        # the trees' own predict, averaged as the forests do: the forests' predict adds input
        # checks and a joblib dispatch that cost 7x the trees themselves on one frame's patches
        votes = np.mean([t.tree_.predict(X) for t in self.classifier_.estimators_], axis=0)
        out[:, 0] = votes[:, list(self.classifier_.classes_).index(True)] / votes.sum(axis=1)
        rows = np.flatnonzero(out[:, 0] >= min_p_head)
        if len(rows):
            reg = np.mean([t.tree_.predict(X[rows]) for t in self.regressor_.estimators_], axis=0)
            out[rows, 1:] = reg.reshape(len(rows), -1)
        return out


def fine_yaw(
    forest: FineForest,
    depth: DepthFrame,
    cloud: NDArray[np.float32],
    pixel: NDArray[np.int32],
    top_z_m: float,
    head_centre_m: NDArray[np.float64],
    cfg: FineConfig = FineConfig(),
) -> FineResult:
    """θ_fine of one person (sensor frame), or the reason it does not operate."""
    rng_m = float(np.hypot(head_centre_m[0], head_centre_m[1]))
    if rng_m > cfg.max_range_m:
        return FineResult(None, None, 0, f"beyond {cfg.max_range_m:.1f} m")
    n_head = int(np.count_nonzero(cloud[:, 2] > top_z_m - 0.2))
    if n_head < cfg.min_head_pixels:
        return FineResult(None, None, 0, "too few head pixels")
    idx = candidates(cloud, pixel, top_z_m, cfg)
    if len(idx) > cfg.max_patches:  # an even spread over the region, the same every time
        idx = idx[np.linspace(0, len(idx) - 1, cfg.max_patches).astype(np.intp)]
    out = forest.predict(patch_features(depth, pixel[idx], cfg), min_p_head=cfg.p_head)
    head = out[:, 0] >= cfg.p_head
    if np.count_nonzero(head) < cfg.min_votes:
        return FineResult(None, None, int(np.count_nonzero(head)), "too few head patches")
    votes = cloud[idx[head]].astype(np.float64) + out[head, 1:4]
    w, sc = out[head, 0], out[head, 4:6]
    centre = np.asarray(head_centre_m, np.float64)
    near = np.ones(len(votes), bool)
    for _ in range(4):  # mean shift with a flat kernel, from the segmented head's centre
        near = np.linalg.norm(votes - centre, axis=1) < cfg.cluster_m
        if np.count_nonzero(near) < cfg.min_votes:
            return FineResult(None, None, int(np.count_nonzero(near)), "votes disagree")
        centre = np.average(votes[near], axis=0, weights=w[near])
    s, c = np.average(sc[near], axis=0, weights=w[near])
    return FineResult(float(np.arctan2(s, c)), tuple(float(x) for x in centre), int(np.count_nonzero(near)))  # type: ignore[arg-type]


def training_patches(
    depth: DepthFrame,
    cloud: NDArray[np.float32],
    pixel: NDArray[np.int32],
    top_z_m: float,
    head_truth_m: NDArray[np.float64],
    yaw_truth_rad: float,
    rng: np.random.Generator,
    n: int = 24,
    cfg: FineConfig = FineConfig(),
    head_radius_m: float = 0.12,
) -> tuple[NDArray[np.float32], NDArray[np.float64]]:
    """Labelled patches (X, Y as ``FineForest.fit`` takes them) of one person with known truth.

    A patch is a head patch when its centre lies within ``head_radius_m`` of the true head centre;
    its offset is the vector from its centre to the true head centre."""
    idx = candidates(cloud, pixel, top_z_m, cfg)
    if len(idx) == 0:
        return np.zeros((0, N_FEATURES), np.float32), np.zeros((0, 5))
    idx = rng.choice(idx, min(n, len(idx)), replace=False)
    pts = cloud[idx].astype(np.float64)
    offset = head_truth_m[None, :] - pts
    is_head = np.linalg.norm(offset, axis=1) < head_radius_m
    Y = np.column_stack([is_head, offset, np.full(len(idx), yaw_truth_rad)])
    return patch_features(depth, pixel[idx], cfg), Y
