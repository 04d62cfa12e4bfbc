"""A real ROS robot and its camera through rosbridge: ``--robot rosbridge://HOST:PORT`` and
``--sensor rosbridge[://HOST:PORT]``.

This is the only module that imports roslibpy (the optional ``ros`` extra), and only when a
connection is opened; parsing URLs and configuration works without it. It speaks the rosbridge
v2 JSON protocol (advertise, publish, subscribe) over one websocket per robot or sensor, on
roslibpy's asyncio transport, which reconnects by itself.

``RosbridgeRobot`` implements ``woz.robot.Robot``:

- head goals go out as one ``trajectory_msgs/JointTrajectory`` per cue on ``head_topic``: the
  goals, clamped to the joint limits and speed as for the simulated head (``clamp_goal``), become
  timed points (time = distance / speed, a hold repeats the point later), positions only, so the
  controller interpolates linearly at the commanded speed, as the simulated head moves;
- words go out as ``std_msgs/String`` on ``speech_topic``, lights as a ``std_msgs/String`` colour
  on ``lights_topic``, the passenger-information display as a ``std_msgs/String`` holding JSON on
  ``display_topic``;
- ``sensor_msgs/JointState`` from ``joint_states_topic`` is the feedback: a message that holds
  both head joints becomes a ``RobotState`` (the head joints renamed ``head_pan``/``head_tilt``,
  stamped at receipt on the console's clock, as everything in a session is);
- the link is healthy while the websocket is up and joint states arrive; otherwise cues are
  refused with the reason (``RobotUnavailableError``), and the link comes back by itself.

A head cue's phases come from the joint states, through ``woz.cue_lifecycle`` as for the simulated
robot: ``acknowledged`` at the first joint state that shows the head moving towards its goal (the
command reached the controller), ``started`` once it has moved 0.2°, ``completed`` when the trajectory's time is
up and the head is at its last point; ``failed`` when no motion towards the goal shows within
``ack_timeout_s``, when the goal is not reached ``goal_timeout_s`` after the trajectory's end,
or when the link is lost. Words and display modes have no feedback topic: they are acknowledged
and started once published, and completed after the estimated time of saying the line
(``Speech.seconds_for``) or the display's flash time.

``RosbridgeSource`` implements ``woz.sources.Source``: depth (``sensor_msgs/Image``, ``16UC1`` mm
or ``32FC1`` m), its ``CameraInfo``, and optionally colour (``rgb8``/``bgr8`` ``Image``, or a
``CompressedImage`` when the topic ends in ``/compressed``) with its ``CameraInfo``, throttled at
the bridge to the sensor rate. Frames are stamped at receipt. The camera's pose is not read
(no tf): the Read pipeline levels the cloud on the floor it finds, as for a recording without one.

Topic names and timings are ``RosRobotConfig`` / ``RosSensorConfig``, read from the ``[robot]``
and ``[sensor]`` tables of a TOML file (``load_ros_config``); docs/console.md lists them.
"""

from __future__ import annotations

import base64
import dataclasses
import json
import math
import socket
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import numpy as np

from pipelines.messages import CameraIntrinsics, ColorFrame, DepthFrame, Message, RobotState
from pipelines.robot_model import HEAD_POSITION_M, MAX_HEAD_SPEED_RAD_S
from pipelines.study.cues import CuePlan, HeadGoal

from .cue_lifecycle import CueLifecycle, Trajectory
from .robot import (
    JOINTS,
    LIGHTS,
    REST_PAN_TILT_RAD,
    DisplayState,
    Robot,
    RobotEvent,
    RobotHealth,
    RobotUnavailableError,
    Speech,
    clamp_goal,
)
from .sources import SensorFrame, Source

Clock = Callable[[], int]
DEFAULT_PORT = 9090  # rosbridge_server's default
_MIN_SEGMENT_S = 0.02  # trajectory points must be strictly later than the one before


class RosbridgeError(Exception):
    """rosbridge cannot be used: roslibpy is missing, or the bridge cannot be reached."""


# --------------------------------------------------------------------------------------------
# Addresses and configuration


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


# --------------------------------------------------------------------------------------------
# The connection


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
        return bool(self.ros.is_connected) and not self.closed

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


# --------------------------------------------------------------------------------------------
# ROS messages as JSON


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


# --------------------------------------------------------------------------------------------
# The robot


class RosbridgeRobot(Robot):
    """A ROS robot through rosbridge (see the module docstring)."""

    def __init__(self, url: BridgeUrl, cfg: RosRobotConfig | None = None, *, clock: Clock = time.time_ns) -> None:
        self.cfg = cfg = cfg or RosRobotConfig()
        self.url = url
        self.name = str(url)
        self.head_position_m = (0.0, 0.0, cfg.head_height_m)
        self.rest_pan_tilt_rad = REST_PAN_TILT_RAD
        self._clock = clock
        self._cmd = threading.Lock()  # one command at a time; held while publishing, never in callbacks
        self._io = threading.Lock()  # state shared with roslibpy's thread; never held while calling roslibpy
        self._ros2: bool | None = {0: None, 1: False, 2: True}[cfg.ros_version]
        self._inbox: list[tuple[RobotState, float]] = []
        self._life = CueLifecycle()  # under _io; events decided while sending are stamped at the next poll
        self._last: RobotState | None = None
        self._last_rx: float | None = None
        self._lost = False  # the link dropped since the last poll
        self._speech_until: float | None = None
        self._speech_text = ""
        self._lights = "off"
        self._link = _Link(url, cfg.reconnect_max_s, on_close=self._on_link_lost)
        self._head_topic = self._link.topic(cfg.head_topic, "trajectory_msgs/JointTrajectory")
        self._speech_topic = self._link.topic(cfg.speech_topic, "std_msgs/String") if cfg.speech_topic else None
        self._speech_stop = self._link.topic(cfg.speech_stop_topic, "std_msgs/Empty") if cfg.speech_stop_topic else None
        self._lights_topic = self._link.topic(cfg.lights_topic, "std_msgs/String") if cfg.lights_topic else None
        self._display_topic = self._link.topic(cfg.display_topic, "std_msgs/String") if cfg.display_topic else None
        for t in (self._head_topic, self._speech_topic, self._speech_stop, self._lights_topic, self._display_topic):
            if t is not None:
                t.advertise()
        self._js_topic = self._link.topic(cfg.joint_states_topic, "sensor_msgs/JointState", queue_length=1)
        self._js_topic.subscribe(self._on_joint_state)

    def wait_connected(self, timeout_s: float | None = None) -> bool:
        """Whether the websocket is up within ``timeout_s`` (default: the config's connect timeout)."""
        return self._link.wait_connected(self.cfg.connect_timeout_s if timeout_s is None else timeout_s)

    # -- callbacks (roslibpy's thread) ------------------------------------------------------

    def _on_joint_state(self, msg: dict[str, Any]) -> None:
        t, mono = self._clock(), time.monotonic()
        names = [str(n) for n in msg.get("name") or ()]
        pos = [float(p) for p in msg.get("position") or ()]
        cfg = self.cfg
        if cfg.pan_joint not in names or cfg.tilt_joint not in names or len(pos) != len(names):
            return  # another group's joints (robots often publish them apart)
        pan = cfg.pan_sign * pos[names.index(cfg.pan_joint)]
        tilt = cfg.tilt_sign * pos[names.index(cfg.tilt_joint)]
        others = [(n, p) for n, p in zip(names, pos, strict=True) if n not in (cfg.pan_joint, cfg.tilt_joint)]
        state = RobotState(t, (*JOINTS, *(n for n, _ in others)), (pan, tilt, *(p for _, p in others)))
        with self._io:
            if self._ros2 is None:
                self._ros2 = _stamp_is_ros2(msg)
            self._last, self._last_rx = state, mono
            self._inbox.append((state, mono))
            if len(self._inbox) > 1000:  # nobody polls: keep the newest only
                del self._inbox[:-1000]

    def _on_link_lost(self) -> None:
        with self._io:
            self._lost = True

    # -- the interface ----------------------------------------------------------------------

    def health(self) -> RobotHealth:
        with self._io:
            last = self._last_rx
        if not self._link.connected:
            what = "link lost, reconnecting" if self._link.ever_connected.is_set() else "connecting"
            return RobotHealth(False, f"{self.url}: {what}")
        if last is None:
            return RobotHealth(False, f"no joint states on {self.cfg.joint_states_topic} yet")
        age = time.monotonic() - last
        if age > self.cfg.joint_state_timeout_s:
            return RobotHealth(False, f"no joint states on {self.cfg.joint_states_topic} for {age:.1f} s")
        return RobotHealth(True, "")

    def _check_link(self) -> None:
        h = self.health()
        if not h.connected:
            raise RobotUnavailableError(f"robot disconnected: {h.detail}")

    def perform(self, cue_id: str, plan: CuePlan) -> None:
        with self._cmd:
            self._check_link()
            if plan.cancel_queue:
                self._stop(cue_id, plan.cue, plan.goals)
            elif plan.goals:
                with self._io:
                    busy = self._life.head_busy
                if busy is not None:
                    self._defer(cue_id, "refused", f"head busy with {busy}")
                    return
                self._send_head(cue_id, plan.cue, plan.goals)
            elif plan.text:
                if self._speech_topic is None:
                    self._defer(cue_id, "failed", "no speech topic configured")
                    return
                if self.speaking:
                    self._defer(cue_id, "refused", "already speaking")
                    return
                self._link.publish(self._speech_topic, {"data": plan.text})
                seconds = Speech.seconds_for(plan.text)
                with self._io:
                    now = time.monotonic()
                    self._speech_text, self._speech_until = plan.text, now + seconds
                    start = f"published on {self.cfg.speech_topic}"
                    self._life.timed_sent(cue_id, plan, seconds, now, "published", start, "estimated")
            elif plan.display_mode:
                if self._display_topic is None:
                    self._defer(cue_id, "failed", "no display topic configured")
                    return
                shown = {
                    "mode": plan.display_mode,
                    "direction": plan.direction,
                    "flash_hz": plan.flash_hz,
                    "flashes": plan.flashes,
                }
                self._link.publish(self._display_topic, {"data": json.dumps(shown)})
                with self._io:
                    self._life.timed_sent(
                        cue_id, plan, plan.duration_s, time.monotonic(), "published", plan.display_mode
                    )
            else:
                self._defer(cue_id, "failed", f"nothing to do for a {plan.kind} cue")

    def stop(self, cue_id: str = "stop") -> None:
        with self._cmd:
            self._check_link()
            self._stop(cue_id, "stop", (HeadGoal(*self.rest_pan_tilt_rad, MAX_HEAD_SPEED_RAD_S),))

    def set_lights(self, colour: str) -> None:
        if colour not in LIGHTS:
            raise ValueError(f"lights: {colour!r} is not one of {', '.join(LIGHTS)}")
        with self._cmd:
            self._check_link()
            if self._lights_topic is None:
                raise RobotUnavailableError("no lights topic configured")
            self._link.publish(self._lights_topic, {"data": colour})
            self._lights = colour

    def poll(self) -> tuple[list[RobotEvent], list[RobotState]]:
        now_ns, mono = self._clock(), time.monotonic()
        with self._io:
            inbox, self._inbox = self._inbox, []
            for state, _ in inbox:
                self._life.joint_state(state)
            if self._lost:
                self._lost = False
                self._life.cancel_all(self._clock(), "link lost")
            self._life.flush(now_ns)
            self._life.follow(inbox, now_ns, mono)
            self._life.take_up_timed(now_ns, mono)
            self._life.observe_timed(now_ns, mono)
            return self._life.take()

    def joint_state(self) -> RobotState | None:
        return self._last

    @property
    def speaking(self) -> str:
        with self._io:
            live = self._speech_until is not None and time.monotonic() < self._speech_until
            return self._speech_text if live else ""

    @property
    def display(self) -> DisplayState:
        with self._io:
            return self._life.display(time.monotonic())

    @property
    def lights(self) -> str:
        return self._lights

    @property
    def pan_tilt_rad(self) -> tuple[float, float]:
        s = self._last
        return (0.0, 0.0) if s is None else (s.positions_rad[0], s.positions_rad[1])

    def close(self) -> None:
        self._link.close()

    # -- commands ---------------------------------------------------------------------------

    def _defer(self, cue_id: str, kind: str, detail: str = "") -> None:
        with self._io:
            self._life.later(cue_id, kind, detail)  # type: ignore[arg-type]

    def _send_head(self, cue_id: str, name: str, goals: Sequence[HeadGoal]) -> None:
        with self._io:
            last, ros2 = self._last, bool(self._ros2)
        if last is None:
            raise RobotUnavailableError(f"robot disconnected: no joint states on {self.cfg.joint_states_topic}")
        start = (last.positions_rad[0], last.positions_rad[1])
        points = head_points(start, goals)
        cfg = self.cfg
        msg = {
            "joint_names": [cfg.pan_joint, cfg.tilt_joint],
            # positions only: the controller interpolates linearly, at the speed the timing implies
            # (zero velocities at the points would make it a spline, up to 1.5x faster in between)
            "points": [
                {"positions": [cfg.pan_sign * p, cfg.tilt_sign * q], "time_from_start": _duration(t, ros2)}
                for t, p, q in points
            ],
        }
        self._link.publish(self._head_topic, msg)
        tol = math.radians(cfg.goal_tolerance_deg)
        trajectory = Trajectory(points, time.monotonic(), tol, cfg.ack_timeout_s, cfg.goal_timeout_s)
        with self._io:
            self._life.head_sent(cue_id, name, start, trajectory)

    def _stop(self, cue_id: str, name: str, goals: Sequence[HeadGoal]) -> None:
        why = f"stopped by {cue_id}"
        with self._io:
            self._life.cancel_all(None, why)
            self._speech_until, self._speech_text = None, ""
        if self._speech_stop is not None:
            self._link.publish(self._speech_stop, {})
        self._send_head(cue_id, name, goals)  # a new trajectory replaces the one under way


# --------------------------------------------------------------------------------------------
# The sensor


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
