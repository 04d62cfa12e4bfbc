"""The console's robot: clamping to the RobotAssist head's limits and speed, refusal when
disconnected, one head cue at a time, Stop, speech and the passenger-information display."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from pipelines.robot_model import PAN_LIMITS_RAD, TILT_LIMITS_RAD
from pipelines.study.cues import MAX_HEAD_SPEED_RAD_S, CuePlan, HeadGoal, load_cues, plan_cue
from woz.robot import RobotEvent, RobotUnavailableError, SimulatedRobot, Speech, clamp_goal


def _wait_for(robot: SimulatedRobot, cue_id: str, kind: str, timeout_s: float = 10.0) -> list[RobotEvent]:
    """Every event until ``cue_id`` reports ``kind`` (fails after the timeout)."""
    seen: list[RobotEvent] = []
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        events, _states = robot.poll()
        seen += events
        if any(e.cue_id == cue_id and e.kind == kind for e in seen):
            return seen
        time.sleep(0.02)
    raise AssertionError(f"{cue_id} never reported {kind}: {seen}")


@pytest.fixture
def robot():
    r = SimulatedRobot(mute=True)
    yield r
    r.close()


def test_goals_are_clamped_to_the_joint_limits_and_speed() -> None:
    g = clamp_goal(HeadGoal(math.radians(200), math.radians(-90), 50.0, -1.0))
    assert (g.pan_rad, g.tilt_rad) == pytest.approx((PAN_LIMITS_RAD[1], TILT_LIMITS_RAD[0]))
    assert g.speed_rad_s == pytest.approx(MAX_HEAD_SPEED_RAD_S) and g.hold_s == 0.0
    g = clamp_goal(HeadGoal(math.radians(-300), math.radians(300), 0.5, 0.2))
    assert (g.pan_rad, g.tilt_rad, g.speed_rad_s) == pytest.approx((PAN_LIMITS_RAD[0], TILT_LIMITS_RAD[1], 0.5))


def test_the_head_never_passes_its_limits_nor_its_speed(robot: SimulatedRobot) -> None:
    # a plan that did not come from plan_cue: far past both limits, asking for 10x the speed
    plan = CuePlan("wild", "mutual_gaze", (HeadGoal(math.radians(170), math.radians(-120), 30.0, 0.0),))
    robot.perform("c1", plan)
    seen = _wait_for(robot, "c1", "completed")
    assert [e.kind for e in seen if e.cue_id == "c1"] == ["acknowledged", "started", "completed"]
    pan, tilt = robot.pan_tilt_rad
    assert pan == pytest.approx(PAN_LIMITS_RAD[1]) and tilt == pytest.approx(TILT_LIMITS_RAD[0])
    t_start = next(e.t_ns for e in seen if e.kind == "started")
    t_end = next(e.t_ns for e in seen if e.kind == "completed")
    distance = math.hypot(PAN_LIMITS_RAD[1], TILT_LIMITS_RAD[0])  # from rest (0, 0)
    assert (t_end - t_start) / 1e9 >= 0.9 * distance / MAX_HEAD_SPEED_RAD_S  # no faster than ~150°/s


def test_cues_are_refused_with_the_reason_while_disconnected_and_it_reconnects(robot: SimulatedRobot) -> None:
    cues = load_cues("default")
    plan = plan_cue(cues.get("neutral"), None, {}, (0.0, 0.0))
    robot.disconnect("cable pulled", reconnect_after_s=0.6)
    assert not robot.health().connected and robot.health().detail == "cable pulled"
    with pytest.raises(RobotUnavailableError, match="disconnected: cable pulled"):
        robot.perform("c1", plan)
    with pytest.raises(RobotUnavailableError, match="cable pulled"):
        robot.stop("s1")
    with pytest.raises(RobotUnavailableError):
        robot.set_lights("red")
    time.sleep(0.7)
    assert robot.health().connected  # back by itself
    robot.perform("c2", plan)
    _wait_for(robot, "c2", "completed")


def test_one_head_cue_at_a_time_and_stop_cancels_it(robot: SimulatedRobot) -> None:
    cues = load_cues("default")
    ja = plan_cue(cues.get("ja_left"), (0.0, -0.2), {"left": (0.8, 0.3)}, (0.0, 0.0))
    robot.perform("ja", ja)
    robot.perform("again", ja)
    seen = _wait_for(robot, "again", "refused")
    assert any(e.cue_id == "ja" and e.kind == "acknowledged" for e in seen)
    time.sleep(0.9)  # mid-glance (after 0.5 s of mutual gaze)
    assert abs(robot.pan_tilt_rad[0]) > math.radians(5)
    robot.stop("stop")
    seen = _wait_for(robot, "stop", "completed")
    assert any(e.cue_id == "ja" and e.kind == "failed" and "stopped" in e.detail for e in seen)
    assert robot.pan_tilt_rad == pytest.approx((0.0, 0.0), abs=1e-6)  # at rest


def test_speech_shows_the_words_for_as_long_as_saying_them_takes(robot: SimulatedRobot) -> None:
    plan = CuePlan("hello", "say", text="Hello there, thank you for coming.")
    t0 = time.monotonic()
    robot.perform("say", plan)
    time.sleep(0.15)
    assert robot.speaking == plan.text
    seen = _wait_for(robot, "say", "completed")
    assert time.monotonic() - t0 >= 0.9 * Speech.seconds_for(plan.text)
    assert [e.kind for e in seen if e.cue_id == "say"] == ["acknowledged", "started", "completed"]
    assert robot.speaking == ""


def test_responsive_arrows_flash_at_their_rate_then_stay_lit(robot: SimulatedRobot) -> None:
    plan = CuePlan("pi", "passenger_info", display_mode="responsive", direction="left", flash_hz=4.0, flashes=4)
    robot.perform("pi", plan)
    lit = []
    t_end = time.monotonic() + 0.9
    while time.monotonic() < t_end:
        lit.append(robot.display.lit)
        time.sleep(0.01)
    assert True in lit and False in lit  # flashing
    _wait_for(robot, "pi", "completed", timeout_s=3.0)
    time.sleep(0.1)
    assert robot.display.mode == "responsive" and robot.display.lit


def test_joint_states_stream_from_the_head(robot: SimulatedRobot) -> None:
    time.sleep(0.35)
    _events, states = robot.poll()
    assert len(states) >= 3  # ~30 Hz (fewer on a busy machine)
    assert all(s.joint_names == ("head_pan", "head_tilt") for s in states)
    assert np.all(np.diff([s.t_ns for s in states]) > 0)


def test_a_wavs_length_is_counted_from_its_bytes() -> None:
    import io
    import wave

    from woz.robot import wav_seconds

    buf = io.BytesIO()
    with wave.open(buf, "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(22050)
        w.writeframes(b"\0\0" * 22050 * 2)
    assert wav_seconds(buf.getvalue()) == pytest.approx(2.0)
    assert wav_seconds(b"not a wav") is None


@pytest.mark.skipif(not __import__("shutil").which("espeak-ng"), reason="espeak-ng is not installed")
def test_espeak_ng_sets_how_long_a_line_lasts() -> None:
    speech = Speech()
    text = "Thank you for coming. Look to your left at the white box on the table."
    t0 = time.monotonic()
    speech.say(text)
    assert speech.active and speech.text == text
    while speech.active and time.monotonic() - t0 < 20:
        time.sleep(0.02)
    took = time.monotonic() - t0
    assert 0.5 * Speech.seconds_for(text) < took < 2.0 * Speech.seconds_for(text)  # the WAV's length, not 0
