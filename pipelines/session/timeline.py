"""What a recorded session says about each frame to be coded: time, stage, condition, choices, cues.

The frames coded are the colour images of the session's camera (the depth images where there is
no colour). Everything alongside a frame comes from the recording, never typed in: the stage
entered last (``/gazewoz/protocol``), the condition, the choices recorded so far, the cues started
(``/gazewoz/cue/event``) and the robot's head pan and tilt (``/joint_states``, sampled when a frame
is shown). Opening reads only the message indexes and the few protocol and cue messages, so an
hour of frames opens in well under a second.

JA cues (the thesis ch.6 window mode) are the cues whose name starts with ``ja_``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipelines.messages import CueEvent, ProtocolEvent, RobotState
from pipelines.session import codec
from pipelines.session.errors import SessionError
from pipelines.session.reader import Session
from pipelines.session.sidecar import SessionRef

WINDOW_S = 1.5  # thesis §6.2.7: the 1.5 s before each JA cue decide Looking / Not Looking


@dataclass(frozen=True)
class CueMark:
    t_ns: int
    frame: int
    cue: str
    cue_id: str

    @property
    def is_ja(self) -> bool:
        return self.cue.startswith("ja_")


@dataclass(frozen=True)
class Timeline:
    ref: SessionRef
    camera: str
    t_ns: np.ndarray
    """Time of every frame (int64 ns, sorted)."""
    stage_of_frame: np.ndarray
    """Index into ``stages`` per frame (-1 before the first stage)."""
    stages: tuple[str, ...]
    condition: str
    choices: tuple[tuple[int, str], ...]
    """(frame, "choice1=left") in recording order."""
    cues: tuple[CueMark, ...]

    @property
    def n_frames(self) -> int:
        return len(self.t_ns)

    def stage(self, frame: int) -> str:
        k = int(self.stage_of_frame[frame])
        return self.stages[k] if k >= 0 else ""

    def stage_labels(self) -> np.ndarray:
        """Stage name per frame (object array; "" before the first stage), for per-stage statistics."""
        return np.array([*self.stages, ""], dtype=object)[self.stage_of_frame]

    def choices_at(self, frame: int) -> str:
        return ", ".join(v for f, v in self.choices if f <= frame)

    def next_stage(self, frame: int, direction: int = 1) -> int | None:
        starts = np.flatnonzero(np.diff(self.stage_of_frame, prepend=-2) != 0)
        return next_mark(starts, frame, direction)

    def next_cue(self, frame: int, direction: int = 1) -> int | None:
        return next_mark(np.array(sorted({c.frame for c in self.cues}), np.int64), frame, direction)

    def window(self, cue: CueMark, seconds: float = WINDOW_S) -> tuple[int, int]:
        """The frames of the ``seconds`` before a cue (first, last), at least the cue's own frame."""
        first = int(np.searchsorted(self.t_ns, cue.t_ns - int(seconds * 1e9), side="left"))
        last = max(first, int(np.searchsorted(self.t_ns, cue.t_ns, side="left")) - 1)
        return first, min(last, self.n_frames - 1)

    @property
    def ja_cues(self) -> tuple[CueMark, ...]:
        return tuple(c for c in self.cues if c.is_ja)


def next_mark(marks: np.ndarray, frame: int, direction: int) -> int | None:
    """The first of the sorted ``marks`` after ``frame`` (direction > 0) or the last before it."""
    if direction > 0:
        later = marks[marks > frame]
        return int(later[0]) if len(later) else None
    earlier = marks[marks < frame]
    return int(earlier[-1]) if len(earlier) else None


def frame_stream_topic(s: Session, camera: str) -> str:
    for compressed in (True, False):
        topic = codec.color_topic(camera, compressed)
        if topic in s.topics and len(s.stream(topic)):
            return topic
    return codec.depth_topic(camera)


def open_timeline(s: Session, camera: str | None = None) -> Timeline:
    cameras = s.cameras()
    if not cameras:
        raise SessionError(f"{s.path}: no camera stream to code")
    camera = camera or cameras[0]
    if camera not in cameras:
        raise SessionError(f"{s.path}: no camera {camera!r} (has {', '.join(cameras)})")
    topic = frame_stream_topic(s, camera)
    t = np.asarray(s.stream(topic).t_ns, np.int64)
    if len(t) == 0:
        raise SessionError(f"{s.path}: {topic} has no frames to code")
    md = s.metadata
    condition = md.condition
    stages: list[str] = []
    stage_starts: list[tuple[int, int]] = []
    choices = []
    if "/gazewoz/protocol" in s.topics:
        for m in s.messages(["/gazewoz/protocol"]):
            if not isinstance(m, ProtocolEvent):
                continue
            frame = int(np.searchsorted(t, m.t_ns, side="left"))
            if m.kind == "stage":
                if m.value not in stages:
                    stages.append(m.value)
                stage_starts.append((frame, stages.index(m.value)))
            elif m.kind == "condition":
                condition = m.value
            elif m.kind == "choice":
                choices.append((frame, f"{m.value}={m.detail}" if m.detail else m.value))
    stage_of_frame = np.full(len(t), -1, np.int16)
    for frame, k in stage_starts:
        stage_of_frame[frame:] = k
    cues = []
    if "/gazewoz/cue/event" in s.topics:
        for m in s.messages(["/gazewoz/cue/event"]):
            if isinstance(m, CueEvent) and m.phase == "started":
                frame = min(int(np.searchsorted(t, m.t_ns, side="left")), len(t) - 1)
                cues.append(CueMark(m.t_ns, frame, m.cue, m.cue_id))
    ref = SessionRef(Path(s.path).name, s.session_id, topic, len(t), int(t[0]), int(t[-1]), (s.legacy_session_id,))
    return Timeline(ref, camera, t, stage_of_frame, tuple(stages), condition, tuple(choices), tuple(cues))


def robot_look(s: Session, t_ns: int) -> tuple[float, float] | None:
    """The robot head's (pan, tilt) in radians at ``t_ns`` (None: no joint states)."""
    if "/joint_states" not in s.topics:
        return None
    m = s.stream("/joint_states").sample(t_ns, "before")
    if not isinstance(m, RobotState):
        return None
    try:
        return m.position_rad("head_pan"), m.position_rad("head_tilt")
    except ValueError:
        return None
