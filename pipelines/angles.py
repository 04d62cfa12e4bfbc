"""Angles are circular: wrap them, average them on the circle, score them with circular error."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def wrap_rad(a: ArrayLike) -> NDArray[np.float64]:
    """Wrap to [-pi, pi)."""
    return (np.asarray(a, np.float64) + np.pi) % (2 * np.pi) - np.pi


def circular_error_rad(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """|a - b| on the circle, in [0, pi]."""
    return np.abs(wrap_rad(np.asarray(a, np.float64) - np.asarray(b, np.float64)))
