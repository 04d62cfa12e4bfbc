"""Stage 2: people in a sensor-frame cloud: floor removal, clustering, a human-shape test, tracks.

Points are binned on a 2-D grid over the floor plane (x, y); connected cells form clusters.
A cluster is a person when it is person-sized and its top is a head: the top 0.2 m is
head-wide (10-35 cm across the line of sight), not flat, and the body widens below it. Without a floor
(no camera height) only the head-and-shoulders test applies, which is what a seated Biwi
subject, cut off at the chest, gives.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from pipelines.read.s1_points import Cloud, Plane, column_means

HEAD_SPAN_M = 0.2  # C_y of thesis §5.2.2


@dataclass(frozen=True)
class SegmentConfig:
    """Parameters of person segmentation (metres)."""

    cell_m: float = 0.06
    floor_clearance_m: float = 0.08
    min_points: int = 150
    max_footprint_m: float = 1.3
    min_height_span_m: float = 0.3
    head_width_m: tuple[float, float] = (0.10, 0.36)
    top_height_m: tuple[float, float] = (0.9, 2.15)
    """Allowed height of the top of a person above the floor, when the floor is known."""
    min_head_relief_m: float = 0.006
    """Least spread of the top 0.2 m off its best-fit plane: a head's is 1.5-3 cm from any side
    (more with sensor noise), a wall's or a door's edge seen at a grazing angle ~1 mm."""
    max_range_m: float = 6.0
    track_gate_m: float = 0.6


@dataclass(frozen=True, eq=False)
class Person:
    """One detected person: position (sensor frame), cloud, and how sure we are."""

    x_m: float
    y_m: float
    top_z_m: float  # sensor frame (camera at z = 0)
    cloud: NDArray[np.float32]  # (N, 3), sensor frame
    pixel: NDArray[np.int32]  # (N,) flat pixel indices of the cloud
    confidence: float
    track_id: int = 0


def quantiles(a: NDArray[np.floating], qs: tuple[float, ...]) -> list[float]:
    """Nearest-rank quantiles (0-1) by partial sorting: np.percentile's price, many times a frame,
    was a quarter of the pipeline's."""
    k = [min(len(a) - 1, max(0, round(q * (len(a) - 1)))) for q in qs]
    part = np.partition(a, k)
    return [float(part[i]) for i in k]


def extent(a: NDArray[np.floating], lo: float = 0.03, hi: float = 0.97) -> float:
    """Robust extent: the spread between two quantiles (3 % and 97 % by default)."""
    q = quantiles(a, (lo, hi))
    return q[1] - q[0]


def _width_across(pts: NDArray[np.float32]) -> float:
    """Robust extent of points across the line of sight (horizontal, perpendicular to it)."""
    c = column_means(pts[:, :2])
    d = np.linalg.norm(c)
    across = np.array([-c[1], c[0]]) / (d if d > 0 else 1.0)
    return extent(pts[:, :2] @ across)


def find_people(cloud: Cloud, cfg: SegmentConfig = SegmentConfig()) -> list[Person]:
    """Detect the people in a cloud (untracked: ``track_id`` 0)."""
    pts, pix = cloud.xyz_m, cloud.pixel
    keep = np.hypot(pts[:, 0], pts[:, 1]) < cfg.max_range_m
    if cloud.camera_height_m is not None:
        keep &= pts[:, 2] > -cloud.camera_height_m + cfg.floor_clearance_m  # off the floor
    pts, pix = np.compress(keep, pts, axis=0), np.compress(keep, pix)  # 3x faster than pts[keep] on (N, 3)
    if len(pts) < cfg.min_points:
        return []
    i, j = (np.floor(pts[:, k] / cfg.cell_m).astype(np.int64) for k in (0, 1))  # per column: see column_means
    i -= i.min()
    j -= j.min()
    shape = (int(i.max()) + 1, int(j.max()) + 1)
    flat = i * shape[1] + j
    occ = np.bincount(flat, minlength=int(shape[0] * shape[1])).reshape(shape)
    labels, n = ndimage.label(occ >= 2, structure=np.ones((3, 3)))
    if n == 0:
        return []
    # cheap rejections first: clusters whose footprint is bigger than a person (walls, furniture)
    max_cells = int(np.ceil(cfg.max_footprint_m / cfg.cell_m)) + 1
    size_ok = np.zeros(n + 1, bool)
    for k, sl in enumerate(ndimage.find_objects(labels), start=1):
        size_ok[k] = sl is not None and all(x.stop - x.start <= max_cells for x in sl)
    point_label = labels.ravel()[flat]
    point_label[~size_ok[point_label]] = 0
    order = np.argsort(point_label, kind="stable")
    bounds = np.searchsorted(point_label[order], np.arange(1, n + 2))
    people = []
    for k in np.flatnonzero(size_ok[1:]):
        idx = order[bounds[k] : bounds[k + 1]]
        if len(idx) < cfg.min_points:
            continue
        p = _person(pts[idx], pix[idx], cloud.camera_height_m, cfg)
        if p is not None:
            people.append(p)
    return people


def _person(
    pts: NDArray[np.float32], pix: NDArray[np.int32], camera_height_m: float | None, cfg: SegmentConfig
) -> Person | None:
    x, y = pts[:, 0], pts[:, 1]
    if max(np.ptp(x), np.ptp(y)) > cfg.max_footprint_m:
        return None
    bottom, top = quantiles(pts[:, 2], (0.005, 0.995))
    if top - bottom < cfg.min_height_span_m:
        return None
    if camera_height_m is not None and not cfg.top_height_m[0] <= top + camera_height_m <= cfg.top_height_m[1]:
        return None
    z = pts[:, 2]
    head = np.compress(z > top - HEAD_SPAN_M, pts, axis=0)
    below = np.compress((z <= top - HEAD_SPAN_M) & (z > top - 2 * HEAD_SPAN_M - 0.1), pts, axis=0)
    if len(head) < 30 or len(below) < 30:
        return None
    w_head, w_below = _width_across(head), _width_across(below)
    if not cfg.head_width_m[0] <= w_head <= cfg.head_width_m[1] or w_below < 1.15 * w_head:
        return None  # a person's shoulders are wider than their head
    if _relief(head) < cfg.min_head_relief_m:
        return None  # flat: a wall seen edge-on passes the width tests, and hides from the background model
    # confidence: how head-like the top is and how much of the person was seen
    conf = float(np.clip(len(head) / 400, 0.2, 1.0) * np.clip((w_below / w_head - 1.0) / 0.8, 0.3, 1.0))
    return Person(float(np.median(x)), float(np.median(y)), top, pts, pix, conf)


def _relief(pts: NDArray[np.float32]) -> float:
    """Standard deviation of the points off their best-fit plane (the smallest principal axis)."""
    return Plane(pts).spread_m


@dataclass(frozen=True)
class Tracks:
    """Tracker state: last known positions of live tracks, and the next id to give."""

    positions: dict[int, tuple[float, float]] = field(default_factory=dict)
    missed: dict[int, int] = field(default_factory=dict)
    next_id: int = 1


def track(
    state: Tracks, people: list[Person], cfg: SegmentConfig = SegmentConfig(), max_missed: int = 15
) -> tuple[Tracks, list[Person]]:
    """Give people the ids of the nearest live tracks (greedy, gated); new tracks otherwise."""
    free = dict(state.positions)
    assigned: list[Person] = []
    pairs = sorted(
        ((np.hypot(p.x_m - xy[0], p.y_m - xy[1]), i, tid) for i, p in enumerate(people) for tid, xy in free.items()),
    )
    taken: dict[int, int] = {}
    used: set[int] = set()
    for d, i, tid in pairs:
        if d > cfg.track_gate_m or i in taken or tid in used:
            continue
        taken[i] = tid
        used.add(tid)
    next_id = state.next_id
    positions: dict[int, tuple[float, float]] = {}
    missed = {tid: state.missed.get(tid, 0) + 1 for tid in state.positions if tid not in used}
    for i, p in enumerate(people):
        tid = taken.get(i)
        if tid is None:
            tid, next_id = next_id, next_id + 1
        positions[tid] = (p.x_m, p.y_m)
        assigned.append(Person(p.x_m, p.y_m, p.top_z_m, p.cloud, p.pixel, p.confidence, tid))
    for tid, n in missed.items():
        if n <= max_missed:
            positions[tid] = state.positions[tid]
    return Tracks(positions, {t: n for t, n in missed.items() if n <= max_missed}, next_id), assigned
