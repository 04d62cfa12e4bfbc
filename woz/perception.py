"""Perception for the live console: who is where, facing where, and Looking, in the robot's base frame.

``ReadPipeline`` runs the Read pipeline (``pipelines.read.pipeline.step``) with the shipped head-yaw
model; ``TruthPerception`` reads the simulator's ground truth instead. ``perceive`` puts either's
people into the base frame and picks the participant; ``Presence`` turns that into the protocol's
``entered`` / ``in_zone`` / ``left`` events.
"""

from __future__ import annotations

import dataclasses
import math
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipelines.messages import HeadYawEstimate, Message, PersonTruth
from pipelines.robot_model import aim as aim  # re-exported: the head is aimed by the robot model
from pipelines.robot_model import sensor_frame
from pipelines.study.zones import interaction_zone
from viewer.frame import LEVEL_SENSOR, PersonView, SceneLayout

from .sources import SensorFrame


@dataclass(frozen=True)
class Perceived:
    """The pipeline's view of one frame, in the robot's base frame."""

    t_ns: int
    frame: int
    people: tuple[PersonView, ...]

    @property
    def participant(self) -> PersonView | None:
        return next((p for p in self.people if p.participant), None)


def perceive(estimates: list[Any], T_base_optical: np.ndarray | None, t_ns: int, frame: int) -> Perceived:
    """Pipeline estimates (sensor frame) as people in the base frame; the nearest is the participant."""
    T = sensor_frame(T_base_optical) if T_base_optical is not None else LEVEL_SENSOR
    psi = math.atan2(T[1, 0], T[0, 0])  # the sensor frame's heading in the base frame
    people = []
    for e in estimates:
        base = T @ np.array([e.x_m, e.y_m, 0.0, 1.0])
        head = None
        facing = None
        if e.head_m is not None:
            h = T @ np.array([*e.head_m, 1.0])
            head = (float(h[0]), float(h[1]), float(h[2]))
        if e.yaw_rad is not None:
            hx, hy = (e.head_m[0], e.head_m[1]) if e.head_m is not None else (e.x_m, e.y_m)
            facing = math.atan2(-hy, -hx) + e.yaw_rad + psi  # θ = 0 faces the sensor
        x, y = float(base[0]), float(base[1])
        people.append(
            PersonView(
                int(e.person),
                x,
                y,
                head,
                facing,
                e.yaw_std_rad,
                e.p_looking,
                e.looking,
                interaction_zone(x, y),
                head_status=getattr(e, "head_status", ""),  # a head cut by the image's edge: Looking unknown
            )
        )
    if people:
        nearest = min(people, key=lambda p: (math.hypot(p.x_m, p.y_m), p.person_id))
        people = [dataclasses.replace(p, participant=p is nearest) for p in people]
    return Perceived(t_ns, frame, tuple(people))


@dataclass
class Presence:
    """Turns per-frame perception into the protocol's events: ``entered`` (someone tracked for
    ``enter_s``), ``in_zone`` (the participant inside the interaction zone for ``zone_s``) and
    ``left`` (nobody for ``leave_s``). Each fires once per occurrence."""

    enter_s: float = 0.5
    leave_s: float = 2.0
    zone_s: float = 0.3
    zone_out_s: float = 1.0
    present: bool = False
    in_zone: bool = False
    _seen: int | None = None
    _unseen: int | None = None
    _zone: int | None = None
    _out: int | None = None

    def update(self, t_ns: int, anyone: bool, participant_in_zone: bool) -> list[str]:
        out = []
        if anyone:
            self._unseen = None
            self._seen = t_ns if self._seen is None else self._seen
            if not self.present and t_ns - self._seen >= self.enter_s * 1e9:
                self.present = True
                out.append("entered")
        else:
            self._seen = None
            self._unseen = t_ns if self._unseen is None else self._unseen
            if self.present and t_ns - self._unseen >= self.leave_s * 1e9:
                self.present = False
                out.append("left")
        if participant_in_zone:
            self._out = None
            self._zone = t_ns if self._zone is None else self._zone
            if not self.in_zone and t_ns - self._zone >= self.zone_s * 1e9:
                self.in_zone = True
                out.append("in_zone")
        else:
            self._zone = None
            self._out = t_ns if self._out is None else self._out
            if self.in_zone and t_ns - self._out >= self.zone_out_s * 1e9:
                self.in_zone = False
        return out


class Perception(ABC):
    """Who is where and Looking, per frame: the Read pipeline, or the simulator's ground truth."""

    status: str = ""
    """What it runs on, for the console ("head-yaw model hye.joblib", "no model: ...")."""

    @abstractmethod
    def __call__(self, f: SensorFrame) -> tuple[Perceived, list[Message]] | None:
        """The frame's people, and what to record of them (None: nothing for this frame)."""


class ReadPipeline(Perception):
    """The Read pipeline (``pipelines.read.pipeline.step``), one frame at a time, with the shipped
    head-yaw model; without a model it still tracks people, and retries loading it every 10 s."""

    def __init__(self, layout: SceneLayout, model: Path | None = None) -> None:
        from pipelines.read.pipeline import Models, State

        self.layout, self.model = layout, model
        fusion, fine, self.status = load_models(model)
        self._models = Models(fusion=fusion, fine=fine)
        self._state = State()
        self._last_try = time.monotonic()

    def __call__(self, f: SensorFrame) -> tuple[Perceived, list[Message]] | None:
        from pipelines.read.pipeline import Models, step

        if self._models.fusion is None and time.monotonic() - self._last_try > 10.0:  # the model may appear later
            self._last_try = time.monotonic()
            fusion, fine, status = load_models(self.model)
            if fusion is not None:
                self._models, self.status = Models(fusion=fusion, fine=fine), f"{status} (loaded while running)"
        if f.depth is None:
            return None
        models = dataclasses.replace(self._models, landmarks_m=landmarks(self.layout, f.T_base_optical))
        self._state, estimates = step(models, self._state, f.depth, f.T_base_optical)
        records: list[Message] = [
            HeadYawEstimate(f.t_ns, e.person, e.yaw_rad, e.yaw_std_rad or 0.0, e.looking, "live", f.depth.camera)
            for e in estimates
            if e.yaw_rad is not None
        ]
        return perceive(estimates, f.T_base_optical, f.t_ns, f.index), records


@dataclass(frozen=True)
class Seen:
    """One person as a perception reports them (sensor frame; what ``perceive`` reads)."""

    person: int
    x_m: float
    y_m: float
    head_m: tuple[float, float, float] | None
    yaw_rad: float | None
    yaw_std_rad: float | None
    p_looking: float | None
    looking: bool | None


class TruthPerception(Perception):
    """The simulator's ground truth instead of the estimator (an oracle: the console without a
    model, or what a perfect Read would do). Looking is the true gaze target being the robot;
    P(Looking) is 1 or 0. Only for sources with ground truth (simulated, or replayed simulations)."""

    status = "simulator ground truth (not the estimator)"

    def seen(self, f: SensorFrame) -> list[Seen]:
        if f.depth is None:
            return []
        cam, k = f.depth.camera, f.depth.intrinsics
        half_fov = math.atan2(k.width / 2, k.fx)

        def visible(t: PersonTruth) -> bool:  # some of the body in view, as the depth pipeline needs
            d = math.hypot(t.x_m, t.y_m)
            return t.x_m > 0.4 and abs(math.atan2(t.y_m, t.x_m)) <= half_fov + math.atan2(0.3, d)

        truths = [m for m, _ in f.record if isinstance(m, PersonTruth) and m.camera == cam and visible(m)]
        return [
            Seen(
                t.person_id,
                t.x_m,
                t.y_m,
                (t.head_x_m, t.head_y_m, t.head_z_m),
                t.yaw_rad,
                0.0,
                1.0 if t.looking else 0.0,
                t.looking,
            )
            for t in truths
        ]

    def __call__(self, f: SensorFrame) -> tuple[Perceived, list[Message]] | None:
        return perceive(self.seen(f), f.T_base_optical, f.t_ns, f.index), []


def landmarks(layout: SceneLayout, T_base_optical: np.ndarray | None) -> dict[str, tuple[float, float, float]]:
    """The gaze targets (the robot, or the arrows device, and the objects) in a frame's sensor frame."""
    T = sensor_frame(T_base_optical) if T_base_optical is not None else LEVEL_SENSOR
    inv = np.linalg.inv(T)
    pts = {"robot": layout.device_m or layout.robot_head_m, **layout.objects}
    out = {}
    for name, xyz in pts.items():
        p = inv @ np.array([*xyz, 1.0])
        out[name] = (float(p[0]), float(p[1]), float(p[2]))
    return out


def load_models(path: Path | None = None) -> tuple[Any, Any, str]:
    """(fusion, fine, status) of the head-yaw model; (None, None, why) if it cannot be loaded
    (the pipeline then runs without it: people are tracked, Looking is unknown)."""
    from .hye_cmd import DEFAULT_MODEL, _load

    p = path or DEFAULT_MODEL
    if not p.exists():
        return None, None, f"no head-yaw model at {p}: Looking unavailable"
    try:
        fusion, fine, _card = _load(path)
    except Exception as e:  # a model of another version, a file being replaced: run without it
        return None, None, f"head-yaw model not usable ({str(e).splitlines()[0] if str(e) else type(e).__name__})"
    if fusion is None:
        return None, fine, f"{p.name} holds no fusion estimator: Looking unavailable"
    return fusion, fine, f"head-yaw model {p.name}"
