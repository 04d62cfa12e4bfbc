"""Adapting Read to a lab's own participants from its coders' codes (``labels.CodedDataset``).

Two corrections on top of a fitted fusion, each learnt from what coders label:

- ``LookingCalibrator``: P(Looking) as this lab's coders mean it. A logistic regression on the base
  model's answer (θ̂, |θ̂|, σ̂) and the angle features it came from (θ_fine, FPYE, FPYE'), fitted to
  the coders' Looking / Not Looking. Where the base model's Looking band sits
  at the wrong place for these people (heads turned 15-20° read as frontal), the calibrator moves
  it to where the coders put it.
- ``YawResidual`` (on request, ``yaw=True``): θ itself, from the weak labels (``labels``): a
  Gaussian process on (θ̂, FPYE, FPYE', x, y) of the correction θ - θ̂, each sample at its own
  noise (an object code's spread, the Looking band's width), falling back to 0 (the base model)
  where it has seen no such heads; fitted only where there are ``MIN_YAW_LABELS`` θ labels. Off by
  default: on the adaptation benchmark (``benchmarks/bench_adapt.py``) it made θ worse, not better
  (docs/read.md has the figures): the weak labels say where the eyes went, and how much of that the
  head did differs from person to person more than the base model's errors do.

``AdaptedFusion`` holds the base fusion and both corrections and answers as the fusion does
(``predict``, ``predict_methods``), plus the calibrated P(Looking) that ``pipeline.step`` uses
in place of the band's Gaussian mass.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from sklearn.base import BaseEstimator, ClassifierMixin, RegressorMixin
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel
from sklearn.linear_model import LogisticRegression
from sklearn.preprocessing import StandardScaler
from sklearn.utils.validation import check_is_fitted

from pipelines.angles import wrap_rad
from pipelines.read.labels import HEAD_SHARE, HEAD_SHARE_SPREAD_DEG, OBJECT, OTHER, ROBOT, CodedDataset
from pipelines.read.s5_fusion import HyeFusion
from pipelines.read.s6_look import LookConfig

MIN_YAW_LABELS = 300
"""Fewest θ labels (object codes, Looking codes outside the band) for adapting θ itself."""
MIN_PER_CLASS = 20
"""Fewest frames of each of Looking and Not Looking for recalibrating P(Looking)."""


def look_features(X: NDArray[np.float64], yaw_rad: NDArray[np.float64], std_rad: NDArray[np.float64]) -> NDArray:
    """The calibrator's inputs (degrees): θ̂, |θ̂|, θ̂², σ̂, |θ_fine| (|θ̂| where it did not operate)
    and whether it did, |FPYE| and |FPYE'|. Not the head-to-shoulder signature nor the position:
    with the signature the calibrator learns the coded people rather than their heads (it fits the
    people it was adapted on far better than new ones: ``python benchmarks/bench_adapt.py
    --ablation``), and the position tells apart the few people of one session (adapting on the
    first third of a session with it made the proposals for the next third worse)."""
    X = np.asarray(X, np.float64)
    yaw = np.degrees(np.asarray(yaw_rad, np.float64))
    fine = np.isfinite(X[:, 0])
    fine_abs = np.where(fine, np.abs(np.degrees(np.nan_to_num(X[:, 0]))), np.abs(yaw))
    cols = [yaw, np.abs(yaw), yaw**2 / 10.0, np.degrees(std_rad), fine_abs, fine.astype(float)]
    return np.column_stack([*cols, np.abs(np.degrees(X[:, 1])), np.abs(np.degrees(X[:, 2]))])


def too_few(looking: NDArray[np.bool_]) -> str:
    """Why these frames cannot calibrate Looking ("" when they can): fewer than ``MIN_PER_CLASS`` of either class."""
    yes = int(np.sum(looking))
    no = len(looking) - yes
    if min(yes, no) >= MIN_PER_CLASS:
        return ""
    return f"{yes} Looking and {no} Not Looking frames: each needs at least {MIN_PER_CLASS}"


class LookingCalibrator(ClassifierMixin, BaseEstimator):
    """P(Looking) from ``look_features``: standardised inputs, L2-regularised logistic regression.

    Parameters
    ----------
    C : float
        Inverse regularisation strength (scikit-learn's ``LogisticRegression``).
    """

    def __init__(self, C: float = 1.0) -> None:
        self.C = C

    def fit(self, F: NDArray[np.float64], y: NDArray[np.bool_]) -> LookingCalibrator:
        y = np.asarray(y, bool)
        if why := too_few(y):
            raise ValueError(why)
        self.scaler_ = StandardScaler().fit(F)
        self.logistic_ = LogisticRegression(C=self.C, max_iter=2000).fit(self.scaler_.transform(F), y)
        self.classes_ = self.logistic_.classes_
        self.n_features_in_ = F.shape[1]
        return self

    def predict_proba(self, F: NDArray[np.float64]) -> NDArray[np.float64]:
        check_is_fitted(self)
        return self.logistic_.predict_proba(self.scaler_.transform(F))

    def predict(self, F: NDArray[np.float64]) -> NDArray[np.bool_]:
        return self.predict_proba(F)[:, 1] >= 0.5


def yaw_inputs(X: NDArray[np.float64], yaw_rad: NDArray[np.float64]) -> NDArray[np.float64]:
    """The θ correction's inputs: θ̂, FPYE, FPYE' (radians), x, y."""
    return np.column_stack([yaw_rad, X[:, 1], X[:, 2], X[:, 3], X[:, 4]])


class YawResidual(RegressorMixin, BaseEstimator):
    """The correction θ - θ̂ (radians) as a Gaussian process with zero prior mean, each training
    sample at its own noise (``fit``'s ``noise_std``); kernel hyperparameters by marginal likelihood.

    Parameters
    ----------
    max_samples : int
        Training samples kept (a random subset; fitting is O(N³)).
    random_state : int
        Seed of the subset and the optimiser.
    """

    def __init__(self, max_samples: int = 1500, random_state: int = 0) -> None:
        self.max_samples = max_samples
        self.random_state = random_state

    def fit(self, Z: NDArray[np.float64], r: NDArray[np.float64], noise_std: NDArray[np.float64]) -> YawResidual:
        rng = np.random.default_rng(self.random_state)
        keep = np.sort(rng.permutation(len(r))[: self.max_samples])
        Z, r, noise_std = Z[keep], r[keep], noise_std[keep]
        self.scaler_ = StandardScaler().fit(Z)
        kernel = ConstantKernel(np.radians(5.0) ** 2, (1e-6, 1.0)) * RBF(np.ones(Z.shape[1]), (0.1, 100.0))
        self.gp_ = GaussianProcessRegressor(kernel, alpha=noise_std**2, random_state=self.random_state)
        with warnings.catch_warnings():  # a length scale at its bound: that input does not matter
            warnings.simplefilter("ignore", ConvergenceWarning)
            self.gp_.fit(self.scaler_.transform(Z), r)
        self.n_features_in_ = Z.shape[1]
        self.n_samples_ = len(r)
        return self

    def predict(self, Z: NDArray[np.float64]) -> NDArray[np.float64]:
        check_is_fitted(self)
        return self.gp_.predict(self.scaler_.transform(Z))


def yaw_labels(data: CodedDataset, band_deg: float = LookConfig.band_deg) -> tuple[NDArray, NDArray, NDArray]:
    """(rows, correction θ - θ̂, its noise) of the frames whose codes say something about θ beyond θ̂:
    object codes (``HEAD_SHARE`` x the object's direction ± ``HEAD_SHARE_SPREAD_DEG``), Looking codes
    with θ̂ outside the band (pulled to its edge), and Not Looking ones with θ̂ inside it (pushed out)."""
    b = np.radians(band_deg)
    yaw = data.yaw_rad
    inside = np.abs(yaw) <= b
    obj = (data.kind == OBJECT) & np.isfinite(data.object_yaw_rad)
    robot_out = (data.kind == ROBOT) & ~inside
    other_in = (data.kind == OTHER) & inside
    target = np.full(len(yaw), np.nan)
    target[obj] = HEAD_SHARE * data.object_yaw_rad[obj]
    target[robot_out] = np.sign(yaw[robot_out]) * b
    target[other_in] = np.sign(yaw[other_in]) * b
    noise = np.where(obj, np.radians(HEAD_SHARE_SPREAD_DEG), b / np.sqrt(3.0))
    rows = np.flatnonzero(obj | robot_out | other_in)
    return rows, wrap_rad(target[rows] - yaw[rows]), noise[rows]


@dataclass(frozen=True, eq=False)
class AdaptedFusion:
    """A fusion with its lab's corrections: θ = base θ̂ + the residual (where fitted), P(Looking)
    from the calibrator. Answers as ``HyeFusion`` does."""

    base: HyeFusion
    looking: LookingCalibrator
    yaw: YawResidual | None = None

    def estimate(
        self, X: NDArray[np.float64], base: tuple[NDArray, NDArray] | None = None
    ) -> tuple[NDArray, NDArray, NDArray]:
        """(θ, σ, P(Looking)) per row: one pass through the base fusion for all three, or none when
        ``base`` is its answer (θ̂, σ̂) for these rows already (the coding page adapts again and again)."""
        mu, sd = base if base is not None else self.base.predict(X, return_std=True)
        return self._corrected(X, mu), sd, self.looking.predict_proba(look_features(X, mu, sd))[:, 1]

    def _corrected(self, X: NDArray[np.float64], mu: NDArray[np.float64]) -> NDArray[np.float64]:
        return mu if self.yaw is None else wrap_rad(mu + self.yaw.predict(yaw_inputs(X, mu)))

    def predict(self, X: NDArray[np.float64], return_std: bool = False) -> object:
        mu, sd = self.base.predict(X, return_std=True)
        mu = self._corrected(X, mu)
        return (mu, sd) if return_std else mu

    def predict_methods(self, X: NDArray[np.float64]) -> dict[str, tuple[NDArray, NDArray]]:
        return {k: (self._corrected(X, mu), sd) for k, (mu, sd) in self.base.predict_methods(X).items()}


C_GRID = (0.01, 0.1, 1.0, 10.0)
"""The calibrator's regularisation is chosen from these by cross-validation grouped by session."""


def choose_C(F: NDArray[np.float64], y: NDArray[np.bool_], group: NDArray[np.int64]) -> tuple[float, str]:
    """The ``C_GRID`` value of least log-loss on held-out sessions (folds grouped by session), and how
    it was chosen; with fewer than 3 sessions, or a fold with too few frames of a class, the
    strongest regularisation of the grid (few people: stay near what they share)."""
    from sklearn.metrics import log_loss
    from sklearn.model_selection import GroupKFold

    groups = np.unique(group)
    if len(groups) < 3:
        return min(C_GRID), f"default ({len(groups)} session(s): too few to cross-validate)"
    losses = {}
    for C in C_GRID:
        held = []
        for train, test in GroupKFold(n_splits=min(5, len(groups))).split(F, y, group):
            if too_few(y[train]):
                return min(C_GRID), "default (a fold with too few frames of a class)"
            p = LookingCalibrator(C).fit(F[train], y[train]).predict_proba(F[test])[:, 1]
            held.append(log_loss(y[test], p, labels=[False, True]) * len(test))
        losses[C] = sum(held) / len(y)
    best = min(losses, key=lambda c: losses[c])
    return best, f"cross-validated over {len(groups)} sessions (log-loss {losses[best]:.3f})"


def adapt(
    base: HyeFusion | AdaptedFusion, data: CodedDataset, yaw: bool = False, C: float | None = None
) -> tuple[AdaptedFusion, dict[str, object]]:
    """The base fusion (an adapted one's own base: adaptation starts again from it) with a calibrator
    fitted to ``data``'s Looking codes (``C`` None: chosen by ``choose_C``) and, when ``yaw`` and there
    are ``MIN_YAW_LABELS`` θ labels, a θ correction; and a record of what was fitted on. ValueError:
    too few frames of a class."""
    fusion = base.base if isinstance(base, AdaptedFusion) else base
    F = look_features(data.X, data.yaw_rad, data.std_rad)
    if why := too_few(data.looking):  # refused before choosing C or fitting anything
        raise ValueError(why)
    C, how = (C, "given") if C is not None else choose_C(F, data.looking, data.group)
    looking = LookingCalibrator(C).fit(F, data.looking)
    rows, r, noise = yaw_labels(data)
    residual = None
    why = ""
    if not yaw:
        why = "not asked for (--theta)"
    elif len(rows) < MIN_YAW_LABELS:
        why = f"{len(rows)} θ labels, fewer than {MIN_YAW_LABELS}"
    else:
        residual = YawResidual().fit(yaw_inputs(data.X[rows], data.yaw_rad[rows]), r, noise)
    record: dict[str, object] = {
        "frames": data.counts(),
        "sessions": list(data.sessions),
        "coders": list(data.coders),
        "looking_calibrator": {"C": C, "C_chosen": how, "inputs": looking.n_features_in_},
        "yaw_labels": len(rows),
        "yaw_adapted": residual is not None,
        "yaw_not_adapted_because": why,
        "head_share": HEAD_SHARE,
        "head_share_spread_deg": HEAD_SHARE_SPREAD_DEG,
    }
    return AdaptedFusion(fusion, looking, residual), record
