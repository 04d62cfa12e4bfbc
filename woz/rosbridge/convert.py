"""ROS messages as rosbridge's JSON, both ways: head trajectories out, depth, colour and camera info in."""

from __future__ import annotations

import base64
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from pipelines.messages import CameraIntrinsics, ColorFrame, DepthFrame
from pipelines.study.cues import HeadGoal

from ..robot import (
    clamp_goal,
)
from .link import _MIN_SEGMENT_S


def _duration(t_s: float, ros2: bool) -> dict[str, int]:
    ns = round(t_s * 1e9)
    secs, nsecs = divmod(ns, 1_000_000_000)
    return {"sec": secs, "nanosec": nsecs} if ros2 else {"secs": secs, "nsecs": nsecs}


def head_points(start: tuple[float, float], goals: Sequence[HeadGoal]) -> list[tuple[float, float, float]]:
    """The goals (clamped) as timed points (t_s from now, pan, tilt) from ``start``: each reached at
    its speed along a straight line in (pan, tilt), as the simulated head moves, and a hold as the
    same point again later. Points are strictly later than the one before."""
    t, (pan, tilt) = 0.0, start
    out: list[tuple[float, float, float]] = []
    for g in map(clamp_goal, goals):
        dist = math.hypot(g.pan_rad - pan, g.tilt_rad - tilt)
        t += max(dist / g.speed_rad_s, _MIN_SEGMENT_S)
        out.append((t, g.pan_rad, g.tilt_rad))
        if g.hold_s > 0:
            t += g.hold_s
            out.append((t, g.pan_rad, g.tilt_rad))
        pan, tilt = g.pan_rad, g.tilt_rad
    return out


def _stamp_is_ros2(msg: dict[str, Any]) -> bool | None:
    stamp = (msg.get("header") or {}).get("stamp") or {}
    if "nanosec" in stamp or "sec" in stamp:
        return True
    if "nsecs" in stamp or "secs" in stamp:
        return False
    return None


def _bytes(data: Any) -> bytes:
    """A uint8[] field: rosbridge sends it base64-encoded (or, from some bridges, as numbers)."""
    if isinstance(data, str):
        return base64.b64decode(data)
    return bytes(bytearray(data))


def intrinsics_from_camera_info(msg: dict[str, Any]) -> CameraIntrinsics:
    """sensor_msgs/CameraInfo (ROS 1 ``K``/``D`` or ROS 2 ``k``/``d``) as intrinsics."""
    K = msg.get("K", msg.get("k"))
    D = msg.get("D", msg.get("d")) or ()
    if not K or len(K) != 9:
        raise ValueError("camera_info: no 3x3 K")
    return CameraIntrinsics(
        int(msg["width"]),
        int(msg["height"]),
        float(K[0]),
        float(K[4]),
        float(K[2]),
        float(K[5]),
        str(msg.get("distortion_model") or "plumb_bob"),
        tuple(float(d) for d in D),
    )


def _rows(msg: dict[str, Any], dtype: np.dtype[Any], channels: int) -> np.ndarray:
    h, w = int(msg["height"]), int(msg["width"])
    dt = dtype.newbyteorder(">" if msg.get("is_bigendian") else "<")
    raw = np.frombuffer(_bytes(msg["data"]), dt)
    step = int(msg.get("step") or w * channels * dt.itemsize)
    per_row = step // dt.itemsize
    if raw.size < h * per_row:
        raise ValueError(f"image: {raw.size} values for {h} rows of {per_row}")
    return raw[: h * per_row].reshape(h, per_row)[:, : w * channels].reshape(h, w, channels)


def depth_from_image(
    msg: dict[str, Any], intrinsics: CameraIntrinsics, t_ns: int, camera: str = "camera"
) -> DepthFrame:
    """sensor_msgs/Image 16UC1 (mm) or 32FC1 (m, NaN or 0: no return) as a DepthFrame."""
    enc = str(msg.get("encoding", ""))
    if enc in ("16UC1", "mono16"):
        mm = _rows(msg, np.dtype(np.uint16), 1)[:, :, 0].astype(np.uint16)
    elif enc == "32FC1":
        m = _rows(msg, np.dtype(np.float32), 1)[:, :, 0]
        ok = np.isfinite(m) & (m > 0)
        mm = np.where(ok, np.clip(np.round(np.where(ok, m, 0) * 1000.0), 0, 65535), 0).astype(np.uint16)
    else:
        raise ValueError(f"depth image: encoding {enc!r}, expected 16UC1 or 32FC1")
    if mm.shape != (intrinsics.height, intrinsics.width):
        raise ValueError(
            f"depth image {mm.shape[1]}x{mm.shape[0]} but camera_info {intrinsics.width}x{intrinsics.height}"
        )
    frame_id = (msg.get("header") or {}).get("frame_id") or f"{camera}_depth_optical_frame"
    return DepthFrame(t_ns, mm, intrinsics, camera, frame_id)


def _scaled(k: CameraIntrinsics, width: int, height: int) -> CameraIntrinsics:
    sx, sy = width / k.width, height / k.height
    return CameraIntrinsics(width, height, k.fx * sx, k.fy * sy, k.cx * sx, k.cy * sy, k.distortion_model)


def color_from_message(
    msg: dict[str, Any],
    compressed: bool,
    intrinsics: CameraIntrinsics | None,
    depth_k: CameraIntrinsics,
    t_ns: int,
    camera: str,
) -> ColorFrame:
    """sensor_msgs/Image (rgb8, bgr8) or CompressedImage (JPEG, PNG) as a ColorFrame. Without its
    own camera_info, the depth camera's intrinsics scaled to the image's size."""
    frame_id = (msg.get("header") or {}).get("frame_id") or f"{camera}_color_optical_frame"
    if compressed:
        data = _bytes(msg["data"])
        k = intrinsics
        if k is None:
            import cv2

            img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
            if img is None:
                raise ValueError("colour image: the compressed bytes do not decode")
            k = _scaled(depth_k, img.shape[1], img.shape[0])
        return ColorFrame(t_ns, data, k, camera, frame_id)
    enc = str(msg.get("encoding", ""))
    if enc not in ("rgb8", "bgr8"):
        raise ValueError(f"colour image: encoding {enc!r}, expected rgb8 or bgr8")
    rgb = _rows(msg, np.dtype(np.uint8), 3)
    if enc == "bgr8":
        rgb = rgb[:, :, ::-1]
    h, w = rgb.shape[:2]
    k = (
        intrinsics
        if intrinsics is not None and (intrinsics.width, intrinsics.height) == (w, h)
        else _scaled(depth_k, w, h)
    )
    return ColorFrame(t_ns, np.ascontiguousarray(rgb), k, camera, frame_id)
