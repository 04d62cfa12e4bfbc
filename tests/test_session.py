"""Write -> read round trips of every message type, indexes, chunking and drop accounting."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from pipelines.messages import (
    CameraIntrinsics,
    ColorFrame,
    CueEvent,
    DepthFrame,
    DropReport,
    HeadYawEstimate,
    ProtocolEvent,
    RobotState,
    Transform,
)
from pipelines.session import Session, SessionError, SessionMetadata, SessionWriter

from .synthetic import SMALL, T0_NS, T_base_camera, color_image, depth_image, frame_times, make_session


@pytest.fixture(scope="module")
def session_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_session(tmp_path_factory.mktemp("s") / "s.mcap", n_frames=30)


@pytest.mark.parametrize("compression", ["lz4", "zstd", "none"])
def test_round_trip_every_message_type(tmp_path: Path, compression: str) -> None:
    p = make_session(tmp_path / "s.mcap", n_frames=12, compression=compression)
    times = frame_times(12)
    with Session.open(p) as s:
        depth = [m for m in s.messages(["/camera/depth/image_raw"])]
        assert [f.t_ns for f in depth] == times
        for i, f in enumerate(depth):
            assert isinstance(f, DepthFrame) and f.intrinsics == SMALL
            np.testing.assert_array_equal(f.depth_mm, depth_image(i, SMALL))
        color = list(s.messages(["/camera/color/image_raw"]))
        for i, c in enumerate(color):
            assert isinstance(c, ColorFrame)
            np.testing.assert_array_equal(c.rgb, color_image(i, SMALL))
        (tf,) = s.static_transforms()
        np.testing.assert_allclose(tf.T_parent_child, T_base_camera(), atol=1e-12)
        robot = list(s.messages(["/joint_states"]))
        assert robot[3] == RobotState(times[3], ("head_pan", "head_tilt"), (0.03, -0.1))
        yaw = list(s.messages(["/gazewoz/head_yaw"]))
        assert yaw[5] == HeadYawEstimate(times[5], 1, 0.1, 0.05, False, "test")
        events = list(s.messages(["/gazewoz/protocol"]))
        assert [(e.kind, e.value) for e in events] == [("condition", "JA"), ("stage", "stage0"), ("stage", "stage1")]
        (cue,) = s.messages(["/gazewoz/cue/event"])
        assert cue == CueEvent(times[-1], "c1", "ja_left", "completed", 120_000_000, True)


def test_messages_come_in_time_order_and_respect_ranges(session_file: Path) -> None:
    with Session.open(session_file) as s:
        t = [m.t_ns for m in s.messages() if hasattr(m, "t_ns")]
        assert t == sorted(t)
        times = frame_times(30)
        sub = list(s.messages(["/camera/depth/image_raw"], start_ns=times[5], end_ns=times[9]))
        assert [f.t_ns for f in sub] == times[5:9]


def test_metadata_config_and_summary(session_file: Path) -> None:
    with Session.open(session_file) as s:
        m = s.metadata
        assert (m.participant_id, m.protocol, m.condition, m.seed, m.start_time_ns) == (
            "P07",
            "box-choice",
            "JA",
            11,
            T0_NS,
        )
        assert m.extra == {"site": "lab A"}
        assert s.config == {"rate_hz": 30, "camera": {"fx": SMALL.fx}}
        assert s.metadata_records["recorder"]["dropped_total"] == "0"
        info = s.streams
        assert info["/camera/depth/image_raw"].count == 30
        assert info["/camera/depth/image_raw"].rate_hz == pytest.approx(30.0, rel=1e-6)
        assert info["/camera/depth/camera_info"].count == 30  # with every image, as ROS drivers do
        assert s.cameras() == ["camera"]
        assert s.duration_s == pytest.approx(29 / 30, abs=1e-6)


@settings(max_examples=60, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(offset_ns=st.integers(-2_000_000_000, 3_000_000_000))
@example(offset_ns=1)  # 1 ns after a frame: inside a 1 ns tolerance
def test_sample_matches_brute_force(session_file: Path, offset_ns: int) -> None:
    times = np.array(frame_times(30))
    t = T0_NS + offset_ns
    with Session.open(session_file) as s:
        depth = s.depth()
        f = depth.sample(t, "nearest")
        assert f.t_ns == times[np.argmin(np.abs(times - t))]
        before = depth.sample(t, "before")
        older = times[times <= t]
        assert (before is None) if len(older) == 0 else (before.t_ns == older[-1])
        within = depth.sample(t, tolerance_ns=1)
        assert (within is not None) == bool(np.abs(times - t).min() <= 1)


def test_frame_index_access(session_file: Path) -> None:
    with Session.open(session_file) as s:
        depth = s.depth()
        assert len(depth) == 30
        np.testing.assert_array_equal(depth[17].depth_mm, depth_image(17, SMALL))
        np.testing.assert_array_equal(depth[-1].depth_mm, depth_image(29, SMALL))
        with pytest.raises(IndexError):
            depth[30]
        np.testing.assert_array_equal(depth.t_ns, frame_times(30))


def test_chunks_are_capped_in_duration(tmp_path: Path) -> None:
    p = make_session(tmp_path / "s.mcap", n_frames=120, chunk_duration_s=0.25, chunk_size_bytes=1 << 30)
    with open(p, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) >= 15  # 4 s of frames in <= 0.25 s chunks
    assert max(c.message_end_time - c.message_start_time for c in chunks) <= 0.25e9


def test_drops_are_counted_recorded_and_reported(tmp_path: Path) -> None:
    k = CameraIntrinsics.kinect_v1()
    big = np.full((480, 640), 2000, np.uint16)
    accepted = 0
    n = 400
    with SessionWriter(tmp_path / "d.mcap", queue_size=2, compression="zstd") as w:
        for t in frame_times(n):
            accepted += w.write(DepthFrame(t, big, k))  # a burst far faster than zstd can keep up
        dropped_live = w.dropped
    stats = w.close()
    assert stats.dropped_total > 0 and stats.dropped == dropped_live
    assert accepted + stats.dropped_total == n
    with Session.open(tmp_path / "d.mcap") as s:
        assert s.streams["/camera/depth/image_raw"].count == accepted
        reports = [m for m in s.messages(["/gazewoz/recorder/drops"])]
        assert all(isinstance(r, DropReport) for r in reports)
        assert sum(r.dropped for r in reports) == stats.dropped_total
        assert json.loads(s.metadata_records["recorder"]["dropped_by_topic"]) == stats.dropped


def test_writer_never_overwrites_and_rejects_bad_settings(tmp_path: Path) -> None:
    p = make_session(tmp_path / "s.mcap", n_frames=2)
    with pytest.raises(SessionError, match="already exists"):
        SessionWriter(p)
    with pytest.raises(ValueError):
        SessionWriter(tmp_path / "x.mcap", chunk_duration_s=2.0)
    with pytest.raises(SessionError, match="compression"):
        SessionWriter(tmp_path / "y.mcap", compression="gzip")


def test_writer_rejects_unknown_messages_at_the_call(tmp_path: Path) -> None:
    with SessionWriter(tmp_path / "s.mcap") as w, pytest.raises(TypeError):
        w.write("not a message")  # type: ignore[arg-type]


def test_many_producer_threads(tmp_path: Path) -> None:
    import threading

    def produce(k: int) -> None:
        for i in range(200):
            w.write(ProtocolEvent(T0_NS + i, "note", f"{k}:{i}"), block=True)

    with SessionWriter(tmp_path / "s.mcap", SessionMetadata()) as w:
        threads = [threading.Thread(target=produce, args=(k,)) for k in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    with Session.open(tmp_path / "s.mcap") as s:
        values = {m.value for m in s.messages(["/gazewoz/protocol"])}
    assert values == {f"{k}:{i}" for k in range(4) for i in range(200)}


def test_dynamic_intrinsics_follow_the_frames(tmp_path: Path) -> None:
    k2 = CameraIntrinsics(width=64, height=48, fx=60.0, fy=60.0, cx=31.0, cy=23.0)
    times = frame_times(4)
    with SessionWriter(tmp_path / "s.mcap") as w:
        for i, t in enumerate(times):
            w.write(DepthFrame(t, depth_image(i, SMALL), SMALL if i < 2 else k2), block=True)
    with Session.open(tmp_path / "s.mcap") as s:
        assert [f.intrinsics for f in s.messages(["/camera/depth/image_raw"])] == [SMALL, SMALL, k2, k2]
        assert s.streams["/camera/depth/camera_info"].count == 4


def test_transform_topic_override(tmp_path: Path) -> None:
    with SessionWriter(tmp_path / "s.mcap") as w:
        w.write(Transform(T0_NS, "odom", "base_link", np.eye(4)), topic="/tf")
    with Session.open(tmp_path / "s.mcap") as s:
        assert s.topics == ["/tf"] and s.static_transforms() == []


def test_atomic_writer_leaves_nothing_on_failure_and_live_keeps_everything(tmp_path: Path) -> None:
    for atomic in (True, False):
        p = tmp_path / f"{atomic}.mcap"
        with pytest.raises(RuntimeError), SessionWriter(p, atomic=atomic) as w:
            w.write(ProtocolEvent(T0_NS, "note", "before the failure"), block=True)
            if atomic:
                assert not p.exists() and (tmp_path / f".{p.name}.partial").exists()
            raise RuntimeError("producer failed")
        if atomic:
            assert list(tmp_path.iterdir()) == []
        else:
            with Session.open(p) as s:  # a live recording is finished, nothing recorded is lost
                assert [m.value for m in s.messages()] == ["before the failure"]


def test_one_session_read_from_many_threads_at_once(tmp_path: Path) -> None:
    """The coding page, its Rerun replay and its 3D view read one Session at once: no thread may
    see another's file position, so a good file is never reported damaged (and every read is right)."""
    import threading

    p = make_session(tmp_path / "s.mcap", n_frames=60, chunk_duration_s=0.05, chunk_size_bytes=64 << 10)
    times = frame_times(60)
    with Session.open(p) as truth:
        assert len(truth._mcap._chunks) > 10  # many chunks, more than the cache holds
    errors: list[str] = []
    wrong: list[str] = []
    with Session.open(p) as s:
        depth, color = s.depth(), s.color()

        def hammer(k: int) -> None:
            rng = np.random.default_rng(k)
            try:
                for n in range(60):
                    i = int(rng.integers(0, 60))
                    what = (n + k) % 5
                    if what == 0:
                        f = depth.sample(times[i])
                        if not np.array_equal(f.depth_mm, depth_image(i, SMALL)):
                            wrong.append(f"depth {i}")
                    elif what == 1:
                        c = color[i]
                        if not np.array_equal(c.rgb, color_image(i, SMALL)):
                            wrong.append(f"color {i}")
                    elif what == 2:
                        got = [m.t_ns for m in s.messages(["/joint_states"], times[i], times[min(59, i + 5)])]
                        if got != times[i : min(59, i + 5)]:
                            wrong.append(f"messages {i}")
                    elif what == 3:
                        if s.config != {"rate_hz": 30, "camera": {"fx": SMALL.fx}}:
                            wrong.append("config")
                    elif s.metadata.participant_id != "P07":
                        wrong.append("metadata")
            except Exception as e:  # a SessionError from a good file is the bug this guards
                errors.append(f"{type(e).__name__}: {e}")

        threads = [threading.Thread(target=hammer, args=(k,)) for k in range(8)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert errors == []
    assert wrong == []
