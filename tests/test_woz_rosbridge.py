"""The rosbridge robot and sensor against a real rosbridge v2 websocket server with a fake 2-DOF
head and a simulated camera behind it (tests/rosbridge_server.py): a JA-left cue moves the fake
robot's joints as §2.2.2 prescribes and its timing comes back in order; goals are clamped before
they leave the console; a lost link refuses cues with the reason and comes back by itself; ROS 2
messages, renamed and inverted joints; words, lights and the display on their topics; depth and
colour frames with the camera's intrinsics; and ``gazewoz woz --robot rosbridge://...`` end to end."""

from __future__ import annotations

import dataclasses
import json
import math
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("roslibpy")

from pipelines.messages import CueCommand, DepthFrame, RobotState
from pipelines.robot_model import PAN_LIMITS_RAD, TILT_LIMITS_RAD
from pipelines.session import Session
from pipelines.study.cues import MAX_HEAD_SPEED_RAD_S, CuePlan, HeadGoal, load_cues, plan_cue
from woz.robot import RobotEvent, RobotHealth, RobotUnavailableError, Speech
from woz.rosbridge import (
    RosbridgeRobot,
    RosbridgeSource,
    RosRobotConfig,
    RosSensorConfig,
    load_ros_config,
    parse_url,
)

from .conftest import ROOT
from .rosbridge_server import FakeRosbridge, SimCamera
from .woz_helpers import check_ja_motion, cue_record, free_protocol, read, wait_until

CUES = load_cues("default")


def _events_until(robot: RosbridgeRobot, cue_id: str, kind: str, timeout_s: float = 10.0) -> list[RobotEvent]:
    """Every event until ``cue_id`` reports ``kind`` (fails after the timeout, or on another ending)."""
    seen: list[RobotEvent] = []
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        events, _states = robot.poll()
        seen += events
        mine = [e for e in seen if e.cue_id == cue_id]
        if any(e.kind == kind for e in mine):
            return seen
        if any(e.kind in ("completed", "failed", "refused") for e in mine):
            raise AssertionError(f"{cue_id} ended otherwise: {mine}")
        time.sleep(0.02)
    raise AssertionError(f"{cue_id} never reported {kind}: {seen}")


@pytest.fixture
def bridge() -> Iterator[FakeRosbridge]:
    b = FakeRosbridge().start()
    yield b
    b.stop()


def _robot(bridge: FakeRosbridge, **cfg: object) -> RosbridgeRobot:
    r = RosbridgeRobot(parse_url(bridge.url), RosRobotConfig(**cfg))  # type: ignore[arg-type]
    wait_until(lambda: r.health().connected, 10, "the robot's link and joint states")
    return r


@pytest.fixture
def robot(bridge: FakeRosbridge) -> Iterator[RosbridgeRobot]:
    r = _robot(bridge)
    yield r
    r.close()


def test_ja_left_moves_the_fake_robots_head_as_prescribed_and_its_timing_comes_back_in_order(
    tmp_path: Path, bridge: FakeRosbridge
) -> None:
    from pipelines.robot_model import aim
    from pipelines.study.protocol import load_protocol, protocol_cues
    from woz.live import LiveConfig, LiveLoop
    from woz.perception import TruthPerception
    from woz.sources import SimSource

    p = load_protocol(free_protocol(tmp_path))
    src = SimSource("box-choice", seed=1, condition="JA", rate_hz=15.0, mute=True)
    robot = _robot(bridge)
    loop = LiveLoop(
        LiveConfig(p, protocol_cues(p), "JA", tmp_path / "sessions", participant="P01"), src, robot, TruthPerception()
    )
    loop.start()
    try:
        wait_until(lambda: any(q.participant for q in loop.status().people), 10, "the participant to be tracked")
        t_cue = time.time_ns() / 1e9
        cid = loop.trigger("ja_left")
        wait_until(
            lambda: any(t.cue_id == cid and t.outcome != "running" for t in loop.status().timings), 20, "the cue's end"
        )
        timing = next(t for t in loop.status().timings if t.cue_id == cid)
    finally:
        loop.stop()
    assert timing.outcome == "completed", timing
    assert 0 <= timing.sent_ms <= timing.ack_ms <= timing.start_ms < timing.end_ms  # type: ignore[operator]
    assert timing.ack_ms < 500  # the first joint states after the command show it
    obj_pan = aim(robot.head_position_m, loop.layout.objects["left_object"])[0]
    assert loop.session_path is not None
    msgs = read(loop.session_path)
    # the session's joint states are the fake robot's, and they moved as §2.2.2 prescribes
    gaze_pan, gaze_tilt, lowered = check_ja_motion(msgs, cid, obj_pan)
    cmd, _events = cue_record(msgs, cid)
    assert cmd.target == "left_object"
    (traj,) = bridge.published("/head_controller/command")
    assert traj["joint_names"] == ["head_pan", "head_tilt"] and len(traj["points"]) >= 4
    # the fake head itself: at the object, lowered, back to the participant, never over ~150°/s
    h = [x for x in bridge.history if x[0] >= t_cue]
    assert max(x[1] for x in h) == pytest.approx(obj_pan, abs=1e-6)
    assert max(x[2] for x in h) == pytest.approx(gaze_tilt + lowered, abs=math.radians(0.5))
    assert h[-1][1:] == pytest.approx((gaze_pan, gaze_tilt), abs=math.radians(0.5))
    assert bridge.max_speed_rad_s(t_cue) <= MAX_HEAD_SPEED_RAD_S * 1.05
    assert bridge.errors == []


def test_goals_are_clamped_to_the_joint_limits_and_speed_before_they_reach_the_robot(
    bridge: FakeRosbridge, robot: RosbridgeRobot
) -> None:
    # far past both limits at 10x the speed: the fake head would do exactly that if sent so
    plan = CuePlan("wild", "mutual_gaze", (HeadGoal(math.radians(170), math.radians(-120), 30.0, 0.0),))
    t0 = time.time_ns() / 1e9
    robot.perform("c1", plan)
    seen = _events_until(robot, "c1", "completed")
    assert [e.kind for e in seen if e.cue_id == "c1"] == ["acknowledged", "started", "completed"]
    (traj,) = bridge.published("/head_controller/command")
    assert traj["points"][-1]["positions"] == pytest.approx([PAN_LIMITS_RAD[1], TILT_LIMITS_RAD[0]])
    assert bridge.head() == pytest.approx((PAN_LIMITS_RAD[1], TILT_LIMITS_RAD[0]))
    assert all(PAN_LIMITS_RAD[0] <= p <= PAN_LIMITS_RAD[1] and TILT_LIMITS_RAD[0] <= q for _t, p, q in bridge.history)
    assert bridge.max_speed_rad_s(t0) <= MAX_HEAD_SPEED_RAD_S * 1.05
    distance = math.hypot(PAN_LIMITS_RAD[1], TILT_LIMITS_RAD[0])
    t_start = next(e.t_ns for e in seen if e.kind == "started")
    t_end = next(e.t_ns for e in seen if e.kind == "completed")
    assert (t_end - t_start) / 1e9 >= 0.9 * distance / MAX_HEAD_SPEED_RAD_S
    assert robot.pan_tilt_rad == pytest.approx((PAN_LIMITS_RAD[1], TILT_LIMITS_RAD[0]))


def test_a_lost_link_refuses_cues_with_the_reason_and_comes_back_by_itself(
    bridge: FakeRosbridge, robot: RosbridgeRobot
) -> None:
    neutral = plan_cue(CUES.get("neutral"), None, {}, (0.0, 0.0))
    slow = CuePlan("slow", "mutual_gaze", (HeadGoal(1.0, 0.5, 0.2, 0.0),))  # ~5.6 s of motion
    robot.perform("long", slow)
    _events_until(robot, "long", "started")
    bridge.drop(1.5)
    wait_until(lambda: not robot.health().connected, 5, "the robot to see the link lost")
    assert "link lost, reconnecting" in robot.health().detail
    seen = _events_until(robot, "long", "failed")
    assert [e.detail for e in seen if e.cue_id == "long" and e.kind == "failed"] == ["link lost"]
    with pytest.raises(RobotUnavailableError, match=r"robot disconnected: rosbridge://127\.0\.0\.1:\d+: link lost"):
        robot.perform("c1", neutral)
    with pytest.raises(RobotUnavailableError, match="link lost"):
        robot.stop("s1")
    with pytest.raises(RobotUnavailableError):
        robot.set_lights("red")
    wait_until(lambda: robot.health().connected, 15, "the link to come back by itself")
    assert bridge.connections == 2
    t_back = time.monotonic()
    robot.perform("c2", neutral)
    seen = _events_until(robot, "c2", "completed")
    assert [e.kind for e in seen if e.cue_id == "c2"] == ["acknowledged", "started", "completed"]
    assert time.monotonic() - t_back < 5
    assert bridge.head() == pytest.approx((math.radians(30), math.radians(10)), abs=1e-6)  # the neutral pose
    assert len(bridge.published("/head_controller/command")) == 2  # nothing queued while down was sent later


def test_without_joint_states_the_robot_counts_as_disconnected(bridge: FakeRosbridge) -> None:
    r = RosbridgeRobot(parse_url(bridge.url), RosRobotConfig(joint_states_topic="/nobody/joint_states"))
    try:
        assert r.wait_connected()
        assert r.health() == RobotHealth(False, "no joint states on /nobody/joint_states yet")
        with pytest.raises(RobotUnavailableError, match="no joint states"):
            r.perform("c1", plan_cue(CUES.get("neutral"), None, {}, (0.0, 0.0)))
    finally:
        r.close()
    assert bridge.published("/head_controller/command") == []


def test_a_ros2_robot_with_its_own_joint_names_and_an_inverted_tilt() -> None:
    b = FakeRosbridge(ros_version=2, joints=("head_1_joint", "head_2_joint")).start()
    try:
        r = _robot(b, pan_joint="head_1_joint", tilt_joint="head_2_joint", tilt_sign=-1.0)
        try:
            r.perform("n", plan_cue(CUES.get("neutral"), None, {}, (0.0, 0.0)))
            _events_until(r, "n", "completed")
        finally:
            r.close()
    finally:
        b.stop()
    assert b.errors == []  # ROS 2 durations (sec/nanosec), found from the joint states' header
    (traj,) = b.published("/head_controller/command")
    assert set(traj["points"][0]["time_from_start"]) == {"sec", "nanosec"}
    assert b.head() == pytest.approx((math.radians(30), -math.radians(10)), abs=1e-6)  # tilt down is negative there
    s = r.joint_state()
    assert s is not None and s.joint_names == ("head_pan", "head_tilt")
    assert (s.position_rad("head_pan"), s.position_rad("head_tilt")) == pytest.approx(
        (math.radians(30), math.radians(10)), abs=1e-6
    )


def test_the_fake_bridge_refuses_a_ros1_duration_on_a_ros2_robot() -> None:
    # the fake checks messages as rosbridge converts them; so the robot's format is really tested
    b = FakeRosbridge(ros_version=2).start()
    try:
        r = _robot(b, ros_version=1, ack_timeout_s=0.5)
        try:
            r.perform("n", plan_cue(CUES.get("neutral"), None, {}, (0.0, 0.0)))
            seen = _events_until(r, "n", "failed")
        finally:
            r.close()
    finally:
        b.stop()
    assert "no motion towards the goal within 0.5 s" in [e.detail for e in seen if e.cue_id == "n"]
    assert b.errors and "is not a ROS 2 duration" in b.errors[0]


def test_stop_replaces_the_running_trajectory_and_returns_to_rest(bridge: FakeRosbridge, robot: RosbridgeRobot) -> None:
    robot.perform("slow", CuePlan("slow", "mutual_gaze", (HeadGoal(1.0, 0.0, 0.5, 0.0),)))
    _events_until(robot, "slow", "started")
    time.sleep(0.4)
    robot.stop("stop")
    seen = _events_until(robot, "stop", "completed")
    assert [e.detail for e in seen if e.cue_id == "slow" and e.kind == "failed"] == ["stopped by stop"]
    assert bridge.head() == pytest.approx((0.0, 0.0), abs=math.radians(1))  # completed: within the tolerance
    wait_until(lambda: bridge.head() == (0.0, 0.0), 2, "the head at rest")
    assert max(p for _t, p, _q in bridge.history) < 0.9  # it never got to the first goal


def test_words_lights_and_the_display_go_out_on_their_topics(bridge: FakeRosbridge, robot: RosbridgeRobot) -> None:
    say = CuePlan("hello", "say", text="Hello there, thank you for coming.")
    t0 = time.monotonic()
    robot.perform("say", say)
    assert robot.speaking == say.text
    robot.perform("again", say)
    seen = _events_until(robot, "say", "completed")
    assert time.monotonic() - t0 >= 0.9 * Speech.seconds_for(say.text)
    assert [e.kind for e in seen if e.cue_id == "say"] == ["acknowledged", "started", "completed"]
    assert [(e.kind, e.detail) for e in seen if e.cue_id == "again"] == [("refused", "already speaking")]
    wait_until(lambda: bridge.published("/speech"), 5, "the words at the robot")
    assert bridge.published("/speech") == [{"data": say.text}]
    robot.set_lights("green")
    with pytest.raises(ValueError, match="not one of"):
        robot.set_lights("purple")
    pi = plan_cue(CUES.get("pi_responsive"), None, {}, (0.0, 0.0))
    robot.perform("pi", pi)
    assert robot.display.mode == "responsive"
    _events_until(robot, "pi", "completed", timeout_s=5)
    wait_until(lambda: bridge.published("/passenger_info/display"), 5, "the display mode at the robot")
    assert bridge.published("/lights") == [{"data": "green"}] and robot.lights == "green"
    shown = json.loads(bridge.published("/passenger_info/display")[0]["data"])
    assert shown == {"mode": "responsive", "direction": pi.direction, "flash_hz": pi.flash_hz, "flashes": pi.flashes}
    assert bridge.errors == []


@pytest.mark.parametrize(("depth_encoding", "color"), [("16UC1", "rgb8"), ("32FC1", "jpeg")])
def test_the_sensor_yields_depth_frames_with_the_cameras_intrinsics(depth_encoding: str, color: str) -> None:
    topic = "/camera/rgb/image_color" + ("/compressed" if color == "jpeg" else "")
    cam = SimCamera(frames=2, depth_encoding=depth_encoding, color=color, color_topic=topic)
    b = FakeRosbridge(camera=cam).start()
    src = RosbridgeSource(parse_url(b.url), RosSensorConfig(color_topic=topic), rate_hz=8.0)
    stop = threading.Event()
    frames = []
    try:
        assert src.wait_connected()
        t_end = time.monotonic() + 20
        for f in src.frames(stop):
            frames.append(f)
            if len(frames) >= 3 or time.monotonic() > t_end:
                break
    finally:
        stop.set()
        src.close()
        b.stop()
    assert len(frames) == 3 and src.errors == []
    assert [f.index for f in frames] == [0, 1, 2] and frames[0].t_ns < frames[1].t_ns < frames[2].t_ns
    for f in frames:
        assert f.depth is not None and f.color is not None
        k = f.depth.intrinsics  # from camera_info: size, fx, fy, cx, cy, and D as the camera sends it (5 zeros)
        assert dataclasses.replace(k, distortion=()) == cam.depth[0].intrinsics and k.distortion == (0.0,) * 5
        i = next(i for i, d in enumerate(cam.depth) if np.array_equal(d.depth_mm, f.depth.depth_mm))  # bit for bit
        assert f.depth.frame_id == cam.depth[i].frame_id and (f.depth.depth_mm == 0).any()  # no return stays 0
        if color == "jpeg":
            assert f.color.image in cam.jpegs and f.color.rgb.shape == (480, 640, 3)
        else:
            assert any(np.array_equal(c.rgb, f.color.rgb) for c in cam.colors)
        assert dataclasses.replace(f.color.intrinsics, distortion=()) == cam.colors[0].intrinsics
        assert [type(m).__name__ for m, _ in f.record] == ["DepthFrame", "ColorFrame"]
    # throttled at the bridge to the sensor's rate (8 Hz), though the camera publishes at 10
    assert (frames[2].t_ns - frames[0].t_ns) / 1e9 >= 2 / 8 * 0.9


def test_ros_config_and_urls() -> None:
    assert parse_url("rosbridge://robot.local:9091") == parse_url("rosbridge://robot.local:9091/")
    assert parse_url("rosbridge://10.0.0.2").port == 9090
    assert str(parse_url("rosbridge://[::1]:9090")) == "rosbridge://[::1]:9090"
    for bad in ("rosbridge://", "ws://h:9090", "rosbridge://h:99999", "rosbridge://h:x", "rosbridge://h:1/x"):
        with pytest.raises(ValueError):
            parse_url(bad)
    assert load_ros_config(None) == (RosRobotConfig(), RosSensorConfig())


def test_ros_config_files_are_read_strictly(tmp_path: Path) -> None:
    f = tmp_path / "robot.toml"
    f.write_text('[robot]\nhead_topic = "/head/cmd"\ngoal_timeout_s = 3\n[sensor]\ncolor_topic = ""\n')
    robot, sensor = load_ros_config(f)
    assert robot.head_topic == "/head/cmd" and robot.goal_timeout_s == 3.0 and sensor.color_topic == ""
    for text, message in [
        ("[robot]\nhead_topc = 1\n", "unknown key 'head_topc'"),
        ("[robot]\nack_timeout_s = 'soon'\n", "ack_timeout_s: expected float, got str"),
        ("[robot]\ntilt_sign = 2\n", "tilt_sign must be 1 or -1"),
        ("[camera]\n", "unknown table"),
    ]:
        f.write_text(text)
        with pytest.raises(ValueError, match=message):
            load_ros_config(f)


# --------------------------------------------------------------------------------------------
# gazewoz woz


def _gazewoz(*args: str, timeout: float = 90) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "gazewoz", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout
    )


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_console_records_the_fake_robots_joint_states(tmp_path: Path) -> None:
    start = (0.3, -0.1)  # a pose the simulated robot never has at the start (it rests at 0, 0)
    b = FakeRosbridge(start_rad=start).start()
    try:
        r = _gazewoz(
            "woz", "--robot", b.url, "--sensor", "sim", "--seconds", "6", "--looking", "truth", "--port", "0",
            "--record-dir", str(tmp_path), "--mute", "--autostart",
        )  # fmt: skip
    finally:
        b.stop()
    assert r.returncode == 0, r.stderr
    assert f"robot {b.url}" in r.stdout
    (path,) = tmp_path.glob("*.mcap")
    with Session.open(path) as s:
        assert s.metadata.extra["robot"] == b.url
        msgs = list(s.messages())
    states = [m for m in msgs if isinstance(m, RobotState)]
    assert len(states) > 30  # ~30 Hz for ~5 s, fewer on a busy machine
    assert sum(isinstance(m, DepthFrame) for m in msgs) > 10
    assert b.history[0][1:] == start  # the fake head started there, where the simulated one never is
    # ch6's first stage sends the neutral pose: the fake head took it, and the session saw it move there
    assert [m.cue for m in msgs if isinstance(m, CueCommand)][:1] == ["neutral"]
    neutral = [math.radians(30), math.radians(10)]
    traj = next(m for t, m in b.received if t == "/head_controller/command")
    assert traj["points"][-1]["positions"] == pytest.approx(neutral)
    assert any(list(s.positions_rad[:2]) == pytest.approx(neutral, abs=1e-6) for s in states)
    # every joint state recorded is one the fake robot published, to the bit
    fake = {(p, q) for _t, p, q in b.history}
    assert all(s.positions_rad[:2] in fake for s in states)
    assert any(s.positions_rad[0] not in (0.0, math.radians(30)) for s in states)  # seen on the way there


def test_the_console_with_the_robots_camera_records_its_depth_frames(tmp_path: Path) -> None:
    cam = SimCamera(frames=2, rate_hz=10.0)
    b = FakeRosbridge(camera=cam).start()
    try:
        r = _gazewoz(
            "woz", "--robot", b.url, "--sensor", "rosbridge", "--seconds", "6", "--port", "0",
            "--record-dir", str(tmp_path / "rec"), "--mute", "--sensor-hz", "5", "--autostart",
            "--protocol", str(free_protocol(tmp_path)),  # records from the start (ch5 waits for someone)
        )  # fmt: skip
    finally:
        b.stop()
    assert r.returncode == 0, r.stderr
    assert f"sensor rosbridge:127.0.0.1:{b.port}, robot {b.url}" in r.stdout
    (path,) = (tmp_path / "rec").glob("*.mcap")
    with Session.open(path) as s:
        assert s.metadata.source == f"rosbridge:127.0.0.1:{b.port}" and s.metadata.protocol == "free"
        assert s.config is not None and s.config["rosbridge_sensor"]["depth_topic"] == cam.depth_topic
        depth = [m for m in s.messages() if isinstance(m, DepthFrame)]
    assert len(depth) >= 5  # 5 Hz for ~5 s, fewer on a busy machine
    assert all(any(np.array_equal(d.depth_mm, c.depth_mm) for c in cam.depth) for d in depth)
    assert dataclasses.replace(depth[0].intrinsics, distortion=()) == cam.depth[0].intrinsics


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--robot", "rosbridge://"], "no host"),
        (["--robot", "rosbridge://127.0.0.1:99999"], "port is not a number"),
        (
            ["--robot", "rosbridge://127.0.0.1:@PORT@"],
            "cannot reach rosbridge at ws://127.0.0.1:@PORT@: Connection refused",
        ),
        (["--sensor", "rosbridge"], "--sensor rosbridge: give rosbridge://HOST:PORT"),
        (["--sensor", "rosbridge://127.0.0.1:@PORT@"], "cannot reach rosbridge"),
        (["--robot", "rosbridge://127.0.0.1:9090", "--ros-config", "nowhere.toml"], "nowhere.toml: cannot read"),
    ],
)
def test_a_bad_or_unreachable_bridge_is_refused_in_one_line(args: list[str], message: str, tmp_path: Path) -> None:
    port = str(_free_port())  # nothing listens there
    args = [a.replace("@PORT@", port) for a in args]
    r = _gazewoz("woz", "--record-dir", str(tmp_path), "--port", "0", *args, timeout=60)
    assert r.returncode == 2, r.stderr
    assert message.replace("@PORT@", port) in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not any(tmp_path.iterdir())
