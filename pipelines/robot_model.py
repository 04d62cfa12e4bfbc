"""The robot as every part of gazewoz sees it: the RobotAssist head's joints, limits, speed and
kinematics, and the sensor frame of the camera it carries.

One model for the simulated head (``pipelines.sim``), the console's robots (``woz.robot``,
``woz.rosbridge``) and the cue plans (``pipelines.study.cues``). Frames are REP-103 (x ahead, y
left, z up, floor at z = 0); head angles are pan + to the robot's left, tilt + down.
"""

from __future__ import annotations

import math

import numpy as np

JOINTS = ("head_pan", "head_tilt")
PAN_LIMITS_RAD = (np.radians(-110), np.radians(64))  # thesis §4.3.3 (RobotAssist servos)
TILT_LIMITS_RAD = (np.radians(-45), np.radians(80))
MAX_HEAD_SPEED_RAD_S = float(np.radians(150))  # §2.2.2's ~150°/s
HEAD_POSITION_M = (0.0, 0.0, 1.25)  # the head's pivot (the camera's height, assumed; RobotAssist is ~1.4 m tall)
REST_PAN_TILT_RAD = (0.0, 0.0)
"""The head's rest pose, where Stop returns it: straight ahead, level."""


def clamp_pan_tilt(pan_rad: float, tilt_rad: float) -> tuple[float, float]:
    """Head angles within the joint limits."""
    return float(np.clip(pan_rad, *PAN_LIMITS_RAD)), float(np.clip(tilt_rad, *TILT_LIMITS_RAD))


def aim(head_m: tuple[float, float, float], target_m: tuple[float, float, float]) -> tuple[float, float]:
    """Head (pan, tilt) that looks from ``head_m`` at ``target_m`` (pan + left, tilt + down)."""
    dx, dy, dz = (t - h for t, h in zip(target_m, head_m, strict=True))
    return math.atan2(dy, dx), math.atan2(-dz, math.hypot(dx, dy))


def sensor_frame(T_base_camera: np.ndarray) -> np.ndarray:
    """T_base_sensor: at the camera, x along the horizontal projection of the optical axis, z up."""
    z_opt = T_base_camera[:3, 2]
    yaw = float(np.arctan2(z_opt[1], z_opt[0]))
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = T_base_camera[:3, 3]
    return T
