"""A small session to code: 90 frames at 30 Hz with stages, a choice, a JA cue and the robot's head."""

from __future__ import annotations

from pathlib import Path

from pipelines.messages import ColorFrame, CueCommand, CueEvent, DepthFrame, ProtocolEvent, RobotState, Transform
from pipelines.session import SessionMetadata, SessionWriter

from .synthetic import SMALL, T0_NS, T_base_camera, color_image, depth_image, frame_times

N_FRAMES = 90
STAGES = {0: "stage1", 30: "choice1", 60: "ja"}
JA_FRAME = 75  # the JA cue starts here: its window is the 45 frames (1.5 s) before


def coding_session(path: Path, n_frames: int = N_FRAMES, condition: str = "JA") -> Path:
    meta = SessionMetadata(participant_id="P03", protocol="ch6-box-choice", condition=condition, start_time_ns=T0_NS)
    with SessionWriter(path, meta) as w:
        w.write(Transform(T0_NS, "base_link", "camera_depth_optical_frame", T_base_camera()), block=True)
        w.write(ProtocolEvent(T0_NS, "condition", condition), block=True)
        for i, t in enumerate(frame_times(n_frames)):
            w.write(DepthFrame(t, depth_image(i, SMALL), SMALL), block=True)
            w.write(ColorFrame(t, color_image(i, SMALL), SMALL), block=True)
            pan = 0.5 if JA_FRAME <= i < JA_FRAME + 10 else 0.0  # the JA glance to the robot's left
            w.write(RobotState(t, ("head_pan", "head_tilt"), (pan, 0.0)), block=True)
            if i in STAGES:
                w.write(ProtocolEvent(t, "stage", STAGES[i]), block=True)
            if i == 50:
                w.write(ProtocolEvent(t, "choice", "choice1=left_object"), block=True)
            if i == JA_FRAME:
                w.write(CueCommand(t, "c1", "ja_left", "operator", target="left_object"), block=True)
                w.write(CueEvent(t, "c1", "ja_left", "started", 1_000_000, True), block=True)
    return path


def damage_chunk(path: Path, k: int) -> tuple[int, int]:
    """Overwrite bytes in the middle of the session's ``k``-th chunk (in time order), as a disk
    error would; the file still opens. Returns the frames (first, last) of that chunk."""
    from mcap.reader import make_reader

    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    ci = sorted(summary.chunk_indexes, key=lambda c: c.message_start_time)[k]
    data = bytearray(path.read_bytes())
    middle = ci.chunk_start_offset + ci.chunk_length // 2
    data[middle : middle + 64] = bytes(64)
    path.write_bytes(data)
    times = frame_times(N_FRAMES)
    inside = [i for i, t in enumerate(times) if ci.message_start_time <= t <= ci.message_end_time]
    return inside[0], inside[-1]
