"""A session's colour frames as an MP4 that ELAN and BORIS play, on the codes' clock.

The video has a constant frame rate, the recording's (one over the median frame interval, to
0.001 fps), and starts at the timeline's first frame: video time 0 is time 0 of the ELAN and
BORIS exports (``pipelines.session.interchange``, ``pipelines.session.boris``). Video frame ``k``
covers ``[k, k + 1) / fps`` and shows the last recorded frame at or before the middle of that
slot, so a frame that was dropped in the recording shows the frame before it again (the
time stays aligned; nothing is interpolated) and recording jitter of under half a frame moves
nothing. The video lasts as long as the coded frames do: the last frame's start plus one
median interval.

Encoding is OpenCV's FFmpeg writer with the MPEG-4 Part 2 codec (``mp4v``), the MP4 codec the
opencv-python wheels can write without a GPL encoder; ELAN's default players (Windows Media
Foundation, macOS AVFoundation, VLC) and BORIS (mpv) play it. Frames keep their recorded size
(a frame of another size is scaled to the first one's). The file is written atomically.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipelines.messages import ColorFrame
from pipelines.session import codec
from pipelines.session.atomic import atomic_path
from pipelines.session.errors import SessionError
from pipelines.session.reader import Session

FOURCC = "mp4v"
MIME_TYPE = "video/mp4"


@dataclass(frozen=True)
class VideoInfo:
    """What was written: its file, frame rate, frame count and length, and how many of its frames
    repeat the recorded frame before them (dropped or late frames in the recording)."""

    path: Path
    fps: float
    n_frames: int
    repeated: int
    skipped: int
    """Recorded frames no video frame shows (two frames within one frame slot: recording jitter)."""

    @property
    def duration_s(self) -> float:
        return self.n_frames / self.fps


def colour_topic(s: Session, topic: str) -> str:
    """``topic`` when it is a colour stream of the session, else a one-line ``SessionError``."""
    cam = codec.parse_camera_topic(topic)
    if cam is None or cam[1] != "color" or cam[2] == "camera_info" or topic not in s.topics:
        raise SessionError(f"{s.path}: no colour stream to write as video (the frames coded are {topic})")
    return topic


def video_fps(t_ns: np.ndarray) -> float:
    """The recording's frame rate: one over the median frame interval, to 0.001 fps."""
    if len(t_ns) < 2:
        return 30.0  # one frame: any rate shows it; 30 fps is what the sensor records
    return round(1e9 / float(np.median(np.diff(t_ns))), 3)


def frame_plan(t_ns: np.ndarray, fps: float) -> np.ndarray:
    """For each video frame, the index of the recorded frame it shows (see the module doc)."""
    t = np.asarray(t_ns, np.int64)
    step = 1e9 / fps
    span = float(t[-1] - t[0]) + (float(np.median(np.diff(t))) if len(t) > 1 else step)
    n = max(1, round(span / step))
    middles = (np.arange(n) + 0.5) * step  # ns after the first frame
    return np.clip(np.searchsorted(t - t[0], middles, side="right") - 1, 0, len(t) - 1)


def _bgr(frame: ColorFrame) -> np.ndarray:
    import cv2

    if isinstance(frame.image, bytes):
        img = cv2.imdecode(np.frombuffer(frame.image, np.uint8), cv2.IMREAD_COLOR)
        if img is None:
            raise SessionError(f"colour frame at {frame.t_ns} ns is not a decodable JPEG/PNG")
        return img
    return np.ascontiguousarray(frame.image[:, :, ::-1])


def write_colour_video(
    s: Session, topic: str, t_ns: np.ndarray, path: str | Path, *, progress: bool | None = None
) -> VideoInfo:
    """The frames of colour ``topic`` (their times ``t_ns``, the timeline's) as an MP4 at ``path``;
    ``progress``: a tqdm bar (None: only on a terminal)."""
    path = Path(path)
    colour_topic(s, topic)
    t = np.asarray(t_ns, np.int64)
    if len(t) == 0:
        raise SessionError(f"{s.path}: {topic} has no frames to write as video")
    fps = video_fps(t)
    plan = frame_plan(t, fps)
    with atomic_path(path) as tmp:
        # OpenCV picks the container from the file name: write NAME.mp4, then move it onto the temp path.
        named = tmp.with_name(tmp.name + ".mp4")
        try:
            _encode(s.messages([topic]), plan, named, fps, s.path, topic, progress)
            named.replace(tmp)
        finally:
            named.unlink(missing_ok=True)
    repeated = int(np.count_nonzero(np.diff(plan) == 0))
    return VideoInfo(path, fps, len(plan), repeated, len(t) - len(np.unique(plan)))


def _encode(
    frames: Iterator[Any], plan: np.ndarray, out: Path, fps: float, where: Path, topic: str, progress: bool | None
) -> None:
    import cv2
    from tqdm import tqdm

    writer, size = None, (0, 0)
    shown, image = -1, None
    try:
        for want in tqdm(
            plan.tolist(), unit="frame", desc=f"video {out.name}", disable=None if progress is None else not progress
        ):
            while shown < want:  # decode only the frames that are shown
                frame = next(frames, None)
                if frame is None:
                    raise SessionError(f"{where}: {topic} ends after {shown + 1} frames, before its timeline does")
                shown += 1
                if shown == want:
                    assert isinstance(frame, ColorFrame)
                    image = _bgr(frame)
            assert image is not None
            if writer is None:
                size = (image.shape[1], image.shape[0])
                writer = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*FOURCC), fps, size)
                if not writer.isOpened():
                    raise SessionError(f"{out}: OpenCV cannot write {FOURCC} video here")
            if (image.shape[1], image.shape[0]) != size:
                image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
            writer.write(image)
    finally:
        if writer is not None:
            writer.release()


def video_path_for(out: str | Path) -> Path:
    """Where the video of an export ``out`` goes: beside it, ``NAME.colour.mp4``."""
    out = Path(out)
    stem = out.name.split(".")[0] or out.stem
    return out.with_name(f"{stem}.colour.mp4")


def frame_of(seconds: float, fps: float) -> int:
    """The video frame showing the recorded frame that starts ``seconds`` after the first."""
    return max(0, math.ceil(seconds * fps - 0.5))


__all__ = [
    "FOURCC",
    "MIME_TYPE",
    "VideoInfo",
    "colour_topic",
    "frame_of",
    "frame_plan",
    "video_fps",
    "video_path_for",
    "write_colour_video",
]
