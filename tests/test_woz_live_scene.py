"""What a console recording says of its scene: the objects and robot the console knew (a simulated
scenario's, a replayed session's), written at record time, so that the viewers read them from the
session; a camera in a room the console does not know writes none."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path

from pipelines.session import Session
from pipelines.study.protocol import load_protocol, protocol_cues
from woz.live import LiveConfig, LiveLoop
from woz.perception import TruthPerception
from woz.robot import SimulatedRobot
from woz.sources import ReplaySource, SensorFrame, Source

from .woz_helpers import free_protocol, live_loop, wait_until


def test_a_console_recording_holds_the_scene_it_was_recorded_in(tmp_path: Path) -> None:
    with live_loop(tmp_path, free_protocol(tmp_path)) as loop:
        wait_until(lambda: loop.status().sensor_hz > 0, 15, "sensor frames")
        layout = loop.layout
        path = loop.session_path
    assert layout.objects  # box-choice: the two boxes
    with Session.open(path) as s:
        assert s.metadata.landmarks == layout
    replayed = ReplaySource(path)
    assert replayed.layout == layout  # read back from the session (not rebuilt from a scenario)
    replayed.close()


class _UnknownRoom(Source):
    """A camera the console knows nothing of the room of (no frames needed)."""

    def frames(self, stop: threading.Event) -> Iterator[SensorFrame]:
        stop.wait()
        yield from ()


def test_a_camera_in_an_unknown_room_records_no_scene(tmp_path: Path) -> None:
    p = load_protocol(free_protocol(tmp_path))
    loop = LiveLoop(
        LiveConfig(p, protocol_cues(p), "JA", tmp_path / "out"),
        _UnknownRoom(),
        SimulatedRobot(mute=True),
        TruthPerception(),
    )
    loop.start()
    loop.stop()
    assert loop.session_path is not None
    with Session.open(loop.session_path) as s:
        assert s.metadata.landmarks is None
        assert "landmarks" not in s.metadata.extra
