"""Evaluation in the manner of thesis Tables 5.1 and 5.2 and Figs. 5.16/5.18.

- ``cv_rms``: 5-fold cross-validated RMS error of the GP fusion for feature subsets, folds
  grouped by person (a person is never on both sides of a split). Table 5.1.
- ``band_table``: mean absolute error by lateral offset (0 / 0.5 / 1 m) and θ band
  (θ = 0, -10..0, 0..10, -10..10°) for each method. Table 5.2.
- ``heatmap``: error by β (x) and the person's distance x_person (y); NaN where a method did not
  operate or no sample fell. Figs. 5.16/5.18.
- ``write_tables`` / ``tables_markdown``: Tables 5.1 and 5.2 as CSV files and as markdown.
- ``codes_agreement``: the estimator's L/!L against human coders' (their consensus), κ, the ROC of
  P(Looking) against it and the threshold that agrees best with them.

Errors are circular (degrees). Where a method did not operate (θ_fine beyond its range) its
estimate is NaN and it is left out of the cell, never filled in.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from sklearn.model_selection import GroupKFold

from pipelines.angles import circular_error_rad
from pipelines.annotation.agreement import kappa_from_confusions
from pipelines.read.s5_fusion import NOISE_FLOOR, GPFusion

OFFSETS_M = (0.0, 0.5, 1.0)
BANDS_DEG = {"θ=0": (-2.5, 2.5), "-10..0": (-10.0, 0.0), "0..10": (0.0, 10.0), "-10..10": (-10.0, 10.0)}
# column sets of the 25-D vector (θ_fine, FPYE, FPYE', x, y, 20 x HSS), as in thesis Table 5.1
SUBSETS = {
    "25-D (θ_fine, FPYE, FPYE', x, y, HSS)": list(range(25)),
    "24-D (no θ_fine)": list(range(1, 25)),
    "5-D (θ_fine, FPYE, FPYE', x, y)": list(range(5)),
    "3-D (θ_fine, FPYE, FPYE')": list(range(3)),
}


def cv_rms(
    X: NDArray[np.float64],
    yaw_rad: NDArray[np.float64],
    groups: NDArray[np.int64],
    folds: int = 5,
    max_samples: int = 600,
) -> dict[str, float]:
    """Cross-validated RMS circular error (degrees) per feature subset, folds grouped by person.

    As in the thesis, on the samples where every input exists, i.e. where θ_fine operated."""
    out = {}
    ok = np.isfinite(X).all(axis=1)
    X, yaw_rad, groups = X[ok], yaw_rad[ok], groups[ok]
    k = min(folds, len(np.unique(groups)))
    if k < 2:
        raise ValueError("cross-validation grouped by person needs at least two identities")
    for name, cols in SUBSETS.items():
        errs = []
        for tr, te in GroupKFold(n_splits=k).split(X, yaw_rad, groups):
            # the fused model's noise floor, so that the table speaks for the shipped GPs
            m = GPFusion(max_samples=max_samples, n_restarts_optimizer=0, min_noise_level=NOISE_FLOOR)
            m.fit(X[np.ix_(tr, cols)], yaw_rad[tr])
            errs.append(circular_error_rad(m.predict(X[np.ix_(te, cols)]), yaw_rad[te]))
        e = np.degrees(np.concatenate(errs))
        out[name] = float(np.sqrt(np.mean(e**2)))
    return out


@dataclass(frozen=True)
class BandRow:
    method: str
    offset_m: float
    band: str
    n: int
    mae_deg: float  # NaN where the method has no estimate there


def band_table(
    yaw_rad: NDArray[np.float64], offset_m: NDArray[np.float64], methods: dict[str, NDArray[np.float64]]
) -> list[BandRow]:
    """MAE per method, offset and θ band; estimates may be NaN where a method did not operate."""
    theta = np.degrees(yaw_rad)
    rows = []
    for name, est in methods.items():
        err = np.degrees(circular_error_rad(est, yaw_rad))
        for off in OFFSETS_M:
            at = np.abs(np.abs(offset_m) - off) < 0.2
            for band, (lo, hi) in BANDS_DEG.items():
                sel = at & (theta >= lo) & (theta <= hi) & np.isfinite(err)
                rows.append(BandRow(name, off, band, int(sel.sum()), float(err[sel].mean()) if sel.any() else np.nan))
    return rows


def heatmap(
    err_deg: NDArray[np.float64],
    beta_rad: NDArray[np.float64],
    x_m: NDArray[np.float64],
    beta_edges_deg: NDArray[np.float64],
    x_edges_m: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Mean error per (x bin, β bin) cell; NaN where empty or where the method never operated."""
    bi = np.digitize(np.degrees(beta_rad), beta_edges_deg) - 1
    xi = np.digitize(x_m, x_edges_m) - 1
    grid = np.full((len(x_edges_m) - 1, len(beta_edges_deg) - 1), np.nan)
    ok = (bi >= 0) & (bi < grid.shape[1]) & (xi >= 0) & (xi < grid.shape[0]) & np.isfinite(err_deg)
    for i, j in set(zip(xi[ok].tolist(), bi[ok].tolist(), strict=True)):
        grid[i, j] = err_deg[ok & (xi == i) & (bi == j)].mean()
    return grid


def write_tables(out_dir: Path, t51: Mapping[str, float], rows: Sequence[BandRow]) -> None:
    """table51.csv (features, cv_rms_deg) and table52.csv (method, offset_m, band, n, mae_deg)."""
    with open(out_dir / "table51.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["features", "cv_rms_deg"])
        w.writerows([k, f"{v:.2f}"] for k, v in t51.items())
    with open(out_dir / "table52.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["method", "offset_m", "band", "n", "mae_deg"])
        w.writerows([r.method, r.offset_m, r.band, r.n, f"{r.mae_deg:.2f}"] for r in rows)


def tables_markdown(
    summary: str, t51: Mapping[str, float], rows: Sequence[BandRow], methods: Sequence[str]
) -> list[str]:
    """Tables 5.1 and 5.2 as markdown lines, under a title and the one-line ``summary`` of the data."""
    md = [
        "# Head-yaw evaluation",
        "",
        summary,
        "",
        "## Table 5.1: 5-fold CV RMS (°), folds grouped by person, samples with θ_fine",
        "",
        "| features | RMS ° |",
        "|---|---|",
    ]
    md += [f"| {k} | {v:.1f} |" for k, v in t51.items()]
    md += [
        "",
        "## Table 5.2: MAE (°) by lateral offset and θ band",
        "",
        "| offset | band | " + " | ".join(methods) + " | n |",
        "|---|---|" + "---|" * (len(methods) + 1),
    ]
    bands = list(dict.fromkeys(r.band for r in rows))
    for off in sorted({r.offset_m for r in rows}):
        for band in bands:
            cells = {r.method: r for r in rows if r.offset_m == off and r.band == band}
            vals = " | ".join("–" if np.isnan(cells[m].mae_deg) else f"{cells[m].mae_deg:.1f}" for m in methods)
            md.append(f"| {off:.1f} m | {band} | {vals} | {max(c.n for c in cells.values())} |")
    return md


@dataclass(frozen=True)
class CodesAgreement:
    """The estimator's Looking against coders' Looking, over the frames both have."""

    n_frames: int
    n_looking: int
    """Of them, the frames the coders coded Looking."""
    percent: float
    """L/!L agreement of the estimator's decisions (P(Looking) ≥ 0.5), %."""
    kappa: float
    auc: float
    """Area under the ROC of P(Looking) against the coders; NaN when they used one class only."""
    best_threshold: float
    """The P(Looking) threshold with the highest κ against the coders (NaN with one class)."""
    best_percent: float
    best_kappa: float
    fpr: NDArray[np.float64]
    tpr: NDArray[np.float64]
    thresholds: NDArray[np.float64]


def _confusions(tp: np.ndarray, fp: np.ndarray, fn: np.ndarray, tn: np.ndarray) -> np.ndarray:
    """(..., 2, 2) confusion matrices, rows the coders (Not Looking, Looking), columns the estimator."""
    return np.stack([np.stack([tn, fp], -1), np.stack([fn, tp], -1)], -2).astype(np.int64)


def codes_agreement(
    p_looking: np.ndarray, coded: np.ndarray, decided: np.ndarray | None = None, threshold: float = 0.5
) -> CodesAgreement:
    """``p_looking`` per frame (NaN: no estimate) against ``coded`` (1 Looking, 0 Not Looking, -1 not
    coded); frames lacking either are left out. Agreement and κ of the estimator's decisions
    (``decided``, as the estimator made them; default ``p_looking >= threshold``); the ROC over all
    thresholds, and the one whose κ with the coders is highest."""
    from sklearn.metrics import roc_auc_score, roc_curve

    both = np.isfinite(p_looking) & (coded >= 0)
    p, y = p_looking[both], coded[both].astype(bool)
    n, pos = len(p), int(y.sum())
    if n == 0:
        raise ValueError("no frame has both an estimate and a coder's Looking code")
    est = (p >= threshold) if decided is None else decided[both].astype(bool)
    counts = [np.sum(est & y), np.sum(est & ~y), np.sum(~est & y), np.sum(~est & ~y)]  # tp, fp, fn, tn
    kappa, percent, _ = (float(v) for v in kappa_from_confusions(_confusions(*map(np.asarray, counts))))
    nan = float("nan")
    if 0 < pos < n:
        fpr, tpr, thr = roc_curve(y, p)
        auc = float(roc_auc_score(y, p))
        # each threshold's confusion from its rates: counts of frames, so whole numbers
        tps, fps = np.rint(tpr * pos).astype(np.int64), np.rint(fpr * (n - pos)).astype(np.int64)
        kappas, percents, _ = kappa_from_confusions(_confusions(tps, fps, pos - tps, (n - pos) - fps))
        k = int(np.nanargmax(kappas))
        best = (float(min(thr[k], 1.0)), float(percents[k]), float(kappas[k]))
    else:  # one class only: no ROC, no threshold to choose
        fpr = tpr = thr = np.array([], float)
        auc, best = nan, (nan, nan, nan)
    return CodesAgreement(n, pos, percent, kappa, auc, *best, fpr, tpr, thr)


CODES_COLUMNS = (
    *("session", "coders", "n_frames", "n_looking", "percent", "kappa", "auc"),
    *("best_threshold", "best_percent", "best_kappa"),
)
"""codes_agreement.csv of ``hye evaluate --codes``: one row for all sessions pooled, then one per session."""


def write_codes_agreement(out_dir: Path, rows: Sequence[tuple[str, str, CodesAgreement]]) -> None:
    """codes_agreement.csv (one row per (session, coders, result), the pooled one first) and roc.csv
    (the first row's ROC: threshold, false- and true-positive rate)."""
    with open(out_dir / "codes_agreement.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CODES_COLUMNS)
        for name, who, r in rows:
            vals = (r.percent, r.kappa, r.auc, r.best_threshold, r.best_percent, r.best_kappa)
            w.writerow([name, who, r.n_frames, r.n_looking, *(f"{v:.4f}" for v in vals)])
    a = rows[0][2]
    with open(out_dir / "roc.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["threshold", "fpr", "tpr"])
        w.writerows(
            [f"{min(t, 1.0):.6f}", f"{x:.6f}", f"{y:.6f}"] for t, x, y in zip(a.thresholds, a.fpr, a.tpr, strict=True)
        )
