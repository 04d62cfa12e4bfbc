"""Analytic primitives and a z-buffer ray caster, pure numpy.

Rays leave the camera origin in the optical frame with direction ``(x, y, 1)`` per pixel, so
the ray parameter ``t`` *is* the depth z. Every primitive is cast only over the pixels of its
projected bounding box, which is what keeps a 640x480 frame with several people real-time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pipelines.messages import CameraIntrinsics

NEAR_M = 0.05


def rot_z(a: float) -> NDArray[np.float64]:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def rot_y(a: float) -> NDArray[np.float64]:
    """Rotation about y; positive turns x towards -z (pitch down, in REP-103)."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def rot_x(a: float) -> NDArray[np.float64]:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


@dataclass(frozen=True, eq=False)
class Ellipsoid:
    """An ellipsoid (optionally cut by a plane: a flattened face, a hat brim), base frame.

    ``R`` holds the principal axes as columns, ``radii_m`` their half-lengths. The cut keeps
    the points ``p`` with ``cut_normal . (p - center) <= cut_offset_m``; an ``open`` cut leaves
    a shell (hair, a hat) instead of a solid with a flat face.
    """

    center_m: NDArray[np.float64]
    R: NDArray[np.float64]
    radii_m: NDArray[np.float64]
    material: int
    cut_normal: NDArray[np.float64] | None = None
    cut_offset_m: float = 0.0
    open: bool = False


@dataclass(frozen=True, eq=False)
class Box:
    """An oriented box, base frame: centre, axes as columns of ``R``, half-extents."""

    center_m: NDArray[np.float64]
    R: NDArray[np.float64]
    half_m: NDArray[np.float64]
    material: int


Primitive = Ellipsoid | Box


class Surfaces:
    """Everything needed to shade a hit after the z-test: per surface a quadric ``A``, ``A c``
    (camera frame), a material and a person. The normal at ``p = t d`` is ``t A d - A c``, so a
    flat face is ``A = 0, A c = -normal``. Normals are computed once, for visible pixels only."""

    def __init__(self) -> None:
        self.A: list[NDArray[np.float32]] = []
        self.Ac: list[NDArray[np.float32]] = []
        self.material: list[int] = []
        self.person: list[int] = []

    def add(self, A: NDArray[np.float64], Ac: NDArray[np.float64], material: int, person: int) -> int:
        self.A.append(np.asarray(A, np.float32))
        self.Ac.append(np.asarray(Ac, np.float32))
        self.material.append(material)
        self.person.append(person)
        return len(self.A) - 1

    def add_plane(self, normal: NDArray[np.float64], material: int, person: int) -> int:
        return self.add(np.zeros((3, 3)), -np.asarray(normal), material, person)

    def resolve(
        self, ids: NDArray[np.int32], t: NDArray[np.float32], x: NDArray[np.float32], y: NDArray[np.float32]
    ) -> tuple[NDArray[np.float32], NDArray[np.int16], NDArray[np.int16]]:
        """(unit normal, material, person) of hits on surfaces ``ids`` at depth t, ray (x, y, 1)."""
        A = np.stack(self.A)[ids]
        Ac = np.stack(self.Ac)[ids]
        n = t[:, None] * (x[:, None] * A[:, :, 0] + y[:, None] * A[:, :, 1] + A[:, :, 2]) - Ac
        n /= np.sqrt(np.einsum("ij,ij->i", n, n))[:, None] + np.float32(1e-12)
        return n, np.asarray(self.material, np.int16)[ids], np.asarray(self.person, np.int16)[ids]


@dataclass
class Raster:
    """A z-buffer: depth (m, inf = nothing) and the id of the surface seen (-1 = none)."""

    z_m: NDArray[np.float32]
    surface: NDArray[np.int32]

    @classmethod
    def empty(cls, k: CameraIntrinsics) -> Raster:
        return cls(np.full((k.height, k.width), np.inf, np.float32), np.full((k.height, k.width), -1, np.int32))

    def write(self, flat: NDArray[np.intp], t: NDArray[np.float32], ids: NDArray[np.int32] | int) -> None:
        """Z-test hits at flat pixel indices and keep the closer ones."""
        z = self.z_m.reshape(-1)
        closer = t < z[flat]
        f = flat[closer]
        z[f] = t[closer]
        self.surface.reshape(-1)[f] = ids if isinstance(ids, int) else ids[closer]


class RayGrid:
    """Per-pixel ray directions of a camera, (x, y, 1) in the optical frame."""

    def __init__(self, k: CameraIntrinsics) -> None:
        self.k = k
        u = (np.arange(k.width, dtype=np.float32) + 0.5 - np.float32(k.cx)) / np.float32(k.fx)
        v = (np.arange(k.height, dtype=np.float32) + 0.5 - np.float32(k.cy)) / np.float32(k.fy)
        self.x = u  # (W,)
        self.y = v  # (H,)

    def bbox(self, center: NDArray[np.float64], radius: float) -> tuple[int, int, int, int] | None:
        """Pixel rows/cols (v0, v1, u0, u1) that can see a sphere, or None if it is out of view."""
        k = self.k
        x, y, z = center
        if z + radius <= NEAR_M:
            return None
        if z - radius <= NEAR_M:
            return 0, k.height, 0, k.width
        zs = (z - radius, z + radius)
        us = [k.fx * (x + s * radius) / zz + k.cx for s in (-1, 1) for zz in zs]
        vs = [k.fy * (y + s * radius) / zz + k.cy for s in (-1, 1) for zz in zs]
        u0, u1 = max(0, int(np.floor(min(us)))), min(k.width, int(np.ceil(max(us))) + 1)
        v0, v1 = max(0, int(np.floor(min(vs)))), min(k.height, int(np.ceil(max(vs))) + 1)
        if u0 >= u1 or v0 >= v1:
            return None
        return v0, v1, u0, u1


def cast(
    r: Raster,
    grid: RayGrid,
    prims: list[Primitive],
    T_camera_base: NDArray[np.float64],
    surfaces: Surfaces,
    person: int = -1,
) -> None:
    """Draw primitives (given in the base frame) into the z-buffer."""
    Rcb, tcb = T_camera_base[:3, :3], T_camera_base[:3, 3]
    for p in prims:
        c = Rcb @ p.center_m + tcb
        R = Rcb @ p.R
        if isinstance(p, Ellipsoid):
            _ellipsoid(r, grid, c, R, p, surfaces, person)
        else:
            _box(r, grid, c, R, p, surfaces, person)


def _ellipsoid_bbox(
    grid: RayGrid,
    c: NDArray[np.float64],
    R: NDArray[np.float64],
    radii: NDArray[np.float64],
) -> tuple[int, int, int, int] | None:
    """Tight pixel box of an ellipsoid's silhouette, from its dual quadric (a conic's tangents)."""
    if c[2] - radii.max() <= NEAR_M:
        return grid.bbox(c, float(radii.max()))
    C = (R * radii**2) @ R.T - np.outer(c, c)  # dual image conic for the camera [I | 0]
    k = grid.k
    out = []
    for i, (f, cc, size) in enumerate(((k.fx, k.cx, k.width), (k.fy, k.cy, k.height))):
        # tangent lines x = s: C00 - 2 s C02 + s^2 C22 = 0 (and likewise for y)
        a, b, e = C[2, 2], -2 * C[i, 2], C[i, i]
        disc = b * b - 4 * a * e
        if disc < 0 or a == 0:
            return grid.bbox(c, float(radii.max()))
        r1, r2 = sorted(((-b - np.sqrt(disc)) / (2 * a), (-b + np.sqrt(disc)) / (2 * a)))
        lo, hi = max(0, int(np.floor(f * r1 + cc - 0.5))), min(size, int(np.ceil(f * r2 + cc + 0.5)) + 1)
        if lo >= hi:
            return None
        out.append((lo, hi))
    (u0, u1), (v0, v1) = out
    return v0, v1, u0, u1


def _ellipsoid(
    r: Raster,
    grid: RayGrid,
    c: NDArray[np.float64],
    R: NDArray[np.float64],
    p: Ellipsoid,
    surfaces: Surfaces,
    person: int,
) -> None:
    box = _ellipsoid_bbox(grid, c, R, p.radii_m)
    if box is None:
        return
    v0, v1, u0, u1 = box
    # (p - c)^T A (p - c) = 1 with p = t (x, y, 1): a t^2 - 2 b t + e = 0, where a and b are a
    # quadratic and a linear polynomial in the pixel's (x, y): no per-pixel 3-vectors needed.
    A = (R / p.radii_m**2) @ R.T
    Ac = A @ c
    e = np.float32(c @ Ac - 1.0)
    x, y = grid.x[u0:u1], grid.y[v0:v1]
    A32 = A.astype(np.float32)
    ax = (A32[0, 0] * x + 2 * A32[0, 2]) * x
    ay = (A32[1, 1] * y + 2 * A32[1, 2]) * y + A32[2, 2]
    a = ay[:, None] + ax[None, :] + np.outer((2 * A32[0, 1]) * y, x)
    b = (np.float32(Ac[1]) * y + np.float32(Ac[2]))[:, None] + (np.float32(Ac[0]) * x)[None, :]
    disc = b * b - a * e
    iy, ix = np.nonzero(disc > 0)
    if iy.size == 0:
        return
    a, b, sq = a[iy, ix], b[iy, ix], np.sqrt(disc[iy, ix])
    t = (b - sq) / a
    sid = surfaces.add(A, Ac, p.material, person)
    ids: NDArray[np.int32] | int = sid
    if p.cut_normal is not None:
        xs, ys = x[ix], y[iy]
        n = R @ p.cut_normal  # the cut normal is given in the ellipsoid's axes
        nd = np.float32(n[0]) * xs + np.float32(n[1]) * ys + np.float32(n[2])
        bound = np.float32(p.cut_offset_m + n @ c) / np.where(nd == 0, np.float32(1e-9), nd)
        enter = nd < 0  # rays entering the kept half-space across the plane
        from_cut = enter & (bound > t)
        if p.open:  # a shell: the ellipsoid's own surface point must be on the kept side
            keep = ~from_cut & ~(~enter & (bound < t))
        else:  # a solid with a flat face where the plane cuts it
            t_out = np.where(~enter & (bound < (b + sq) / a), bound, (b + sq) / a)
            t = np.where(from_cut, bound, t)
            keep = t < t_out
            ids = np.where(from_cut, surfaces.add_plane(n, p.material, person), sid).astype(np.int32)
        t, iy, ix = t[keep], iy[keep], ix[keep]
        if not isinstance(ids, int):
            ids = ids[keep]
    front = t > NEAR_M
    r.write((iy[front] + v0) * grid.k.width + (ix[front] + u0), t[front], ids if isinstance(ids, int) else ids[front])


def _box(
    r: Raster, grid: RayGrid, c: NDArray[np.float64], R: NDArray[np.float64], p: Box, surfaces: Surfaces, person: int
) -> None:
    box = grid.bbox(c, float(np.linalg.norm(p.half_m)))
    if box is None:
        return
    v0, v1, u0, u1 = box
    x, y = grid.x[u0:u1], grid.y[v0:v1]
    o = R.T @ (-c)  # camera origin in box coordinates
    t_in = np.full((v1 - v0, u1 - u0), -np.inf, np.float32)
    t_out = np.full((v1 - v0, u1 - u0), np.inf, np.float32)
    axis = np.zeros(t_in.shape, np.int8)
    for i in range(3):  # slabs; the ray direction along box axis i is linear in the pixel's (x, y)
        dl = (np.float32(R[1, i]) * y + np.float32(R[2, i]))[:, None] + (np.float32(R[0, i]) * x)[None, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.float32(1.0) / dl
            t1 = (np.float32(-p.half_m[i] - o[i])) * inv
            t2 = (np.float32(p.half_m[i] - o[i])) * inv
        lo, hi = np.fmin(t1, t2), np.fmax(t1, t2)
        lo = np.where(dl == 0, np.where(abs(o[i]) <= p.half_m[i], -np.inf, np.inf), lo)
        hi = np.where(dl == 0, np.inf, hi)
        # which face is entered: index 2 i (at -half) or 2 i + 1 (at +half, when moving towards -axis)
        later = lo > t_in
        axis = np.where(later, 2 * i + (dl < 0), axis).astype(np.int8)
        t_in = np.where(later, lo, t_in)
        t_out = np.minimum(t_out, hi)
    hit = (t_in < t_out) & (t_in > NEAR_M)
    iy, ix = np.nonzero(hit)
    if iy.size == 0:
        return
    faces = [surfaces.add_plane(R[:, i] * sgn, p.material, person) for i in range(3) for sgn in (-1, 1)]
    ids = np.asarray(faces, np.int32)[axis[iy, ix]]
    r.write((iy + v0) * grid.k.width + (ix + u0), t_in[iy, ix], ids)
