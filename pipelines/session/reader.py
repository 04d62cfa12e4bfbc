"""Reading a session: streams, typed messages, and time-indexed random access.

    with Session.open("p01.mcap") as s:
        print(s.streams)                              # topic -> StreamInfo
        depth = s.stream("/camera/depth/image_raw")
        frame = depth.sample(t_ns, method="nearest")  # a DepthFrame, via the MCAP indexes
        for msg in s.messages(["/gazewoz/protocol"]):
            ...

Every alignment goes through ``Stream.sample``. Nothing here scans the file to answer a
question the summary or the message indexes can answer.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, Literal

import numpy as np

from pipelines.messages import CameraIntrinsics, ColorFrame, DepthFrame, Message, MessageError, Transform
from pipelines.session import codec
from pipelines.session._mcap import ChannelInfo, McapIn, RawMessage
from pipelines.session.errors import SessionError
from pipelines.session.metadata import SessionMetadata
from pipelines.session.poses import CameraPoses


@dataclass(frozen=True)
class StreamInfo:
    """One topic of a session, from the summary and message indexes."""

    topic: str
    schema_name: str
    message_encoding: str
    count: int
    first_ns: int
    last_ns: int
    decodable: bool
    """Whether gazewoz turns this topic into typed messages (else it is carried, not read)."""

    @property
    def duration_s(self) -> float:
        return (self.last_ns - self.first_ns) / 1e9

    @property
    def rate_hz(self) -> float:
        return (self.count - 1) / self.duration_s if self.count > 1 and self.duration_s > 0 else 0.0


def _decodable(ch: ChannelInfo) -> bool:
    if ch.message_encoding == "json":
        return ch.schema_name in codec.JSON_BY_SCHEMA
    if ch.message_encoding != "cdr":
        return False
    cam = codec.parse_camera_topic(ch.topic)
    if cam is not None:
        leaf = cam[2]
        wanted = {"camera_info": codec.CAMERA_INFO, "image_raw": codec.IMAGE}
        return ch.schema_name == wanted.get(leaf, codec.COMPRESSED_IMAGE)
    return ch.schema_name in (codec.TF_MESSAGE, codec.JOINT_STATE)


class Stream:
    """Time-indexed access to one topic: ``t_ns``, ``sample(t)``, ``[i]``, ``len()``."""

    def __init__(self, session: Session, channel: ChannelInfo) -> None:
        self._s = session
        self.channel = channel
        self.topic = channel.topic
        self._t, self._chunk, self._off = session._mcap.index(channel.id)

    @property
    def t_ns(self) -> np.ndarray:
        """Log times of every message, sorted (int64 ns)."""
        return self._t

    def __len__(self) -> int:
        return len(self._t)

    def __getitem__(self, i: int) -> Any:
        n = len(self._t)
        if not -n <= i < n:
            raise IndexError(f"{self.topic}: index {i} out of range ({n} messages)")
        i %= n
        return self._s._decode_one(self._s._mcap.read_at(int(self._chunk[i]), int(self._off[i])))

    def index_of(self, t_ns: int, method: Literal["nearest", "before"] = "nearest") -> int | None:
        """Index of the message nearest to ``t_ns``, or the last one at or before it (None if none)."""
        n = len(self._t)
        if n == 0:
            return None
        j = int(np.searchsorted(self._t, t_ns, side="right"))  # first index with t > t_ns
        if method == "before":
            return j - 1 if j > 0 else None
        if method != "nearest":
            raise ValueError(f"method must be 'nearest' or 'before', not {method!r}")
        if j == 0:
            return 0
        if j == n:
            return n - 1
        return j if self._t[j] - t_ns < t_ns - self._t[j - 1] else j - 1

    def sample(
        self, t_ns: int, method: Literal["nearest", "before"] = "nearest", tolerance_ns: int | None = None
    ) -> Any:
        """The message at ``t_ns`` by ``method``; None if there is none (within ``tolerance_ns``)."""
        i = self.index_of(t_ns, method)
        if i is None or (tolerance_ns is not None and abs(int(self._t[i]) - t_ns) > tolerance_ns):
            return None
        return self[i]


class Session:
    """A recorded session, opened read-only. Use ``Session.open(path)``."""

    def __init__(self, mcap: McapIn) -> None:
        self._mcap = mcap
        self.path = mcap.path
        self._by_topic = {ch.topic: ch for ch in mcap.channels.values()}
        self._streams: dict[str, Stream] = {}
        self._intrinsics: dict[tuple[str, int], CameraIntrinsics] = {}
        self._infos: dict[bytes, CameraIntrinsics] = {}

    @classmethod
    def open(cls, path: str | Path) -> Session:
        """Open a finished session file; raises SessionError with one line if it can't be read."""
        return cls(McapIn(Path(path)))

    def close(self) -> None:
        self._mcap.close()

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- what is in it ----------------------------------------------------------------------

    @property
    def metadata(self) -> SessionMetadata:
        return SessionMetadata.from_record(self._mcap.metadata.get("session", {}))

    @cached_property
    def session_id(self) -> str:
        """Which recording this is: the unique id its writer gave it, or, for a file recorded before
        gazewoz gave one, ``sha256:`` and 32 hex digits of its content (``McapIn.content_hash``)."""
        return self.metadata.session_id or f"sha256:{self._mcap.content_hash()[:32]}"

    @property
    def legacy_session_id(self) -> str:
        """How sidecars written before sessions had ids named this one (participant@start), which is
        not unique: it only lets such a sidecar be read, with its frames checked."""
        md = self.metadata
        return f"{md.participant_id or Path(self.path).stem}@{md.start_time_ns}"

    @property
    def metadata_records(self) -> dict[str, dict[str, str]]:
        """Every MCAP metadata record by name (``session``, ``recorder``, ``recovery``, ...)."""
        return self._mcap.metadata

    @property
    def config(self) -> dict[str, Any] | None:
        """The resolved configuration the session was recorded with, if stored."""
        data = self._mcap.attachment("config.json")
        if data is None:
            return None
        try:
            return json.loads(data)
        except ValueError:
            raise SessionError(f"{self.path}: config.json attachment is not valid JSON") from None

    @property
    def attachments(self) -> list[str]:
        return self._mcap.attachment_names()

    @property
    def library(self) -> str:
        return self._mcap.library

    @property
    def start_ns(self) -> int:
        return self._mcap.start_ns

    @property
    def end_ns(self) -> int:
        return self._mcap.end_ns

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9

    @property
    def topics(self) -> list[str]:
        return sorted(self._by_topic)

    @property
    def streams(self) -> dict[str, StreamInfo]:
        """Every topic with its type, count, time span and rate."""
        out = {}
        for topic in self.topics:
            ch = self._by_topic[topic]
            t = self._mcap.index(ch.id)[0]
            out[topic] = StreamInfo(
                topic,
                ch.schema_name,
                ch.message_encoding,
                len(t),
                int(t[0]) if len(t) else 0,
                int(t[-1]) if len(t) else 0,
                _decodable(ch),
            )
        return out

    def cameras(self) -> list[str]:
        """Names of the cameras with a depth stream."""
        return sorted(
            p[0] for t in self._by_topic if (p := codec.parse_camera_topic(t)) and p[1:] == ("depth", "image_raw")
        )

    # -- reading ----------------------------------------------------------------------------

    def stream(self, topic: str) -> Stream:
        if topic not in self._by_topic:
            raise SessionError(f"{self.path}: no topic {topic!r} (has {', '.join(self.topics) or 'none'})")
        if topic not in self._streams:
            self._streams[topic] = Stream(self, self._by_topic[topic])
        return self._streams[topic]

    def depth(self, camera: str = "camera") -> Stream:
        return self.stream(codec.depth_topic(camera))

    def color(self, camera: str = "camera") -> Stream:
        for compressed in (True, False):
            topic = codec.color_topic(camera, compressed)
            if topic in self._by_topic:
                return self.stream(topic)
        raise SessionError(f"{self.path}: no colour stream for camera {camera!r}")

    def messages(
        self, topics: Iterable[str] | None = None, start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[Message]:
        """Typed messages in time order, ``start_ns <= t < end_ns``; foreign topics are skipped
        unless asked for by name (then they raise)."""
        if topics is None:
            ids = [ch.id for ch in self._by_topic.values() if _decodable(ch)]
        else:
            ids = [self.stream(t).channel.id for t in topics]
        for raw in self._mcap.iter_messages(ids, start_ns, end_ns):
            decoded = self._decode_one(raw)
            if isinstance(decoded, list):
                yield from decoded
            else:
                yield decoded

    def static_transforms(self) -> list[Transform]:
        """Every transform on ``/tf_static`` (the sensor's mounting), in recording order."""
        if codec.TF_STATIC_TOPIC not in self._by_topic:
            return []
        return [m for m in self.messages([codec.TF_STATIC_TOPIC]) if isinstance(m, Transform)]

    def depth_with_pose(self, camera: str = "camera") -> Iterator[tuple[DepthFrame, Transform | None]]:
        """Every depth frame of a camera with the camera's pose at that time: from ``/tf`` (a
        moving camera) when the recording has it for the frame, else ``/tf_static``, else None
        (``pipelines.session.poses``)."""
        poses = CameraPoses.of(self)
        for frame in self.messages([codec.depth_topic(camera)]):
            assert isinstance(frame, DepthFrame)
            yield frame, poses.at(frame.frame_id, frame.t_ns)

    def intrinsics(self, camera: str, kind: str, t_ns: int) -> CameraIntrinsics:
        """The camera's intrinsics in force at ``t_ns``: the latest CameraInfo at or before it
        (or the first one, for images that arrived before their CameraInfo)."""
        topic = codec.info_topic(camera, kind)
        s = self.stream(topic) if topic in self._by_topic else None
        if s is None or len(s) == 0:
            raise SessionError(f"{self.path}: {kind} images of camera {camera!r} have no CameraInfo on {topic}")
        i = s.index_of(t_ns, "before") or 0
        key = (topic, i)
        if key not in self._intrinsics:
            self._intrinsics[key] = s[i]
        return self._intrinsics[key]

    def _decode_one(self, raw: RawMessage) -> Any:
        ch = raw.channel
        if not _decodable(ch):
            raise SessionError(
                f"{self.path}: topic {ch.topic} ({ch.schema_name or 'no schema'}, {ch.message_encoding}) "
                f"is not a type gazewoz reads"
            )
        try:
            return self._decode(ch, raw)
        except SessionError:
            raise
        except Exception as e:  # a CDR/JSON payload that does not match its schema
            detail = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise SessionError(f"{self.path}: bad {ch.schema_name} message on {ch.topic} ({detail})") from None

    def _decode(self, ch: ChannelInfo, raw: RawMessage) -> Any:
        if ch.message_encoding == "json":
            return codec.decode_json(ch.schema_name, raw.data)
        cam = codec.parse_camera_topic(ch.topic)
        if cam is not None and cam[2] == "camera_info":
            # Recorded with every image and identical but for the stamp: decode each kind once.
            key = raw.data[12:]
            if key not in self._infos:
                self._infos[key] = codec.intrinsics_from_ros(codec.deserialize(raw.data, ch.schema_name))
            return self._infos[key]
        msg = codec.deserialize(raw.data, ch.schema_name)
        if cam is not None:
            camera, kind, _leaf = cam
            t_ns = codec.stamp_ns(msg.header) or raw.log_time_ns
            k = self.intrinsics(camera, kind, raw.log_time_ns)
            if kind == "depth":
                return DepthFrame(t_ns, codec.depth_mm_from_ros(msg), k, camera, str(msg.header.frame_id))
            return ColorFrame(t_ns, codec.color_from_ros(msg, ch.schema_name), k, camera, str(msg.header.frame_id))
        if ch.schema_name == codec.TF_MESSAGE:
            return codec.transforms_from_ros(msg)
        if ch.schema_name == codec.JOINT_STATE:
            return codec.robot_state_from_ros(msg)
        raise MessageError(f"no decoder for {ch.schema_name}")
