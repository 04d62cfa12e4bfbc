"""How simulated people move and look: paths, gaze targets, and the head/eye split.

A gaze shift is shared between head and eyes by the person's ``head_turn_fraction``
(thesis §6.2.7); the eyes cover the rest, up to their range, beyond which the head must turn
further. The head follows its goal with a short lag and a bounded speed, so ground-truth
head yaw lags and undershoots the gaze target as real heads do.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from pipelines.angles import wrap_rad
from pipelines.messages import GazeTarget
from pipelines.sim.people import BodyShape, PersonPose, Posture, anatomy

EYE_RANGE_YAW_RAD = np.radians(30)
EYE_RANGE_PITCH_RAD = np.radians(22)
NECK_RANGE_YAW_RAD = np.radians(80)
HEAD_TAU_S = 0.12
HEAD_MAX_SPEED_RAD_S = np.radians(250)


def wrap(a: float) -> float:
    return float(wrap_rad(a))


@dataclass(frozen=True)
class Target:
    """Something a person can look at, and what a coder would call it."""

    position_m: tuple[float, float, float]
    category: GazeTarget


@dataclass(frozen=True)
class Place:
    """Where a person's body is at one instant."""

    x_m: float
    y_m: float
    body_yaw_rad: float
    posture: Posture = "standing"
    gait_phase_rad: float = 0.0


@dataclass
class Agent:
    """One person in a scenario: a body, a path, a gaze plan, and the head state it drives."""

    track_id: int
    body: BodyShape
    body_index: int
    place: Callable[[float], Place]
    gaze: Callable[[float], str]
    """Name of the target looked at, at time t (a key of the scenario's targets)."""
    enter_s: float = 0.0
    exit_s: float = float("inf")
    role: str = "participant"
    head_share: float | None = None
    """Overrides the body's head_turn_fraction (e.g. 1.0 when told to point the head)."""
    head_yaw_rad: float = 0.0
    head_pitch_rad: float = 0.0
    memo: dict[str, object] = field(default_factory=dict)

    def active(self, t_s: float) -> bool:
        return self.enter_s <= t_s < self.exit_s

    def update(self, t_s: float, dt_s: float, targets: dict[str, Target]) -> tuple[PersonPose, str]:
        """Advance the head towards the current gaze target; returns the pose and the target."""
        p = self.place(t_s)
        name = self.gaze(t_s)
        pose = PersonPose(
            p.x_m, p.y_m, p.body_yaw_rad, self.head_yaw_rad, self.head_pitch_rad, 0.0, p.posture, p.gait_phase_rad
        )
        head = anatomy(self.body, pose).head_center_m
        share = self.head_share if self.head_share is not None else self.body.head_turn_fraction
        goal_yaw, goal_pitch = head_goal(head, p.body_yaw_rad, np.array(targets[name].position_m), share)
        alpha = 1 - np.exp(-dt_s / HEAD_TAU_S)
        cap = HEAD_MAX_SPEED_RAD_S * dt_s
        self.head_yaw_rad += float(np.clip(alpha * wrap(goal_yaw - self.head_yaw_rad), -cap, cap))
        self.head_pitch_rad += float(np.clip(alpha * (goal_pitch - self.head_pitch_rad), -cap, cap))
        roll = self.body.head_roll_bias_rad + 0.12 * self.head_yaw_rad  # a habitual tilt, more when turned
        pose = PersonPose(
            p.x_m, p.y_m, p.body_yaw_rad, self.head_yaw_rad, self.head_pitch_rad, roll, p.posture, p.gait_phase_rad
        )
        return pose, name


def head_goal(
    head_m: NDArray[np.float64], body_yaw_rad: float, target_m: NDArray[np.float64], share: float
) -> tuple[float, float]:
    """Head yaw (relative to the torso) and pitch (+ = down) that a person uses to look at a target."""
    v = target_m - head_m
    gaze_yaw = wrap(np.arctan2(v[1], v[0]) - body_yaw_rad)
    gaze_pitch = float(np.arctan2(-v[2], np.hypot(v[0], v[1])))
    yaw = share * gaze_yaw
    yaw = float(np.clip(yaw, gaze_yaw - EYE_RANGE_YAW_RAD, gaze_yaw + EYE_RANGE_YAW_RAD))
    yaw = float(np.clip(yaw, -NECK_RANGE_YAW_RAD, NECK_RANGE_YAW_RAD))
    v_share = min(1.0, share + 0.15)  # vertical shifts: many people move mostly the head (§6.2.7)
    pitch = float(np.clip(v_share * gaze_pitch, gaze_pitch - EYE_RANGE_PITCH_RAD, gaze_pitch + EYE_RANGE_PITCH_RAD))
    return yaw, float(np.clip(pitch, np.radians(-40), np.radians(60)))


# --------------------------------------------------------------------------------------------
# Building blocks for paths and gaze plans


def stay(x: float, y: float, yaw: float, posture: Posture = "standing") -> Callable[[float], Place]:
    return lambda t: Place(x, y, yaw, posture)


def walk(
    points: list[tuple[float, float]],
    t0: float,
    speed_m_s: float,
    wander_m: float = 0.0,
    seed: int = 0,
    end_yaw: float | None = None,
) -> tuple[Callable[[float], Place], float]:
    """A walk through waypoints starting at t0; returns (place function, arrival time).

    ``wander_m`` adds a smooth lateral sway, as real walking paths have."""
    pts = np.array(points, np.float64)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(cum[-1])
    rng = np.random.default_rng(seed)
    phase, freq = rng.uniform(0, 2 * np.pi), rng.uniform(0.3, 0.7)
    stride_hz = speed_m_s / 1.4

    def place(t: float) -> Place:
        s = float(np.clip((t - t0) * speed_m_s, 0.0, total))
        i = min(int(np.searchsorted(cum, s, side="right")) - 1, len(seg) - 1)
        f = (s - cum[i]) / seg[i] if seg[i] > 0 else 0.0
        xy = pts[i] + f * (pts[i + 1] - pts[i])
        d = (pts[i + 1] - pts[i]) / (seg[i] or 1.0)
        sway = wander_m * np.sin(2 * np.pi * freq * (t - t0) + phase)
        xy = xy + sway * np.array([-d[1], d[0]])
        moving = 0.0 < s < total
        yaw = float(np.arctan2(d[1], d[0])) if moving or end_yaw is None else end_yaw
        return Place(
            float(xy[0]),
            float(xy[1]),
            yaw,
            "walking" if moving else "standing",
            2 * np.pi * stride_hz * (t - t0) if moving else 0.0,
        )

    return place, t0 + total / speed_m_s


def schedule(segments: list[tuple[float, str]], default: str) -> Callable[[float], str]:
    """A gaze plan from (start time, target) pairs, sorted by time."""
    times = [s for s, _ in segments]
    names = [n for _, n in segments]

    def gaze(t: float) -> str:
        i = int(np.searchsorted(times, t, side="right")) - 1
        return names[i] if i >= 0 else default

    return gaze


def alternate(
    rng: np.random.Generator,
    t0: float,
    t1: float,
    weights: dict[str, float],
    mean_dwell_s: float,
    min_dwell_s: float = 0.25,
) -> list[tuple[float, str]]:
    """Random gaze segments in [t0, t1): targets drawn by weight, dwell times exponential."""
    names = list(weights)
    p = np.array([weights[n] for n in names], np.float64)
    p /= p.sum()
    out: list[tuple[float, str]] = []
    t = t0
    last = None
    while t < t1:
        name = str(rng.choice(names, p=p))
        if name == last and len(names) > 1:
            continue
        out.append((t, name))
        last = name
        t += max(min_dwell_s, float(rng.exponential(mean_dwell_s)))
    return out
