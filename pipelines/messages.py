"""Typed messages: everything a gazewoz session records or a pipeline stage passes on.

Every message is a frozen dataclass with its units and frames in its field names and its
shapes checked in ``__post_init__``. Array fields are made read-only so that ``frozen`` holds.
Times are integer nanoseconds since the Unix epoch (``t_ns``), angles are radians inside
(``_rad``), lengths metres (``_m``) except depth images, which stay in millimetres as the
sensor (and ROS' 16UC1) delivers them.

Small messages (``JsonMessage`` subclasses) are stored as JSON; the session layer derives a
JSON Schema per channel from the field annotations (see ``json_schema``).
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass
from functools import cache, cached_property
from typing import Any, ClassVar, Literal, get_args, get_origin

import numpy as np
from numpy.typing import NDArray


class MessageError(ValueError):
    """A message was constructed with values that break its contract."""


def _frozen_array(value: Any, dtype: type, shape: tuple[int | None, ...], name: str) -> NDArray[Any]:
    arr = np.asarray(value)
    if arr.dtype != dtype:
        raise MessageError(f"{name}: dtype {arr.dtype}, expected {np.dtype(dtype)}")
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape, strict=True)):
        raise MessageError(f"{name}: shape {arr.shape}, expected {shape}")
    if arr.flags.writeable:
        arr = arr.copy()  # the caller may keep writing to its buffer
        arr.setflags(write=False)
    return arr


# --------------------------------------------------------------------------------------------
# Camera


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of one camera (ROS CameraInfo), pixels."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion_model: str = "plumb_bob"
    distortion: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise MessageError(f"image size must be positive, got {self.width}x{self.height}")
        if not (self.fx > 0 and self.fy > 0):
            raise MessageError(f"focal lengths must be positive, got fx={self.fx} fy={self.fy}")
        object.__setattr__(self, "distortion", tuple(float(d) for d in self.distortion))

    @classmethod
    def kinect_v1(cls) -> CameraIntrinsics:
        """Default Kinect v1 depth camera: 640x480, f = 575.8 px, principal point at the centre."""
        return cls(width=640, height=480, fx=575.8, fy=575.8, cx=320.0, cy=240.0)

    @property
    def K(self) -> NDArray[np.float64]:
        """3x3 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, eq=False)
class DepthFrame:
    """One depth image, millimetres, 0 = no return, in the camera's optical frame."""

    t_ns: int
    depth_mm: NDArray[np.uint16]  # (height, width)
    intrinsics: CameraIntrinsics
    camera: str = "camera"
    frame_id: str = "camera_depth_optical_frame"

    def __post_init__(self) -> None:
        shape = (self.intrinsics.height, self.intrinsics.width)
        object.__setattr__(self, "depth_mm", _frozen_array(self.depth_mm, np.uint16, shape, "depth_mm"))

    @property
    def depth_m(self) -> NDArray[np.float32]:
        """Depth in metres, NaN where the sensor returned nothing."""
        d = self.depth_mm.astype(np.float32) * np.float32(1e-3)
        d[self.depth_mm == 0] = np.nan
        return d


@dataclass(frozen=True, eq=False)
class ColorFrame:
    """One colour image registered to the depth camera of the same name.

    ``image`` is either an (height, width, 3) uint8 RGB array or the JPEG bytes as recorded;
    ``rgb`` always gives the array (decoded once, on first use).
    """

    t_ns: int
    image: NDArray[np.uint8] | bytes
    intrinsics: CameraIntrinsics
    camera: str = "camera"
    frame_id: str = "camera_color_optical_frame"

    def __post_init__(self) -> None:
        if isinstance(self.image, bytes | bytearray | memoryview):
            object.__setattr__(self, "image", bytes(self.image))
        else:
            shape = (self.intrinsics.height, self.intrinsics.width, 3)
            object.__setattr__(self, "image", _frozen_array(self.image, np.uint8, shape, "image"))

    @cached_property
    def rgb(self) -> NDArray[np.uint8]:
        """The image as an (height, width, 3) uint8 RGB array."""
        if not isinstance(self.image, bytes):
            return self.image
        import cv2  # only here: decoding is the one place a colour frame needs OpenCV

        bgr = cv2.imdecode(np.frombuffer(self.image, np.uint8), cv2.IMREAD_COLOR)
        if bgr is None:
            raise MessageError("image: bytes are not a decodable JPEG/PNG")
        rgb = np.ascontiguousarray(bgr[:, :, ::-1])
        rgb.setflags(write=False)
        return rgb


@dataclass(frozen=True, eq=False)
class Transform:
    """A rigid transform ``T_parent_child`` (4x4, metres): maps child-frame points into the parent."""

    t_ns: int
    parent_frame: str
    child_frame: str
    T_parent_child: NDArray[np.float64]

    def __post_init__(self) -> None:
        T = _frozen_array(np.asarray(self.T_parent_child, dtype=np.float64), np.float64, (4, 4), "T")
        R = T[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or not np.allclose(T[3], [0, 0, 0, 1]):
            raise MessageError("T_parent_child: not a rigid transform")
        object.__setattr__(self, "T_parent_child", T)


@dataclass(frozen=True)
class RobotState:
    """Joint positions of the robot (for gazewoz: at least the head's pan and tilt)."""

    t_ns: int
    joint_names: tuple[str, ...]
    positions_rad: tuple[float, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "joint_names", tuple(str(n) for n in self.joint_names))
        object.__setattr__(self, "positions_rad", tuple(float(p) for p in self.positions_rad))
        if len(self.joint_names) != len(self.positions_rad):
            raise MessageError("joint_names and positions_rad differ in length")

    def position_rad(self, joint: str) -> float:
        """Position of one joint by name."""
        return self.positions_rad[self.joint_names.index(joint)]


# --------------------------------------------------------------------------------------------
# Small messages stored as JSON


def _check_value(name: str, hint: Any, value: Any) -> Any:
    """Check ``value`` against a field annotation; returns it normalised (lists -> tuples)."""
    origin = get_origin(hint)
    if origin is Literal:
        if value not in get_args(hint):
            raise MessageError(f"{name}: {value!r} not one of {get_args(hint)}")
        return value
    if origin in (types.UnionType, typing.Union):
        args = get_args(hint)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _check_value(name, arg, value)
            except MessageError as e:
                errors.append(str(e))
        raise MessageError("; ".join(errors))
    if origin is tuple:
        (item, _ellipsis) = get_args(hint)
        if not isinstance(value, list | tuple):
            raise MessageError(f"{name}: expected a list, got {type(value).__name__}")
        return tuple(_check_value(f"{name}[]", item, v) for v in value)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise MessageError(f"{name}: expected a number, got {type(value).__name__}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int | np.integer):
            raise MessageError(f"{name}: expected an integer, got {type(value).__name__}")
        return int(value)
    if hint in (str, bool):
        if not isinstance(value, hint):
            raise MessageError(f"{name}: expected {hint.__name__}, got {type(value).__name__}")
        return value
    raise TypeError(f"unsupported field annotation {hint!r}")  # a programming error, not bad data


@cache
def _field_hints(cls: type) -> tuple[tuple[str, Any], ...]:
    hints = typing.get_type_hints(cls)
    return tuple((f.name, hints[f.name]) for f in dataclasses.fields(cls))


@dataclass(frozen=True)
class JsonMessage:
    """Base of messages stored as JSON. Field values are type-checked on construction."""

    schema_name: ClassVar[str]
    default_topic: ClassVar[str]

    def __post_init__(self) -> None:
        for name, hint in _field_hints(type(self)):
            object.__setattr__(self, name, _check_value(name, hint, getattr(self, name)))

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> JsonMessage:
        if not isinstance(data, dict):
            raise MessageError(f"{cls.__name__}: expected a JSON object")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise MessageError(f"{cls.__name__}: unknown fields {sorted(unknown)}")
        try:
            return cls(**data)
        except TypeError as e:  # missing required fields
            raise MessageError(f"{cls.__name__}: {e}") from None


def _schema_of(hint: Any) -> dict[str, Any]:
    origin = get_origin(hint)
    if origin is Literal:
        return {"enum": list(get_args(hint))}
    if origin in (types.UnionType, typing.Union):
        return {"anyOf": [_schema_of(a) for a in get_args(hint)]}
    if origin is tuple:
        return {"type": "array", "items": _schema_of(get_args(hint)[0])}
    if hint is type(None):
        return {"type": "null"}
    return {"type": {int: "integer", float: "number", str: "string", bool: "boolean"}[hint]}


def json_schema(cls: type[JsonMessage]) -> dict[str, Any]:
    """JSON Schema (draft 2020-12) of a JSON message class, from its annotations and docstring."""
    hints = typing.get_type_hints(cls)
    fields = dataclasses.fields(cls)
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": cls.schema_name,
        "description": (cls.__doc__ or "").strip().splitlines()[0],
        "type": "object",
        "properties": {f.name: _schema_of(hints[f.name]) for f in fields},
        "required": [
            f.name for f in fields if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        ],
        "additionalProperties": False,
    }


@dataclass(frozen=True)
class PersonDetection(JsonMessage):
    """A person found in a depth frame, in the sensor's REP-103 frame (x ahead, y left)."""

    schema_name: ClassVar[str] = "gazewoz.PersonDetection"
    default_topic: ClassVar[str] = "/gazewoz/people"
    t_ns: int
    person_id: int
    x_m: float
    y_m: float
    height_m: float
    n_points: int
    confidence: float
    camera: str = "camera"


@dataclass(frozen=True)
class HeadYawEstimate(JsonMessage):
    """Estimated head yaw θ of one person (θ = 0: facing the sensor; θ > 0: turned to their left)."""

    schema_name: ClassVar[str] = "gazewoz.HeadYawEstimate"
    default_topic: ClassVar[str] = "/gazewoz/head_yaw"
    t_ns: int
    person_id: int
    yaw_rad: float
    sigma_rad: float
    looking: bool | None
    method: str
    camera: str = "camera"


@dataclass(frozen=True)
class CueCommand(JsonMessage):
    """A request for the robot to perform a cue (from the operator, the script or the gate)."""

    schema_name: ClassVar[str] = "gazewoz.CueCommand"
    default_topic: ClassVar[str] = "/gazewoz/cue/command"
    t_ns: int
    cue_id: str
    cue: str
    source: Literal["operator", "script", "gate"]
    gate: Literal["none", "when_looking", "in_zone"] = "none"
    """Issued straight away, or held back until the participant is Looking / in the interaction zone."""
    target: str = ""


@dataclass(frozen=True)
class CueEvent(JsonMessage):
    """What happened to a cue command, with its latency from the command (ns).

    A live cue goes ``queued`` (held by the gate) -> ``sent`` (to the robot) -> ``acknowledged``
    (the robot accepted it) -> ``started`` (motion or speech began) -> ``completed``; or it ends
    ``suppressed`` (refused, cancelled, timed out) or ``failed``.
    """

    schema_name: ClassVar[str] = "gazewoz.CueEvent"
    default_topic: ClassVar[str] = "/gazewoz/cue/event"
    t_ns: int
    cue_id: str
    cue: str
    phase: Literal["queued", "sent", "acknowledged", "started", "completed", "suppressed", "failed"]
    latency_ns: int
    looking: bool | None = None
    detail: str = ""


@dataclass(frozen=True)
class CueGate(JsonMessage):
    """A gated cue's gate: armed, and how it ended (fired, timed out, cancelled), with what it saw then."""

    schema_name: ClassVar[str] = "gazewoz.CueGate"
    default_topic: ClassVar[str] = "/gazewoz/cue/gate"
    t_ns: int
    cue_id: str
    cue: str
    status: Literal["armed", "fire", "timeout", "cancelled"]
    condition: Literal["looking", "in_zone"]
    p_threshold: float
    hold_ms: float
    timeout_s: float
    fallback: str
    waited_s: float = 0.0
    """Since the cue was armed."""
    held_ms: float = 0.0
    """How long the condition had held."""
    person_id: int = 0
    """The participant the gate watched (0: nobody tracked)."""
    p_looking: float | None = None
    looking: bool | None = None
    in_zone: bool = False
    yaw_rad: float | None = None
    """The head-yaw estimate θ at that moment, and its standard deviation."""
    sigma_rad: float | None = None
    issued: str = ""
    """The cue performed as a result: the cue itself, its fallback, or "" (none)."""


@dataclass(frozen=True)
class ProtocolEvent(JsonMessage):
    """A step of the study protocol: a stage entered, a condition assigned, a choice, a note."""

    schema_name: ClassVar[str] = "gazewoz.ProtocolEvent"
    default_topic: ClassVar[str] = "/gazewoz/protocol"
    t_ns: int
    kind: Literal["trial", "stage", "condition", "choice", "note"]
    value: str
    detail: str = ""


@dataclass(frozen=True)
class CodeLabel(JsonMessage):
    """A human code over an interval: e.g. tier "looking" value "L" / "!L", or "target" "left"."""

    schema_name: ClassVar[str] = "gazewoz.CodeLabel"
    default_topic: ClassVar[str] = "/gazewoz/codes"
    t_ns: int
    duration_ns: int
    coder: str
    tier: str
    value: str
    person_id: int = 0


@dataclass(frozen=True)
class DropReport(JsonMessage):
    """The recorder could not keep up and dropped messages of ``topic`` (never silently)."""

    schema_name: ClassVar[str] = "gazewoz.DropReport"
    default_topic: ClassVar[str] = "/gazewoz/recorder/drops"
    t_ns: int
    topic: str
    dropped: int
    total_dropped: int


GazeTarget = Literal["robot", "left_object", "right_object", "other"]
Split = Literal["train", "val", "test", "shifted-adapt", "shifted-test"]
"""The simulator's populations (``pipelines.sim.people.SPLITS``)."""


@dataclass(frozen=True)
class PersonTruth(JsonMessage):
    """Simulator ground truth for one person seen by one camera (sensor frame, REP-103).

    ``yaw_rad`` is θ to this camera (0 = facing it, + = turned to the person's left); ``beta_rad``
    the head-to-shoulder angle; ``gaze_target`` where the eyes are directed, which may differ
    from where the head points.
    """

    schema_name: ClassVar[str] = "gazewoz.PersonTruth"
    default_topic: ClassVar[str] = "/gazewoz/sim/truth"
    t_ns: int
    person_id: int
    identity: int
    split: Split
    camera: str
    x_m: float
    y_m: float
    head_x_m: float
    head_y_m: float
    head_z_m: float
    yaw_rad: float
    beta_rad: float
    pitch_rad: float
    roll_rad: float
    gaze_target: GazeTarget
    looking: bool
    in_view: bool
    posture: Literal["standing", "walking", "seated"]
    role: Literal["participant", "passer_by"] = "participant"


JSON_MESSAGES: tuple[type[JsonMessage], ...] = (
    PersonDetection,
    HeadYawEstimate,
    CueCommand,
    CueEvent,
    CueGate,
    ProtocolEvent,
    CodeLabel,
    DropReport,
    PersonTruth,
)

Message = DepthFrame | ColorFrame | Transform | RobotState | JsonMessage

__all__ = [
    "JSON_MESSAGES",
    "CameraIntrinsics",
    "CodeLabel",
    "ColorFrame",
    "CueCommand",
    "CueEvent",
    "CueGate",
    "DepthFrame",
    "DropReport",
    "HeadYawEstimate",
    "JsonMessage",
    "Message",
    "MessageError",
    "PersonDetection",
    "PersonTruth",
    "ProtocolEvent",
    "RobotState",
    "Transform",
    "json_schema",
]
