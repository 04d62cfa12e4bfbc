"""Stage 1: depth image -> 3-D points in the sensor frame, and where the floor is.

The sensor frame (REP-103) has its origin at the camera, x along the horizontal projection
of the optical axis, y left, z up. With the camera pose known (``/tf_static``) points are
rotated by it; without, the floor plane, when visible, gives the camera's pitch, roll and
height; otherwise the camera is assumed level (optical -y is up) and its height unknown.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from pipelines.messages import DepthFrame

# optical (x right, y down, z ahead) -> REP-103 (x ahead, y left, z up)
R_SENSOR_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def column_means(pts: NDArray[np.floating]) -> NDArray[np.float64]:
    """Mean of each column of (N, k) points, in float64. One 1-D reduction per column: numpy's
    reduction along axis 0 of so narrow an array is ~10x slower (numpy 2.4; 200 against 17 µs
    per column for 10,000 points on the benchmark machine), and it ran many times a frame."""
    return np.array([pts[:, k].mean(dtype=np.float64) for k in range(pts.shape[1])])


class Plane:
    """The least-squares plane of (N, 3) points (principal component analysis): through their centre,
    its normal the axis along which they spread least. Stage 1 refines the floor with it, stage 2
    measures a head's relief, stage 3 takes the face plane; each computes only what it reads.

    ``centre`` defaults to ``column_means``; the floor passes numpy's own mean of its inliers, which
    can differ from that in the last bit, so that its fit stays what it was bit for bit."""

    def __init__(self, pts: NDArray[np.floating], centre: NDArray[np.float64] | None = None) -> None:
        self.centre = column_means(pts) if centre is None else centre
        self._centred = pts.astype(np.float64) - self.centre

    @cached_property
    def axes(self) -> NDArray[np.float64]:
        """(3, 3), rows: the first two principal axes lie in the plane, the third is its normal
        (its sign as the SVD gives it)."""
        return np.linalg.svd(self._centred, full_matrices=False)[2]

    @cached_property
    def spread_m(self) -> float:
        """Standard deviation of the points off the plane: the root of their covariance's least
        eigenvalue (the 3x3 covariance, not the SVD: a head's relief is tested on every candidate;
        np.cov's own overhead was 2x this on a head's few hundred points)."""
        d = self._centred
        cov = d.T @ (d / (len(d) - 1))
        return float(np.sqrt(max(np.linalg.eigvalsh(cov)[0], 0.0)))


@dataclass(frozen=True, eq=False)
class Cloud:
    """Points of one depth frame in the sensor frame, with the pixel each came from."""

    xyz_m: NDArray[np.float32]  # (N, 3), sensor frame
    pixel: NDArray[np.int32]  # (N,), flat pixel index v * width + u
    camera_height_m: float | None
    """Height of the camera above the floor, if known (tf or fitted floor)."""
    floor_fitted: bool


def deproject(
    depth: DepthFrame, stride: int = 1, drop: NDArray[np.bool_] | None = None
) -> tuple[NDArray[np.float32], NDArray[np.int32]]:
    """Valid pixels as optical-frame points (N, 3) and their flat pixel indices.

    ``drop`` (the stride-sampled image's shape) leaves pixels out before they cost anything."""
    k = depth.intrinsics
    d = depth.depth_mm[::stride, ::stride]
    v, u = np.divmod(np.flatnonzero(d if drop is None else (d != 0) & ~drop), d.shape[1])  # 2-D nonzero: 2-4x this
    z = d[v, u].astype(np.float32) * np.float32(1e-3)
    u = u * stride
    v = v * stride
    x = (u.astype(np.float32) - np.float32(k.cx)) * z / np.float32(k.fx)
    y = (v.astype(np.float32) - np.float32(k.cy)) * z / np.float32(k.fy)
    return np.stack([x, y, z], axis=1), (v * k.width + u).astype(np.int32)


def sensor_rotation(T_base_optical: NDArray[np.float64]) -> NDArray[np.float64]:
    """R_sensor_optical for a camera pose: keeps the camera's pitch and roll, drops its yaw."""
    R = T_base_optical[:3, :3]
    z_opt = R[:, 2]
    yaw = np.arctan2(z_opt[1], z_opt[0])
    c, s = np.cos(yaw), np.sin(yaw)
    R_base_sensor = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return R_base_sensor.T @ R


def fit_floor(
    points_opt: NDArray[np.float32], rng: np.random.Generator, iterations: int = 60, tol_m: float = 0.03
) -> tuple[NDArray[np.float64], float] | None:
    """RANSAC floor plane among optical-frame points: (unit normal pointing up, camera height) or None.

    Only near-horizontal planes below the camera are accepted: normal within 35° of optical -y,
    0.3-2.5 m below it, holding at least 5 % of the points."""
    if len(points_opt) < 500:
        return None
    low = points_opt[points_opt[:, 1] > 0.2]  # below the optical axis by more than 20 cm
    if len(low) < 300:
        return None
    sample = low[rng.integers(0, len(low), min(len(low), 4000))].astype(np.float64)
    # all hypotheses at once: planes through random point triples
    P = sample[rng.integers(0, len(sample), (iterations, 3))]
    n = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-9
    n = n[ok] / norm[ok, None]
    n[n[:, 1] > 0] *= -1  # point up, i.e. towards optical -y
    h = -(n * P[ok, 0]).sum(axis=1)  # height of the camera (origin) above each plane
    ok = (n[:, 1] < -np.cos(np.radians(35))) & (h > 0.3) & (h < 2.5)
    if not ok.any():
        return None
    n, h = n[ok], h[ok]
    counts = (np.abs(sample @ n.T + h) < tol_m).sum(axis=0)
    k = int(np.argmax(counts))
    best = (int(counts[k]), n[k], float(h[k]))
    if best[0] < 0.05 * len(sample):
        return None
    _, n, h = best
    # the floor is the lowest surface and spreads out: reject planes with much below them
    # (a table, a person's shoulders) or whose inliers are bunched together
    if np.count_nonzero(points_opt @ n + h < -0.08) > 0.01 * len(points_opt):
        return None
    inl = sample[np.abs(sample @ n + h) < tol_m]
    if np.ptp(inl[:, 0]) < 0.8 or np.ptp(inl[:, 2]) < 0.8:
        return None
    # refine by least squares on the inliers
    plane = Plane(inl, centre=inl.astype(np.float64).mean(axis=0))
    normal = plane.axes[2]
    n2 = normal if normal[1] < 0 else -normal
    return n2, float(-(n2 @ plane.centre))


def level_rotation_from_floor(n_opt: NDArray[np.float64]) -> NDArray[np.float64]:
    """R_sensor_optical that makes the floor normal (optical frame) point along sensor +z."""
    z_s = n_opt  # sensor up, in optical coordinates
    x_s = np.array([0.0, 0.0, 1.0]) - z_s * z_s[2]  # optical axis made horizontal
    x_s /= np.linalg.norm(x_s)
    y_s = np.cross(z_s, x_s)
    return np.stack([x_s, y_s, z_s])  # rows: sensor axes in optical coordinates


def to_sensor(
    depth: DepthFrame,
    T_base_optical: NDArray[np.float64] | None = None,
    stride: int = 1,
    rng: np.random.Generator | None = None,
    drop: NDArray[np.bool_] | None = None,
) -> Cloud:
    """Deproject a depth frame into the sensor frame (see module docstring for the three cases).

    ``drop``: pixels to leave out (``static_pixels``, the learned static scene); without a camera
    pose the floor is still fitted on all of them, since the floor is mostly static scene."""
    if T_base_optical is not None:
        pts, pix = deproject(depth, stride, drop)
        R = sensor_rotation(T_base_optical)
        return Cloud((pts @ R.T.astype(np.float32)), pix, float(T_base_optical[2, 3]), False)
    pts, pix = deproject(depth, stride)
    floor = fit_floor(pts, rng or np.random.default_rng(0))
    if drop is not None:
        keep = ~drop.ravel()[_cell(pix, depth.intrinsics.width, stride)]
        pts, pix = pts[keep], pix[keep]
    if floor is not None:
        n, h = floor
        R = level_rotation_from_floor(n)
        return Cloud(pts @ R.T.astype(np.float32), pix, h, True)
    return Cloud(pts @ R_SENSOR_OPTICAL.T.astype(np.float32), pix, None, False)


STABLE_FRAMES = 15
"""Frames a pixel's depth must hold before it counts as static scene (0.5 s at 30 Hz)."""


@dataclass(frozen=True, eq=False)
class Background:
    """The static scene's depth per pixel, learned online from the pixels no person covers.

    Used to drop walls and furniture before clustering. It is tied to one camera pose: a moving
    camera (a robot turning its head) starts a new one. A pixel becomes background once its
    depth held for ``STABLE_FRAMES`` frames within the sensor's noise; a surface revealed
    further away replaces it at once, a nearer one (a chair moved in) after as many frames.
    Kept at the pipeline's stride only: the pixels it never reads cost nothing."""

    depth_mm: NDArray[np.int32]  # (H/stride * W/stride,) 0 = not known yet
    seen: NDArray[np.int32]  # frames the depth has held
    pose_key: bytes
    shape: tuple[int, int, int]  # (height, width, stride) of the frames it was learned from


def _tolerance_mm(z_mm: NDArray[np.int32]) -> NDArray[np.int32]:
    # twice the Kinect-v1 disparity step (Δz ≈ 2.85e-3 Z², see shared data README) plus 15 mm;
    # floored to whole mm, which changes no comparison with a whole-mm difference, and keeps those in int32
    z = z_mm.astype(np.float32)
    return (np.float32(15.0) + np.float32(5.7e-6) * z * z).astype(np.int32)


def pose_key(T_base_optical: NDArray[np.float64] | None) -> bytes:
    return b"" if T_base_optical is None else np.round(T_base_optical, 3).tobytes()


def _strided(depth: DepthFrame, stride: int) -> NDArray[np.int32]:
    return depth.depth_mm[::stride, ::stride].astype(np.int32).ravel()


def _cell(pixel: NDArray[np.int32], width: int, stride: int) -> NDArray[np.int64]:
    """Index into a stride-sampled image of full-frame flat pixel indices (on the stride grid)."""
    w_s = (width + stride - 1) // stride
    return (pixel // width // stride) * w_s + (pixel % width) // stride


def static_pixels(bg: Background | None, depth: DepthFrame, key: bytes, stride: int) -> NDArray[np.bool_] | None:
    """The stride-sampled pixels that show the learned static scene (None when none is known for
    this camera pose), to be left out before deprojection (``to_sensor(drop=...)``)."""
    k = depth.intrinsics
    if bg is None or bg.pose_key != key or bg.shape != (k.height, k.width, stride):
        return None
    z = _strided(depth, stride)
    static = (bg.seen >= STABLE_FRAMES) & (np.abs(z - bg.depth_mm) <= _tolerance_mm(z))
    return static.reshape(depth.depth_mm[::stride, ::stride].shape)


def learn_background(
    bg: Background | None, depth: DepthFrame, stride: int, people_pixels: list[NDArray[np.int32]], key: bytes
) -> Background:
    """Update the background with one frame, leaving out the pixels of the people found in it."""
    k = depth.intrinsics
    z = _strided(depth, stride)
    shape = (k.height, k.width, stride)
    if bg is None or bg.pose_key != key or bg.shape != shape:
        bg = Background(np.zeros(len(z), np.int32), np.zeros(len(z), np.int32), key, shape)
    free = z > 0
    for pix in people_pixels:
        free[_cell(pix, k.width, stride)] = False
    b, s = bg.depth_mm, bg.seen
    tol = _tolerance_mm(z)
    diff = z - b
    known = b > 0
    close = free & known & (np.abs(diff) <= tol)
    farther = free & (~known | (diff > tol))
    nearer = free & known & (diff < -tol)
    # the masked updates as blends, x + (y - x) * mask (the three masks are disjoint): this runs on
    # every pixel of every frame, and np.where / copyto cost 3-8x as much on masks as ragged as these
    b2 = b + (diff >> 3) * close  # a slow running mean against noise (>> 3: floor of / 8)
    s2 = s + close * (s < 1 << 20)
    b2 += (z - b2) * farther
    s2 += (1 - s2) * farther
    s2 -= nearer & (s2 > 0)
    moved_in = nearer & (s2 == 0)
    b2 += (z - b2) * moved_in
    s2 += moved_in
    return Background(b2, s2, key, shape)
