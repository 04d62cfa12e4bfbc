"""The console's reading and health, without a browser: the topic-rate window, the enter/leave alerts
(debounced, once each), the timeline's columns (gaps where the head is not in view, never 0), the
robot's link and its reconnect (the simulated robot, and a rosbridge robot behind a real websocket)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from viewer.frame import PersonView
from woz.health import TopicRates, health_markdown, link_state, reconnect
from woz.reading_view import PresenceAlerts, Reading, ReadingSample, reading_markdown, sample_of, timeline_data

S = 1_000_000_000


def _person(p: float | None = 0.9, head_status: str = "", theta: float | None = 0.1) -> PersonView:
    looking = None if p is None else p >= 0.5
    return PersonView(1, 1.2, 0.0, (1.2, 0.0, 1.5), 0.0, 0.1, p, looking, "near", True, head_status, theta)


def test_topic_rates_count_the_messages_in_a_sliding_window() -> None:
    r = TopicRates(window_s=2.0)
    for k in range(60):  # 15 Hz for 4 s
        r.add("/camera/depth/image_raw", k / 15)
    r.add("/gazewoz/protocol", 3.9)
    rates = r.rates(59 / 15)
    assert rates["/camera/depth/image_raw"] == pytest.approx(15.0, abs=0.5)
    assert rates["/gazewoz/protocol"] == pytest.approx(0.5)
    assert list(rates) == ["/camera/depth/image_raw", "/gazewoz/protocol"]  # in the order first seen
    assert r.rates(10.0) == {"/camera/depth/image_raw": 0.0, "/gazewoz/protocol": 0.0}  # gone quiet
    r.clear()
    assert r.rates(10.0) == {}


def test_an_alert_once_per_transition_and_none_for_a_flicker_shorter_than_the_debounce() -> None:
    a = PresenceAlerts(debounce_s=0.5)
    seen = lambda t, person: a.update(sample_of(int(t * S), person))  # noqa: E731
    assert seen(0.0, None) is None  # starts out of the view: nothing to say
    assert seen(0.1, _person()) is None
    assert seen(0.3, None) is None  # a 0.2 s flicker into the view: no alert
    assert [seen(t, _person()) for t in (0.4, 0.6, 0.8)] == [None, None, None]
    entered = seen(0.9, _person())  # in view since 0.4 s: 0.5 s held
    assert entered is not None and (entered.kind, entered.text) == ("entered", "participant in view")
    assert all(seen(t, _person(p=0.1)) is None for t in (1.0, 2.0, 3.0))  # in view, not looking: still in view
    assert seen(3.1, _person(None, "head cut by the image's left edge")) is None
    left = seen(3.7, _person(None, "head cut by the image's left edge"))
    assert left is not None and left.kind == "left" and left.seq == entered.seq + 1
    assert left.text == "participant out of view (head cut by the image's left edge)"
    assert seen(5.0, None) is None  # still out (now nobody tracked): no second alert


def test_samples_say_head_not_in_view_as_its_own_state() -> None:
    assert sample_of(0, None).state == "not in view"
    cut = sample_of(0, _person(None, "head cut by the image's left edge"))
    assert (cut.state, cut.p_looking, cut.why) == ("head not in view", None, "head cut by the image's left edge")
    assert sample_of(0, _person(None)).state == "no estimate"
    s = sample_of(0, _person(0.2, theta=math.radians(-40)))
    assert (s.state, s.p_looking, s.theta_deg) == ("not looking", 0.2, pytest.approx(-40))
    text = reading_markdown((cut,), 0.8)
    assert "HEAD NOT IN VIEW" in text and "Looking unknown" in text and "not looking" not in text.lower()
    assert reading_markdown((), 0.8) == "_no perception yet_"


def test_the_timeline_has_gaps_where_the_head_is_not_in_view_never_zero() -> None:
    r = Reading(window_s=30.0)
    now = 100 * S
    for k in range(40):  # 10 Hz: in view, then the head cut, then in view again
        t = now - 4 * S + k * S // 10
        cut = 10 <= k < 20
        r.on_perception(t, _person(None, "head cut") if cut else _person(0.9))
    x, p, theta, thr, band = timeline_data(tuple(r.samples), now, 0.8)
    assert len(x) == len(p) == len(theta) == len(thr) == len(band) == 40
    assert np.all(np.diff(x) > 0) and x[0] == pytest.approx(-4.0) and x[-1] <= 0
    out = np.arange(40)[(np.arange(40) >= 10) & (np.arange(40) < 20)]
    assert np.all(np.isnan(p[out])) and np.all(np.isnan(theta[out]))  # a gap, not 0
    assert np.all(band[out] == 0.0) and np.all(np.isnan(np.delete(band, out)))  # the band marks it
    assert np.all(np.delete(p, out) == 0.9) and np.all(thr == 0.8)
    assert [al.kind for al in r.alerts] == ["entered", "left", "entered"][::-1]  # newest first


def test_the_timeline_breaks_where_no_perception_came_and_keeps_only_its_window() -> None:
    now = 100 * S
    samples = (
        ReadingSample(now - 40 * S, "looking", 0.9, 1.0),  # older than the window
        ReadingSample(now - 10 * S, "looking", 0.9, 1.0),
        ReadingSample(now - 5 * S, "looking", 0.7, 2.0),  # 5 s with nothing in between
    )
    x, p, theta, _thr, _band = timeline_data(samples, now, 0.8, window_s=30.0)
    assert list(x[[0, 2]]) == [-10.0, -5.0] and len(x) == 3
    assert np.isnan(p[1]) and np.isnan(theta[1]) and -10 < x[1] < -5
    x, p, *_ = timeline_data((), now, 0.8)
    assert list(x) == [-30.0, 0.0] and np.all(np.isnan(p))


def test_the_simulated_robots_link_and_reconnect() -> None:
    from woz.robot import SimulatedRobot

    robot = SimulatedRobot()
    try:
        time.sleep(0.2)
        link = link_state(robot, time.time_ns())
        assert (link.kind, link.connected) == ("simulated", True)
        assert link.last_message_s is not None and link.last_message_s < 1.0
        assert reconnect(robot) == "simulated robot: always connected"
        robot.disconnect("drill")
        assert "simulated robot: **drill**" in health_markdown((), {}, link_state(robot, time.time_ns()), True)
        assert reconnect(robot) == "simulated robot: link restored" and robot.health().connected
        text = health_markdown((("/camera/depth/image_raw", 15.0),), {"/tf": 3}, link, True)
        assert "simulated robot: always connected" in text
        assert "| `/camera/depth/image_raw` | 15.0 | 0 |" in text and "| `/tf` | 0.0 | **3** |" in text
    finally:
        robot.close()


def test_reconnect_gives_a_rosbridge_robot_a_new_working_link() -> None:
    pytest.importorskip("roslibpy")
    from pipelines.study.cues import load_cues, plan_cue
    from woz.rosbridge import RosbridgeRobot, RosRobotConfig, parse_url

    from .rosbridge_server import FakeRosbridge
    from .woz_helpers import wait_until

    bridge = FakeRosbridge().start()
    robot = RosbridgeRobot(parse_url(bridge.url), RosRobotConfig(reconnect_max_s=60.0))
    try:
        wait_until(lambda: robot.health().connected, 10, "the link")
        assert link_state(robot, time.time_ns()).kind == robot.name
        bridge.drop(1.0)
        wait_until(lambda: not robot.health().connected, 5, "the link lost")
        assert "DISCONNECTED" in health_markdown((), {}, link_state(robot, time.time_ns()), True)
        time.sleep(1.2)  # the bridge is back; the old link waits for its next retry
        assert reconnect(robot) == f"{robot.name}: reconnecting"
        wait_until(lambda: robot.health().connected, 10, "the new link")
        assert bridge.connections >= 2
        cues = load_cues("default")
        robot.perform("n1", plan_cue(cues.get("neutral"), None, {}, (0.0, 0.0)))
        events: list = []
        wait_until(lambda: events.extend(robot.poll()[0]) or any(e.kind == "completed" for e in events), 15, "the cue")
        assert [e.kind for e in events if e.cue_id == "n1"] == ["acknowledged", "started", "completed"]
    finally:
        robot.close()
        bridge.stop()
