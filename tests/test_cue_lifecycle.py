"""The one cue lifecycle both robots share: phases from joint states, timeouts, Stop, words and displays."""

from __future__ import annotations

import math

from pipelines.messages import RobotState
from pipelines.study.cues import CuePlan
from woz.cue_lifecycle import CueLifecycle, Trajectory

JOINTS = ("head_pan", "head_tilt")


def _traj(points: list[tuple[float, float, float]], sent_s: float = 0.0) -> Trajectory:
    return Trajectory(points, sent_s, math.radians(1.0), ack_timeout_s=1.0, goal_timeout_s=2.0)


def _kinds(life: CueLifecycle) -> list[tuple[int, str, str]]:
    return [(e.t_ns, e.cue_id, e.kind) for e in life.take()[0]]


def test_a_trajectory_is_acknowledged_started_and_completed_from_the_joint_states() -> None:
    life = CueLifecycle()
    life.head_sent("c1", "look", (0.0, 0.0), _traj([(0.5, 0.5, 0.0)]))
    assert life.head_busy == "look"
    life.follow([(RobotState(10, JOINTS, (0.001, 0.0)), 0.1)], 5, 0.1)  # towards the goal, under 0.2°
    life.follow([(RobotState(20, JOINTS, (0.1, 0.0)), 0.2)], 20, 0.2)
    life.follow([(RobotState(30, JOINTS, (0.5, 0.0)), 0.4)], 30, 0.4)  # there, but before its time
    assert _kinds(life) == [(10, "c1", "acknowledged"), (20, "c1", "started")]
    life.follow([(RobotState(40, JOINTS, (0.5, 0.0)), 0.6)], 40, 0.6)
    assert _kinds(life) == [(40, "c1", "completed")] and life.head_busy is None


def test_no_motion_fails_the_cue_after_the_acknowledgement_timeout() -> None:
    life = CueLifecycle()
    life.head_sent("c1", "look", (0.0, 0.0), _traj([(0.5, 0.5, 0.0)]))
    life.follow([(RobotState(10, JOINTS, (0.0, 0.0)), 0.5)], 10, 0.5)
    assert _kinds(life) == []
    life.follow([], 11, 1.01)
    (e,) = life.take()[0]
    assert (e.kind, e.detail) == ("failed", "no motion towards the goal within 1 s")


def test_a_head_that_says_it_is_done_completes_and_stop_fails_what_runs_at_the_next_flush() -> None:
    life = CueLifecycle()
    life.head_taken(1, "c1", "look", (0.0, 0.0))
    life.head_done(2)  # no motion needed
    assert [(e.kind, e.detail) for e in life.take()[0]] == [
        ("acknowledged", ""),
        ("started", "no motion needed"),
        ("completed", ""),
    ]
    life.head_taken(3, "c2", "look", (0.0, 0.0))
    life.timed_sent("s1", CuePlan("hi", "say", text="hi"), 5.0, 0.0)
    life.cancel_all(None, "stopped by stop")
    assert [e.kind for e in life.take()[0]] == ["acknowledged"] and life.head_busy is None
    life.flush(9)
    assert _kinds(life) == [(9, "c2", "failed"), (9, "s1", "failed")]


def test_a_display_mode_replaces_a_flash_and_words_end_when_said() -> None:
    life = CueLifecycle()
    flash = CuePlan("pi", "passenger_info", display_mode="responsive", direction="left", flash_hz=4.0, flashes=8)
    life.timed_sent("d1", flash, flash.duration_s, 0.0)
    life.take_up_timed(1, 0.0)
    life.timed_sent("d2", CuePlan("pi2", "passenger_info", display_mode="dynamic"), 0.0, 0.5)
    life.timed_sent("w1", CuePlan("hi", "say", text="hi"), 99.0, 0.5)
    life.take_up_timed(2, 0.5)
    life.observe_timed(3, 0.6, speaking=True)
    life.observe_timed(4, 0.7, speaking=False)
    assert _kinds(life) == [
        (1, "d1", "acknowledged"),
        (1, "d1", "started"),
        (2, "d2", "acknowledged"),
        (2, "d2", "started"),
        (2, "w1", "acknowledged"),
        (2, "w1", "started"),
        (3, "d2", "completed"),
        (4, "w1", "completed"),
    ]
    assert life.display(1.0).mode == "dynamic" and life.display(1.0).lit
