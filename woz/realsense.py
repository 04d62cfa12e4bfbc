"""``--sensor realsense``: an Intel RealSense depth camera through pyrealsense2 (the optional
``realsense`` extra). This is the only module that imports pyrealsense2, and only when the camera
is opened.

Depth (``z16``) and colour (``rgb8``) stream at 640x480; the colour is aligned to the depth
camera (``rs.align``), so the ColorFrame is registered to the depth frame and shares its
intrinsics. Depth is converted to millimetres with the device's depth scale. Frames are stamped
at receipt on the console's clock. The camera's pose is not known: the Read pipeline levels the
cloud on the floor it finds, as for a recording without a pose.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np

from pipelines.messages import CameraIntrinsics, ColorFrame, DepthFrame, Message

from .sources import SensorFrame, Source

FPS = (6, 15, 30)  # the rates a RealSense streams 640x480 depth and colour at


class RealsenseError(Exception):
    """The camera cannot be used: pyrealsense2 is missing, or no camera is connected."""


def _rs() -> Any:
    try:
        import pyrealsense2 as rs
    except ImportError:
        raise RealsenseError("--sensor realsense needs pyrealsense2: pip install 'gazewoz[realsense]'") from None
    return rs


def _intrinsics(i: Any, rs: Any) -> CameraIntrinsics:
    # ROS' name for the five Brown-Conrady coefficients (all zero for "none")
    plumb_bob = (rs.distortion.none, rs.distortion.brown_conrady, rs.distortion.modified_brown_conrady)
    model = "plumb_bob" if i.model in plumb_bob else str(i.model).removeprefix("distortion.")
    return CameraIntrinsics(
        int(i.width), int(i.height), float(i.fx), float(i.fy), float(i.ppx), float(i.ppy), model, tuple(i.coeffs)
    )


class RealsenseSource(Source):
    """Depth and aligned colour from the first RealSense camera (see the module docstring)."""

    def __init__(self, *, rate_hz: float = 15.0, width: int = 640, height: int = 480, camera: str = "camera") -> None:
        rs = _rs()
        devices = rs.context().query_devices()
        if len(devices) == 0:
            raise RealsenseError("--sensor realsense: no RealSense camera connected (plugged in, on USB 3?)")
        self._rs = rs
        self.camera = camera
        self.fps = next((f for f in FPS if f >= rate_hz), FPS[-1])
        self.rate_hz = float(self.fps)
        dev = devices[0]
        self.serial = str(dev.get_info(rs.camera_info.serial_number))
        self.label = f"realsense:{self.serial}"
        cfg = rs.config()
        cfg.enable_device(self.serial)
        cfg.enable_stream(rs.stream.depth, width, height, rs.format.z16, self.fps)
        cfg.enable_stream(rs.stream.color, width, height, rs.format.rgb8, self.fps)
        self._pipeline = rs.pipeline()
        try:
            profile = self._pipeline.start(cfg)
        except RuntimeError as e:  # busy, or a USB 2 link that cannot carry these streams
            raise RealsenseError(f"--sensor realsense: camera {self.serial} does not start: {e}") from None
        self._mm_per_unit = profile.get_device().first_depth_sensor().get_depth_scale() * 1000.0
        stream = profile.get_stream(rs.stream.depth).as_video_stream_profile()
        self.intrinsics = _intrinsics(stream.get_intrinsics(), rs)
        self._align = rs.align(rs.stream.depth)  # colour onto the depth camera: one set of intrinsics

    def config(self) -> dict[str, Any]:
        return {"realsense": {"serial": self.serial, "fps": self.fps, "mm_per_unit": self._mm_per_unit}}

    def frames(self, stop: threading.Event) -> Iterator[SensorFrame]:
        index = 0
        k = self.intrinsics
        while not stop.is_set():
            ok, fs = self._pipeline.try_wait_for_frames(500)
            if not ok:
                continue
            t_ns = time.time_ns()
            fs = self._align.process(fs)
            d, c = fs.get_depth_frame(), fs.get_color_frame()
            if not d:
                continue
            raw = np.asanyarray(d.get_data())
            mm = raw if abs(self._mm_per_unit - 1.0) < 1e-9 else np.round(raw * self._mm_per_unit)
            depth = DepthFrame(t_ns, np.clip(mm, 0, 65535).astype(np.uint16), k, self.camera)
            color = None
            if c:  # aligned: in the depth camera's frame
                color = ColorFrame(t_ns, np.asanyarray(c.get_data()).copy(), k, self.camera, depth.frame_id)
            record: list[tuple[Message, str | None]] = [(depth, None)] + ([(color, None)] if color else [])
            yield SensorFrame(t_ns, index, depth, color, None, tuple(record))
            index += 1

    def close(self) -> None:
        try:
            self._pipeline.stop()
        except RuntimeError:  # never started
            pass
