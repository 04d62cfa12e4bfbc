"""What becomes of a robot's cues, one way for every robot: queued, sent, then ``acknowledged``,
``started``, ``completed`` (or ``failed``, or ``refused`` while the head or the voice is busy).

The console queues a cue and sends it (``Robot.perform``); from there on ``CueLifecycle`` keeps the
phases, and a robot adapter only sends the goals and reports what it observes:

- a **head cue** (one at a time): acknowledged when the robot takes it (``head_taken``), or, for a
  trajectory sent to a controller (``head_sent``), at the first joint state that shows the head
  moving towards its goal; started once the head has moved more than ``MOVED_RAD`` from where it
  was; completed when the robot says its motion is done (``head_done``) or, for a trajectory, when
  its time is up and the head is at its last point; failed when no motion shows within the
  acknowledgement timeout or the goal is not reached in time (``tick``);
- a **timed cue** (words, a display mode): acknowledged and started when the robot takes it up
  (``take_up_timed``), completed when the line has been said or the display's flash time is up; a
  new display mode replaces a flash;
- ``cancel_all`` (Stop, a lost link) fails whatever runs, with the reason.

No I/O here: the adapters (``woz.robot.SimulatedRobot``, ``woz.rosbridge.RosbridgeRobot``) hold
the locks and call in.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

from pipelines.messages import RobotState
from pipelines.study.cues import CuePlan

EventKind = Literal["acknowledged", "refused", "started", "completed", "failed"]
MOVED_RAD = math.radians(0.2)  # a joint change larger than this is motion, not noise
TOWARDS_RAD = math.radians(0.05)  # closer to the goal by more than this: the controller is acting
KEEP_STATES = 1000  # joint states kept for a console that does not poll: the newest


@dataclass(frozen=True)
class RobotEvent:
    """What the robot reports about a command: accepted, refused, begun, finished (or failed)."""

    t_ns: int
    cue_id: str
    kind: EventKind
    detail: str = ""


@dataclass(frozen=True)
class DisplayState:
    """The passenger-information arrows (thesis §7.2.1): mode and whether they are lit now."""

    mode: str = "off"
    direction: str = "left"
    lit: bool = False


def moved(start: tuple[float, float], pan_rad: float, tilt_rad: float) -> bool:
    """Whether the head has left ``start`` (more than ``MOVED_RAD`` in (pan, tilt))."""
    return math.hypot(pan_rad - start[0], tilt_rad - start[1]) > MOVED_RAD


@dataclass
class Trajectory:
    """A head trajectory sent to a controller: timed points (t_s from sending, pan, tilt)."""

    points: Sequence[tuple[float, float, float]]
    sent_s: float
    """When it was published (monotonic)."""
    tolerance_rad: float
    ack_timeout_s: float
    goal_timeout_s: float
    goal: tuple[float, float] | None = None
    """The first point the head must move to (None: it is there already)."""
    d0: float = 0.0

    @property
    def total_s(self) -> float:
        return self.points[-1][0]

    @property
    def end(self) -> tuple[float, float]:
        return self.points[-1][1], self.points[-1][2]


@dataclass
class HeadCue:
    cue_id: str
    name: str
    start: tuple[float, float]
    trajectory: Trajectory | None = None
    """None: the robot says itself when the motion is done (``head_done``)."""
    active_ns: int | None = None  # when feedback was first looked at (events are no earlier)
    acked: bool = False
    started: bool = False


@dataclass
class TimedCue:
    cue_id: str
    kind: str  # "say" or "display"
    seconds: float
    t0: float | None
    """When it was taken up (monotonic; None: not yet)."""
    ack_detail: str = ""
    start_detail: str = ""
    done_detail: str = ""


@dataclass
class CueLifecycle:
    """The phases of one robot's cues (see the module docstring). Not thread-safe: the adapter locks."""

    events: list[RobotEvent] = field(default_factory=list)
    states: list[RobotState] = field(default_factory=list)
    last: RobotState | None = None
    head: HeadCue | None = None
    timed: list[TimedCue] = field(default_factory=list)
    display_plan: tuple[CuePlan, float] | None = None
    deferred: list[tuple[str, EventKind, str]] = field(default_factory=list)

    def emit(self, t_ns: int, cue_id: str, kind: EventKind, detail: str = "") -> None:
        self.events.append(RobotEvent(t_ns, cue_id, kind, detail))

    def take(self) -> tuple[list[RobotEvent], list[RobotState]]:
        """Events and joint states since the last call (oldest first)."""
        events, states = self.events, self.states
        self.events, self.states = [], []
        return events, states

    def joint_state(self, state: RobotState) -> None:
        """A joint state the robot reported (kept for ``take``; the newest ``KEEP_STATES``)."""
        self.last = state
        self.states.append(state)
        if len(self.states) > KEEP_STATES:
            del self.states[:-KEEP_STATES]

    # -- head cues ----------------------------------------------------------------------------

    @property
    def head_busy(self) -> str | None:
        """The head cue running (None: the head is free)."""
        return None if self.head is None else self.head.name

    def head_taken(self, t_ns: int, cue_id: str, name: str, start: tuple[float, float]) -> None:
        """The robot has taken a head cue (it reports the motion's end with ``head_done``)."""
        self.emit(t_ns, cue_id, "acknowledged")
        self.head = HeadCue(cue_id, name, start, acked=True)

    def head_sent(self, cue_id: str, name: str, start: tuple[float, float], trajectory: Trajectory) -> None:
        """A trajectory has gone to the head's controller: its phases come from the joint states."""
        tol = trajectory.tolerance_rad
        trajectory.goal = next(
            ((p, q) for _t, p, q in trajectory.points if math.hypot(p - start[0], q - start[1]) > tol), None
        )
        if trajectory.goal is not None:
            trajectory.d0 = math.hypot(trajectory.goal[0] - start[0], trajectory.goal[1] - start[1])
        self.head = HeadCue(cue_id, name, start, trajectory)

    def head_moved(self, t_ns: int, pan_rad: float, tilt_rad: float) -> None:
        """The head's pose now, for the head cue's start."""
        hc = self.head
        if hc is not None and not hc.started and moved(hc.start, pan_rad, tilt_rad):
            if not hc.acked:
                hc.acked = True
                self.emit(t_ns, hc.cue_id, "acknowledged", "joint states move towards the goal")
            hc.started = True
            self.emit(t_ns, hc.cue_id, "started")

    def head_done(self, t_ns: int) -> None:
        """The robot says the head cue's motion is done."""
        hc = self.head
        if hc is None:
            return
        if not hc.started:
            self.emit(t_ns, hc.cue_id, "started", "no motion needed")
        self.emit(t_ns, hc.cue_id, "completed")
        self.head = None

    def follow(self, inbox: Sequence[tuple[RobotState, float]], now_ns: int, now_s: float) -> None:
        """Joint states (with their monotonic receipt times) since the last call, for a trajectory cue;
        then the trajectory's timeouts at ``now_s``."""
        hc = self.head
        if hc is None or hc.trajectory is None:
            return
        tr = hc.trajectory
        if hc.active_ns is None:
            hc.active_ns = now_ns
            if tr.goal is None:
                self.emit(now_ns, hc.cue_id, "acknowledged", "already at the goal")
                self.emit(now_ns, hc.cue_id, "started", "no motion needed")
                hc.acked = hc.started = True
        for state, rx in inbox:
            if rx < tr.sent_s:
                continue  # from before the command
            t = max(state.t_ns, hc.active_ns)
            pan, tilt = state.positions_rad[0], state.positions_rad[1]
            if (
                tr.goal is not None
                and not hc.acked
                and tr.d0 - math.hypot(tr.goal[0] - pan, tr.goal[1] - tilt) > TOWARDS_RAD
            ):
                hc.acked = True
                self.emit(t, hc.cue_id, "acknowledged", "joint states move towards the goal")
            self.head_moved(t, pan, tilt)
            at_end = math.hypot(pan - tr.end[0], tilt - tr.end[1]) <= tr.tolerance_rad
            if hc.started and at_end and rx - tr.sent_s >= tr.total_s:
                self.emit(t, hc.cue_id, "completed")
                self.head = None
                return
        self._timeouts(hc, tr, now_ns, now_s)

    def _timeouts(self, hc: HeadCue, tr: Trajectory, now_ns: int, now_s: float) -> None:
        elapsed = now_s - tr.sent_s
        if not hc.acked and elapsed > tr.ack_timeout_s:
            self.emit(now_ns, hc.cue_id, "failed", f"no motion towards the goal within {tr.ack_timeout_s:g} s")
            self.head = None
        elif tr.goal is None and elapsed >= tr.total_s:
            self.emit(now_ns, hc.cue_id, "completed")
            self.head = None
        elif elapsed > tr.total_s + tr.goal_timeout_s:
            pan, tilt = (0.0, 0.0) if self.last is None else self.last.positions_rad[:2]
            off = math.degrees(math.hypot(pan - tr.end[0], tilt - tr.end[1]))
            self.emit(now_ns, hc.cue_id, "failed", f"the head did not reach its goal ({off:.1f}° off)")
            self.head = None

    # -- words and displays -------------------------------------------------------------------

    def timed_sent(
        self, cue_id: str, plan: CuePlan, seconds: float, now_s: float, ack: str = "", start: str = "", done: str = ""
    ) -> None:
        """Words or a display mode sent (``ack``, ``start``, ``done``: the events' details). A display
        mode replaces a flash under way (which then has no ending)."""
        kind = "say" if plan.text else "display"
        if kind == "display":
            self.timed = [c for c in self.timed if c.kind != "display"]
            self.display_plan = (plan, now_s)
        self.timed.append(TimedCue(cue_id, kind, seconds, None, ack, start, done))

    def take_up_timed(self, t_ns: int, now_s: float) -> None:
        """Words and displays sent since the last call are acknowledged and started now."""
        for c in self.timed:
            if c.t0 is None:
                c.t0 = now_s
                self.emit(t_ns, c.cue_id, "acknowledged", c.ack_detail)
                self.emit(t_ns, c.cue_id, "started", c.start_detail)

    def observe_timed(self, t_ns: int, now_s: float, speaking: bool | None = None) -> None:
        """End the timed cues whose time is up (a line: once ``speaking`` is False, where the robot knows)."""
        still = []
        for c in self.timed:
            if c.t0 is not None and (
                not speaking if c.kind == "say" and speaking is not None else now_s - c.t0 >= c.seconds
            ):
                self.emit(t_ns, c.cue_id, "completed", c.done_detail)
            else:
                still.append(c)
        self.timed = still

    def display(self, now_s: float) -> DisplayState:
        if self.display_plan is None:
            return DisplayState()
        plan, t0 = self.display_plan
        return DisplayState(plan.display_mode, plan.direction, plan.arrows_lit(now_s - t0))

    def cancel_all(self, t_ns: int | None, why: str) -> None:
        """Fail every cue under way (Stop, a lost link); ``t_ns`` None: stamped at the next ``flush``."""
        running = ([self.head.cue_id] if self.head is not None else []) + [c.cue_id for c in self.timed]
        for cue_id in running:
            if t_ns is None:
                self.later(cue_id, "failed", why)
            else:
                self.emit(t_ns, cue_id, "failed", why)
        self.head, self.timed = None, []

    def later(self, cue_id: str, kind: EventKind, detail: str = "") -> None:
        """An event decided while a command is being sent, stamped at the next ``flush``: never
        before the console has noted the command as sent."""
        self.deferred.append((cue_id, kind, detail))

    def flush(self, t_ns: int) -> None:
        for cue_id, kind, detail in self.deferred:
            self.emit(t_ns, cue_id, kind, detail)
        self.deferred = []
