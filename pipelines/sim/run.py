"""Running a scenario: frame by frame (live, for the WoZ console) or into a session file.

``Simulation.step()`` advances the world by one frame and returns everything a session
records: per camera the depth and colour frames, per person and camera the ground truth,
the robot's joints and camera pose, protocol events and what became of cues. ``record``
writes that as a normal session; ``Simulation.live()`` yields it in real time.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from pipelines.angles import wrap_rad
from pipelines.messages import (
    ColorFrame,
    CueCommand,
    CueEvent,
    DepthFrame,
    Message,
    PersonTruth,
    ProtocolEvent,
    RobotState,
    Transform,
)
from pipelines.robot_model import JOINTS, sensor_frame
from pipelines.session import SessionMetadata, SessionWriter
from pipelines.sim.behaviour import Agent
from pipelines.sim.camera import NoisePool, SensorModel
from pipelines.sim.people import PersonPose, Split, anatomy, population
from pipelines.sim.robot import Move
from pipelines.sim.scenarios import MATERIALS, SCENARIOS, Scenario
from pipelines.sim.world import CameraRig, World

__all__ = ["T0_NS", "SimConfig", "SimStep", "Simulation", "record", "truth"]

T0_NS = 1_767_225_600_000_000_000  # 2026-01-01 00:00 UTC: simulated sessions share one clock


@dataclass(frozen=True)
class SimConfig:
    """A simulated session (the resolved configuration is stored in the session)."""

    scenario: str
    seconds: float = 30.0
    seed: int = 0
    population: Split = "test"
    """Which identities appear: estimators are trained on ``train`` and evaluated on ``test``."""
    people: int | None = None
    """People in the scene at once (default: the scenario's; extra ones are passers-by)."""
    condition: str | None = None
    """The scenario's condition (default: drawn from the seed)."""
    rate_hz: float = 30.0
    sensor: SensorModel = field(default_factory=SensorModel)

    def __post_init__(self) -> None:
        if self.scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {self.scenario!r}; one of {', '.join(SCENARIOS)}")
        if not self.seconds > 0 or not self.rate_hz > 0:
            raise ValueError("seconds and rate_hz must be positive")
        if self.people is not None and self.people < 1:
            raise ValueError("people must be at least 1")


@dataclass
class SimStep:
    t_ns: int
    messages: list[Message]


def truth(
    agent: Agent,
    pose: PersonPose,
    gaze_name: str,
    scn: Scenario,
    rig: CameraRig,
    T_base_camera: np.ndarray,
    t_ns: int,
) -> PersonTruth:
    """Ground truth of one person as seen by one camera."""
    an = anatomy(agent.body, pose)
    cam = T_base_camera[:3, 3]
    T_sensor_base = np.linalg.inv(sensor_frame(T_base_camera))
    torso = T_sensor_base @ np.array([pose.x_m, pose.y_m, 0.0, 1.0])
    head = T_sensor_base @ np.append(an.head_center_m, 1.0)
    facing = an.R_head[:, 0]
    to_sensor = cam - an.head_center_m
    theta = wrap_rad(np.arctan2(facing[1], facing[0]) - np.arctan2(to_sensor[1], to_sensor[0]))
    p_cam = np.linalg.inv(T_base_camera) @ np.append(an.head_center_m, 1.0)
    k = rig.intrinsics
    in_view = bool(
        p_cam[2] > 0.4
        and 0 <= k.fx * p_cam[0] / p_cam[2] + k.cx < k.width
        and 0 <= k.fy * p_cam[1] / p_cam[2] + k.cy < k.height
    )
    category = scn.targets[gaze_name].category
    return PersonTruth(
        t_ns=t_ns,
        person_id=agent.track_id,
        identity=agent.body.identity,
        split=agent.body.split,
        camera=rig.name,
        x_m=float(torso[0]),
        y_m=float(torso[1]),
        head_x_m=float(head[0]),
        head_y_m=float(head[1]),
        head_z_m=float(head[2]),
        yaw_rad=float(theta),
        beta_rad=float(wrap_rad(pose.head_yaw_rad)),
        pitch_rad=float(pose.head_pitch_rad),
        roll_rad=float(pose.head_roll_rad),
        gaze_target=category,
        looking=category == "robot",
        in_view=in_view,
        posture=pose.posture,
        role="passer_by" if agent.role == "passer_by" else "participant",
    )


class Simulation:
    """A scenario running in the synthetic world, one frame per ``step()``.

    ``operator=True`` hands the robot to an operator (the WoZ console): the scenario's own cues
    and head moves are not performed, and cues come in through ``perform``.
    """

    def __init__(self, cfg: SimConfig, operator: bool = False) -> None:
        self.cfg = cfg
        self.operator = operator
        bodies = population(cfg.population)
        self.scenario = SCENARIOS[cfg.scenario](bodies, cfg.seed, cfg.seconds, cfg.people, cfg.condition)
        self.scenario.autonomous_robot = not operator
        self.world = World(MATERIALS, self.scenario.static, bodies, cfg.sensor)
        self.noise = NoisePool(np.random.default_rng([cfg.seed, 7]))
        self.frame = 0
        self.n_frames = round(cfg.seconds * cfg.rate_hz)
        self._event_i = 0
        self._cue_i = 0
        self._cue_n = 0
        self._open_cues: dict[str, tuple[str, int]] = {}  # cue name -> (cue id, issued t_ns)
        self._looking: dict[int, bool] = {}
        self.after_robot: Callable[[], None] | None = None
        """Called in each ``step`` right after the robot has moved, before the cameras render (a
        live robot driver observes the head then, not a render later)."""
        self.drive_robot: Callable[[], tuple[float, float]] | None = None
        """A live driver that moves the head itself, in real time between frames (the WoZ console's
        simulated robot): called in each ``step`` in place of the head's one-frame step, it returns
        the head's pose now, which the frame renders and reports. None: the head moves here."""

    @property
    def t_s(self) -> float:
        return self.frame / self.cfg.rate_hz

    def t_ns(self, t_s: float) -> int:
        return T0_NS + round(t_s * 1e9)

    def static_messages(self) -> list[Message]:
        """What a session holds before the first frame: the fixed cameras' mounting."""
        scn = self.scenario
        return [
            Transform(T0_NS, "base_link", f"{rig.name}_depth_optical_frame", rig.T_base_camera())
            for i, rig in enumerate(scn.rigs)
            if not (scn.robot_mounted and i == 0)
        ]

    def cue(self, name: str, source: Literal["operator", "script", "gate"] = "operator") -> list[Message]:
        """Ask the robot for a cue now (``ja_left`` / ``ja_right``): the WoZ console calls this."""
        scn, t_ns = self.scenario, self.t_ns(self.t_s)
        self._cue_n += 1
        cue_id = f"sim-{self._cue_n}"
        side = {"ja_left": "left_object", "ja_right": "right_object"}.get(name)
        out: list[Message] = [CueCommand(t_ns, cue_id, name, source, target=side or "")]
        if side is None or side not in scn.targets:
            return [*out, CueEvent(t_ns, cue_id, name, "failed", 0, detail="no such object in this scenario")]
        x, y, _z = scn.targets[side].position_m
        head = np.array(scn.targets["robot"].position_m)
        pan = float(np.arctan2(y - head[1], x - head[0]))
        if not scn.robot.joint_attention(name, pan, self.t_s):
            return [*out, CueEvent(t_ns, cue_id, name, "suppressed", 0, detail="robot busy with another cue")]
        self._open_cues[name] = (cue_id, t_ns)
        participant_looking = any(v for v in self._looking.values())
        scn.on_cue(self.t_s, name, dict(self._looking))
        return [*out, CueEvent(t_ns, cue_id, name, "started", 0, participant_looking)]

    def perform(self, name: str, moves: list[Move], *, cancel: bool = False, social: bool = False) -> bool:
        """Start a cue of head moves now (a plan from ``pipelines.study.cues.plan_cue``); False if the
        head is busy with another cue (and ``cancel`` is not set).

        ``social``: the cue is one the simulated participants react to (a joint-attention glance):
        the scenario hears of it with who was Looking at that moment, as for ``cue``."""
        if not self.scenario.robot.perform(name, moves, self.t_s, cancel):
            return False
        if social:
            self.hear_cue(name)
        return True

    def hear_cue(self, name: str) -> None:
        """The scenario hears of a social cue now, with who was Looking at that moment (call it
        from the thread that steps the simulation)."""
        self.scenario.on_cue(self.t_s, name, dict(self._looking))

    def step(self, render: bool = True) -> SimStep:
        """Advance one frame and return its messages.

        ``render=False`` advances people, robot and events without rendering the cameras (no
        images, poses or ground truth): a real-time caller that has fallen behind catches up so."""
        cfg, scn = self.cfg, self.scenario
        t_s, dt = self.t_s, 1.0 / cfg.rate_hz
        t_ns = self.t_ns(t_s)
        msgs: list[Message] = []
        while not self.operator and self._cue_i < len(scn.cues) and scn.cues[self._cue_i].t_s <= t_s:
            msgs += self.cue(scn.cues[self._cue_i].name, "script")
            self._cue_i += 1
        if self.drive_robot is None:
            done = scn.robot.step(t_s, dt)
            pan, tilt = scn.robot.pan_rad, scn.robot.tilt_rad
        else:  # the driver moved the head (and reports its cues' ends itself)
            done, (pan, tilt) = None, self.drive_robot()
        if self.after_robot is not None:
            self.after_robot()
        if done in self._open_cues:
            cue_id, t0 = self._open_cues.pop(done)
            msgs.append(CueEvent(t_ns, cue_id, done, "completed", t_ns - t0))
        poses, gazes, active = {}, {}, []
        for a in scn.agents:
            if a.active(t_s):
                poses[a.body_index], gazes[a.track_id] = a.update(t_s, dt, scn.targets)
                active.append(a)
        self._looking = {
            a.track_id: scn.targets[gazes[a.track_id]].category == "robot" for a in active if a.role == "participant"
        }
        for i, rig in enumerate(scn.rigs if render else ()):
            moving = scn.robot_mounted and i == 0
            T = rig.T_base_camera(pan, tilt) if moving else rig.T_base_camera()
            if moving:
                msgs.append(Transform(t_ns, "base_link", f"{rig.name}_depth_optical_frame", T))
            f = self.world.render(rig, T, poses, self.noise)
            frame_id = f"{rig.name}_depth_optical_frame"
            msgs.append(DepthFrame(t_ns, f.depth_mm, rig.intrinsics, rig.name, frame_id))
            msgs.append(ColorFrame(t_ns, f.rgb, rig.intrinsics, rig.name, frame_id))
            for a in active:
                msgs.append(truth(a, poses[a.body_index], gazes[a.track_id], scn, rig, T, t_ns))
        if scn.robot_mounted:
            msgs.append(RobotState(t_ns, JOINTS, (pan, tilt)))
        events = list(scn.events[self._event_i :])
        due = [e for e in events if e.t_s <= t_s]
        self._event_i += len(due)
        for e in due + scn.tick(t_s):
            msgs.append(ProtocolEvent(self.t_ns(e.t_s) if e.t_s <= t_s else t_ns, e.kind, e.value, e.detail))  # type: ignore[arg-type]
        self.frame += 1
        return SimStep(t_ns, msgs)

    def frames(self) -> Iterator[SimStep]:
        """Every frame of the configured duration, as fast as it renders."""
        while self.frame < self.n_frames:
            yield self.step()

    def truth_frames(self) -> Iterator[tuple[DepthFrame, np.ndarray | None, list[PersonTruth]]]:
        """Every frame as (depth, camera pose, ground truth for that camera), for training."""
        for st in self.frames():
            poses = {m.child_frame: m.T_parent_child for m in st.messages if isinstance(m, Transform)}
            truths = [m for m in st.messages if isinstance(m, PersonTruth)]
            for m in st.messages:
                if isinstance(m, DepthFrame):
                    rig = next(r for r in self.scenario.rigs if r.name == m.camera)
                    pose = poses.get(m.frame_id, rig.T_base_camera())
                    yield m, pose, [t for t in truths if t.camera == m.camera]

    def live(self) -> Iterator[SimStep]:
        """Frames paced to real time (the live source of the WoZ console); runs until closed."""
        start = time.monotonic()
        while True:
            yield self.step()
            time.sleep(max(0.0, start + self.frame / self.cfg.rate_hz - time.monotonic()))


Progress = Callable[[Iterator[SimStep], int], Iterator[SimStep]]


def record(cfg: SimConfig, out: str | Path, progress: Progress | None = None, participant_id: str = "") -> int:
    """Write a simulated session to ``out``; returns the number of frames."""
    sim = Simulation(cfg)
    scn = sim.scenario
    meta = SessionMetadata(
        participant_id=participant_id,
        protocol=cfg.scenario,
        condition=scn.condition,
        seed=cfg.seed,
        source=f"sim:{cfg.scenario}",
        start_time_ns=T0_NS,
        landmarks=scn.layout(),
        extra={"population": cfg.population, "cameras": ",".join(r.name for r in scn.rigs)},
    )
    config = {"sim": {**asdict(cfg), "condition": scn.condition, "people": scn.people}}
    frames = sim.frames() if progress is None else progress(sim.frames(), sim.n_frames)
    with SessionWriter(out, meta, config=config, atomic=True) as w:
        for m in sim.static_messages():
            w.write(m, topic="/tf_static", block=True)
        for step in frames:
            for m in step.messages:
                w.write(m, topic="/tf" if isinstance(m, Transform) else None, block=True)
    return sim.frame
