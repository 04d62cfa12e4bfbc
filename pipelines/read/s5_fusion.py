"""Stage 5: fusion of the yaw features into one head yaw θ with an uncertainty (thesis §5.2.2).

``GPFusion`` is a scikit-learn regressor on the fused feature vector
g = [θ_fine?, θ_FPYE, θ_FPYE', x, y, 20 x HSS]: a Gaussian process with an isotropic
squared-exponential kernel plus white noise, hyperparameters by marginal likelihood, on
standardised inputs. Because θ is circular it regresses (sin θ, cos θ) and returns
atan2 of the two, with the standard deviation propagated to the angle.

``HyeFusion`` holds both fusion configurations of §5.2.2 on the 25-D vector, θ_fine first
(NaN wherever the fine estimator did not operate):

- **GP fusion** (default, ``method="gp"``). θ_fine missing is treated by conditioning on what
  was observed rather than by imputing it: the model holds one GP fitted on the samples where
  θ_fine exists (25-D) and one fitted on every sample without the θ_fine input (24-D), and a
  query is answered by the GP whose inputs it has.
- **Near-frontal experts.** Each GP has a twin fitted only on the training heads within
  ``near_yaw_deg`` (30°) of facing the sensor, as the thesis' own training data spanned
  β = -35..35° "because of the primary goal of detecting mutual attention" (§5.2.2). A query
  goes to the twin when the full-range GP's mean puts it within ``gate_deg`` (20°), else to the
  full-range GP. FPYE' saturates at ~±15°, so around FPYE' ≈ 0 the full-range GP averages
  frontal heads with heads turned 30-40°; the twin does not see the latter. Both values were
  chosen on validation identities (README, Read).
- **Mirror images.** The twins also learn from each training sample seen in a mirror (y, θ and
  the three angle features change sign, the HSS widths and depths do not). Each person's own
  bias of θ_fine and FPYE' near θ = 0 (several degrees, and different in every person) then
  cancels against its mirror image instead of being learnt as a correction that new people do
  not share. The full-range GPs keep their samples as they are: their 2,000 kept samples would
  cover each side half as densely, which cost more than the symmetry gave (validation).
- **Bayesian fusion** (``method="bayes"``, eqs. 5.7-5.9). The 24-D GP gives the prior
  N(μ⁻, P⁻); θ_fine is a measurement with variance R = σ²_fine, measured on the training
  samples (the thesis measured 0.66), or R = 1000 deg² where it does not operate. The MAP
  posterior of two Gaussians is P⁺ = (1/P⁻ + 1/R)⁻¹, μ⁺ = P⁺ (μ⁻/P⁻ + z/R); the thesis prints
  μ⁺ = μ⁻ + P⁺(...), which counts μ⁻ twice, so we use the standard form. On the circle the
  measurement is first unwrapped next to the prior, z = μ⁻ + wrap(θ_fine - μ⁻).
"""

from __future__ import annotations

import copy
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import cholesky, solve_triangular
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel
from sklearn.utils.validation import check_is_fitted, validate_data

from pipelines.angles import circular_error_rad, wrap_rad
from pipelines.read.s3_head import HSS_SLICES

N_HSS = 2 * HSS_SLICES
FEATURES_24 = ["fpye_rad", "fpye_prime_rad", "x_m", "y_m", *[f"hss{i}" for i in range(N_HSS)]]
FEATURES_25 = ["fine_rad", *FEATURES_24]
MIRROR_COLUMNS = [FEATURES_25.index(n) for n in ("fine_rad", "fpye_rad", "fpye_prime_rad", "y_m")]
"""The columns of the 25-D vector that change sign in a mirror (y -> -y)."""
METHODS = ("gp", "bayes")
FINE_OFF_VAR_DEG2 = 1000.0  # thesis §5.2.2: the variance given to θ_fine where it does not operate
NOISE_FLOOR = 4e-3
"""Lower bound of the GPs' white noise on the unit-circle targets (σ ≈ 3.6°). Consecutive frames of
one person are near duplicates, so the marginal likelihood alone settles on ~1e-4 (σ ≈ 0.7°) and
interpolates each training person's own errors, which do not carry over to new people."""
DEFAULT_MAX_SAMPLES = 2000
"""Training samples per GP: fitting is O(N³) once, the mean O(N) per query (alpha_ precomputed)."""


def features(
    fine_rad: float | None, fpye_rad: float, x_m: float, y_m: float, hss: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The 25-D fused feature vector g, θ_fine first (NaN when the fine estimator did not operate)."""
    fine = np.nan if fine_rad is None else fine_rad
    return np.concatenate([[fine, fpye_rad, float(wrap_rad(-fpye_rad)), x_m, y_m], hss])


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
    column_weights : tuple of float or None
        Fixed weights of the standardised inputs (None: all 1). The kernel stays isotropic; the
        weights say how much each input counts in its one distance (see ``HyeFusion``).
    min_noise_level : float
        Lower bound of the white noise. Consecutive frames of one person are near duplicates, so
        the marginal likelihood believes in less noise than there is between people.
    base_column : int or None
        A column that is itself an estimate of θ (an explicit mean function): the GP then learns
        the correction θ - X[:, base_column] and adds it back, so that far from its training
        samples it falls back on that estimate instead of on 0.
    center_targets : bool
        Subtract the training mean of the (sin, cos) targets before fitting and add it back when
        predicting: the thesis' zero mean function "by scaling the data such that it has a mean of
        zero" (§5.2.2). Without it the prior pulls cos toward 0 rather than toward ~1, so between
        training samples atan2(sin, cos) divides the noise of sin by a shrunken cos.
    """

    def __init__(
        self,
        length_scale: float = 3.0,
        noise_level: float = 0.01,
        max_samples: int = 2500,
        n_restarts_optimizer: int = 1,
        random_state: int = 0,
        column_weights: tuple[float, ...] | None = None,
        base_column: int | None = None,
        min_noise_level: float = 1e-5,
        center_targets: bool = True,
    ) -> None:
        self.length_scale = length_scale
        self.noise_level = noise_level
        self.max_samples = max_samples
        self.n_restarts_optimizer = n_restarts_optimizer
        self.random_state = random_state
        self.column_weights = column_weights
        self.base_column = base_column
        self.min_noise_level = min_noise_level
        self.center_targets = center_targets

    def fit(self, X: NDArray[np.float64], y: NDArray[np.float64]) -> GPFusion:
        X, y = validate_data(self, X, y, y_numeric=True)
        rng = np.random.default_rng(self.random_state)
        if len(X) > self.max_samples:
            keep = rng.choice(len(X), self.max_samples, replace=False)
            X, y = X[keep], y[keep]
        self.mean_ = X.mean(axis=0)
        self.scale_ = X.std(axis=0)
        self.scale_[self.scale_ < 1e-9] = 1.0
        if self.column_weights is not None:
            if len(self.column_weights) != X.shape[1]:
                raise ValueError(f"column_weights has {len(self.column_weights)} values for {X.shape[1]} columns")
            self.scale_ = self.scale_ / np.asarray(self.column_weights, np.float64)
        kernel = ConstantKernel(1.0) * RBF(self.length_scale) + WhiteKernel(
            max(self.noise_level, self.min_noise_level), (self.min_noise_level, 1.0)
        )
        self.gp_ = GaussianProcessRegressor(
            kernel=kernel,
            normalize_y=False,
            random_state=self.random_state,
            n_restarts_optimizer=self.n_restarts_optimizer,
        )
        r = wrap_rad(y - self._base(X))
        T = np.column_stack([np.sin(r), np.cos(r)])
        self.y_mean_ = T.mean(axis=0) if self.center_targets else np.zeros(2)
        with warnings.catch_warnings():
            # hyperparameters at their bounds are expected, not a failure: the noise floor is deliberate,
            # and a length scale at 1e5 says "no structure" (the model card records every kernel)
            warnings.simplefilter("ignore", ConvergenceWarning)
            self.gp_.fit((X - self.mean_) / self.scale_, T - self.y_mean_)
        self.kernel_ = self.gp_.kernel_
        self.L32_ = self.gp_.L_.astype(np.float32)
        return self

    def _base(self, X: NDArray[np.float64]) -> NDArray[np.float64] | float:
        return 0.0 if self.base_column is None else X[:, self.base_column]

    def __getstate__(self) -> dict[str, object]:
        # The Cholesky factor L_ is N^2 floats (32 MB at 2000 samples), most of a model file, and
        # follows from what is kept (the kernel and X_train_): leave it out, refactor on load.
        state = dict(super().__getstate__())  # a copy: object.__getstate__ hands out __dict__ itself
        state.pop("L32_", None)
        gp = state.get("gp_")
        if isinstance(gp, GaussianProcessRegressor) and hasattr(gp, "L_"):
            slim = copy.copy(gp)
            del slim.L_
            state["gp_"] = slim
        return state

    def __setstate__(self, state: dict[str, object]) -> None:
        super().__setstate__(state)
        gp = self.__dict__.get("gp_")
        if isinstance(gp, GaussianProcessRegressor) and not hasattr(gp, "L_"):
            K = gp.kernel_(gp.X_train_)  # as GaussianProcessRegressor.fit factors it
            K[np.diag_indices_from(K)] += gp.alpha
            gp.L_ = cholesky(K, lower=True, check_finite=False)
        if isinstance(gp, GaussianProcessRegressor):
            self.L32_ = gp.L_.astype(np.float32)

    def predict(
        self, X: NDArray[np.float64], return_std: bool = False
    ) -> NDArray[np.float64] | tuple[NDArray[np.float64], NDArray[np.float64]]:
        check_is_fitted(self)
        if not _plain_rows(X, self.n_features_in_) or hasattr(self, "feature_names_in_"):
            X = validate_data(self, X, reset=False)  # 0.35 ms a call: only for what is not already plain
        Z = (X - self.mean_) / self.scale_
        # GaussianProcessRegressor.predict, written out on its precomputed alpha_ and L_: the mean
        # costs O(N) per query, the std O(N^2); sklearn's own adds 4 ms of input checks per call
        gp = self.gp_
        K = gp.kernel_(Z, gp.X_train_)
        sc = K @ gp.alpha_ + getattr(self, "y_mean_", 0.0)  # models fitted before centring have none
        if not return_std:
            return wrap_rad(np.arctan2(sc[:, 0], sc[:, 1]) + self._base(X))
        # the O(N^2) solve in float32 (L32_, a copy of L_): it is memory-bound, so twice as fast, and
        # the variance is floored by the white noise, so σ moves by < 1e-5 of itself (measured)
        v = solve_triangular(self.L32_, K.T.astype(np.float32), lower=True, check_finite=False).astype(np.float64)
        std = np.sqrt(np.maximum(gp.kernel_.diag(Z) - np.einsum("ij,ij->j", v, v), 0.0))
        corr = np.arctan2(sc[:, 0], sc[:, 1])
        r = np.maximum(np.hypot(sc[:, 0], sc[:, 1]), 1e-3)
        # delta method: d(angle) = (cos dS - sin dC) / r
        sigma = std / r  # both outputs share the kernel, so the same std: (cos² + sin²) std² / r²
        return wrap_rad(corr + self._base(X)), sigma

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.regressor_tags.poor_score = True  # score is minus the circular error, not an R² above 0.5
        return tags

    def score(self, X: NDArray[np.float64], y: NDArray[np.float64], sample_weight: None = None) -> float:
        """Negative mean circular error (radians): higher is better, as scikit-learn expects."""
        return -float(circular_error_rad(self.predict(X), y).mean())


def _plain_rows(X: object, n_features: int) -> bool:
    """Whether X is already what ``validate_data`` would make of it: finite float64 rows of n_features."""
    return (
        type(X) is np.ndarray
        and X.dtype == np.float64
        and X.ndim == 2
        and X.shape[1] == n_features
        and len(X) > 0
        and bool(np.isfinite(X).all())
    )


class HyeFusion(BaseEstimator):
    """GP fusion and Bayesian fusion of the 25-D vector (θ_fine NaN where missing); see the module.

    Parameters
    ----------
    method : {"gp", "bayes"}
        Which configuration ``predict`` answers with (``predict_methods`` gives both).
    max_samples : int
        Training samples kept by each GP.
    min_fine_samples : int
        Fewest samples with θ_fine needed to fit the 25-D GP (else θ_fine is used by Bayes only).
    n_restarts_optimizer : int
        Restarts of each GP's marginal-likelihood optimiser.
    random_state : int
        Seed of the subsampling and the optimisers.
    signature_weight : float
        Weight of each standardised HSS value in the GPs' one isotropic distance (the angles and
        the position weigh 1). With 20 HSS values at weight 1 the signature outweighs the
        angles 20:2 and the GP stops following them; 1/sqrt(20) lets the signature count as
        much as one input in all (the default, chosen on validation identities).
    base : str or None
        The 24-D GP's mean function (a feature that is itself an estimate of θ; see GPFusion).
    min_noise_level : float
        The GPs' white-noise floor (``NOISE_FLOOR``).
    fine_base : bool
        Whether the 25-D GP takes θ_fine as its mean function instead of ``base``.
    near_yaw_deg : float or None
        Training range (|θ| <= this) of the near-frontal twin of each GP; None: no twins.
    gate_deg : float
        A query is answered by the twins where the full-range GP's mean is within ±gate_deg.
    mirror : bool
        Whether the twins also learn from the mirror image of each of their training samples.
    """

    def __init__(
        self,
        method: str = "gp",
        max_samples: int = DEFAULT_MAX_SAMPLES,
        min_fine_samples: int = 50,
        n_restarts_optimizer: int = 1,
        random_state: int = 0,
        signature_weight: float = N_HSS**-0.5,
        base: str | None = "fpye_prime_rad",
        min_noise_level: float = NOISE_FLOOR,
        fine_base: bool = True,
        near_yaw_deg: float | None = 30.0,
        gate_deg: float = 20.0,
        mirror: bool = True,
    ) -> None:
        self.method = method
        self.max_samples = max_samples
        self.min_fine_samples = min_fine_samples
        self.n_restarts_optimizer = n_restarts_optimizer
        self.random_state = random_state
        self.signature_weight = signature_weight
        self.base = base
        self.min_noise_level = min_noise_level
        self.fine_base = fine_base
        self.near_yaw_deg = near_yaw_deg
        self.gate_deg = gate_deg
        self.mirror = mirror

    def _gp(self, n_columns: int) -> GPFusion:
        weights = (1.0,) * (n_columns - N_HSS) + (self.signature_weight,) * N_HSS
        names = FEATURES_25[-n_columns:]
        base = "fine_rad" if n_columns == 25 and self.fine_base else self.base
        return GPFusion(
            base_column=None if base is None else names.index(base),
            min_noise_level=self.min_noise_level,
            max_samples=self.max_samples,
            n_restarts_optimizer=self.n_restarts_optimizer,
            random_state=self.random_state,
            column_weights=weights,
        )

    def fit(self, X: NDArray[np.float64], y: NDArray[np.float64]) -> HyeFusion:
        X, y = np.asarray(X, np.float64), np.asarray(y, np.float64)
        if X.ndim != 2 or X.shape[1] != len(FEATURES_25) or len(y) != len(X):
            raise ValueError(f"expected X (N, {len(FEATURES_25)}) and y (N,), got {X.shape} and {y.shape}")
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, not {self.method!r}")
        fine = np.isfinite(X[:, 0])
        self.n_features_in_ = X.shape[1]
        self.gp24_ = self._gp(24).fit(X[:, 1:], y)
        self.gp25_ = self._gp(25).fit(X[fine], y[fine]) if fine.sum() >= self.min_fine_samples else None
        near = np.zeros(len(y), bool)  # no twins
        if self.near_yaw_deg is not None:
            near = np.abs(wrap_rad(y)) <= np.radians(self.near_yaw_deg)
        enough = near.sum() >= self.min_fine_samples
        Xn, yn = mirrored(X[near], y[near]) if self.mirror else (X[near], y[near])
        self.gp24_near_ = self._gp(24).fit(Xn[:, 1:], yn) if enough else None
        enough = self.gp25_ is not None and (near & fine).sum() >= self.min_fine_samples
        fn = np.isfinite(Xn[:, 0])
        self.gp25_near_ = self._gp(25).fit(Xn[fn], yn[fn]) if enough else None
        # σ²_fine as the thesis characterised it: the fine estimator's error variance on training data
        resid = wrap_rad(X[fine, 0] - y[fine])
        self.fine_var_rad2_ = float(np.mean(resid**2)) if fine.sum() >= 2 else FINE_OFF_VAR_DEG2 * np.radians(1) ** 2
        self.fine_fraction_ = float(fine.mean())
        return self

    def predict_methods(self, X: NDArray[np.float64]) -> dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]]:
        """θ and its standard deviation (radians) from both configurations: {"gp": ..., "bayes": ...}."""
        check_is_fitted(self)
        X = np.asarray(X, np.float64)
        fine = np.isfinite(X[:, 0])
        prior_mu, prior_sd = self._gated(self.gp24_, self._twin("gp24_near_"), X[:, 1:])
        gp_mu, gp_sd = prior_mu.copy(), prior_sd.copy()
        if self.gp25_ is not None and fine.any():
            gp_mu[fine], gp_sd[fine] = self._gated(self.gp25_, self._twin("gp25_near_"), X[fine])
        P = np.maximum(prior_sd, 1e-6) ** 2
        R = np.where(fine, self.fine_var_rad2_, FINE_OFF_VAR_DEG2 * np.radians(1) ** 2)
        z = prior_mu + wrap_rad(np.where(fine, X[:, 0], prior_mu) - prior_mu)
        P_post = 1.0 / (1.0 / P + 1.0 / R)
        mu_post = wrap_rad(P_post * (prior_mu / P + z / R))
        return {"gp": (gp_mu, gp_sd), "bayes": (mu_post, np.sqrt(P_post))}

    def predict(
        self, X: NDArray[np.float64], return_std: bool = False
    ) -> NDArray[np.float64] | tuple[NDArray[np.float64], NDArray[np.float64]]:
        if self.method == "bayes" or self.gp25_ is None:
            mu, sd = self.predict_methods(X)[self.method]
        else:  # each row from the one GP whose inputs it has: the 24-D prior is not needed
            check_is_fitted(self)
            X = np.asarray(X, np.float64)
            fine = np.isfinite(X[:, 0])
            mu, sd = _by_rows(
                len(X),
                (fine, lambda r: self._gated(self.gp25_, self._twin("gp25_near_"), X[r])),
                (~fine, lambda r: self._gated(self.gp24_, self._twin("gp24_near_"), X[r, 1:])),
            )
        return (mu, sd) if return_std else mu

    def _twin(self, name: str) -> GPFusion | None:
        return getattr(self, name, None)  # models fitted before the twins have none

    def _gated(
        self, full: GPFusion, near: GPFusion | None, X: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """θ and σ from the near-frontal twin where the full-range GP's mean is inside the gate."""
        if near is None:
            return full.predict(X, return_std=True)  # type: ignore[return-value]
        inside = np.abs(full.predict(X)) <= np.radians(self.gate_deg)  # the mean alone: O(N) a query
        return _by_rows(
            len(X),
            (inside, lambda r: near.predict(X[r], return_std=True)),
            (~inside, lambda r: full.predict(X[r], return_std=True)),
        )


def mirrored(X: NDArray[np.float64], y: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The samples and their mirror images (y -> -y): the angles and y change sign, HSS does not."""
    M = X.copy()
    M[:, MIRROR_COLUMNS] *= -1.0
    return np.concatenate([X, M]), np.concatenate([y, -y])


def _by_rows(n: int, *parts: tuple[NDArray[np.bool_], Any]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(θ, σ) of n rows, each part answering its own rows: ``(rows, answer(rows) -> (θ, σ))``."""
    mu, sd = np.empty(n), np.empty(n)
    for rows, answer in parts:
        if rows.any():
            mu[rows], sd[rows] = answer(rows)
    return mu, sd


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
