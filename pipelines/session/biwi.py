"""Frames of the Biwi Kinect Head Pose Database (Fanelli et al.): depth and ground-truth pose.

The depth files are Fanelli's run-length encoding (int32 width, height, then blocks of
[int32 n_empty][int32 n_full][n_full x int16 mm]); the pose files six float32: head centre in mm
(optical frame) and pitch, yaw, roll in degrees. ``BiwiPose.theta_rad`` converts the pose to
gazewoz's θ (see docs/conventions.md): the facing direction in the optical frame is
(-sin b, sin a cos b, -cos a cos b) for pitch a and yaw b (Fanelli's demo code).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipelines.angles import wrap_rad
from pipelines.messages import CameraIntrinsics, DepthFrame
from pipelines.session.errors import SessionError

BIWI_INTRINSICS = CameraIntrinsics(640, 480, 575.816, 575.816, 320.0, 240.0)


@dataclass(frozen=True)
class BiwiPose:
    head_mm: tuple[float, float, float]  # optical frame: x right, y down, z ahead
    pitch_deg: float
    yaw_deg: float
    roll_deg: float

    @property
    def theta_rad(self) -> float:
        """θ: facing azimuth minus the azimuth of head -> sensor, in the REP-103 sensor frame."""
        a, b = np.radians(self.pitch_deg), np.radians(self.yaw_deg)
        x, _y, z = self.head_mm
        facing = np.arctan2(np.sin(b), -np.cos(a) * np.cos(b))  # sensor-frame X = z_opt, Y = -x_opt
        to_sensor = np.arctan2(x, -z)
        return float(wrap_rad(facing - to_sensor))


def read_depth(path: Path, t_ns: int = 0) -> DepthFrame:
    """One Biwi depth frame (background already removed by the database)."""
    try:
        data = path.read_bytes()
        w, h = (int(v) for v in np.frombuffer(data[:8], "<i4"))
        out = np.zeros(w * h, np.uint16)
        pos, p = 8, 0
        while p < w * h:
            empty, full = (int(v) for v in np.frombuffer(data[pos : pos + 8], "<i4"))
            pos += 8
            p += empty
            out[p : p + full] = np.frombuffer(data[pos : pos + 2 * full], "<i2")
            pos += 2 * full
            p += full
    except (OSError, ValueError) as e:
        raise SessionError(f"{path}: not a Biwi depth file ({e})") from None
    return DepthFrame(t_ns, out.reshape(h, w), BIWI_INTRINSICS)


def read_pose(path: Path) -> BiwiPose:
    try:
        v = np.frombuffer(path.read_bytes(), "<f4")
    except OSError as e:
        raise SessionError(f"{path}: cannot read ({e})") from None
    if len(v) != 6:
        raise SessionError(f"{path}: not a Biwi pose file (expected 6 floats, found {len(v)})")
    return BiwiPose((float(v[0]), float(v[1]), float(v[2])), float(v[3]), float(v[4]), float(v[5]))
