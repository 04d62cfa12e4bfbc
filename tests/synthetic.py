"""Small synthetic sessions with known content, for tests."""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import numpy as np

from pipelines.messages import (
    CameraIntrinsics,
    CodeLabel,
    ColorFrame,
    CueCommand,
    CueEvent,
    DepthFrame,
    HeadYawEstimate,
    PersonDetection,
    ProtocolEvent,
    RobotState,
    Transform,
)
from pipelines.session import SessionMetadata, SessionWriter

T0_NS = 1_765_000_000_000_000_000
SMALL = CameraIntrinsics(width=64, height=48, fx=57.6, fy=57.6, cx=32.0, cy=24.0)


def depth_image(i: int, k: CameraIntrinsics) -> np.ndarray:
    """A frame-dependent depth image (mm): a tilted plane with a hole of no returns."""
    v, u = np.mgrid[0 : k.height, 0 : k.width]
    d = (1500 + 3 * u + 5 * v + 7 * i).astype(np.uint16)
    d[:4, :4] = 0
    return d


def color_image(i: int, k: CameraIntrinsics) -> np.ndarray:
    img = np.zeros((k.height, k.width, 3), np.uint8)
    img[..., 0] = (i * 10) % 256
    img[..., 1] = np.arange(k.width, dtype=np.uint8)[None, :]
    img[..., 2] = 200
    return img


def T_base_camera() -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]  # optical (z ahead, x right, y down) in REP-103
    T[:3, 3] = [0.1, 0.0, 1.3]
    return T


def frame_times(n: int, rate_hz: float = 30.0) -> list[int]:
    return [T0_NS + round(i * 1e9 / rate_hz) for i in range(n)]


def make_session(
    path: Path,
    n_frames: int = 30,
    *,
    k: CameraIntrinsics = SMALL,
    jpeg_quality: int = 0,
    compression: str = "lz4",
    **writer_kw: object,
) -> Path:
    """A session with every message type; frame i has depth_image(i) and color_image(i)."""
    meta = SessionMetadata(
        participant_id="P07",
        protocol="box-choice",
        condition="JA",
        seed=11,
        start_time_ns=T0_NS,
        extra={"site": "lab A"},
    )
    with SessionWriter(
        path,
        meta,
        config={"rate_hz": 30, "camera": {"fx": k.fx}},
        compression=compression,
        jpeg_quality=jpeg_quality,
        **writer_kw,
    ) as w:
        w.write(Transform(T0_NS, "base_link", "camera_depth_optical_frame", T_base_camera()), block=True)
        w.write(ProtocolEvent(T0_NS, "condition", "JA"), block=True)
        for i, t in enumerate(frame_times(n_frames)):
            w.write(DepthFrame(t, depth_image(i, k), k), block=True)
            w.write(ColorFrame(t, color_image(i, k), k), block=True)
            w.write(RobotState(t, ("head_pan", "head_tilt"), (0.01 * i, -0.1)), block=True)
            w.write(PersonDetection(t, 1, 1.2 + 0.01 * i, 0.1, 1.7, 900, 0.9), block=True)
            w.write(HeadYawEstimate(t, 1, 0.02 * i, 0.05, i % 2 == 0, "test"), block=True)
            if i % 10 == 0:
                w.write(ProtocolEvent(t, "stage", f"stage{i // 10}"), block=True)
        w.write(CueCommand(t, "c1", "ja_left", "operator", "when_looking", "left_object"), block=True)
        w.write(CueEvent(t, "c1", "ja_left", "completed", 120_000_000, True), block=True)
        w.write(CodeLabel(t, 33_000_000, "coder_a", "looking", "L"), block=True)
    return path


@functools.cache
def _world() -> Any:
    from pipelines.sim.camera import SensorModel
    from pipelines.sim.people import population
    from pipelines.sim.scenarios import _M, MATERIALS
    from pipelines.sim.world import World, box

    static = [
        box(_M, "floor", (4.0, 0.0, -0.05), (8.0, 8.0, 0.05)),
        box(_M, "wall", (4.55, 0.0, 1.4), (0.05, 3.0, 1.4)),
    ]
    return World(MATERIALS, static, population("test"), SensorModel())


def person_in_view(
    x_m: float = 2.0, pan_deg: float = 0.0, body: int = 0, t_ns: int = T0_NS
) -> tuple[DepthFrame, np.ndarray]:
    """A Kinect-like depth frame of one simulated test person standing ``x_m`` ahead of the robot and
    facing its head camera (θ = 0: Looking), and the camera's pose. ``pan_deg`` turns the robot's head
    away from them: at ±28° their head is cut by the image's side; at x_m = 1.2 a tall person's head
    by the image's top."""
    from pipelines.sim.camera import NoisePool
    from pipelines.sim.people import PersonPose
    from pipelines.sim.world import CameraRig

    rig = CameraRig()
    T = rig.T_base_camera(np.radians(pan_deg), 0.0)
    f = _world().render(rig, T, {body: PersonPose(x_m, 0.0, np.pi)}, NoisePool(np.random.default_rng(body)))
    return DepthFrame(t_ns, f.depth_mm, rig.intrinsics), T


def person_session(path: Path, views: list[tuple[float, float, int]]) -> Path:
    """A session of ``person_in_view`` frames at 30 Hz, one per (x_m, pan_deg, body), with the camera's pose."""
    meta = SessionMetadata(participant_id="P01", protocol="box-choice", start_time_ns=T0_NS)
    with SessionWriter(path, meta, jpeg_quality=0) as w:
        for t, (x_m, pan_deg, body) in zip(frame_times(len(views)), views, strict=True):
            depth, T = person_in_view(x_m, pan_deg, body, t)
            w.write(Transform(t, "base_link", depth.frame_id, T), block=True)
            w.write(depth, block=True)
    return path
