"""Perception for the live console: who is where, facing where, and Looking, in the robot's base frame.

``ReadPipeline`` runs the Read pipeline (``pipelines.read.perception.ReadLoop``) with the shipped head-yaw
model; ``TruthPerception`` reads the simulator's ground truth instead. ``perceive`` puts either's
people into the base frame and picks the participant; ``Presence`` turns that into the protocol's
``entered`` / ``in_zone`` / ``left`` events.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipelines.messages import HeadYawEstimate, Message, PersonTruth
from pipelines.read.model import load_models
from pipelines.read.perception import ReadLoop, landmarks, participant
from pipelines.session.metadata import SceneLayout
from viewer.frame import PersonView, person_views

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


def perceive(people: Sequence[Any], T_base_optical: np.ndarray | None, t_ns: int, frame: int) -> Perceived:
    """People as a perception reports them (sensor frame) in the base frame, the participant marked by
    the one rule (``pipelines.read.perception.participant``: the person nearest the robot)."""
    chosen = participant(people, T_base_optical)
    return Perceived(t_ns, frame, person_views(people, T_base_optical, None if chosen is None else chosen.person))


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
    """The Read pipeline (``pipelines.read.perception.ReadLoop``), one frame at a time, with the shipped
    head-yaw model; without a model it still tracks people, and retries loading it every 10 s.

    What it records of each frame: a ``HeadYawEstimate`` (method ``live``) for every person it
    estimated θ of, stamped with the frame's time, so that a session holds what the console saw."""

    def __init__(self, layout: SceneLayout, model: Path | None = None) -> None:
        from pipelines.read.pipeline import Models

        self.layout, self.model = layout, model
        fusion, fine, self.status = load_models(model)
        self._loop = ReadLoop(Models(fusion=fusion, fine=fine), lambda T: landmarks(layout, T))
        self._last_try = time.monotonic()

    def __call__(self, f: SensorFrame) -> tuple[Perceived, list[Message]] | None:
        from pipelines.read.pipeline import Models

        if self._loop.models.fusion is None and time.monotonic() - self._last_try > 10.0:  # the model may appear later
            self._last_try = time.monotonic()
            fusion, fine, status = load_models(self.model)
            if fusion is not None:
                self._loop.models, self.status = Models(fusion=fusion, fine=fine), f"{status} (loaded while running)"
        if f.depth is None:
            return None
        r = self._loop(f.depth, f.T_base_optical)
        records: list[Message] = [
            HeadYawEstimate(f.t_ns, e.person, e.yaw_rad, e.yaw_std_rad or 0.0, e.looking, "live", f.depth.camera)
            for e in r.estimates
            if e.yaw_rad is not None
        ]
        who = None if r.participant is None else r.participant.person
        return Perceived(f.t_ns, f.index, person_views(r.estimates, f.T_base_optical, who)), records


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
