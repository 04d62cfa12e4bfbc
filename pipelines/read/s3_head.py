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
- **Seen whole or not** (``unseen``): a head that reaches the edge of what the sensor sees (or
  whose shoulders do, down to where the HSS reaches), or that shows less surface than any whole
  head does, is partly out of view. Its features describe the part that is seen (a head cut at the
  image's side has its face plane turned towards the cut), so no yaw and no Looking decision are
  made from it: the pipeline reports it as unknown.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pipelines.angles import wrap_rad
from pipelines.messages import CameraIntrinsics
from pipelines.read.s1_points import Plane
from pipelines.read.s2_people import HEAD_SPAN_M, Person, extent

HSS_SLICES = 10
HEAD_RADIUS_M = 0.18
"""Horizontal reach of the head crop from its median axis. The farthest point of a clean head was
0.14 m from it (the evaluation walk, 2.3-3 m, where the sensor's noise is largest)."""
MIN_HEAD_POINTS = 40
EDGE_MARGIN_PX = 4
"""A head with a pixel this close to the edge of the sensor's field (full-resolution pixels) is cut by it."""
SIGNATURE_SPAN_M = 0.5
"""How far below the top the features reach: the HSS's 10 slices of a third of a head's width (~15 cm).
The person's points there cut by the image's side distort the signature: a participant facing the robot,
whose shoulder the image's side cut, was given θ = -23° and -20° (two of 560 views, panned 0-31°)."""
MIN_HEAD_AREA_M2 = 0.015
"""Least surface a head crop shows when the head is seen whole: half of the 0.03 m² that a whole head
shows at any range (median of the simulated test people; the fewest of the evaluation walk's was 0.023).
Below it the head is hidden in part (a passer-by in front) or cut off: in the elevator foyer (90 s, test
people) the 111 participant frames below it had a mean θ error of 37°, the 1,699 above it 15°."""


@dataclass(frozen=True, eq=False)
class Head:
    """The head of one person: its points, centre and coarse yaw features (sensor frame)."""

    cloud: NDArray[np.float32]  # (N, 3)
    centre_m: NDArray[np.float64]  # (3,)
    fpye_rad: float
    hss: NDArray[np.float64]  # (20,)
    pixel: NDArray[np.int32] | None = None  # (N,) flat pixel index of each point

    @property
    def fpye_prime_rad(self) -> float:
        return float(wrap_rad(-self.fpye_rad))


def head_points(person: Person) -> NDArray[np.float32]:
    return person.cloud[head_index(person)]


def head_index(person: Person) -> NDArray[np.intp]:
    """Which of the person's points are the head crop (indices into ``person.cloud``)."""
    top = np.flatnonzero(person.cloud[:, 2] > person.top_z_m - HEAD_SPAN_M)
    if len(top) == 0:
        return top
    pts = np.take(person.cloud, top, axis=0)
    # the median axis: a strip of wall in the cluster is a minority of the points at head height
    dx, dy = (pts[:, k] - np.median(pts[:, k]) for k in (0, 1))
    return top[dx * dx + dy * dy <= HEAD_RADIUS_M**2]


def face_plane(head: NDArray[np.float32]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The PCA plane of the head cloud: its centre, and its axes as rows (first two in the plane,
    the third its normal, turned towards the sensor)."""
    plane = Plane(head)
    c, vt = plane.centre, plane.axes.copy()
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
    idx = head_index(person)
    if len(idx) < MIN_HEAD_POINTS:
        return None
    pts = np.take(person.cloud, idx, axis=0)
    centre, axes = face_plane(pts)  # its centre is the head's: computed once
    return Head(pts, centre, _plane_yaw(centre, axes), hss(person, centre), np.take(person.pixel, idx))


def sensor_field(depth_mm: NDArray[np.uint16], stride: int = 1) -> tuple[int, int, int] | None:
    """(first column, last column, last row) of the image that return any depth, in full-resolution
    pixels (None: nothing returned). A Kinect v1 returns none in bands along its right and bottom
    edges (29 columns and 18 rows in the recordings of ../shared/data), so a head cut there ends
    short of the image's edge. The top rows are left out: above people there is often nothing in
    range, which says nothing about the sensor's field."""
    d = depth_mm[::stride, ::stride] > 0
    cols, rows = np.flatnonzero(d.any(axis=0)), np.flatnonzero(d.any(axis=1))
    if len(cols) == 0:
        return None
    return int(cols[0]) * stride, int(cols[-1]) * stride, int(rows[-1]) * stride


def visible_area_m2(h: Head, k: CameraIntrinsics, stride: int) -> float:
    """The surface the head crop shows, about: each point stands for stride² pixels of (range / f)² m²."""
    r2 = float(h.centre_m @ h.centre_m)
    return len(h.cloud) * stride * stride * r2 / (k.fx * k.fy)


def unseen(
    person: Person,
    h: Head | None,
    k: CameraIntrinsics,
    stride: int,
    field: tuple[int, int, int] | None,
    margin_px: int = EDGE_MARGIN_PX,
) -> str:
    """Why the head is not seen whole ("" when it is): too few points, or the head or the shoulders
    below it (the signature's span) cut by the edge of the sensor's field (``sensor_field``; the
    image's top row at the top)."""
    if h is None or visible_area_m2(h, k, stride) < MIN_HEAD_AREA_M2:
        return "too few head points"
    if h.pixel is None or field is None:
        return ""
    u_lo, u_hi, v_hi = field

    def cut(pix: NDArray[np.int32], top: bool) -> str:
        u, v = pix % k.width, pix // k.width
        edges = (
            ("top", top and int(v.min()) <= margin_px),
            ("left", int(u.min()) <= u_lo + margin_px),
            ("right", int(u.max()) >= u_hi - margin_px),
            ("bottom", int(v.max()) >= v_hi - margin_px),
        )
        return " and ".join(name for name, hit in edges if hit)

    if edge := cut(h.pixel, top=True):
        return f"head cut by the image's {edge} edge"
    # the body below it, as far down as the signature reaches (the head is above it: no top edge)
    if edge := cut(person.pixel[person.cloud[:, 2] > person.top_z_m - SIGNATURE_SPAN_M], top=False):
        return f"shoulders cut by the image's {edge} edge"
    return ""
