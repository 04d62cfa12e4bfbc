"""The simulated world: a room, furniture, objects, people, and the cameras that see them.

``World.render`` gives what one camera sees: a sensor depth image (mm), a colour image
registered to it (simple Lambert shading of skin, hair, clothes and objects), and the person
index of every pixel. The static part of the scene is cast once per camera pose and cached.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from pipelines.messages import CameraIntrinsics
from pipelines.sim.camera import NoisePool, SensorModel, sense
from pipelines.sim.geometry import Box, Primitive, Raster, RayGrid, Surfaces, cast, rot_y, rot_z
from pipelines.sim.people import (
    GLASSES,
    HAIR,
    HAT,
    N_PARTS,
    SHIRT,
    SHOES,
    SKIN,
    TROUSERS,
    BodyShape,
    PersonPose,
    primitives,
)

# optical frame (x right, y down, z ahead) expressed in REP-103 axes (x ahead, y left, z up)
R_BASE_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class CameraRig:
    """A depth camera in the scene (base frame), e.g. in the robot's head."""

    name: str = "camera"
    intrinsics: CameraIntrinsics = field(default_factory=CameraIntrinsics.kinect_v1)
    x_m: float = 0.0
    y_m: float = 0.0
    height_m: float = 1.25
    yaw_rad: float = 0.0
    tilt_rad: float = 0.0
    """Downward tilt of the mount; the robot's head tilt adds to it."""

    def T_base_camera(self, pan_rad: float = 0.0, tilt_rad: float = 0.0) -> NDArray[np.float64]:
        """Pose of the optical frame in the base frame, with the robot head's pan and tilt."""
        T = np.eye(4)
        T[:3, :3] = rot_z(self.yaw_rad + pan_rad) @ rot_y(self.tilt_rad + tilt_rad) @ R_BASE_OPTICAL
        T[:3, 3] = (self.x_m, self.y_m, self.height_m)
        return T


@dataclass(frozen=True)
class Material:
    name: str
    rgb: tuple[int, int, int]
    keep_prob: float = 1.0
    """Probability that a pixel of this material returns depth (hair: low)."""


def box(
    name_to_mat: dict[str, int],
    mat: str,
    center: tuple[float, float, float],
    half: tuple[float, float, float],
    yaw_rad: float = 0.0,
) -> Box:
    return Box(np.array(center, np.float64), rot_z(yaw_rad), np.array(half, np.float64), name_to_mat[mat])


@dataclass
class Frame:
    """What one camera saw."""

    depth_mm: NDArray[np.uint16]
    rgb: NDArray[np.uint8]
    person: NDArray[np.int16]  # index into the world's people, -1 elsewhere


class World:
    """Static primitives and materials plus the people of a scenario, rendered per camera."""

    def __init__(
        self,
        materials: list[Material],
        static: list[Primitive],
        bodies: list[BodyShape],
        model: SensorModel | None = None,
    ) -> None:
        self.model = model or SensorModel()
        self.bodies = bodies
        mats = list(materials)
        self.person_mat0: list[int] = []
        for b in bodies:
            self.person_mat0.append(len(mats))
            parts = {
                SKIN: Material("skin", b.skin_rgb),
                HAIR: Material("hair", b.hair_rgb, b.hair_return),
                SHIRT: Material("shirt", b.shirt_rgb),
                TROUSERS: Material("trousers", b.trousers_rgb),
                GLASSES: Material("glasses", (25, 25, 30), 0.8),
                HAT: Material("hat", (60, 40, 90)),
                SHOES: Material("shoes", (30, 30, 30)),
            }
            mats.extend(parts[i] for i in range(N_PARTS))
        self.materials = mats
        self.static = static
        void = np.array([[0, 0, 0]], np.float32)
        self._palette = np.concatenate([np.array([m.rgb for m in mats], np.float32), void])
        self._keep = np.array([m.keep_prob for m in mats] + [1.0], np.float32)
        self._cache: dict[tuple[str, bytes], _Static] = {}
        self._grids: dict[str, tuple[RayGrid, NDArray[np.float32]]] = {}

    def _grid(self, rig: CameraRig) -> tuple[RayGrid, NDArray[np.float32]]:
        if rig.name not in self._grids:
            g = RayGrid(rig.intrinsics)
            unit = np.empty((rig.intrinsics.height, rig.intrinsics.width, 3), np.float32)
            unit[..., 0], unit[..., 1], unit[..., 2] = g.x[None, :], g.y[:, None], 1.0
            unit /= np.linalg.norm(unit, axis=-1, keepdims=True)
            self._grids[rig.name] = (g, unit)
        return self._grids[rig.name]

    def _static(self, rig: CameraRig, T_base_camera: NDArray[np.float64]) -> _Static:
        key = (rig.name, np.round(T_base_camera, 9).tobytes())
        if key not in self._cache:
            if len(self._cache) > 64:  # a moving head: keep memory bounded
                self._cache.clear()
            grid, unit = self._grid(rig)
            r, surfaces = Raster.empty(rig.intrinsics), Surfaces()
            cast(r, grid, self.static, np.linalg.inv(T_base_camera), surfaces)
            k = rig.intrinsics
            normal = np.zeros((k.height, k.width, 3), np.float32)
            material = np.full((k.height, k.width), -1, np.int16)
            seen = r.surface >= 0
            iy, ix = np.nonzero(seen)
            normal[seen], material[seen], _ = surfaces.resolve(r.surface[seen], r.z_m[seen], grid.x[ix], grid.y[iy])
            self._cache[key] = _Static(r.z_m, *self._shade(normal, material, unit))
        return self._cache[key]

    def _shade(
        self,
        normal: NDArray[np.float32],
        material: NDArray[np.int16],
        unit: NDArray[np.float32],
    ) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.uint8]]:
        """(cosine of incidence, keep probability, shaded RGB) for pixels of given normal/material."""
        cos = -np.einsum("...c,...c->...", normal, unit)
        mat = np.where(material < 0, len(self.materials), material)
        shade = np.float32(0.3) + np.float32(0.7) * np.clip(cos, 0, 1)
        return cos, self._keep[mat], (self._palette[mat] * shade[..., None]).astype(np.uint8)

    def render(
        self, rig: CameraRig, T_base_camera: NDArray[np.float64], poses: dict[int, PersonPose], noise: NoisePool
    ) -> Frame:
        """Render the people ``poses`` (by index into ``bodies``) with the static scene."""
        grid, unit = self._grid(rig)
        st = self._static(rig, T_base_camera)
        r = Raster(st.z_m.copy(), np.full(st.z_m.shape, -1, np.int32))
        surfaces = Surfaces()
        T_camera_base = np.linalg.inv(T_base_camera)
        for i, pose in poses.items():
            cast(r, grid, primitives(self.bodies[i], pose, self.person_mat0[i]), T_camera_base, surfaces, person=i)
        cos, keep, rgb = st.cos.copy(), st.keep.copy(), st.rgb.copy()
        person = np.full(st.z_m.shape, -1, np.int16)
        idx = np.flatnonzero(r.surface >= 0)  # only pixels the people cover differ from the cached scene
        if idx.size:
            w = rig.intrinsics.width
            n, mat, who = surfaces.resolve(
                r.surface.ravel()[idx], r.z_m.ravel()[idx], grid.x[idx % w], grid.y[idx // w]
            )
            c, kp, col = self._shade(n, mat, unit.reshape(-1, 3)[idx])
            cos.ravel()[idx], keep.ravel()[idx], person.ravel()[idx] = c, kp, who
            rgb.reshape(-1, 3)[idx] = col
        depth = sense(r.z_m, cos, keep, rig.intrinsics, self.model, noise)
        return Frame(depth, rgb, person)


@dataclass
class _Static:
    z_m: NDArray[np.float32]
    cos: NDArray[np.float32]
    keep: NDArray[np.float32]
    rgb: NDArray[np.uint8]
