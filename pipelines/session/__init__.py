"""Sessions: one ROS 2 MCAP file per recorded (or simulated, or imported) study session.

This package is the only place in ``pipelines`` that does file I/O; the stages receive
messages, never files.
"""

from pipelines.session.errors import SessionError
from pipelines.session.metadata import SessionMetadata, software_version
from pipelines.session.reader import Session, Stream, StreamInfo
from pipelines.session.writer import RecorderStats, SessionWriter, topic_of

__all__ = [
    "RecorderStats",
    "Session",
    "SessionError",
    "SessionMetadata",
    "SessionWriter",
    "Stream",
    "StreamInfo",
    "software_version",
    "topic_of",
]
