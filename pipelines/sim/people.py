"""Parametric people: a seeded population of bodies, and their pose as ray-castable primitives.

Every identity has its own head (width, depth, height, face flatness, nose, chin), hair
(volume, length, how sparsely it returns depth), glasses or a hat, neck, shoulders (width,
slope), torso, arms, legs and height (1.5-1.95 m), and its own way of splitting a gaze shift
between head and eyes (thesis §6.2.7: some turn the head ~25-30° of a 35° shift, others
mainly move their eyes). The population is split by identity into train / val / test so
that estimators are always evaluated on people they never saw.

Identities from 100 on (``shifted-adapt`` 100-119, ``shifted-test`` 120-139) are a *shifted*
population, drawn from other ranges than the 60 above, as a new lab's participants would be:

- heads narrower (12.8-13.5 cm) or wider (16.5-17.5 cm), shorter (17-17.5 cm) or longer
  (20.5-21.5 cm) front to back, 20-26 cm high;
- faces fully round (flatness 0), or for one in five flat (0.9-1.2: the originals' flattest and
  flatter);
  noses 3-4.2 cm, chins 3.5-5 cm;
- hair with more volume (2.5-4.5 cm; 1.5 cm under a hat), mostly long (length 0.5-1.5), and
  sparser depth returns (3-10 % of hair pixels);
- glasses for 60 %, a hat for 30 %;
- more eye-movers: the head does N(0.5, 0.15) of a gaze shift, clipped to 0.2-0.85
  (originals: N(0.6, 0.2), 0.2-0.95);
- heights 1.7-1.95 m (box-choice's robot camera cuts shorter people's shoulders off the image,
  and Read then gives no estimate: that is framing, not the shift this population is for).

Bodies below the head and clothes come from the original ranges.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from pipelines.messages import Split
from pipelines.sim.geometry import Box, Ellipsoid, Primitive, rot_x, rot_y, rot_z

Posture = Literal["standing", "walking", "seated"]
POPULATION_SIZE = 60
SHIFTED_FROM = 100
"""Identities from here on are drawn from the shifted ranges (the module docstring)."""
SPLITS: dict[Split, range] = {
    "train": range(0, 40),
    "val": range(40, 50),
    "test": range(50, 60),
    "shifted-adapt": range(100, 120),
    "shifted-test": range(120, 140),
}

# Part indices: a person's materials are ``base + part`` (see world.World).
SKIN, HAIR, SHIRT, TROUSERS, GLASSES, HAT, SHOES = range(7)
N_PARTS = 7


@dataclass(frozen=True)
class BodyShape:
    """One simulated identity's body (metres, radians, RGB 0-255)."""

    identity: int
    height_m: float
    head_width_m: float
    head_depth_m: float
    head_height_m: float
    face_flatness: float  # 0 = round ellipsoid face, 1 = strongly flattened face plane
    nose_length_m: float
    chin_m: float
    hair_volume_m: float
    hair_length: float  # 0 = none/short ... 1 = long, down to the shoulders
    hair_return: float  # probability that a hair pixel returns depth at all
    glasses: bool
    hat: bool
    neck_length_m: float
    neck_radius_m: float
    shoulder_width_m: float
    shoulder_slope_rad: float
    torso_depth_m: float
    arm_radius_m: float
    head_turn_fraction: float  # share of a horizontal gaze shift done by the head (rest: eyes)
    head_roll_bias_rad: float  # how this person habitually tilts the head
    skin_rgb: tuple[int, int, int]
    hair_rgb: tuple[int, int, int]
    shirt_rgb: tuple[int, int, int]
    trousers_rgb: tuple[int, int, int]

    @property
    def split(self) -> Split:
        return next(s for s, ids in SPLITS.items() if self.identity in ids)


def make_body(identity: int, seed: int = 0) -> BodyShape:
    """The body of one identity: the same identity and seed always give the same person."""
    body = _original_body(identity, seed)
    return _shifted(body, seed) if identity >= SHIFTED_FROM else body


def _original_body(identity: int, seed: int) -> BodyShape:
    rng = np.random.default_rng([seed, identity])
    u = rng.uniform
    height = u(1.5, 1.95)
    s = (height - 1.5) / 0.45  # 0..1, bigger people have somewhat bigger parts
    hair_len = float(rng.choice([0.0, 0.2, 0.5, 1.0], p=[0.15, 0.4, 0.25, 0.2]))
    skin = np.array([(232, 190, 160), (198, 140, 105), (141, 85, 60), (90, 56, 37)])[rng.integers(4)]
    hair = np.array([(30, 20, 15), (90, 60, 30), (200, 170, 110), (120, 120, 120)])[rng.integers(4)]
    return BodyShape(
        identity=identity,
        height_m=height,
        head_width_m=u(0.135, 0.16) + 0.01 * s,
        head_depth_m=u(0.175, 0.205) + 0.01 * s,
        head_height_m=u(0.21, 0.245),
        face_flatness=u(0.0, 1.0),
        nose_length_m=u(0.014, 0.03),
        chin_m=u(0.02, 0.04),
        hair_volume_m=u(0.003, 0.03) if hair_len > 0 else 0.002,
        hair_length=hair_len,
        hair_return=u(0.05, 0.7),
        glasses=bool(rng.random() < 0.25),
        hat=bool(rng.random() < 0.1),
        neck_length_m=u(0.08, 0.13),
        neck_radius_m=u(0.05, 0.065),
        shoulder_width_m=u(0.34, 0.42) + 0.06 * s,
        shoulder_slope_rad=np.radians(u(8, 24)),
        torso_depth_m=u(0.2, 0.3),
        arm_radius_m=u(0.035, 0.05),
        head_turn_fraction=float(np.clip(rng.normal(0.6, 0.2), 0.2, 0.95)),
        head_roll_bias_rad=float(np.radians(rng.normal(0.0, 4.0))),
        skin_rgb=tuple(int(c) for c in skin),
        hair_rgb=tuple(int(c) for c in hair),
        shirt_rgb=tuple(int(c) for c in rng.integers(30, 230, 3)),
        trousers_rgb=tuple(int(c) for c in rng.integers(20, 140, 3)),
    )


def _shifted(body: BodyShape, seed: int) -> BodyShape:
    """The body with head, face, hair, glasses, hat and head/eye split redrawn from the shifted
    ranges (module docstring); its own stream, so the rest of the body keeps the original draws."""
    rng = np.random.default_rng([seed, body.identity, 1])
    u = rng.uniform

    def either(low: tuple[float, float], high: tuple[float, float]) -> float:
        return float(u(*low) if rng.random() < 0.5 else u(*high))

    hair_len = float(u(0.5, 1.5)) if rng.random() < 0.8 else 0.2
    volume, glasses, hat = u(0.025, 0.045), bool(rng.random() < 0.6), bool(rng.random() < 0.3)
    # Box-choice's robot camera, 1.2 m away, cuts the shoulders of people under ~1.7 m off the image (Read
    # then makes no estimate at all): the shifted people are as tall as that, so the shift is in the head.
    height = u(1.7, 1.95)
    return replace(
        body,
        height_m=height,
        head_width_m=either((0.128, 0.135), (0.165, 0.175)),
        head_depth_m=either((0.17, 0.175), (0.205, 0.215)),
        head_height_m=u(0.2, 0.26),
        face_flatness=u(0.9, 1.2) if rng.random() < 0.2 else 0.0,
        nose_length_m=u(0.03, 0.042),
        chin_m=u(0.035, 0.05),
        hair_volume_m=min(volume, 0.015) if hat else volume,  # a hat presses the hair down
        hair_length=hair_len,
        hair_return=u(0.03, 0.1),
        glasses=glasses,
        hat=hat,
        head_turn_fraction=float(np.clip(rng.normal(0.5, 0.15), 0.2, 0.85)),
    )


def population(split: Split | Literal["all"] = "all", seed: int = 0) -> list[BodyShape]:
    """The seeded population (the 60 original identities), or one split of it."""
    ids = range(POPULATION_SIZE) if split == "all" else SPLITS[split]
    return [make_body(i, seed) for i in ids]


@dataclass(frozen=True)
class PersonPose:
    """Where a person is and how they hold themselves, in the base frame (floor z = 0)."""

    x_m: float
    y_m: float
    body_yaw_rad: float  # azimuth the torso faces
    head_yaw_rad: float = 0.0  # relative to the torso, + = to the person's left
    head_pitch_rad: float = 0.0  # + = looking down
    head_roll_rad: float = 0.0
    posture: Posture = "standing"
    gait_phase_rad: float = 0.0


def head_rotation(pose: PersonPose) -> NDArray[np.float64]:
    """Head axes (forward, left, up as columns) in the base frame. Pitch + tilts the face down."""
    return rot_z(pose.body_yaw_rad + pose.head_yaw_rad) @ rot_y(pose.head_pitch_rad) @ rot_x(pose.head_roll_rad)


@dataclass(frozen=True)
class Anatomy:
    """Key points of a posed body (base frame), used by primitives and by ground truth."""

    head_center_m: NDArray[np.float64]
    R_head: NDArray[np.float64]
    shoulder_center_m: NDArray[np.float64]
    R_torso: NDArray[np.float64]


def anatomy(body: BodyShape, pose: PersonPose) -> Anatomy:
    H = body.height_m
    seated = pose.posture == "seated"
    drop = (0.53 * H - 0.47) if seated else 0.0  # the hips go down to the seat
    shoulder_z = 0.815 * H - drop
    R_t = rot_z(pose.body_yaw_rad)
    base = np.array([pose.x_m, pose.y_m, 0.0])
    shoulder = base + np.array([0, 0, shoulder_z])
    neck_top = shoulder + np.array([0, 0, body.neck_length_m])
    R_h = head_rotation(pose)
    # the head pivots about the top of the neck; its centre sits above and slightly ahead
    head = neck_top + R_h @ np.array([0.01, 0.0, 0.5 * body.head_height_m - 0.01])
    return Anatomy(head, R_h, shoulder, R_t)


def _ell(
    center: NDArray[np.float64],
    R: NDArray[np.float64],
    radii: tuple[float, float, float],
    mat: int,
    cut: tuple[tuple[float, float, float], float] | None = None,
    open: bool = False,
) -> Ellipsoid:
    if cut is None:
        return Ellipsoid(center, R, np.array(radii), mat)
    return Ellipsoid(center, R, np.array(radii), mat, np.array(cut[0], np.float64), cut[1], open)


def _limb(a: NDArray[np.float64], b: NDArray[np.float64], radius: float, mat: int) -> Ellipsoid:
    """An elongated ellipsoid from point a to point b."""
    axis = b - a
    length = float(np.linalg.norm(axis))
    z = axis / length
    # x = z cross up (or any perpendicular for a vertical limb), y = z cross x; written out: np.cross is slow
    x = np.array([z[1], -z[0], 0.0]) if abs(z[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
    x /= np.sqrt(x @ x)
    y = np.array([z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0]])
    return _ell((a + b) / 2, np.column_stack([x, y, z]), (radius, radius, length / 2 + radius * 0.5), mat)


def primitives(body: BodyShape, pose: PersonPose, mat0: int) -> list[Primitive]:
    """The posed body as primitives; materials are ``mat0 + part``."""
    a = anatomy(body, pose)
    return [*_head_primitives(body, a, mat0), *_body_primitives(body, pose, a, mat0)]


def _head_primitives(body: BodyShape, a: Anatomy, mat0: int) -> list[Primitive]:
    """Head, face plane, nose, chin, and hair, glasses and hat where the identity has them."""
    Rh = a.R_head
    hw, hd, hh = body.head_width_m / 2, body.head_depth_m / 2, body.head_height_m / 2
    skin, hair_m = mat0 + SKIN, mat0 + HAIR
    prims: list[Primitive] = []

    # head: ellipsoid whose front is cut flat (the face plane), nose, chin
    face_at = hd * (1.0 - 0.22 * body.face_flatness)
    prims.append(_ell(a.head_center_m, Rh, (hd, hw, hh), skin, ((1, 0, 0), face_at)))
    prims.append(
        _ell(a.head_center_m + Rh @ [face_at - 0.004, 0, -0.015], Rh, (body.nose_length_m, 0.011, 0.022), skin)
    )
    prims.append(_ell(a.head_center_m + Rh @ [hd * 0.45, 0, -hh * 0.72], Rh, (hd * 0.5, hw * 0.62, body.chin_m), skin))
    # hair: a shell over the back and top of the head, never over the face
    if body.hair_volume_m > 0.002 or body.hair_length > 0:
        v = body.hair_volume_m
        prims.append(
            _ell(
                a.head_center_m + Rh @ [-0.012, 0, 0.012],
                Rh,
                (hd + v, hw + v * 0.8, hh + v),
                hair_m,
                ((1, 0, 0.55), hd * 0.35),
                open=True,
            )
        )
        if body.hair_length >= 0.5:
            prims.append(
                _ell(
                    a.head_center_m + Rh @ [-hd * 0.55, 0, -hh * 1.0],
                    Rh,
                    (0.05 + v, hw * 0.95, 0.06 + 0.09 * body.hair_length),
                    hair_m,
                )
            )
    if body.glasses:
        prims.append(
            Box(
                a.head_center_m + Rh @ [face_at + 0.012, 0, 0.02],
                Rh,
                np.array([0.004, hw * 0.92, 0.02]),
                mat0 + GLASSES,
            )
        )
    if body.hat:
        prims.append(
            _ell(
                a.head_center_m + Rh @ [-0.005, 0, 0.02],
                Rh,
                (hd + 0.02, hw + 0.02, hh + 0.02),
                mat0 + HAT,
                ((0, 0, -1), -hh * 0.25),
                open=True,
            )
        )
    return prims


def _body_primitives(body: BodyShape, pose: PersonPose, a: Anatomy, mat0: int) -> list[Primitive]:
    """Neck, shoulders, torso, arms, legs and shoes, posed (walking, standing, seated on a chair)."""
    Rt = a.R_torso
    fwd, left, up = Rt[:, 0], Rt[:, 1], Rt[:, 2]
    H = body.height_m
    seated = pose.posture == "seated"
    skin, shirt, trousers = mat0 + SKIN, mat0 + SHIRT, mat0 + TROUSERS
    prims: list[Primitive] = []

    # neck and shoulders
    sh = a.shoulder_center_m
    prims.append(
        _ell(
            sh + up * (body.neck_length_m / 2 + 0.02),
            Rt,
            (body.neck_radius_m, body.neck_radius_m, body.neck_length_m / 2 + 0.04),
            skin,
        )
    )
    half = body.shoulder_width_m / 2
    ends = []
    for side in (1, -1):
        tip = sh + left * side * (half - 0.04) - up * np.tan(body.shoulder_slope_rad) * (half - 0.04)
        ends.append(tip)
        prims.append(_limb(sh + up * 0.01, tip, 0.065, shirt))
    # torso
    torso_len = 0.815 * H - 0.53 * H
    hip = sh - up * torso_len
    torso_radii = (body.torso_depth_m / 2, half * 0.82, torso_len / 2 + 0.04)
    prims.append(_ell((sh + hip) / 2 - up * 0.02, Rt, torso_radii, shirt))
    # arms (swinging when walking)
    swing = 0.35 * np.sin(pose.gait_phase_rad) if pose.posture == "walking" else 0.0
    for i, (side, tip) in enumerate(zip((1, -1), ends, strict=True)):
        s = swing if i == 0 else -swing
        elbow = tip + (-up * np.cos(s) + fwd * np.sin(s)) * 0.29 * (H / 1.75) + left * side * 0.02
        fore = -up * np.cos(s * 1.4) + fwd * np.sin(s * 1.4 + (0.5 if seated else 0.1))
        hand = elbow + fore / np.linalg.norm(fore) * 0.27 * (H / 1.75)
        prims.append(_limb(tip, elbow, body.arm_radius_m, shirt))
        prims.append(_limb(elbow, hand, body.arm_radius_m * 0.85, skin))
    # legs
    for i, side in enumerate((1, -1)):
        top = hip + left * side * 0.09
        if seated:
            knee = top + fwd * 0.45
            foot = knee - up * (0.47 - 0.05) + fwd * 0.05
        else:
            s = 0.3 * np.sin(pose.gait_phase_rad + (0 if i else np.pi)) if pose.posture == "walking" else 0.0
            knee = top + (-up * np.cos(s) + fwd * np.sin(s)) * (0.53 * H - 0.05) / 2
            foot = knee + (-up * np.cos(s * 0.6) + fwd * np.sin(s * 0.6)) * (0.53 * H - 0.05) / 2
        prims.append(_limb(top, knee, 0.07, trousers))
        prims.append(_limb(knee, foot, 0.05, trousers))
        prims.append(_ell(foot + fwd * 0.05 - up * (foot[2] - 0.04), Rt, (0.13, 0.05, 0.04), mat0 + SHOES))
    if seated:  # the roller chair: seat, back rest, column
        base = np.array([pose.x_m, pose.y_m, 0.0])
        prims.append(Box(base + fwd * 0.18 + up * 0.44, Rt, np.array([0.24, 0.24, 0.03]), mat0 + SHOES))
        prims.append(Box(base - fwd * 0.1 + up * 0.75, Rt, np.array([0.03, 0.22, 0.22]), mat0 + SHOES))
        prims.append(Box(base + fwd * 0.18 + up * 0.22, Rt, np.array([0.03, 0.03, 0.2]), mat0 + SHOES))
    return prims
