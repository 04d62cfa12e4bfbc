"""The live loop's eyes: the sensor thread (frames from the source, in real time) and the perception
thread (the Read pipeline, or the simulator's truth, on the newest frame).

- **sensor**: frames from the source in real time (the synthetic world, stepped together with the
  simulated robot, or a recorded session replayed as if live), stamped with the wall clock and
  recorded; the newest is kept for the perception thread and the live view;
- **perception**: ``Perception`` on the newest frame (frames that arrive while it works are skipped,
  so it runs at whatever rate the machine allows, up to ``pipeline_hz``); its records (each
  person's head-yaw estimate) are recorded, and what it saw goes to the control thread.
"""

from __future__ import annotations

import queue
import threading
import time
from collections import deque
from collections.abc import Iterator

import numpy as np

from viewer.frame import SceneFrame, view_cloud

from ..perception import Perceived, Perception
from ..robot import Robot
from ..sources import SensorFrame, Source
from .config import SIM_EVENTS_TOPIC
from .journal import Journal


class Rate:
    """Events per second over the last ``window_s``."""

    def __init__(self, window_s: float = 2.0) -> None:
        self._t: deque[float] = deque()
        self._w = window_s

    def tick(self) -> None:
        now = time.monotonic()
        self._t.append(now)
        while self._t and now - self._t[0] > self._w:
            self._t.popleft()

    @property
    def hz(self) -> float:
        if len(self._t) < 2 or time.monotonic() - self._t[-1] > self._w:
            return 0.0
        return (len(self._t) - 1) / max(1e-9, self._t[-1] - self._t[0])


class Sensing:
    """The newest sensor frame and the newest perception of it; ``sensor_loop`` and
    ``perception_loop`` are the bodies of their threads, which run until ``stop`` is set."""

    def __init__(
        self,
        source: Source,
        perception: Perception,
        robot: Robot,
        journal: Journal,
        stop: threading.Event,
        pipeline_hz: float,
        cloud_stride: int,
    ) -> None:
        self.source = source
        self.perception = perception
        self.robot = robot
        self.journal = journal
        self._stop = stop
        self.pipeline_hz = pipeline_hz
        self.cloud_stride = cloud_stride
        self._frame_cv = threading.Condition()
        self.frame: SensorFrame | None = None
        """The newest sensor frame."""
        self.perceived: Perceived | None = None
        """The newest perception."""
        self._perceptions: queue.Queue[Perceived] = queue.Queue(maxsize=8)
        self.sensor_rate, self.pipeline_rate = Rate(), Rate()
        self.sim_events: deque[str] = deque(maxlen=12)
        """A simulated participant's recent scripted events, in words, newest first."""
        self._cloud_cache: tuple[int, np.ndarray, np.ndarray | None] | None = None
        self.robot_seq = 0
        """Counts the robot's changes of state (``Robot.on_state``): the view shows a moving head at once."""

    # -- the two threads ------------------------------------------------------------------------

    def sensor_loop(self) -> None:
        for f in self.source.frames(self._stop):
            self.sensor_rate.tick()
            for m, topic in f.record:
                self.journal.record(m, topic, sensor=True)
            for e in f.sim_events:
                self.journal.record(e, SIM_EVENTS_TOPIC)
                self.sim_events.appendleft(f"{e.kind} {e.value}" + (f" ({e.detail})" if e.detail else ""))
            with self._frame_cv:
                self.frame = f
                self._frame_cv.notify_all()
            if self._stop.is_set():
                break
        if self.source.finished:
            self.journal.note(self.journal.clock(), "info", f"{self.source.label}: end of the recording")

    def perception_loop(self) -> None:
        done = -1
        min_dt = 1.0 / self.pipeline_hz
        next_t = 0.0
        while not self._stop.is_set():
            self.wait_frame(done, 0.5)
            f = self.frame
            if self._stop.is_set():
                break
            if f is None or f.index == done:
                continue
            wait = next_t - time.monotonic()
            if wait > 0:
                self._stop.wait(wait)
                continue
            next_t = time.monotonic() + min_dt
            done = f.index
            out = self.perception(f)
            if out is None:
                continue
            p, records = out
            self.pipeline_rate.tick()
            for m in records:
                self.journal.record(m, sensor=True)
            self.perceived = p
            try:
                self._perceptions.put_nowait(p)
            except queue.Full:  # the control thread is behind: it will read the newest
                pass

    def robot_moved(self) -> None:
        """The robot's head moved (or its display changed): wake the live view (on the robot's thread)."""
        with self._frame_cv:
            self.robot_seq += 1
            self._frame_cv.notify_all()

    def wake(self) -> None:
        """Wake whoever waits for a frame (the loop is stopping)."""
        with self._frame_cv:
            self._frame_cv.notify_all()

    # -- reading (any thread) -------------------------------------------------------------------

    def perceptions(self) -> Iterator[Perceived]:
        """What was perceived since the last call, oldest first."""
        while True:
            try:
                yield self._perceptions.get_nowait()
            except queue.Empty:
                return

    def participant_head(self, now: int) -> tuple[float, float, float] | None:
        """Where the participant's head is (base frame), as perceived in the last 2 s."""
        p = self.perceived
        if p is None or p.participant is None or now - p.t_ns > 2e9:
            return None
        q = p.participant
        return q.head_m or (q.x_m, q.y_m, 1.55)

    def wait_frame(self, newer_than: int | None, timeout_s: float) -> None:
        with self._frame_cv:
            self._frame_cv.wait_for(
                lambda: self._stop.is_set() or (self.frame is not None and self.frame.index != newer_than), timeout_s
            )

    def wait_update(self, newer_than: int | None, robot_seq: int, timeout_s: float) -> None:
        """Block until a frame other than ``newer_than`` is the newest, or the robot's state counts on
        past ``robot_seq``, or the loop stops, or ``timeout_s`` passes."""
        with self._frame_cv:
            self._frame_cv.wait_for(
                lambda: (
                    self._stop.is_set()
                    or self.robot_seq != robot_seq
                    or (self.frame is not None and self.frame.index != newer_than)
                ),
                timeout_s,
            )

    def scene_frame(self) -> SceneFrame | None:
        f = self.frame
        if f is None or f.depth is None:
            return None
        cached = self._cloud_cache
        if cached is None or cached[0] != f.index:
            pts = view_cloud(f.depth, f.T_base_optical, self.cloud_stride)
            img = None if f.color is None else np.ascontiguousarray(f.color.rgb[::2, ::2])
            cached = self._cloud_cache = (f.index, pts, img)
        _index, pts, img = cached
        perceived = self.perceived
        pan, tilt = pan_tilt(self.robot)
        disp = self.robot.display
        people = perceived.people if perceived else ()
        return SceneFrame(f.t_ns, f.index, pts, people, pan, tilt, disp.mode, disp.lit, self.robot.lights, img)


def pan_tilt(robot: Robot) -> tuple[float, float]:
    """The robot's head pan and tilt now (rad; 0, 0 before its first joint state)."""
    js = robot.joint_state()
    if js is None:
        return 0.0, 0.0
    try:
        return js.position_rad("head_pan"), js.position_rad("head_tilt")
    except ValueError:
        return 0.0, 0.0
