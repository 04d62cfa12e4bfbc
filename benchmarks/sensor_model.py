"""Measure the simulated sensor on flat walls at 1, 2, 3 and 4 m against the Kinect v1 model.

    .venv/bin/python benchmarks/sensor_model.py

Prints sigma_z / z^2 and the depth step next to the model: sigma_z = 1.425e-3 z^2 and
step = 2.85e-3 z^2 (issue #3; Khoshelham & Elberink 2012; the steps in ../shared/data).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # `python benchmarks/sensor_model.py`

from benchmarks._common import Row
from pipelines.sim.camera import NoisePool
from pipelines.sim.geometry import Box, Raster, RayGrid, Surfaces, cast, rot_z
from pipelines.sim.world import CameraRig, Material, World


def measure(z0: float, frames: int = 8) -> tuple[float, float, float]:
    rig = CameraRig()
    wall = Box(np.array([z0, 0.0, 1.25]), rot_z(np.radians(25)), np.array([0.01, 3.0, 3.0]), 0)
    world = World([Material("wall", (200, 200, 200))], [wall], [])
    r = Raster.empty(rig.intrinsics)
    cast(r, RayGrid(rig.intrinsics), world.static, np.linalg.inv(rig.T_base_camera()), Surfaces())
    z = r.z_m
    noise = NoisePool(np.random.default_rng(1))
    d = np.stack([world.render(rig, rig.T_base_camera(), {}, noise).depth_mm for _ in range(frames)])
    band = np.abs(z - z0) < 0.04 * z0
    got = d[:, band].astype(np.float64) / 1000
    ok = got > 0
    ref = np.broadcast_to(z[band], got.shape)
    sigma = ((got - ref)[ok] / ref[ok] ** 2).std()
    levels = np.unique(d[:, np.abs(z - z0) < 0.01 * z0])
    step = np.diff(levels[levels > 0]).mean() / 1000
    return float(sigma), float(step), float(ok.mean())


def rows(distances: tuple[float, ...] = (1.0, 2.0, 3.0, 4.0)) -> list[Row]:
    """The simulated sensor's noise and depth step on flat walls, next to the Kinect v1 model."""
    out = []
    for z0 in distances:
        sigma, step, valid = measure(z0)
        out.append(
            Row(
                "sensor",
                f"simulated depth noise σ_z / z² at {z0:.0f} m",
                sigma,
                "1/m",
                "Kinect v1 model 1.425e-3",
                sigma / 1.425e-3,
                f"step {step * 1000:.1f} mm vs model {2.85 * z0**2:.1f} mm; {valid:.0%} valid",
            )
        )
    return out


def main() -> None:
    print("| z m | sigma_z/z^2 measured | model | step mm measured | model 2.85e-3 z^2 | valid |")
    print("|---|---|---|---|---|---|")
    for z0 in (1.0, 2.0, 3.0, 4.0):
        sigma, step, valid = measure(z0)
        print(f"| {z0:.0f} | {sigma:.3e} | 1.425e-03 | {step * 1000:.1f} | {2.85 * z0**2:.1f} | {valid:.0%} |")


if __name__ == "__main__":
    main()
