"""Recording a session: a bounded queue in front of a background encoder/writer thread.

``SessionWriter.write`` never blocks a producer (a 30 Hz camera loop, a UI callback): when
the queue is full the message is dropped, counted, reported in the log, recorded on
``/gazewoz/recorder/drops`` and summed up in the ``recorder`` metadata record at close.
Chunks are closed at least every ``chunk_duration_s`` and go to the OS unbuffered, so a
recorder killed with SIGKILL loses at most the chunk it had open.
"""

from __future__ import annotations

import json
import logging
import os
import queue
import threading
import time
import uuid
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from pipelines.messages import (
    CameraIntrinsics,
    ColorFrame,
    DepthFrame,
    DropReport,
    JsonMessage,
    Message,
    RobotState,
    Transform,
)
from pipelines.session import codec
from pipelines.session._mcap import McapOut
from pipelines.session.errors import SessionError
from pipelines.session.metadata import SessionMetadata, software_version

log = logging.getLogger("gazewoz.session")

_STOP = object()


@dataclass(frozen=True)
class RecorderStats:
    """What a recording wrote and dropped, per topic."""

    written: dict[str, int]
    dropped: dict[str, int]
    encode_errors: dict[str, int] = field(default_factory=dict)

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())


def topic_of(msg: Message, jpeg_quality: int = 90) -> str:
    """The topic a message is recorded on by default."""
    if isinstance(msg, DepthFrame):
        return codec.depth_topic(msg.camera)
    if isinstance(msg, ColorFrame):
        return codec.color_topic(msg.camera, compressed=isinstance(msg.image, bytes) or jpeg_quality > 0)
    if isinstance(msg, Transform):
        return codec.TF_STATIC_TOPIC
    if isinstance(msg, RobotState):
        return codec.JOINT_STATES_TOPIC
    if isinstance(msg, JsonMessage):
        return msg.default_topic
    raise TypeError(f"cannot record a {type(msg).__name__}")


class SessionWriter:
    """Writes one session file (ROS 2 MCAP) from any number of producer threads.

    Args:
        path: the ``.mcap`` file to create; an existing file is never overwritten.
        metadata: participant, protocol, condition, seed... (the ``session`` metadata record).
        config: the resolved configuration, stored as the ``config.json`` attachment.
        compression: chunk compression, ``lz4`` (default, fast), ``zstd`` (smaller) or ``none``.
        chunk_duration_s: the longest a chunk stays open (<= 1 s): the most a crash can lose.
        chunk_size_bytes: chunks are also closed when they grow past this size.
        queue_size: messages that may wait for the writer thread before new ones are dropped.
        jpeg_quality: colour frames given as arrays are stored as JPEG of this quality;
            0 stores them as raw rgb8 Images.
        atomic: for offline writers (import, simulation): write under a hidden partial name and
            rename on a successful close, so that a failed run leaves nothing that looks valid.
            Live recordings are not atomic: what a crash leaves is what ``recover`` salvages.
    """

    def __init__(
        self,
        path: str | Path,
        metadata: SessionMetadata | None = None,
        *,
        config: Mapping[str, Any] | None = None,
        compression: str = "lz4",
        chunk_duration_s: float = 0.5,
        chunk_size_bytes: int = 2 << 20,
        queue_size: int = 256,
        jpeg_quality: int = 90,
        atomic: bool = False,
    ) -> None:
        if not 0 < chunk_duration_s <= 1.0:
            raise ValueError("chunk_duration_s must be in (0, 1]")
        if not 0 <= jpeg_quality <= 100:
            raise ValueError("jpeg_quality must be in [0, 100]")
        self.path = Path(path)
        self._file = self.path.with_name(f".{self.path.name}.partial") if atomic else self.path
        if atomic:
            if self.path.exists():
                raise SessionError(f"{self.path}: already exists; recordings are never overwritten")
            self._file.unlink(missing_ok=True)  # a leftover of an earlier failed run
        self.metadata = metadata or SessionMetadata()
        if not self.metadata.session_id:  # every recording is one session of its own
            self.metadata = replace(self.metadata, session_id=uuid.uuid4().hex)
        self._jpeg_quality = jpeg_quality
        self._chunk_s = chunk_duration_s
        try:
            self._out = McapOut(
                self._file,
                compression=compression,
                chunk_size_bytes=chunk_size_bytes,
                library=f"gazewoz {software_version()}",
            )
        except FileExistsError:
            raise SessionError(f"{self.path}: already exists; recordings are never overwritten") from None
        except OSError as e:
            raise SessionError(f"{self.path}: cannot create ({e.strerror})") from None
        # Metadata and configuration go first, outside chunks, so they survive a crash.
        self._out.metadata("session", self.metadata.to_record())
        if config is not None:
            text = json.dumps(dict(config), indent=2, sort_keys=True, default=str)
            self._out.attachment("config.json", "application/json", text.encode(), self.metadata.start_time_ns)
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=queue_size)
        self._lock = threading.Lock()
        self._dropped: Counter[str] = Counter()
        self._dropped_reported: Counter[str] = Counter()
        self._last_dropped_ns: dict[str, int] = {}
        self._written: Counter[str] = Counter()
        self._encode_errors: Counter[str] = Counter()
        self._error: BaseException | None = None
        self._closed = False
        self._stats: RecorderStats | None = None
        self._thread = threading.Thread(target=self._run, name=f"session-writer:{self.path.name}", daemon=True)
        self._thread.start()

    # -- producer side ----------------------------------------------------------------------

    def write(self, msg: Message, topic: str | None = None, *, block: bool = False) -> bool:
        """Queue a message for recording; returns False (and counts it) if it had to be dropped.

        Live producers never block; offline ones (import, simulation) pass ``block=True`` and
        wait for room instead, so nothing is dropped."""
        if self._closed:
            raise SessionError(f"{self.path}: recording already closed")
        if self._error is not None:
            raise SessionError(f"{self.path}: recording stopped: {self._error}")
        topic = topic or topic_of(msg, self._jpeg_quality)
        try:
            while block:  # wait for room, but not on a writer thread that has died
                try:
                    self._queue.put((msg, topic), timeout=0.5)
                    return True
                except queue.Full:
                    if self._error is not None:
                        raise SessionError(f"{self.path}: recording stopped: {self._error}") from None
            self._queue.put_nowait((msg, topic))
            return True
        except queue.Full:
            with self._lock:
                self._dropped[topic] += 1
                self._last_dropped_ns[topic] = int(msg.t_ns)  # reports stay on the session's clock
                first = self._dropped[topic] == 1
            if first:
                log.warning("%s: recorder falling behind, dropping messages on %s", self.path.name, topic)
            return False

    @property
    def dropped(self) -> dict[str, int]:
        with self._lock:
            return dict(self._dropped)

    def close(self) -> RecorderStats:
        """Write everything queued, the drop summary and the index; returns the stats."""
        if self._stats is not None:
            return self._stats
        self._closed = True
        self._queue.put(_STOP)
        self._thread.join()
        if self._error is not None:
            self._out.abandon()
            raise SessionError(f"{self.path}: recording failed: {self._error}")
        with self._lock:
            stats = RecorderStats(dict(self._written), dict(self._dropped), dict(self._encode_errors))
        self._out.metadata(
            "recorder",
            {
                "written_total": str(sum(stats.written.values())),
                "dropped_total": str(stats.dropped_total),
                "dropped_by_topic": json.dumps(stats.dropped, sort_keys=True),
                "encode_errors": json.dumps(stats.encode_errors, sort_keys=True),
            },
        )
        self._out.finish()
        if self._file != self.path:
            os.replace(self._file, self.path)
        if stats.dropped_total:
            log.warning("%s: %d messages dropped: %s", self.path.name, stats.dropped_total, stats.dropped)
        self._stats = stats
        return stats

    def abort(self) -> None:
        """Stop without finishing: an atomic writer leaves nothing behind, a live one what it wrote."""
        if self._stats is not None:
            return
        self._closed = True
        self._queue.put(_STOP)
        self._thread.join()
        self._out.abandon()
        if self._file != self.path:
            self._file.unlink(missing_ok=True)
        self._stats = RecorderStats(dict(self._written), dict(self._dropped), dict(self._encode_errors))

    def __enter__(self) -> SessionWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        # A live recording is finished even when its producer fails: nothing recorded is lost.
        if exc_type is not None and self._file != self.path:
            self.abort()
        else:
            self.close()

    # -- writer thread ----------------------------------------------------------------------

    def _run(self) -> None:
        cap_ns = self._chunk_s * 1e9
        opened: float | None = None  # wall time the open chunk got its first message
        lo = hi = 0  # log-time span of the open chunk

        def handle(msg: Message, topic: str) -> None:
            nonlocal opened, lo, hi
            t = int(msg.t_ns)
            if opened is not None and max(hi, t) - min(lo, t) >= cap_ns:
                self._out.flush_chunk()
                opened = None
            if opened is None:
                opened, lo, hi = time.monotonic(), t, t
            lo, hi = min(lo, t), max(hi, t)
            self._add(msg, topic)

        try:
            while True:
                try:
                    item = self._queue.get(timeout=self._chunk_s / 4)
                except queue.Empty:
                    item = None
                if item is _STOP:
                    break
                if item is not None:
                    handle(*item)
                for report in self._drop_reports():
                    handle(report, DropReport.default_topic)
                if opened is not None and time.monotonic() - opened >= self._chunk_s:
                    self._out.flush_chunk()
                    opened = None
            for report in self._drop_reports():
                handle(report, DropReport.default_topic)
        except BaseException as e:  # disk full, I/O error: surfaced to the producer on its next write
            self._error = e

    def _drop_reports(self) -> list[DropReport]:
        with self._lock:
            new = {t: n - self._dropped_reported[t] for t, n in self._dropped.items() if n > self._dropped_reported[t]}
            self._dropped_reported.update(new)
            return [DropReport(self._last_dropped_ns[t], t, n, self._dropped[t]) for t, n in new.items()]

    def _add(self, msg: Message, topic: str) -> None:
        try:
            schema, data = self._encode(msg, topic)
        except Exception as e:  # a bad message must not end the recording
            with self._lock:
                self._encode_errors[topic] += 1
            log.error("%s: cannot encode a %s for %s: %s", self.path.name, type(msg).__name__, topic, e)
            return
        self._put(topic, schema, int(msg.t_ns), data)

    def _put(self, topic: str, schema: codec.Schema, t_ns: int, data: bytes) -> None:
        cid = self._out.channel(
            topic,
            message_encoding=schema.message_encoding,
            schema_name=schema.name,
            schema_encoding=schema.encoding,
            schema_data=schema.data,
            metadata=dict(schema.channel_metadata),
        )
        self._out.message(cid, t_ns, data, t_ns, self._written[topic])
        self._written[topic] += 1

    def _camera_info(self, camera: str, kind: str, k: CameraIntrinsics, t_ns: int, frame_id: str) -> None:
        # With every image, as ROS camera drivers do: whatever part of a file survives a crash
        # keeps the intrinsics of its images. The encoding is cached; only the stamp changes.
        topic = codec.info_topic(camera, kind)
        self._put(topic, codec.ros_schema(codec.CAMERA_INFO), t_ns, codec.encode_camera_info(k, t_ns, frame_id))

    def _encode(self, msg: Message, topic: str) -> tuple[codec.Schema, bytes]:
        if isinstance(msg, DepthFrame):
            self._camera_info(msg.camera, "depth", msg.intrinsics, msg.t_ns, msg.frame_id)
            return codec.ros_schema(codec.IMAGE), codec.encode_depth(msg)
        if isinstance(msg, ColorFrame):
            self._camera_info(msg.camera, "color", msg.intrinsics, msg.t_ns, msg.frame_id)
            msgtype, data = codec.encode_color(msg, self._jpeg_quality)
            return codec.ros_schema(msgtype), data
        if isinstance(msg, Transform):
            return codec.ros_schema(codec.TF_MESSAGE), codec.encode_transform(msg)
        if isinstance(msg, RobotState):
            return codec.ros_schema(codec.JOINT_STATE), codec.encode_joint_state(msg)
        if isinstance(msg, JsonMessage):
            return codec.json_message_schema(type(msg)), codec.encode_json(msg)
        raise TypeError(f"cannot record a {type(msg).__name__}")
