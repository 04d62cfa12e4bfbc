"""Stage 3: the head and its coarse features: FPYE, FPYE' and the Head-to-Shoulder Signature.

- **Head**: the points within C_y = 0.2 m of the top of the person cloud (thesis §5.2.2),
  which makes the crop independent of the person's height, and within ``HEAD_RADIUS_M`` of
  the crop's median vertical axis: a person walking beside a wall seen edge-on merges with a
  strip of it in one cluster, and the strip's points at head height would tilt the face plane.
- **FPYE**: PCA of the head cloud; the normal of the plane of the first two components,
  turned towards the sensor, against the direction head -> sensor gives θ_FPYE (same sign
  convention as θ: counter-clockwise seen from above). **FPYE'** = -θ_FPYE.
- **HSS** (our definition, 20 values): 10 horizontal slices from the top of the head down
  past the shoulders, each a third of the head width thick (~5 cm; the head width is the
  extent of the top 12 cm across the line of sight). For each slice its width across the line
  of sight and its depth along it, both divided by the head width, so that the signature does
  not depend on the person's size or distance. Empty slices (occlusion, the image's edge) give 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .angles import wrap_rad
from .s1_points import column_means
from .s2_people import HEAD_SPAN_M, Person, extent

HSS_SLICES = 10
HEAD_RADIUS_M = 0.18
"""Horizontal reach of the head crop from its median axis. The farthest point of a clean head was
0.14 m from it (the evaluation walk, 2.3-3 m, where the sensor's noise is largest)."""


@dataclass(frozen=True, eq=False)
class Head:
    """The head of one person: its points, centre and coarse yaw features (sensor frame)."""

    cloud: NDArray[np.float32]  # (N, 3)
    centre_m: NDArray[np.float64]  # (3,)
    fpye_rad: float
    hss: NDArray[np.float64]  # (20,)

    @property
    def fpye_prime_rad(self) -> float:
        return float(wrap_rad(-self.fpye_rad))


def head_points(person: Person) -> NDArray[np.float32]:
    pts = np.compress(person.cloud[:, 2] > person.top_z_m - HEAD_SPAN_M, person.cloud, axis=0)
    if len(pts) == 0:
        return pts
    # the median axis: a strip of wall in the cluster is a minority of the points at head height
    dx, dy = (pts[:, k] - np.median(pts[:, k]) for k in (0, 1))
    return np.compress(dx * dx + dy * dy <= HEAD_RADIUS_M**2, pts, axis=0)


def face_plane(head: NDArray[np.float32]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The PCA plane of the head cloud: its centre, and its axes as rows (first two in the plane,
    the third its normal, turned towards the sensor)."""
    c = column_means(head)
    _, _, vt = np.linalg.svd(head.astype(np.float64) - c, full_matrices=False)
    if vt[2] @ -c < 0:  # the sensor is at the origin
        vt[2] = -vt[2]
    return c, vt


def fpye_rad(head: NDArray[np.float32]) -> float:
    """Face Plane Yaw Estimation: yaw of the PCA plane's normal against the line head -> sensor."""
    return _plane_yaw(*face_plane(head))


def _plane_yaw(c: NDArray[np.float64], axes: NDArray[np.float64]) -> float:
    n = axes[2]
    return float(wrap_rad(np.arctan2(n[1], n[0]) - np.arctan2(-c[1], -c[0])))


def _across_along(pts: NDArray[np.float32], centre: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
    d = centre[:2] / (np.linalg.norm(centre[:2]) or 1.0)  # horizontal line of sight
    return pts[:, :2] @ np.array([-d[1], d[0]]), pts[:, :2] @ d


def hss(person: Person, centre: NDArray[np.float64]) -> NDArray[np.float64]:
    """The 20-value Head-to-Shoulder Signature (see the module docstring)."""
    z = person.cloud[:, 2]
    across, along = _across_along(person.cloud, centre)
    top = z > person.top_z_m - 0.12
    if np.count_nonzero(top) < 8:
        return np.zeros(2 * HSS_SLICES)
    head_width = extent(across[top])
    if head_width <= 0.02:
        return np.zeros(2 * HSS_SLICES)
    thickness = head_width / 3  # ~5 cm for a 15 cm head: the slices scale with the person
    # slice i holds top - (i+1) thickness < z <= top - i thickness: one pass, grouped by a sort
    depth_below = person.top_z_m - z
    sl = np.ceil(depth_below / thickness).astype(np.int64) - 1
    sl[depth_below <= 0] = 0
    inside = np.flatnonzero((sl >= 0) & (sl < HSS_SLICES))
    order = inside[np.argsort(sl[inside], kind="stable")]
    bounds = np.searchsorted(sl[order], np.arange(HSS_SLICES + 1))
    widths, depths = np.zeros(HSS_SLICES), np.zeros(HSS_SLICES)
    for i in range(HSS_SLICES):
        idx = order[bounds[i] : bounds[i + 1]]
        if len(idx) >= 8:
            widths[i], depths[i] = extent(across[idx]), extent(along[idx])
    return np.concatenate([widths, depths]) / head_width


def head(person: Person) -> Head | None:
    """The head and its coarse features, or None when too little of it was seen."""
    pts = head_points(person)
    if len(pts) < 40:
        return None
    centre, axes = face_plane(pts)  # its centre is the head's: computed once
    return Head(pts, centre, _plane_yaw(centre, axes), hss(person, centre))
