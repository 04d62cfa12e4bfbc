"""``gazewoz woz --sensor realsense`` without a camera: one line and exit code 2, whether the
pyrealsense2 package is missing or no camera is connected."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import ROOT


def _expected() -> str:
    if importlib.util.find_spec("pyrealsense2") is None:
        return "--sensor realsense needs pyrealsense2: pip install 'gazewoz[realsense]'"
    import pyrealsense2 as rs

    if len(rs.context().query_devices()):
        pytest.skip("a RealSense camera is connected")
    return "--sensor realsense: no RealSense camera connected"


def test_realsense_without_the_package_or_a_camera_is_refused_in_one_line(tmp_path: Path) -> None:
    expected = _expected()
    r = subprocess.run(
        [sys.executable, "-m", "gazewoz", "woz", "--sensor", "realsense", "--port", "0", "--record-dir", str(tmp_path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2, r.stderr
    assert expected in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not any(tmp_path.iterdir())  # nothing recorded


def test_without_pyrealsense2_the_refusal_says_how_to_install_it(tmp_path: Path) -> None:
    # as on a machine without the extra, even where it is installed: the import fails
    code = "import sys; sys.modules['pyrealsense2'] = None; from gazewoz import main; sys.exit(main(sys.argv[1:]))"
    r = subprocess.run(
        [sys.executable, "-c", code, "woz", "--sensor", "realsense", "--port", "0", "--record-dir", str(tmp_path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip() == "gazewoz: error: --sensor realsense needs pyrealsense2: pip install 'gazewoz[realsense]'"


def test_realsense_and_ground_truth_do_not_go_together(tmp_path: Path) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "gazewoz", "woz", "--sensor", "realsense", "--looking", "truth", "--port", "0"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and "--looking truth: realsense has no ground truth" in r.stderr, r.stderr


def test_a_realsense_cameras_intrinsics_become_the_sessions() -> None:
    rs = pytest.importorskip("pyrealsense2")
    from woz.realsense import _intrinsics

    i = rs.intrinsics()
    i.width, i.height, i.fx, i.fy, i.ppx, i.ppy = 640, 480, 383.2, 383.5, 320.4, 238.9
    i.model, i.coeffs = rs.distortion.brown_conrady, [0.1, -0.2, 0.0, 0.001, 0.0]
    k = _intrinsics(i, rs)
    assert (k.width, k.height, k.fx, k.fy, k.cx, k.cy) == pytest.approx((640, 480, 383.2, 383.5, 320.4, 238.9))
    assert k.distortion_model == "plumb_bob" and k.distortion == pytest.approx((0.1, -0.2, 0.0, 0.001, 0.0))
    i.model = rs.distortion.inverse_brown_conrady
    assert _intrinsics(i, rs).distortion_model == "inverse_brown_conrady"
