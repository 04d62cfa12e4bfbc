"""The camera pose at a frame, looked up one way (``pipelines.session.poses``): by the batch reader,
the console's replay and the coding workstation alike."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest

from pipelines.messages import Transform
from pipelines.session import Session
from pipelines.session.poses import CameraPoses


def _tf(t_ns: int, child: str, x: float) -> Transform:
    T = np.eye(4)
    T[0, 3] = x
    return Transform(t_ns, "base_link", child, T)


def test_a_frames_pose_is_the_latest_at_or_before_it_else_its_mounting() -> None:
    static = [_tf(0, "cam_a", -1.0), _tf(0, "cam_b", -2.0)]
    moving = [_tf(10, "cam_a", 1.0), _tf(20, "cam_a", 2.0), _tf(20, "cam_a", 2.5), _tf(15, "cam_c", 3.0)]
    poses = CameraPoses(static, moving)
    x = {t: poses.at("cam_a", t).T_parent_child[0, 3] for t in (5, 10, 19, 20, 99)}  # type: ignore[union-attr]
    assert x == {5: 1.0, 10: 1.0, 19: 1.0, 20: 2.5, 99: 2.5}  # before the first: the first; a tie: the last
    assert poses.at("cam_b", 50).T_parent_child[0, 3] == -2.0  # type: ignore[union-attr]  # mounted only
    assert poses.at("cam_c", 0).T_parent_child[0, 3] == 3.0  # type: ignore[union-attr]
    assert poses.at("nowhere", 50) is None
    streamed = CameraPoses(static)
    for m in sorted(moving, key=lambda m: m.t_ns):
        streamed.add(m)
    assert all(streamed.at("cam_a", t) is poses.at("cam_a", t) for t in (5, 10, 19, 20, 99))


@pytest.fixture(scope="module")
def moving_head(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from pipelines.sim.run import SimConfig, record

    path = tmp_path_factory.mktemp("poses") / "bc.mcap"
    record(SimConfig("box-choice", seconds=6.0, seed=3, rate_hz=10.0, condition="JA"), path)  # the head turns at ~3 s
    return path


def test_the_replay_and_the_workstation_see_the_poses_the_reader_sees(moving_head: Path) -> None:
    from coding.workstation import Workstation
    from pipelines.annotation.codes import load_scheme
    from woz.sources import ReplaySource

    with Session.open(moving_head) as s:
        read = [(d.t_ns, None if p is None else p.T_parent_child) for d, p in s.depth_with_pose("camera")]
    assert len({p.tobytes() for _t, p in read if p is not None}) > 1  # the camera moved
    src = ReplaySource(moving_head, speed=100.0)
    try:
        replayed = [f.T_base_optical for f in src.frames(threading.Event())]
    finally:
        src.close()
    assert len(replayed) == len(read)
    assert all(np.array_equal(a, b) for a, (_t, b) in zip(replayed, read, strict=True))
    ws = Workstation(moving_head, "c1", load_scheme())
    try:
        for f, (t, T) in enumerate(read):
            depth = ws.session.depth("camera").sample(t, "nearest")
            assert np.array_equal(ws._pose(depth), T), f
    finally:
        ws.close()
