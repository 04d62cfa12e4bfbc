"""Messages to bytes and back: ROS 2 CDR for standard types, JSON for gazewoz's own streams.

ROS message definitions come from rosbags' typestore (ROS 2 Jazzy), never hand-written, so the
files decode in any ROS 2 tool. Topic names follow the ROS camera conventions, one namespace
per camera (see docs/session-format.md).
"""

from __future__ import annotations

import json
import re
import struct
from dataclasses import dataclass
from functools import cache, lru_cache
from typing import Any

import cv2
import numpy as np
from rosbags.typesys import Stores, get_typestore
from scipy.spatial.transform import Rotation

from pipelines.messages import (
    JSON_MESSAGES,
    CameraIntrinsics,
    ColorFrame,
    DepthFrame,
    JsonMessage,
    MessageError,
    RobotState,
    Transform,
    json_schema,
)

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
T = TYPESTORE.types

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
JOINT_STATE = "sensor_msgs/msg/JointState"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"

TF_STATIC_TOPIC = "/tf_static"
JOINT_STATES_TOPIC = "/joint_states"
JSON_BY_SCHEMA: dict[str, type[JsonMessage]] = {c.schema_name: c for c in JSON_MESSAGES}

_CAMERA_TOPIC = re.compile(
    r"^/(?P<camera>[A-Za-z0-9_]+)/(?P<kind>depth|color)/(?P<leaf>image_raw|image_raw/compressed|camera_info)$"
)


def depth_topic(camera: str) -> str:
    return f"/{camera}/depth/image_raw"


def color_topic(camera: str, compressed: bool) -> str:
    return f"/{camera}/color/image_raw/compressed" if compressed else f"/{camera}/color/image_raw"


def info_topic(camera: str, kind: str) -> str:
    return f"/{camera}/{kind}/camera_info"


def parse_camera_topic(topic: str) -> tuple[str, str, str] | None:
    """(camera, "depth" | "color", leaf) of a camera topic, or None."""
    m = _CAMERA_TOPIC.match(topic)
    return (m["camera"], m["kind"], m["leaf"]) if m else None


@dataclass(frozen=True)
class Schema:
    """How a channel's messages are described: a ROS 2 .msg definition, or (JSON channels) a
    JSON Schema carried in the channel metadata, the MCAP schema left empty (see below)."""

    name: str
    encoding: str  # "ros2msg", or "" for schemaless JSON
    data: bytes
    message_encoding: str  # "cdr" | "json"
    channel_metadata: tuple[tuple[str, str], ...] = ()


@cache
def ros_schema(msgtype: str) -> Schema:
    text, _ = TYPESTORE.generate_msgdef(msgtype, ros_version=2)
    return Schema(msgtype, "ros2msg", text.encode(), "cdr")


@cache
def json_message_schema(cls: type[JsonMessage]) -> Schema:
    # rosbags (0.11) refuses to open any MCAP with a "jsonschema" Schema record, so JSON
    # channels are schemaless at the MCAP level and carry their JSON Schema in the channel
    # metadata ("schema_name", "json_schema"); AnyReader then opens the file and skips them.
    text = json.dumps(json_schema(cls), separators=(",", ":"))
    return Schema(cls.schema_name, "", b"", "json", (("schema_name", cls.schema_name), ("json_schema", text)))


# --------------------------------------------------------------------------------------------
# Encoding


def _header(t_ns: int, frame_id: str) -> Any:
    sec, nanosec = divmod(int(t_ns), 1_000_000_000)
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame_id)


def _cdr(msg: Any, msgtype: str) -> bytes:
    return bytes(TYPESTORE.serialize_cdr(msg, msgtype))


def encode_depth(frame: DepthFrame) -> bytes:
    d = np.ascontiguousarray(frame.depth_mm, dtype="<u2")
    h, w = d.shape
    msg = T[IMAGE](
        header=_header(frame.t_ns, frame.frame_id),
        height=h,
        width=w,
        encoding="16UC1",
        is_bigendian=0,
        step=2 * w,
        data=d.reshape(-1).view(np.uint8),
    )
    return _cdr(msg, IMAGE)


def encode_color(frame: ColorFrame, jpeg_quality: int) -> tuple[str, bytes]:
    """(ROS type, bytes): JPEG CompressedImage when quality > 0 or the frame holds JPEG, else rgb8."""
    header = _header(frame.t_ns, frame.frame_id)
    if isinstance(frame.image, bytes) or jpeg_quality > 0:
        if isinstance(frame.image, bytes):
            jpeg = frame.image
        else:
            ok, buf = cv2.imencode(".jpg", frame.image[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
            if not ok:
                raise MessageError("JPEG encoding failed")
            jpeg = buf.tobytes()
        msg = T[COMPRESSED_IMAGE](header=header, format="jpeg", data=np.frombuffer(jpeg, np.uint8))
        return COMPRESSED_IMAGE, _cdr(msg, COMPRESSED_IMAGE)
    h, w, _ = frame.image.shape
    rgb = np.ascontiguousarray(frame.image).reshape(-1)
    msg = T[IMAGE](header=header, height=h, width=w, encoding="rgb8", is_bigendian=0, step=3 * w, data=rgb)
    return IMAGE, _cdr(msg, IMAGE)


def encode_camera_info(k: CameraIntrinsics, t_ns: int, frame_id: str) -> bytes:
    body = _camera_info_body(k, frame_id)
    sec, nanosec = divmod(int(t_ns), 1_000_000_000)
    return body[:4] + struct.pack("<iI", sec, nanosec) + body[12:]  # CDR header, then the stamp


@lru_cache(maxsize=32)
def _camera_info_body(k: CameraIntrinsics, frame_id: str) -> bytes:
    P = np.zeros((3, 4))
    P[:, :3] = k.K
    roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    msg = T[CAMERA_INFO](
        header=_header(0, frame_id),
        height=k.height,
        width=k.width,
        distortion_model=k.distortion_model,
        d=np.asarray(k.distortion, np.float64),
        k=k.K.reshape(-1),
        r=np.eye(3).reshape(-1),
        p=P.reshape(-1),
        binning_x=0,
        binning_y=0,
        roi=roi,
    )
    return _cdr(msg, CAMERA_INFO)


def encode_joint_state(s: RobotState) -> bytes:
    msg = T[JOINT_STATE](
        header=_header(s.t_ns, "base_link"),
        name=list(s.joint_names),
        position=np.asarray(s.positions_rad, np.float64),
        velocity=np.zeros(0),
        effort=np.zeros(0),
    )
    return _cdr(msg, JOINT_STATE)


def encode_transform(tf: Transform) -> bytes:
    qx, qy, qz, qw = Rotation.from_matrix(tf.T_parent_child[:3, :3]).as_quat()
    x, y, z = tf.T_parent_child[:3, 3]
    ts = T["geometry_msgs/msg/TransformStamped"](
        header=_header(tf.t_ns, tf.parent_frame),
        child_frame_id=tf.child_frame,
        transform=T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z)),
            rotation=T["geometry_msgs/msg/Quaternion"](x=float(qx), y=float(qy), z=float(qz), w=float(qw)),
        ),
    )
    return _cdr(T[TF_MESSAGE](transforms=[ts]), TF_MESSAGE)


def encode_json(msg: JsonMessage) -> bytes:
    return json.dumps(msg.to_dict(), separators=(",", ":"), allow_nan=False).encode()


# --------------------------------------------------------------------------------------------
# Decoding (ROS objects are rosbags dataclasses; arrays are numpy views of the bytes)


def deserialize(data: bytes, msgtype: str) -> Any:
    return TYPESTORE.deserialize_cdr(data, msgtype)


def stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def depth_mm_from_ros(msg: Any) -> np.ndarray:
    """Depth image as uint16 millimetres (0 = no return) from a 16UC1 (mm) or 32FC1 (m) Image."""
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    enc = str(msg.encoding).upper()
    big = bool(msg.is_bigendian)
    raw = np.asarray(msg.data, np.uint8)
    if enc in ("16UC1", "MONO16"):
        bpp, dtype = 2, np.dtype(">u2" if big else "<u2")
    elif enc == "32FC1":
        bpp, dtype = 4, np.dtype(">f4" if big else "<f4")
    else:
        raise MessageError(f"depth encoding {msg.encoding!r} is not 16UC1 (mm) or 32FC1 (m)")
    if h <= 0 or w <= 0 or step < w * bpp or raw.size < step * h:
        raise MessageError(f"image size {w}x{h} (step {step}) does not match {raw.size} data bytes")
    rows = raw[: step * h].reshape(h, step)[:, : w * bpp]
    img = np.ascontiguousarray(rows).view(dtype).reshape(h, w)
    if dtype.kind == "f":
        m = img.astype(np.float64) * 1000.0
        valid = np.isfinite(m) & (m > 0) & (m < 65535.5)
        out = np.zeros((h, w), np.uint16)
        out[valid] = np.rint(m[valid]).astype(np.uint16)
        return out
    return img.astype(np.uint16, copy=False)


def color_from_ros(msg: Any, msgtype: str) -> np.ndarray | bytes:
    """RGB array from an Image (rgb8/bgr8/rgba8/bgra8/mono8) or JPEG/PNG bytes from a CompressedImage."""
    if msgtype == COMPRESSED_IMAGE:
        fmt = str(msg.format).lower()
        if "jpeg" not in fmt and "jpg" not in fmt and "png" not in fmt:
            raise MessageError(f"compressed colour format {msg.format!r} is not JPEG or PNG")
        return bytes(np.asarray(msg.data, np.uint8))
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    enc = str(msg.encoding).lower()
    channels = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}.get(enc)
    if channels is None:
        raise MessageError(f"colour encoding {msg.encoding!r} is not rgb8, bgr8, rgba8, bgra8 or mono8")
    raw = np.asarray(msg.data, np.uint8)
    if h <= 0 or w <= 0 or step < w * channels or raw.size < step * h:
        raise MessageError(f"image size {w}x{h} (step {step}) does not match {raw.size} data bytes")
    img = raw[: step * h].reshape(h, step)[:, : w * channels].reshape(h, w, channels)
    if enc == "mono8":
        return np.repeat(img, 3, axis=2)
    if enc.startswith("bgr"):
        img = img[:, :, 2::-1]
    return np.ascontiguousarray(img[:, :, :3])


def intrinsics_from_ros(msg: Any) -> CameraIntrinsics:
    """Intrinsics from a ROS 2 CameraInfo, or a ROS 1 one (which spells K and D in capitals)."""
    ros1 = not hasattr(msg, "k")
    k = np.asarray(msg.K if ros1 else msg.k, np.float64)
    d = np.asarray(msg.D if ros1 else msg.d, np.float64)
    if k.size != 9 or not (k[0] > 0 and k[4] > 0):
        raise MessageError("CameraInfo has no valid 3x3 camera matrix K")
    return CameraIntrinsics(
        width=int(msg.width),
        height=int(msg.height),
        fx=float(k[0]),
        fy=float(k[4]),
        cx=float(k[2]),
        cy=float(k[5]),
        distortion_model=str(msg.distortion_model) or "plumb_bob",
        distortion=tuple(float(v) for v in d),
    )


def robot_state_from_ros(msg: Any) -> RobotState:
    return RobotState(stamp_ns(msg.header), tuple(msg.name), tuple(float(p) for p in msg.position))


def transforms_from_ros(msg: Any) -> list[Transform]:
    out = []
    for ts in msg.transforms:
        r, tr = ts.transform.rotation, ts.transform.translation
        M = np.eye(4)
        q = np.array([r.x, r.y, r.z, r.w], np.float64)
        if not np.isfinite(q).all() or np.linalg.norm(q) < 1e-9:
            raise MessageError("transform with an invalid quaternion")
        M[:3, :3] = Rotation.from_quat(q / np.linalg.norm(q)).as_matrix()
        M[:3, 3] = (tr.x, tr.y, tr.z)
        out.append(Transform(stamp_ns(ts.header), str(ts.header.frame_id), str(ts.child_frame_id), M))
    return out


def decode_json(schema_name: str, data: bytes) -> JsonMessage:
    cls = JSON_BY_SCHEMA.get(schema_name)
    if cls is None:
        raise MessageError(f"unknown JSON schema {schema_name!r}")
    try:
        obj = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise MessageError(f"invalid JSON ({e})") from None
    return cls.from_dict(obj)
