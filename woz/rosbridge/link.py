"""Where the bridge is, the topics and timings of robot and camera (TOML), and the websocket link itself."""

from __future__ import annotations

import dataclasses
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from pipelines.robot_model import HEAD_POSITION_M

from ..robot import (
    RobotUnavailableError,
)

Clock = Callable[[], int]
DEFAULT_PORT = 9090  # rosbridge_server's default
_MIN_SEGMENT_S = 0.02  # trajectory points must be strictly later than the one before


class RosbridgeError(Exception):
    """rosbridge cannot be used: roslibpy is missing, or the bridge cannot be reached."""


@dataclass(frozen=True)
class BridgeUrl:
    host: str
    port: int = DEFAULT_PORT

    @property
    def ws(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def __str__(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"rosbridge://{host}:{self.port}"


def parse_url(text: str) -> BridgeUrl:
    """``rosbridge://HOST[:PORT]`` (port 9090 when left out); ValueError saying what is wrong."""
    parts = urlsplit(text)
    if parts.scheme != "rosbridge":
        raise ValueError(f"{text!r} is not rosbridge://HOST:PORT")
    try:
        port = parts.port
    except ValueError:
        raise ValueError(f"{text!r}: the port is not a number from 1 to 65535") from None
    if not parts.hostname:
        raise ValueError(f"{text!r}: no host (rosbridge://HOST:PORT)")
    if parts.path not in ("", "/") or parts.query or parts.fragment or parts.username:
        raise ValueError(f"{text!r}: only rosbridge://HOST:PORT, nothing after it")
    if port == 0:
        raise ValueError(f"{text!r}: the port is not a number from 1 to 65535")
    return BridgeUrl(parts.hostname, DEFAULT_PORT if port is None else port)


@dataclass(frozen=True)
class RosRobotConfig:
    """The robot's topics and the link's timings (the ``[robot]`` table of ``--ros-config``)."""

    head_topic: str = "/head_controller/command"
    """trajectory_msgs/JointTrajectory, one per head cue."""
    joint_states_topic: str = "/joint_states"
    """sensor_msgs/JointState; messages without both head joints are ignored."""
    speech_topic: str = "/speech"
    """std_msgs/String: the line to say."""
    speech_stop_topic: str = ""
    """std_msgs/Empty published by Stop to cut a line short ("": none)."""
    lights_topic: str = "/lights"
    """std_msgs/String: one of off, white, green, red, blue."""
    display_topic: str = "/passenger_info/display"
    """std_msgs/String holding JSON: {"mode", "direction", "flash_hz", "flashes"}."""
    pan_joint: str = "head_pan"
    tilt_joint: str = "head_tilt"
    pan_sign: float = 1.0
    """+1 when the joint's positive direction is the console's (pan + left, tilt + down), else -1."""
    tilt_sign: float = 1.0
    head_height_m: float = HEAD_POSITION_M[2]
    """The head's pivot above the base frame's origin, for aiming it at people."""
    ros_version: int = 0
    """1 or 2: the durations' fields (secs/nsecs or sec/nanosec); 0: as in the joint states' header."""
    joint_state_timeout_s: float = 1.0
    """No joint state for this long: the robot counts as disconnected (its motion cannot be seen)."""
    ack_timeout_s: float = 1.0
    goal_tolerance_deg: float = 1.0
    goal_timeout_s: float = 2.0
    connect_timeout_s: float = 5.0
    reconnect_max_s: float = 2.0
    """Reconnection attempts back off from 0.5 s up to this."""

    def __post_init__(self) -> None:
        for sign in ("pan_sign", "tilt_sign"):
            if getattr(self, sign) not in (1.0, -1.0):
                raise ValueError(f"{sign} must be 1 or -1")
        if self.ros_version not in (0, 1, 2):
            raise ValueError("ros_version must be 0 (from the joint states), 1 or 2")
        for name in ("head_topic", "joint_states_topic", "pan_joint", "tilt_joint"):
            if not getattr(self, name):
                raise ValueError(f"{name} must not be empty")
        for f in dataclasses.fields(self):
            if f.name.endswith("_s") and not getattr(self, f.name) > 0:
                raise ValueError(f"{f.name} must be > 0")


@dataclass(frozen=True)
class RosSensorConfig:
    """The camera's topics (the ``[sensor]`` table of ``--ros-config``)."""

    depth_topic: str = "/camera/depth/image_raw"
    """sensor_msgs/Image, 16UC1 (mm) or 32FC1 (m)."""
    depth_info_topic: str = "/camera/depth/camera_info"
    color_topic: str = "/camera/rgb/image_color"
    """sensor_msgs/Image rgb8 or bgr8, or sensor_msgs/CompressedImage if it ends in /compressed ("": none)."""
    color_info_topic: str = "/camera/rgb/camera_info"
    """("": the depth camera's intrinsics, scaled to the colour image)."""
    camera: str = "camera"
    """The camera's name in the session."""
    color_max_age_s: float = 0.2
    """A depth frame is paired with the newest colour image at most this old."""
    connect_timeout_s: float = 5.0
    reconnect_max_s: float = 2.0

    def __post_init__(self) -> None:
        if not self.depth_topic or not self.depth_info_topic:
            raise ValueError("depth_topic and depth_info_topic must not be empty")
        for f in dataclasses.fields(self):
            if f.name.endswith("_s") and not getattr(self, f.name) > 0:
                raise ValueError(f"{f.name} must be > 0")


def _from_table(cls: type, table: Any, where: str) -> Any:
    if not isinstance(table, dict):
        raise ValueError(f"{where}: must be a table")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values: dict[str, Any] = {}
    for key, value in table.items():
        if key not in fields:
            raise ValueError(f"{where}: unknown key {key!r} (one of {', '.join(fields)})")
        want = type(fields[key].default)
        ok = isinstance(value, want) and not isinstance(value, bool)
        if want is float and isinstance(value, int) and not isinstance(value, bool):
            value, ok = float(value), True
        if not ok:
            raise ValueError(f"{where}.{key}: expected {want.__name__}, got {type(value).__name__}")
        values[key] = value
    try:
        return cls(**values)
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from None


def load_ros_config(path: Path | None) -> tuple[RosRobotConfig, RosSensorConfig]:
    """The ``[robot]`` and ``[sensor]`` tables of a TOML file (defaults for what it leaves out);
    None: all defaults. A bad file or key is a one-line ValueError."""
    if path is None:
        return RosRobotConfig(), RosSensorConfig()
    from pipelines._toml import read_toml

    data = read_toml(Path(path))
    unknown = set(data) - {"robot", "sensor"}
    if unknown:
        raise ValueError(f"{path}: unknown table(s) {', '.join(sorted(unknown))} (only [robot] and [sensor])")
    return (
        _from_table(RosRobotConfig, data.get("robot", {}), f"{path}: [robot]"),
        _from_table(RosSensorConfig, data.get("sensor", {}), f"{path}: [sensor]"),
    )


def check_reachable(url: BridgeUrl, timeout_s: float = 3.0) -> None:
    """RosbridgeError with the reason when nothing listens at the bridge's address."""
    try:
        with socket.create_connection((url.host, url.port), timeout=timeout_s):
            pass
    except socket.gaierror:
        raise RosbridgeError(f"cannot reach rosbridge at {url.ws}: unknown host {url.host!r}") from None
    except TimeoutError:
        raise RosbridgeError(f"cannot reach rosbridge at {url.ws}: no answer in {timeout_s:g} s") from None
    except OSError as e:
        raise RosbridgeError(f"cannot reach rosbridge at {url.ws}: {e.strerror or e}") from None


class _Link:
    """One websocket to rosbridge through roslibpy; roslibpy reconnects it and re-subscribes and
    re-advertises its topics by itself. Callbacks run on roslibpy's event-loop thread."""

    def __init__(self, url: BridgeUrl, reconnect_max_s: float, on_close: Callable[[], None] | None = None) -> None:
        try:
            import roslibpy
            from roslibpy.comm import select_factory
        except ImportError:
            raise RosbridgeError("rosbridge needs roslibpy: pip install 'gazewoz[ros]'") from None
        self._roslibpy = roslibpy
        # asyncio, not Twisted: no process-wide reactor that cannot be restarted
        factory = select_factory("asyncio")
        factory.set_initial_delay(0.5)  # the backoff is per class: the same for every link
        factory.set_max_delay(reconnect_max_s)
        self.url = url
        self.closed = False
        self.ever_connected = threading.Event()
        self._on_close = on_close
        self.ros = roslibpy.Ros(url.host, url.port, transport="asyncio")
        self.ros.on("ready", self._ready)
        self.ros.on("close", self._closed)
        self.topics: list[Any] = []

    @property
    def connected(self) -> bool:
        up = bool(self.ros.is_connected) and not self.closed
        if up:  # seen connected: a later loss is "link lost", whether or not roslibpy's "ready" came first
            self.ever_connected.set()
        return up

    def _ready(self, proto: Any) -> None:
        if self.closed:  # a retry that was already under way when we closed
            proto.send_close()
            return
        self.ever_connected.set()

    def _closed(self, _proto: Any) -> None:
        if self._on_close is not None and not self.closed:
            self._on_close()

    def wait_connected(self, timeout_s: float) -> bool:
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            if self.connected:
                return True
            time.sleep(0.02)
        return self.connected

    def topic(self, name: str, msg_type: str, *, throttle_ms: int = 0, queue_length: int = 0) -> Any:
        t = self._roslibpy.Topic(self.ros, name, msg_type, throttle_rate=throttle_ms, queue_length=queue_length)
        self.topics.append(t)
        return t

    def publish(self, topic: Any, msg: dict[str, Any]) -> None:
        # roslibpy would queue a message sent while disconnected and send it on reconnection: a
        # stale head command then. Refuse instead.
        if not self.connected:
            raise RobotUnavailableError(f"robot disconnected: {self.url}: link lost, reconnecting")
        topic.publish(self._roslibpy.Message(msg))

    def close(self) -> None:
        self.closed = True
        try:
            if self.ros.is_connected:
                self.ros.close(timeout=2)
        except Exception:  # closing a link that is going down anyway
            pass
        # roslibpy has no public call that stops the retries of a link that is down
        self.ros.factory._stop = True
