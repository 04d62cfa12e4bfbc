"""Recovery of unfinished or damaged session files into new, finished and indexed ones."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pipelines.session._mcap import Salvage, salvage, write_salvage
from pipelines.session.codec import JOINT_STATES_TOPIC, TF_STATIC_TOPIC, parse_camera_topic, ros_schema
from pipelines.session.errors import SessionError
from pipelines.session.metadata import software_version


@dataclass(frozen=True)
class RecoveryReport:
    out: Path
    messages: int
    first_ns: int
    last_ns: int
    lost_bytes: int
    skipped_chunks: int

    @property
    def duration_s(self) -> float:
        return (self.last_ns - self.first_ns) / 1e9


_CAMERA_TYPES = {
    "camera_info": "sensor_msgs/msg/CameraInfo",
    "image_raw": "sensor_msgs/msg/Image",
    "image_raw/compressed": "sensor_msgs/msg/CompressedImage",
}


def _restore_lost_schemas(s: Salvage) -> None:
    """A schema record lost with a damaged chunk is re-made for the topics whose type the session
    format fixes (camera images and infos, tf, joints), so that their intact messages still read."""
    for ch in s.channels.values():
        if ch.schema_id == 0 or ch.schema_id in s.schemas:
            continue
        cam = parse_camera_topic(ch.topic)
        msgtype = (
            _CAMERA_TYPES.get(cam[2])
            if cam
            else {TF_STATIC_TOPIC: "tf2_msgs/msg/TFMessage", "/tf": "tf2_msgs/msg/TFMessage"}.get(ch.topic)
        )
        if ch.topic == JOINT_STATES_TOPIC:
            msgtype = "sensor_msgs/msg/JointState"
        if msgtype is not None:
            s.schemas[ch.schema_id] = ros_schema(msgtype)  # type: ignore[assignment]


def recover_session(src: str | Path, out: str | Path) -> RecoveryReport:
    """Write every intact message of ``src`` to a new session ``out``; ``src`` is left as it is."""
    src, out = Path(src), Path(out)
    if not src.is_file():
        raise SessionError(f"{src}: no such file")
    if out.exists():
        raise SessionError(f"{out}: already exists; choose another --out")
    if out.resolve() == src.resolve():
        raise SessionError(f"{src}: recovery never overwrites the original; choose another --out")
    try:
        s = salvage(src)
    except OSError as e:
        raise SessionError(f"{src}: cannot read ({e.strerror})") from None
    if not s.channels:
        raise SessionError(f"{src}: nothing to recover (no complete channel or message records)")
    _restore_lost_schemas(s)
    times = [m[2] for m in s.messages]
    written = write_salvage(
        s,
        out,
        library=f"gazewoz {software_version()}",
        extra_metadata={
            "source": str(src),
            "source_bytes": str(s.total_bytes),
            "lost_bytes": str(s.total_bytes - s.good_bytes),
            "skipped_chunks": str(s.skipped_chunks),
            "recovered_messages": str(len(s.messages)),
        },
    )
    return RecoveryReport(
        out, written, min(times, default=0), max(times, default=0), s.total_bytes - s.good_bytes, s.skipped_chunks
    )
