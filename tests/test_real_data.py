"""The simulator's sensor model against the real recordings in ../shared/data.

The depth step of a Kinect-v1-like sensor (disparity matched to 1/8 px) is 2.85e-3 z^2 m; the
real files show it, and the simulated camera uses it (tests/test_sim.py measures that).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipelines.session import Session
from pipelines.session.biwi import read_depth, read_pose
from pipelines.session.ros_import import import_recording
from pipelines.sim.camera import SensorModel


def depth_steps_mm(depth_mm: np.ndarray, z_m: float, band: float = 0.04) -> float:
    """Mean gap between the distinct depth values found within +-band*z of z."""
    v = depth_mm[np.abs(depth_mm.astype(np.float64) / 1000 - z_m) < band * z_m]
    levels = np.unique(v)
    assert len(levels) >= 5, f"too few depth levels near {z_m} m"
    return float(np.diff(levels).mean())


@pytest.mark.parametrize("z_m", [1.9, 3.2, 4.25])
def test_real_ros_bag_depth_steps_follow_the_model(shared_data: Path, tmp_path: Path, z_m: float) -> None:
    bag = shared_data / "ros1-person-2m" / "2019-05-03-12-42-18.bag"
    with Session.open(import_recording(bag, tmp_path / "s.mcap").out) as s:
        depth = s.depth()[0].depth_mm
    assert depth_steps_mm(depth, z_m) == pytest.approx(2.85 * z_m**2, rel=0.10)


def read_biwi_depth(path: Path) -> np.ndarray:
    return np.asarray(read_depth(path).depth_mm)


def test_biwi_pose_gives_the_documented_theta(shared_data: Path) -> None:
    pose = read_pose(shared_data / "biwi-frame" / "frame_00100_pose.bin")
    assert pose.yaw_deg == pytest.approx(19.15, abs=0.01) and pose.pitch_deg == pytest.approx(-26.45, abs=0.01)
    assert np.degrees(pose.theta_rad) == pytest.approx(-16.6, abs=0.1)  # shared data README


def test_biwi_depth_steps_follow_the_model(shared_data: Path) -> None:
    depth = read_biwi_depth(shared_data / "biwi-frame" / "frame_00100_depth.bin")
    valid = depth[depth > 0]
    assert valid.size > 10_000 and 800 <= valid.min() and valid.max() <= 1100  # head and shoulders at ~0.9 m
    assert depth_steps_mm(depth, 0.9) == pytest.approx(2.85 * 0.9**2, rel=0.15)  # integer mm at 2.3 mm steps


def test_simulated_step_is_the_measured_one() -> None:
    # the default Kinect v1 (f = 575.8 px, b = 7.5 cm, 1/8 px) gives the step the files show, within 2 %
    for z in (1.0, 2.0, 3.0):
        assert SensorModel().step_m(z, 575.8) == pytest.approx(2.85e-3 * z**2, rel=0.02)
