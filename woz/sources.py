"""Sensor sources of the live console: frames in real time, stamped with the wall clock.

``SimSource`` renders a scenario of the synthetic world, stepped together with the simulated
robot it drives; ``ReplaySource`` plays a recorded session back as if live. Each yields
``SensorFrame``s: the frame's depth and colour, the camera pose, and what to record of it.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipelines.messages import ColorFrame, DepthFrame, Message, PersonTruth, ProtocolEvent, RobotState, Transform
from pipelines.session import Session, SessionError
from pipelines.session.metadata import SceneLayout
from pipelines.session.poses import CameraPoses
from pipelines.sim.layout import session_layout
from pipelines.sim.run import SimConfig, Simulation

from .robot import SimulatedRobot


@dataclass(frozen=True, eq=False)
class SensorFrame:
    """One frame of the source, stamped with the wall clock, and what to record of it."""

    t_ns: int
    index: int
    depth: DepthFrame | None
    color: ColorFrame | None
    T_base_optical: np.ndarray | None
    record: tuple[tuple[Message, str | None], ...] = ()
    """Messages to record with their topics (None: the default one)."""
    sim_events: tuple[ProtocolEvent, ...] = ()


def restamp(msg: Any, dt_ns: int) -> Any:
    """The message moved in time by ``dt_ns`` (onto the wall clock)."""
    return dataclasses.replace(msg, t_ns=int(msg.t_ns) + dt_ns)


class Source(ABC):
    """A stream of sensor frames in real time."""

    label: str = "live"
    """For the session metadata's ``source``: ``sim:<scenario>``, ``replay:<file>``."""
    layout: SceneLayout = SceneLayout()
    rate_hz: float = 30.0
    finished: bool = False
    """The source has no more frames (a replay at its end)."""
    condition: str | None = None
    """The scenario's condition (a simulation), for the record."""

    def config(self) -> dict[str, Any]:
        return {}

    def static(self, t_ns: int) -> list[Transform]:
        """The fixed cameras' mounting (``/tf_static``), stamped ``t_ns``."""
        return []

    @abstractmethod
    def frames(self, stop: threading.Event) -> Iterator[SensorFrame]: ...

    def close(self) -> None:  # noqa: B027 - nothing to release by default
        pass


class SimSource(Source):
    """The synthetic world (a scenario) rendered in real time, its robot driven by the console.

    The simulated robot moves its head in real time between frames (``woz.robot.SimulatedRobot``);
    each frame renders the world with the head as it is then. At 640x480 a frame takes ~40 ms to
    render here, hence 15 Hz by default.
    ``seconds`` is how much of the scenario is scripted (its people come and go until then).
    """

    def __init__(
        self,
        scenario: str,
        *,
        seed: int = 0,
        condition: str | None = None,
        rate_hz: float = 15.0,
        seconds: float = 1800.0,
        people: int | None = None,
        mute: bool = False,
    ) -> None:
        from pipelines.sim.scenarios import SCENARIOS

        cls = SCENARIOS[scenario]
        cond = condition if condition in cls.conditions else None  # a protocol condition the scenario lacks
        self.sim_config = SimConfig(scenario, seconds, seed, "test", people, cond, rate_hz)
        self.sim = Simulation(self.sim_config, operator=True)
        self.robot = SimulatedRobot(self.sim, mute=mute)
        self.rate_hz = rate_hz
        self.label = f"sim:{scenario}"
        self.layout = self.sim.scenario.layout()
        self.condition = self.sim.scenario.condition

    def config(self) -> dict[str, Any]:
        c = dataclasses.asdict(self.sim_config)
        c.pop("sensor", None)
        return {"sim": {**c, "condition": self.condition, "operator": True}}

    def static(self, t_ns: int) -> list[Transform]:
        return [dataclasses.replace(m, t_ns=t_ns) for m in self.sim.static_messages() if isinstance(m, Transform)]

    def frames(self, stop: threading.Event) -> Iterator[SensorFrame]:
        period = 1.0 / self.rate_hz
        t0 = time.monotonic()
        while not stop.is_set():
            # Keep the simulated clock on the wall clock: when rendering falls behind (a moving
            # head's camera sees the room anew each frame, ~0.2 s here), people and robot still
            # advance frame by frame, and only the newest frame is rendered.
            behind = int((time.monotonic() - t0) / period) - self.sim.frame
            events: list[ProtocolEvent] = []
            for _ in range(min(max(0, behind - 1), 30)):
                t_skip = time.time_ns()
                skipped = self.sim.step(render=False)
                dt = t_skip - skipped.t_ns
                events += [restamp(m, dt) for m in skipped.messages if isinstance(m, ProtocolEvent)]
            if behind > 31:  # hopelessly behind (the machine was suspended): start afresh
                t0 = time.monotonic() - self.sim.frame * period
            t_capture = time.time_ns()  # the world as it is now; the frame is ready ~40-300 ms later
            st = self.sim.step()
            dt = t_capture - st.t_ns
            depth = color = None
            pose = None
            rec: list[tuple[Message, str | None]] = []
            for m in st.messages:
                if isinstance(m, RobotState):
                    continue  # the robot publishes its own joint states
                m = restamp(m, dt)
                if isinstance(m, Transform):
                    pose = m.T_parent_child
                    rec.append((m, "/tf"))
                elif isinstance(m, ProtocolEvent):
                    events.append(m)
                elif isinstance(m, DepthFrame | ColorFrame | PersonTruth):
                    if isinstance(m, DepthFrame) and depth is None:
                        depth = m
                    elif isinstance(m, ColorFrame) and color is None:
                        color = m
                    rec.append((m, None))
            if pose is None and depth is not None:
                rig = next(r for r in self.sim.scenario.rigs if r.name == depth.camera)
                pose = rig.T_base_camera()
            yield SensorFrame(st.t_ns + dt, self.sim.frame - 1, depth, color, pose, tuple(rec), tuple(events))
            stop.wait(max(0.0, t0 + self.sim.frame * period - time.monotonic()))

    def close(self) -> None:
        self.robot.close()


class ReplaySource(Source):
    """A recorded session played back as if live: its depth, colour, camera poses and (for a
    simulated session) ground truth, paced by their recorded times and stamped anew.

    The recorded robot is not replayed (the console's robot publishes its own joint states),
    and the camera pose is the recorded one, whatever the console's robot does."""

    def __init__(self, path: Path, *, speed: float = 1.0, loop: bool = False) -> None:
        self.path = Path(path)
        self.session = Session.open(self.path)
        cams = self.session.cameras()
        if not cams:
            self.session.close()
            raise SessionError(f"{self.path}: no depth stream to replay")
        self.camera = cams[0]
        self.speed, self.loop = speed, loop
        s = self.session
        self.topics = [s.depth(self.camera).channel.topic]
        try:
            self.topics.append(s.color(self.camera).channel.topic)
        except SessionError:
            pass
        self.topics += [t for t in ("/tf", PersonTruth.default_topic) if t in s.topics]
        self._static = {t.child_frame: t for t in s.static_transforms()}
        d = s.depth(self.camera)
        self.rate_hz = max(1.0, (len(d) - 1) / max(1e-9, (d.t_ns[-1] - d.t_ns[0]) / 1e9)) if len(d) > 1 else 30.0
        self.label = f"replay:{self.path.name}"
        self.layout = self._layout()

    def _layout(self) -> SceneLayout:
        layout, condition = session_layout(self.session)
        self.condition = condition or self.condition
        return layout

    def config(self) -> dict[str, Any]:
        return {"replay": {"file": str(self.path), "camera": self.camera, "speed": self.speed, "loop": self.loop}}

    def static(self, t_ns: int) -> list[Transform]:
        return [dataclasses.replace(t, t_ns=t_ns) for t in self._static.values()]

    def frames(self, stop: threading.Event) -> Iterator[SensorFrame]:
        index = 0
        while not stop.is_set():
            t_first: int | None = None
            wall0 = time.monotonic()
            poses = CameraPoses(self._static.values())
            group: list[Message] = []
            for m in self.session.messages(self.topics):
                if stop.is_set():
                    return
                if isinstance(m, Transform):
                    poses.add(m)
                if group and m.t_ns != group[0].t_ns:
                    t_first = group[0].t_ns if t_first is None else t_first
                    out = self._frame(group, poses, t_first, wall0, index, stop)
                    if out is not None:
                        yield out
                        index += 1
                    group = []
                group.append(m)
            if group:
                t_first = group[0].t_ns if t_first is None else t_first
                out = self._frame(group, poses, t_first, wall0, index, stop)
                if out is not None:
                    yield out
                    index += 1
            if not self.loop:
                self.finished = True
                return

    def _frame(
        self, group: list[Message], poses: CameraPoses, t_first: int, wall0: float, index: int, stop: Any
    ) -> SensorFrame | None:
        depth = next((m for m in group if isinstance(m, DepthFrame)), None)
        if depth is None:
            return None
        stop.wait(max(0.0, wall0 + (depth.t_ns - t_first) / 1e9 / self.speed - time.monotonic()))
        dt = time.time_ns() - depth.t_ns
        pose = poses.at(depth.frame_id, depth.t_ns)
        color = next((m for m in group if isinstance(m, ColorFrame)), None)
        rec: list[tuple[Message, str | None]] = []
        for m in group:
            if isinstance(m, DepthFrame | ColorFrame | PersonTruth):
                rec.append((restamp(m, dt), None))
            elif isinstance(m, Transform):
                rec.append((restamp(m, dt), "/tf"))
        d2 = next(m for m, _ in rec if isinstance(m, DepthFrame))
        c2 = next((m for m, _ in rec if isinstance(m, ColorFrame)), None) if color is not None else None
        return SensorFrame(depth.t_ns + dt, index, d2, c2, None if pose is None else pose.T_parent_child, tuple(rec))

    def close(self) -> None:
        self.session.close()
