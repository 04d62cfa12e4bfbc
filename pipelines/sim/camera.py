"""A Kinect-v1-like structured-light depth sensor: what becomes of the true depth.

The model follows the published analyses of the Kinect v1 (Khoshelham & Elberink 2012; ROS
``kinect_calibration/technical``) and the steps measured in ``../shared/data``:

- disparity ``d = f b / z`` with baseline b = 7.5 cm, matched to 1/8 px, so the depth step is
  ``z^2 / (8 f b)`` = 2.9e-3 z^2 m (2.9 mm at 1 m, 11.6 mm at 2 m, 26 mm at 3 m);
- random error sigma_z = 1.425e-3 z^2 m (measured with the quantisation, as here);
- no return where the projector's pattern is shadowed by a nearer surface (a band beside
  every foreground edge), at grazing angles, on sparse materials (hair), and outside 0.5-5 m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pipelines.messages import CameraIntrinsics


@dataclass(frozen=True)
class SensorModel:
    """Noise and dropout parameters of the simulated depth sensor."""

    baseline_m: float = 0.075
    subpixel: int = 8
    """Disparity is matched to 1 / subpixel px."""
    sigma_coeff: float = 1.425e-3
    """Random depth error sigma_z = sigma_coeff * z^2 (m), quantisation included."""
    min_range_m: float = 0.5
    max_range_m: float = 5.0
    grazing_start_deg: float = 70.0
    """Returns thin out from this angle between ray and surface normal..."""
    grazing_end_deg: float = 84.0
    """... and are gone at this one."""
    projector_shadow: bool = True

    def step_m(self, z_m: float | NDArray[np.float64], fx: float) -> float | NDArray[np.float64]:
        """Depth quantisation step at depth z."""
        return np.asarray(z_m) ** 2 / (self.subpixel * fx * self.baseline_m)

    def disparity_sigma_px(self, fx: float) -> float:
        """Disparity noise *before* quantisation, so that noise + quantisation give sigma_z.

        sigma_z = z^2 sigma_d / (f b) and uniform quantisation adds (1/subpixel)^2 / 12."""
        total = self.sigma_coeff * fx * self.baseline_m
        q = 1.0 / self.subpixel
        return float(np.sqrt(max(total**2 - q**2 / 12.0, 0.0)))


class NoisePool:
    """Seeded Gaussian and uniform draws for whole frames at almost no cost per frame: each
    frame reads a window of a large pre-drawn pool at a random offset."""

    def __init__(self, rng: np.random.Generator, size: int = 1 << 22) -> None:
        self._rng = rng
        self._normal = rng.standard_normal(size, dtype=np.float32)
        self._uniform = rng.random(size, dtype=np.float32)

    def normal(self, shape: tuple[int, ...]) -> NDArray[np.float32]:
        return self._take(self._normal, shape)

    def uniform(self, shape: tuple[int, ...]) -> NDArray[np.float32]:
        return self._take(self._uniform, shape)

    def _take(self, pool: NDArray[np.float32], shape: tuple[int, ...]) -> NDArray[np.float32]:
        n = int(np.prod(shape))
        if n > pool.size:
            raise ValueError("frame larger than the noise pool")
        start = int(self._rng.integers(0, pool.size - n + 1))
        return pool[start : start + n].reshape(shape)


def sense(
    z_m: NDArray[np.float32],
    cos_incidence: NDArray[np.float32],
    keep_prob: NDArray[np.float32] | None,
    k: CameraIntrinsics,
    model: SensorModel,
    noise: NoisePool,
) -> NDArray[np.uint16]:
    """Turn the true depth (inf = no surface) into a sensor depth image in mm (0 = no return).

    ``cos_incidence`` is the cosine between each pixel's view ray and the surface normal;
    ``keep_prob`` the per-pixel probability that the material returns the pattern at all.
    """
    fb = np.float32(k.fx * model.baseline_m)
    valid = np.isfinite(z_m) & (z_m >= model.min_range_m) & (z_m <= model.max_range_m)
    disp = np.where(valid, fb / np.where(valid, z_m, 1), np.float32(0))

    if model.projector_shadow:
        # The projector sits one baseline to the camera's +x. A pixel is lit iff its projector
        # column (u - d) lies left of every pixel further right in the row: a reverse running min.
        cols = np.arange(k.width, dtype=np.float32)[None, :]
        xp = cols - disp
        right_min = np.minimum.accumulate(xp[:, ::-1], axis=1)[:, ::-1]
        later = np.concatenate([right_min[:, 1:], np.full((k.height, 1), np.inf, np.float32)], axis=1)
        valid &= xp < later + np.float32(0.5)

    c0, c1 = np.cos(np.radians(model.grazing_start_deg)), np.cos(np.radians(model.grazing_end_deg))
    p_keep = np.clip((cos_incidence - np.float32(c1)) * np.float32(1 / (c0 - c1)), 0, 1)
    if keep_prob is not None:
        p_keep *= keep_prob
    valid &= noise.uniform(z_m.shape) < p_keep

    noisy = disp + noise.normal(z_m.shape) * np.float32(model.disparity_sigma_px(k.fx))
    q = np.float32(model.subpixel)
    dq = np.round(noisy * q) / q
    valid &= dq > 0
    z_mm = np.where(valid, fb * 1000 / np.where(valid, dq, 1), 0)
    return np.clip(np.rint(z_mm), 0, 65535).astype(np.uint16)
