"""``RosbridgeRobot``: a ROS robot's head, speech, lights and display through rosbridge (``woz.robot.Robot``)."""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Sequence
from typing import Any

from pipelines.messages import RobotState
from pipelines.robot_model import MAX_HEAD_SPEED_RAD_S
from pipelines.study.cues import CuePlan, HeadGoal

from ..cue_lifecycle import CueLifecycle, Trajectory
from ..robot import (
    JOINTS,
    LIGHTS,
    REST_PAN_TILT_RAD,
    DisplayState,
    Robot,
    RobotEvent,
    RobotHealth,
    RobotUnavailableError,
    Speech,
)
from .convert import _duration, _stamp_is_ros2, head_points
from .link import BridgeUrl, Clock, RosRobotConfig, _Link


class RosbridgeRobot(Robot):
    """A ROS robot through rosbridge (see the module docstring)."""

    def __init__(self, url: BridgeUrl, cfg: RosRobotConfig | None = None, *, clock: Clock = time.time_ns) -> None:
        self.cfg = cfg = cfg or RosRobotConfig()
        self.url = url
        self.name = str(url)
        self.head_position_m = (0.0, 0.0, cfg.head_height_m)
        self.rest_pan_tilt_rad = REST_PAN_TILT_RAD
        self._clock = clock
        self._cmd = threading.Lock()  # one command at a time; held while publishing, never in callbacks
        self._io = threading.Lock()  # state shared with roslibpy's thread; never held while calling roslibpy
        self._ros2: bool | None = {0: None, 1: False, 2: True}[cfg.ros_version]
        self._inbox: list[tuple[RobotState, float]] = []
        self._life = CueLifecycle()  # under _io; events decided while sending are stamped at the next poll
        self._last: RobotState | None = None
        self._last_rx: float | None = None
        self._lost = False  # the link dropped since the last poll
        self._speech_until: float | None = None
        self._speech_text = ""
        self._lights = "off"
        self._connect()

    def _connect(self) -> None:
        """A link to rosbridge with the robot's topics advertised and its joint states subscribed."""
        cfg = self.cfg
        self._link = _Link(self.url, cfg.reconnect_max_s, on_close=self._on_link_lost)
        self._head_topic = self._link.topic(cfg.head_topic, "trajectory_msgs/JointTrajectory")
        self._speech_topic = self._link.topic(cfg.speech_topic, "std_msgs/String") if cfg.speech_topic else None
        self._speech_stop = self._link.topic(cfg.speech_stop_topic, "std_msgs/Empty") if cfg.speech_stop_topic else None
        self._lights_topic = self._link.topic(cfg.lights_topic, "std_msgs/String") if cfg.lights_topic else None
        self._display_topic = self._link.topic(cfg.display_topic, "std_msgs/String") if cfg.display_topic else None
        for t in (self._head_topic, self._speech_topic, self._speech_stop, self._lights_topic, self._display_topic):
            if t is not None:
                t.advertise()
        self._js_topic = self._link.topic(cfg.joint_states_topic, "sensor_msgs/JointState", queue_length=1)
        self._js_topic.subscribe(self._on_joint_state)

    def reconnect(self) -> None:
        """A new link now, instead of waiting for the old one's next retry (its backoff grows to
        ``reconnect_max_s``); the old link is closed (a loss it had was reported already, and a cue
        running goes on being followed through the new link's joint states)."""
        with self._cmd:  # no command is half sent on the old link
            with self._io:  # the old link's loss ends what ran on it, not what the new one will carry
                if self._lost:
                    self._lost = False
                    self._life.cancel_all(self._clock(), "link lost")
            old = self._link
            self._connect()
        old.close()

    def wait_connected(self, timeout_s: float | None = None) -> bool:
        """Whether the websocket is up within ``timeout_s`` (default: the config's connect timeout)."""
        return self._link.wait_connected(self.cfg.connect_timeout_s if timeout_s is None else timeout_s)

    # -- callbacks (roslibpy's thread) ------------------------------------------------------

    def _on_joint_state(self, msg: dict[str, Any]) -> None:
        t, mono = self._clock(), time.monotonic()
        names = [str(n) for n in msg.get("name") or ()]
        pos = [float(p) for p in msg.get("position") or ()]
        cfg = self.cfg
        if cfg.pan_joint not in names or cfg.tilt_joint not in names or len(pos) != len(names):
            return  # another group's joints (robots often publish them apart)
        pan = cfg.pan_sign * pos[names.index(cfg.pan_joint)]
        tilt = cfg.tilt_sign * pos[names.index(cfg.tilt_joint)]
        others = [(n, p) for n, p in zip(names, pos, strict=True) if n not in (cfg.pan_joint, cfg.tilt_joint)]
        state = RobotState(t, (*JOINTS, *(n for n, _ in others)), (pan, tilt, *(p for _, p in others)))
        with self._io:
            if self._ros2 is None:
                self._ros2 = _stamp_is_ros2(msg)
            moved = self._last is None or self._last.positions_rad[:2] != state.positions_rad[:2]
            self._last, self._last_rx = state, mono
            self._inbox.append((state, mono))
            if len(self._inbox) > 1000:  # nobody polls: keep the newest only
                del self._inbox[:-1000]
        if moved:
            self._state_changed()  # the live view draws the head now

    def _on_link_lost(self) -> None:
        with self._io:
            self._lost = True

    # -- the interface ----------------------------------------------------------------------

    def health(self) -> RobotHealth:
        with self._io:
            last = self._last_rx
        if not self._link.connected:
            what = "link lost, reconnecting" if self._link.ever_connected.is_set() else "connecting"
            return RobotHealth(False, f"{self.url}: {what}")
        if last is None:
            return RobotHealth(False, f"no joint states on {self.cfg.joint_states_topic} yet")
        age = time.monotonic() - last
        if age > self.cfg.joint_state_timeout_s:
            return RobotHealth(False, f"no joint states on {self.cfg.joint_states_topic} for {age:.1f} s")
        return RobotHealth(True, "")

    def _check_link(self) -> None:
        h = self.health()
        if not h.connected:
            raise RobotUnavailableError(f"robot disconnected: {h.detail}")

    def perform(self, cue_id: str, plan: CuePlan) -> None:
        with self._cmd:
            self._check_link()
            if plan.cancel_queue:
                self._stop(cue_id, plan.cue, plan.goals)
            elif plan.goals:
                with self._io:
                    busy = self._life.head_busy
                if busy is not None:
                    self._defer(cue_id, "refused", f"head busy with {busy}")
                    return
                self._send_head(cue_id, plan.cue, plan.goals)
            elif plan.text:
                if self._speech_topic is None:
                    self._defer(cue_id, "failed", "no speech topic configured")
                    return
                if self.speaking:
                    self._defer(cue_id, "refused", "already speaking")
                    return
                self._link.publish(self._speech_topic, {"data": plan.text})
                seconds = Speech.seconds_for(plan.text)
                with self._io:
                    now = time.monotonic()
                    self._speech_text, self._speech_until = plan.text, now + seconds
                    start = f"published on {self.cfg.speech_topic}"
                    self._life.timed_sent(cue_id, plan, seconds, now, "published", start, "estimated")
            elif plan.display_mode:
                if self._display_topic is None:
                    self._defer(cue_id, "failed", "no display topic configured")
                    return
                shown = {
                    "mode": plan.display_mode,
                    "direction": plan.direction,
                    "flash_hz": plan.flash_hz,
                    "flashes": plan.flashes,
                }
                self._link.publish(self._display_topic, {"data": json.dumps(shown)})
                with self._io:
                    self._life.timed_sent(
                        cue_id, plan, plan.duration_s, time.monotonic(), "published", plan.display_mode
                    )
            else:
                self._defer(cue_id, "failed", f"nothing to do for a {plan.kind} cue")

    def stop(self, cue_id: str = "stop") -> None:
        with self._cmd:
            self._check_link()
            self._stop(cue_id, "stop", (HeadGoal(*self.rest_pan_tilt_rad, MAX_HEAD_SPEED_RAD_S),))

    def set_lights(self, colour: str) -> None:
        if colour not in LIGHTS:
            raise ValueError(f"lights: {colour!r} is not one of {', '.join(LIGHTS)}")
        with self._cmd:
            self._check_link()
            if self._lights_topic is None:
                raise RobotUnavailableError("no lights topic configured")
            self._link.publish(self._lights_topic, {"data": colour})
            self._lights = colour

    def poll(self) -> tuple[list[RobotEvent], list[RobotState]]:
        now_ns, mono = self._clock(), time.monotonic()
        with self._io:
            inbox, self._inbox = self._inbox, []
            for state, _ in inbox:
                self._life.joint_state(state)
            if self._lost:
                self._lost = False
                self._life.cancel_all(self._clock(), "link lost")
            self._life.flush(now_ns)
            self._life.follow(inbox, now_ns, mono)
            self._life.take_up_timed(now_ns, mono)
            self._life.observe_timed(now_ns, mono)
            return self._life.take()

    def joint_state(self) -> RobotState | None:
        return self._last

    @property
    def speaking(self) -> str:
        with self._io:
            live = self._speech_until is not None and time.monotonic() < self._speech_until
            return self._speech_text if live else ""

    @property
    def display(self) -> DisplayState:
        with self._io:
            return self._life.display(time.monotonic())

    @property
    def lights(self) -> str:
        return self._lights

    @property
    def pan_tilt_rad(self) -> tuple[float, float]:
        s = self._last
        return (0.0, 0.0) if s is None else (s.positions_rad[0], s.positions_rad[1])

    def close(self) -> None:
        self._link.close()

    # -- commands ---------------------------------------------------------------------------

    def _defer(self, cue_id: str, kind: str, detail: str = "") -> None:
        with self._io:
            self._life.later(cue_id, kind, detail)  # type: ignore[arg-type]

    def _send_head(self, cue_id: str, name: str, goals: Sequence[HeadGoal]) -> None:
        with self._io:
            last, ros2 = self._last, bool(self._ros2)
        if last is None:
            raise RobotUnavailableError(f"robot disconnected: no joint states on {self.cfg.joint_states_topic}")
        start = (last.positions_rad[0], last.positions_rad[1])
        points = head_points(start, goals)
        cfg = self.cfg
        msg = {
            "joint_names": [cfg.pan_joint, cfg.tilt_joint],
            # positions only: the controller interpolates linearly, at the speed the timing implies
            # (zero velocities at the points would make it a spline, up to 1.5x faster in between)
            "points": [
                {"positions": [cfg.pan_sign * p, cfg.tilt_sign * q], "time_from_start": _duration(t, ros2)}
                for t, p, q in points
            ],
        }
        self._link.publish(self._head_topic, msg)
        tol = math.radians(cfg.goal_tolerance_deg)
        trajectory = Trajectory(points, time.monotonic(), tol, cfg.ack_timeout_s, cfg.goal_timeout_s)
        with self._io:
            self._life.head_sent(cue_id, name, start, trajectory)

    def _stop(self, cue_id: str, name: str, goals: Sequence[HeadGoal]) -> None:
        why = f"stopped by {cue_id}"
        with self._io:
            self._life.cancel_all(None, why)
            self._speech_until, self._speech_text = None, ""
        if self._speech_stop is not None:
            self._link.publish(self._speech_stop, {})
        self._send_head(cue_id, name, goals)  # a new trajectory replaces the one under way
