"""Stage 5: fusion of the yaw features into one head yaw θ with an uncertainty (thesis §5.2.2).

``GPFusion`` is a scikit-learn regressor on the fused feature vector
g = [θ_fine?, θ_FPYE, θ_FPYE', x, y, 20 x HSS]: a Gaussian process with an isotropic
squared-exponential kernel plus white noise, hyperparameters by marginal likelihood, on
standardised inputs. Because θ is circular it regresses (sin θ, cos θ) and returns
atan2 of the two, with the standard deviation propagated to the angle.

θ_fine is missing wherever the fine estimator does not operate. Its principled treatment is
to condition on what was observed: the model holds two GPs, one fitted on the samples where
θ_fine exists (25-D), one on every sample without it (24-D), and each query is answered by
the GP whose inputs it has. (This session ships no fine estimator yet, so only the 24-D GP
is fitted; the code path is in place for when it comes.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel
from sklearn.utils.validation import check_is_fitted, validate_data

from .angles import circular_error_rad, wrap_rad
from .s3_head import HSS_SLICES

N_HSS = 2 * HSS_SLICES
FEATURES_24 = ["fpye_rad", "fpye_prime_rad", "x_m", "y_m", *[f"hss{i}" for i in range(N_HSS)]]


def features(fpye_rad: float, x_m: float, y_m: float, hss: NDArray[np.float64]) -> NDArray[np.float64]:
    """The 24-D fused feature vector (without θ_fine)."""
    return np.concatenate([[fpye_rad, float(wrap_rad(-fpye_rad)), x_m, y_m], hss])


class GPFusion(RegressorMixin, BaseEstimator):
    """Gaussian-process fusion of yaw features into θ (radians), with its standard deviation.

    Parameters
    ----------
    length_scale : float
        Initial length scale of the isotropic SE kernel (on standardised inputs).
    noise_level : float
        Initial white-noise variance (on the unit-circle targets).
    max_samples : int
        Training samples kept (a seeded random subset above this): exact GP fitting is O(N^3).
    n_restarts_optimizer : int
        Restarts of the marginal-likelihood optimiser.
    random_state : int
        Seed of the subsampling and of the optimiser restarts.
    """

    def __init__(
        self,
        length_scale: float = 3.0,
        noise_level: float = 0.01,
        max_samples: int = 2500,
        n_restarts_optimizer: int = 1,
        random_state: int = 0,
    ) -> None:
        self.length_scale = length_scale
        self.noise_level = noise_level
        self.max_samples = max_samples
        self.n_restarts_optimizer = n_restarts_optimizer
        self.random_state = random_state

    def fit(self, X: NDArray[np.float64], y: NDArray[np.float64]) -> GPFusion:
        X, y = validate_data(self, X, y, y_numeric=True)
        rng = np.random.default_rng(self.random_state)
        if len(X) > self.max_samples:
            keep = rng.choice(len(X), self.max_samples, replace=False)
            X, y = X[keep], y[keep]
        self.mean_ = X.mean(axis=0)
        self.scale_ = X.std(axis=0)
        self.scale_[self.scale_ < 1e-9] = 1.0
        kernel = ConstantKernel(1.0) * RBF(self.length_scale) + WhiteKernel(self.noise_level)
        self.gp_ = GaussianProcessRegressor(
            kernel=kernel,
            normalize_y=False,
            random_state=self.random_state,
            n_restarts_optimizer=self.n_restarts_optimizer,
        )
        self.gp_.fit((X - self.mean_) / self.scale_, np.column_stack([np.sin(y), np.cos(y)]))
        self.kernel_ = self.gp_.kernel_
        return self

    def predict(
        self, X: NDArray[np.float64], return_std: bool = False
    ) -> NDArray[np.float64] | tuple[NDArray[np.float64], NDArray[np.float64]]:
        check_is_fitted(self)
        X = validate_data(self, X, reset=False)
        Z = (X - self.mean_) / self.scale_
        if not return_std:
            sc = self.gp_.predict(Z)
            return np.arctan2(sc[:, 0], sc[:, 1])
        sc, std = self.gp_.predict(Z, return_std=True)
        theta = np.arctan2(sc[:, 0], sc[:, 1])
        r = np.maximum(np.hypot(sc[:, 0], sc[:, 1]), 1e-3)
        # delta method: d(theta) = (cos dS - sin dC) / r
        s_std = std[:, 0] if std.ndim == 2 else std
        c_std = std[:, 1] if std.ndim == 2 else std
        sigma = np.sqrt((np.cos(theta) * s_std) ** 2 + (np.sin(theta) * c_std) ** 2) / r
        return theta, sigma

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.regressor_tags.poor_score = True  # score is minus the circular error, not an R² above 0.5
        return tags

    def score(self, X: NDArray[np.float64], y: NDArray[np.float64], sample_weight: None = None) -> float:
        """Negative mean circular error (radians): higher is better, as scikit-learn expects."""
        return -float(circular_error_rad(self.predict(X), y).mean())


@dataclass(frozen=True)
class YawTrack:
    """Constant-rate Kalman state of one person's θ: mean (θ, dθ/dt), covariance, time of it."""

    yaw_rad: float
    rate_rad_s: float
    P: tuple[float, float, float]  # covariance entries (θθ, θω, ωω)
    t_ns: int

    @property
    def std_rad(self) -> float:
        return float(np.sqrt(self.P[0]))


def filter_yaw(
    track: YawTrack | None, t_ns: int, yaw_rad: float, std_rad: float, accel_std_rad_s2: float = 6.0
) -> YawTrack:
    """One step of a constant-rate Kalman filter on θ (circular innovation).

    A constant-rate model follows a turning head without the lag of plain smoothing; the
    acceleration noise sets how quickly it believes a new turn. A gap over 1 s restarts it."""
    dt = (t_ns - track.t_ns) / 1e9 if track is not None else -1.0
    R = max(std_rad, 1e-3) ** 2
    if track is None or not 0 < dt <= 1.0:
        return YawTrack(float(wrap_rad(yaw_rad)), 0.0, (R, 0.0, 1.0), t_ns)
    q = accel_std_rad_s2**2
    p00, p01, p11 = track.P
    # predict: x = F x, P = F P F' + Q, with F = [[1, dt], [0, 1]]
    yaw = track.yaw_rad + track.rate_rad_s * dt
    p00, p01, p11 = (
        p00 + 2 * dt * p01 + dt * dt * p11 + q * dt**4 / 4,
        p01 + dt * p11 + q * dt**3 / 2,
        p11 + q * dt * dt,
    )
    # update with the measurement of θ
    innovation = float(wrap_rad(yaw_rad - yaw))
    s = p00 + R
    k0, k1 = p00 / s, p01 / s
    return YawTrack(
        float(wrap_rad(yaw + k0 * innovation)),
        track.rate_rad_s + k1 * innovation,
        ((1 - k0) * p00, (1 - k0) * p01, p11 - k1 * p01),
        t_ns,
    )
