"""The live view shows the robot's head as soon as it moves: the simulated head moves in real time
(not once per camera frame), and the console sends its pose alone, between frames, without waiting
for the next frame or for its own refresh."""

from __future__ import annotations

import itertools
import math
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from pipelines.messages import RobotState
from pipelines.session import Session
from pipelines.study.protocol import load_protocol, protocol_cues
from viewer.access import Access
from viewer.scene import start_server, stop_server
from woz.console import Console
from woz.live import LiveConfig, LiveLoop
from woz.perception import TruthPerception
from woz.sources import SensorFrame, SimSource

from .woz_helpers import free_protocol, wait_until


class _CameraStops(SimSource):
    """The simulated world, whose camera gives one frame and then no more (a camera that stopped)."""

    def frames(self, stop: threading.Event) -> Iterator[SensorFrame]:
        for f in super().frames(stop):
            yield f
            break
        stop.wait()


class _Seen(Console):
    """The console, noting every update it makes: (when, frame shown, head pan, head tilt)."""

    seen: list[tuple[int, int, float, float]]

    def _push(self, frame: Any, *rest: Any) -> None:
        super()._push(frame, *rest)
        if frame is not None:
            self.seen.append((time.time_ns(), frame.frame, frame.head_pan_rad, frame.head_tilt_rad))


def test_a_moving_head_is_sent_at_once_between_frames(tmp_path: Path) -> None:
    p = load_protocol(free_protocol(tmp_path))
    src = _CameraStops("box-choice", seed=0, condition="JA", mute=True)
    loop = LiveLoop(LiveConfig(p, protocol_cues(p), "JA", tmp_path / "out"), src, src.robot, TruthPerception())
    server = start_server("127.0.0.1", 0)
    console = _Seen(server, loop, Access("127.0.0.1"), view_hz=2.0)  # its own refresh: every ~0.45 s
    console.seen = []
    loop.start()
    console.start()
    try:
        wait_until(lambda: bool(console.seen), 30, "the first frame")
        pan0, tilt0 = console.seen[-1][2:]
        assert math.hypot(pan0, tilt0) > math.radians(20)  # box-choice: the head starts looking away
        loop.start_protocol()
        cue_id = loop.stop_robot()  # back to rest, (0, 0): ~32° at 150°/s, 0.2 s
        done = lambda: any(t.cue_id == cue_id and t.outcome == "completed" for t in loop.status().timings)  # noqa: E731
        wait_until(done, 10, "the stop")
        time.sleep(0.2)
        cue = next(t for t in loop.status().timings if t.cue_id == cue_id)
    finally:
        console.stop()
        loop.stop()
        stop_server(server)
    assert cue.start_ms is not None
    started_ns = cue.t_press_ns + cue.start_ms * 1e6
    moved = [s for s in console.seen if math.hypot(s[2] - pan0, s[3] - tilt0) > 1e-3]
    assert {s[1] for s in console.seen} == {console.seen[0][1]}  # one frame only: the camera stopped
    # the first moved pose went out well within the console's own refresh period (0.45 s)
    assert moved and moved[0][0] - started_ns < 0.15e9, (moved[0][0] - started_ns) / 1e6
    # and the head moved smoothly, not in one step: many poses on the way, the last one at rest
    assert len({s[2:] for s in moved}) >= 5
    assert math.hypot(*moved[-1][2:]) < 1e-6
    # the recorded joint states follow the head in real time: on the way, ≤ 150°/s between stamps
    assert loop.session_path is not None
    with Session.open(loop.session_path) as s:
        states = [m for m in s.messages(["/joint_states"]) if isinstance(m, RobotState)]
    way = [m for m in states if started_ns - 0.1e9 <= m.t_ns <= started_ns + 0.4e9]
    assert len(way) >= 10  # ~50 Hz
    for a, b in itertools.pairwise(way):
        step = math.hypot(*(x - y for x, y in zip(b.positions_rad, a.positions_rad, strict=True)))
        assert step <= math.radians(150) * (b.t_ns - a.t_ns) / 1e9 * 1.2 + 1e-4
    assert math.hypot(*way[-1].positions_rad) < 1e-6


def test_the_cloud_keeps_its_length_from_frame_to_frame() -> None:
    """viser's client reallocates a cloud's buffers whenever its length changes: the live cloud's
    length only grows, in blocks, and the points beyond a frame's are copies of one of its own."""
    import numpy as np

    from pipelines.session.metadata import SceneLayout
    from viewer.frame import SceneFrame
    from viewer.scene import CLOUD_BLOCK, LiveScene

    server = start_server("127.0.0.1", 0)
    try:
        scene = LiveScene(server.scene, SceneLayout())
        rng = np.random.default_rng(0)
        lengths = []
        b = CLOUD_BLOCK
        for k, n in enumerate((4 * b - 96, 4 * b - 196, 4 * b, 4 * b + 4, 3 * b - 72)):
            pts = rng.normal(size=(n, 3)).astype(np.float32)
            scene.update(SceneFrame(0, k, pts))
            shown = scene.cloud.points
            lengths.append(len(shown))
            sent = pts.astype(shown.dtype)  # (viser keeps them at half precision)
            assert np.array_equal(shown[:n], sent) and np.all(shown[n:] == sent[0])
        assert lengths == [CLOUD_BLOCK * 4] * 3 + [CLOUD_BLOCK * 5] * 2
        scene.update(SceneFrame(0, 9, rng.normal(size=(3 * b, 3)).astype(np.float32)), cloud=False)
        assert len(scene.cloud.points) == CLOUD_BLOCK * 5 and np.array_equal(scene.cloud.points[: 3 * b - 72], sent)
    finally:
        stop_server(server)


def test_the_views_cloud_leaves_out_the_floor_and_keeps_the_person() -> None:
    """The floor is drawn as a grid: its points are left out of the cloud, and nothing above it."""
    import numpy as np

    from viewer.frame import FLOOR_M, view_cloud

    from .synthetic import person_in_view

    depth, T = person_in_view(x_m=2.0)
    everything = view_cloud(depth, T, stride=4, floor_m=-np.inf)
    shown = view_cloud(depth, T, stride=4)
    floor = everything[:, 2] < FLOOR_M
    assert floor.sum() > 0.1 * len(everything)  # the floor is a good part of a room's points
    assert np.array_equal(shown, everything[~floor])
    person = (np.abs(everything[:, 0] - 2.0) < 0.4) & (np.abs(everything[:, 1]) < 0.4) & (everything[:, 2] > 0.1)
    assert person.sum() > 200 and (shown[:, 2] > 1.5).sum() == (everything[:, 2] > 1.5).sum()  # the head and all
