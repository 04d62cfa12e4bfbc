"""``RosbridgeSource``: a ROS depth camera (and colour) through rosbridge (``woz.sources.Source``)."""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

from pipelines.messages import CameraIntrinsics, Message

from ..sources import SensorFrame, Source
from .convert import color_from_message, depth_from_image, intrinsics_from_camera_info
from .link import BridgeUrl, RosSensorConfig, _Link


class RosbridgeSource(Source):
    """Depth (and colour) frames from a ROS camera through rosbridge (see the module docstring)."""

    def __init__(self, url: BridgeUrl, cfg: RosSensorConfig | None = None, *, rate_hz: float = 15.0) -> None:
        self.cfg = cfg = cfg or RosSensorConfig()
        self.url = url
        self.rate_hz = rate_hz
        self.label = f"rosbridge:{url.host}:{url.port}"
        self._cv = threading.Condition()
        self._depth: tuple[int, dict[str, Any]] | None = None
        self._seq = 0
        self._color: tuple[int, dict[str, Any]] | None = None
        self._depth_info: CameraIntrinsics | None = None
        self._color_info: CameraIntrinsics | None = None
        self.errors: list[str] = []
        """Messages that could not be read (newest last, at most 20), for the log."""
        self._link = _Link(url, cfg.reconnect_max_s)
        throttle = int(1000 / rate_hz)  # at the bridge: an image is ~1 MB of JSON
        self._compressed = cfg.color_topic.endswith("/compressed")
        subs: list[tuple[str, str, Callable[[dict[str, Any]], None], int]] = [
            (cfg.depth_topic, "sensor_msgs/Image", self._on_depth, throttle),
            (cfg.depth_info_topic, "sensor_msgs/CameraInfo", self._on_depth_info, 0),
        ]
        if cfg.color_topic:
            kind = "sensor_msgs/CompressedImage" if self._compressed else "sensor_msgs/Image"
            subs.append((cfg.color_topic, kind, self._on_color, throttle))
            if cfg.color_info_topic:
                subs.append((cfg.color_info_topic, "sensor_msgs/CameraInfo", self._on_color_info, 0))
        for name, kind, cb, ms in subs:
            self._link.topic(name, kind, throttle_ms=ms, queue_length=1).subscribe(cb)

    def wait_connected(self, timeout_s: float | None = None) -> bool:
        return self._link.wait_connected(self.cfg.connect_timeout_s if timeout_s is None else timeout_s)

    def config(self) -> dict[str, Any]:
        return {"rosbridge_sensor": {"url": str(self.url), **dataclasses.asdict(self.cfg)}}

    def _error(self, text: str) -> None:
        with self._cv:
            if not self.errors or self.errors[-1] != text:
                self.errors = [*self.errors[-19:], text]

    # roslibpy's thread: keep the messages, decode them in the sensor thread
    def _on_depth(self, msg: dict[str, Any]) -> None:
        with self._cv:
            self._depth, self._seq = (time.time_ns(), msg), self._seq + 1
            self._cv.notify_all()

    def _on_color(self, msg: dict[str, Any]) -> None:
        with self._cv:
            self._color = (time.time_ns(), msg)
            self._cv.notify_all()

    def _on_depth_info(self, msg: dict[str, Any]) -> None:
        try:
            k = intrinsics_from_camera_info(msg)
        except (KeyError, ValueError, TypeError) as e:
            self._error(f"{self.cfg.depth_info_topic}: {e}")
            return
        with self._cv:
            self._depth_info = k

    def _on_color_info(self, msg: dict[str, Any]) -> None:
        try:
            k = intrinsics_from_camera_info(msg)
        except (KeyError, ValueError, TypeError) as e:
            self._error(f"{self.cfg.color_info_topic}: {e}")
            return
        with self._cv:
            self._color_info = k

    def _fresh_color(self, t_ns: int) -> bool:
        return self._color is not None and abs(self._color[0] - t_ns) <= self.cfg.color_max_age_s * 1e9

    def frames(self, stop: threading.Event) -> Iterator[SensorFrame]:
        seen, index = 0, 0
        cfg = self.cfg
        while not stop.is_set():
            with self._cv:
                if self._seq == seen or self._depth is None:
                    self._cv.wait(0.2)
                    continue
                seen = self._seq
                t_ns, dmsg = self._depth
                if cfg.color_topic:  # the colour image of this moment may come just after the depth
                    t_end = time.monotonic() + cfg.color_max_age_s / 2
                    while not self._fresh_color(t_ns) and time.monotonic() < t_end and not stop.is_set():
                        self._cv.wait(max(0.0, t_end - time.monotonic()))
                cmsg = self._color if self._fresh_color(t_ns) else None
                dk, ck = self._depth_info, self._color_info
            if dk is None:
                continue  # no camera_info yet
            try:
                depth = depth_from_image(dmsg, dk, t_ns, cfg.camera)
            except (KeyError, ValueError, TypeError) as e:
                self._error(f"{cfg.depth_topic}: {e}")
                continue
            color = None
            if cmsg is not None:
                try:
                    color = color_from_message(cmsg[1], self._compressed, ck, dk, cmsg[0], cfg.camera)
                except (KeyError, ValueError, TypeError) as e:
                    self._error(f"{cfg.color_topic}: {e}")
            record: list[tuple[Message, str | None]] = [(depth, None)]
            if color is not None:
                record.append((color, None))
            yield SensorFrame(t_ns, index, depth, color, None, tuple(record))
            index += 1

    def close(self) -> None:
        self._link.close()
