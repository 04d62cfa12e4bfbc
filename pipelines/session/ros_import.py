"""Import of real recordings: ROS 1 ``.bag`` files and rosbag2 directories (sqlite3 or mcap).

Depth (``sensor_msgs/Image``, 16UC1 mm or 32FC1 m with NaN = no return), its CameraInfo,
optional colour (Image or CompressedImage) with its CameraInfo, and ``/tf_static`` become a
gazewoz session. Topics are found by message type, encoding and ``frame_id`` (a depth image
and its CameraInfo share a frame); flags override each choice.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from pipelines.messages import CameraIntrinsics, ColorFrame, DepthFrame, MessageError, Transform
from pipelines.session import codec
from pipelines.session.errors import SessionError
from pipelines.session.metadata import SessionMetadata
from pipelines.session.writer import SessionWriter

DEPTH_ENCODINGS = {"16UC1", "32FC1", "MONO16"}
COLOR_ENCODINGS = {"rgb8", "bgr8", "rgba8", "bgra8", "mono8"}


@dataclass(frozen=True)
class ImportTopics:
    """Which input topics become the session's camera streams (None: detect)."""

    depth: str | None = None
    depth_info: str | None = None
    color: str | None = None
    color_info: str | None = None


@dataclass(frozen=True)
class ImportReport:
    out: Path
    topics: ImportTopics
    depth_frames: int
    color_frames: int
    transforms: int


def _first(reader: AnyReader, conn: Any) -> Any:
    for c, _t, raw in reader.messages(connections=[conn]):
        return reader.deserialize(raw, c.msgtype)
    return None


def _prefix_len(a: str, b: str) -> int:
    n = 0
    for x, y in zip(a.strip("/").split("/"), b.strip("/").split("/"), strict=False):
        if x != y:
            break
        n += 1
    return n


def _pick_info(infos: dict[str, Any], image_topic: str, image_frame: str) -> str | None:
    """The CameraInfo of an image: same frame_id (ROS' rule), then the nearest namespace."""
    if not infos:
        return None
    same = [t for t, m in infos.items() if str(m.header.frame_id) == image_frame]
    pool = same or list(infos)
    return max(pool, key=lambda t: (_prefix_len(t, image_topic), t))


def detect_topics(reader: AnyReader, given: ImportTopics) -> ImportTopics:
    """Fill in what ``given`` leaves open from the connections and their first messages."""
    by_topic = {c.topic: c for c in reader.connections}
    for name, topic in vars(given).items():
        if topic is not None and topic not in by_topic:
            flag = f"--{name.replace('_', '-')}-topic"
            raise SessionError(f"no topic {topic!r} for {flag} (has {', '.join(sorted(by_topic))})")
    firsts = {
        c.topic: _first(reader, c)
        for c in reader.connections
        if c.msgtype in (codec.IMAGE, codec.COMPRESSED_IMAGE, codec.CAMERA_INFO)
    }
    depth, color = [], []
    for topic, m in firsts.items():
        msgtype = by_topic[topic].msgtype
        if msgtype == codec.IMAGE and str(m.encoding).upper() in DEPTH_ENCODINGS:
            depth.append(topic)
        elif msgtype == codec.IMAGE and str(m.encoding).lower() in COLOR_ENCODINGS:
            color.append(topic)
        elif msgtype == codec.COMPRESSED_IMAGE and "compresseddepth" not in str(m.format).lower():
            color.append(topic)
    infos = {t: m for t, m in firsts.items() if by_topic[t].msgtype == codec.CAMERA_INFO}

    def choose(kind: str, explicit: str | None, found: list[str], required: bool) -> str | None:
        if explicit is not None:
            return explicit
        if len(found) == 1:
            return found[0]
        if not found:
            if required:
                raise SessionError(f"no depth images (16UC1 or 32FC1 sensor_msgs/Image); name one with --{kind}-topic")
            return None
        raise SessionError(f"several {kind} topics ({', '.join(sorted(found))}); choose one with --{kind}-topic")

    for topic, allowed in (
        (given.depth, (codec.IMAGE,)),
        (given.color, (codec.IMAGE, codec.COMPRESSED_IMAGE)),
        (given.depth_info, (codec.CAMERA_INFO,)),
        (given.color_info, (codec.CAMERA_INFO,)),
    ):
        if topic is not None and by_topic[topic].msgtype not in allowed:
            raise SessionError(f"topic {topic} is a {by_topic[topic].msgtype}, expected {' or '.join(allowed)}")
    d = choose("depth", given.depth, depth, required=True)
    c = choose("color", given.color, color, required=False)
    assert d is not None
    di = given.depth_info or _pick_info(infos, d, str(firsts[d].header.frame_id))
    if di is None:
        raise SessionError(f"no CameraInfo for depth topic {d}; name one with --depth-info-topic")
    ci = None
    if c is not None:
        ci = given.color_info or _pick_info(infos, c, str(firsts[c].header.frame_id))
        if ci is None:
            raise SessionError(f"no CameraInfo for colour topic {c}; name one with --color-info-topic")
    return ImportTopics(depth=d, depth_info=di, color=c, color_info=ci)


def _open_reader(src: Path) -> AnyReader:
    if not src.exists():
        raise SessionError(f"{src}: no such file or directory")
    store = Stores.ROS1_NOETIC if src.is_file() and src.suffix == ".bag" else Stores.ROS2_JAZZY
    if src.is_file() and src.suffix == ".mcap":
        raise SessionError(f"{src}: a bare .mcap; give the rosbag2 directory, or open it as a session")
    try:
        reader = AnyReader([src], default_typestore=get_typestore(store))
        reader.open()
    except Exception as e:
        kind = "ROS 1 bag" if src.is_file() else "rosbag2 directory"
        detail = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise SessionError(f"{src}: not a readable {kind} ({detail})") from None
    return reader


def import_recording(
    src: str | Path,
    out: str | Path,
    *,
    topics: ImportTopics = ImportTopics(),
    camera: str = "camera",
    metadata: SessionMetadata | None = None,
    compression: str = "lz4",
    jpeg_quality: int = 0,
    progress: Callable[[Iterable[Any], int], Iterable[Any]] | None = None,
) -> ImportReport:
    """Convert a ROS 1 bag or rosbag2 directory into a session file at ``out``.

    The output appears only when the import succeeded (it is written under a hidden partial
    name and renamed); on any error nothing is left behind. ``jpeg_quality`` 0 keeps raw
    colour images lossless; JPEG input stays JPEG.
    """
    src, out = Path(src), Path(out)
    if out.exists():
        raise SessionError(f"{out}: already exists; choose another --out")
    reader = _open_reader(src)
    try:
        chosen = detect_topics(reader, topics)
        meta = metadata or SessionMetadata(source=f"import:{src.name}")
        if meta.source == "live":
            meta = replace(meta, source=f"import:{src.name}")
        meta = replace(meta, start_time_ns=int(reader.start_time))
        by_topic = {c.topic: c for c in reader.connections}
        infos: dict[str, CameraIntrinsics] = {}
        for t in (chosen.depth_info, chosen.color_info):
            if t is not None:
                first = _first(reader, by_topic[t])
                infos[t] = codec.intrinsics_from_ros(first)
        wanted = [by_topic[t] for t in (chosen.depth, chosen.color, chosen.depth_info, chosen.color_info) if t]
        if "/tf_static" in by_topic:
            wanted.append(by_topic["/tf_static"])
        n_total = sum(c.msgcount for c in wanted)
        counts = {"depth": 0, "color": 0, "tf": 0}
        config = {"import": {"source": str(src), "camera": camera, **{k: v for k, v in vars(chosen).items()}}}
        with SessionWriter(
            out, meta, config=config, compression=compression, jpeg_quality=jpeg_quality, atomic=True
        ) as w:
            stream: Iterable[Any] = reader.messages(connections=wanted)
            if progress is not None:
                stream = progress(stream, n_total)
            for conn, log_t, raw in stream:
                try:
                    msg = reader.deserialize(raw, conn.msgtype)
                    t_ns = codec.stamp_ns(msg.header) if hasattr(msg, "header") else 0
                    t_ns = t_ns or int(log_t)
                    if conn.topic in infos:
                        infos[conn.topic] = codec.intrinsics_from_ros(msg)
                    elif conn.topic == chosen.depth:
                        assert chosen.depth_info is not None
                        k = _fit(infos[chosen.depth_info], msg)
                        frame = DepthFrame(t_ns, codec.depth_mm_from_ros(msg), k, camera, str(msg.header.frame_id))
                        w.write(frame, block=True)
                        counts["depth"] += 1
                    elif conn.topic == chosen.color:
                        assert chosen.color_info is not None
                        image = codec.color_from_ros(msg, conn.msgtype)
                        k = infos[chosen.color_info]
                        w.write(ColorFrame(t_ns, image, k, camera, str(msg.header.frame_id)), block=True)
                        counts["color"] += 1
                    elif conn.topic == "/tf_static":
                        for tf in codec.transforms_from_ros(msg):
                            w.write(Transform(t_ns, tf.parent_frame, tf.child_frame, tf.T_parent_child), block=True)
                            counts["tf"] += 1
                except (MessageError, ValueError, KeyError, AttributeError) as e:
                    raise SessionError(f"{src}: bad {conn.msgtype} message on {conn.topic} ({e})") from None
            if counts["depth"] == 0:
                raise SessionError(f"{src}: depth topic {chosen.depth} holds no messages")
    finally:
        reader.close()
    return ImportReport(out, chosen, counts["depth"], counts["color"], counts["tf"])


def _fit(k: CameraIntrinsics, image: Any) -> CameraIntrinsics:
    """Intrinsics matching the image's size (a CameraInfo of another resolution is an error)."""
    if (int(image.width), int(image.height)) != (k.width, k.height):
        raise MessageError(f"image is {image.width}x{image.height} but its CameraInfo says {k.width}x{k.height}")
    return k
