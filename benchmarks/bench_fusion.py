"""Fusion benchmark: GPFusion's prediction written out on alpha_ / L_ vs scikit-learn's own.

    .venv/bin/python benchmarks/bench_fusion.py [--model pipelines/read/models/hye.joblib] [--queries 300]

``GPFusion.predict(X, return_std=True)`` (pipelines/read/s5_fusion.py) computes the posterior mean
and standard deviation itself from the fitted ``GaussianProcessRegressor``'s ``alpha_`` and
``L_``, instead of calling that regressor's ``predict(return_std=True)``. Here both run on the
same model (the 24-D and the 25-D GP of the shipped model) and the same inputs, and both end
in the same θ, and in σ within 1e-5 of itself (ours solves for σ in float32; sklearn's mean and
std go through the same atan2 and delta method); the largest differences are printed next to
the timings, and a larger one fails the run, so a speed-up that changed the answer would show.
Timed: one query at a time (what the pipeline does for each person in each frame, median) and
one batch of all the queries. Pinned to one core.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # `python benchmarks/bench_fusion.py`

from benchmarks._common import Row, one_core
from pipelines.angles import circular_error_rad, wrap_rad
from pipelines.read.model import DEFAULT_MODEL, load


def sklearn_predict(model: Any, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """GPFusion.predict(X, return_std=True) by way of scikit-learn's own predict(return_std=True)."""
    Z = (X - model.mean_) / model.scale_
    sc, std = model.gp_.predict(Z, return_std=True)
    sc = sc + getattr(model, "y_mean_", 0.0)  # the GP is fitted to centred (sin, cos) targets
    std = std[:, 0] if std.ndim == 2 else std  # one std per output; both outputs share the kernel
    r = np.maximum(np.hypot(sc[:, 0], sc[:, 1]), 1e-3)
    base = 0.0 if model.base_column is None else X[:, model.base_column]
    return wrap_rad(np.arctan2(sc[:, 0], sc[:, 1]) + base), std / r


def queries(model: Any, n: int, seed: int = 0) -> np.ndarray:
    """Inputs like the ones the model meets: its training inputs, jittered (in its standardised space)."""
    rng = np.random.default_rng(seed)
    Z = model.gp_.X_train_[rng.integers(0, len(model.gp_.X_train_), n)]
    Z = Z + rng.normal(0, 0.1, Z.shape)
    return Z * model.scale_ + model.mean_


def _median_ms(fn: Any, X: np.ndarray) -> float:
    times = []
    for i in range(len(X)):
        t0 = time.perf_counter()
        fn(X[i : i + 1])
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e3)


def _best_ms(fn: Any, X: np.ndarray, repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(X)
        best = min(best, time.perf_counter() - t0)
    return best * 1e3


def measure(model: Any, n: int) -> dict[str, float]:
    X = queries(model, n)
    ours = lambda x: model.predict(x, return_std=True)  # noqa: E731
    theirs = lambda x: sklearn_predict(model, x)  # noqa: E731
    (mu_a, sd_a), (mu_b, sd_b) = ours(X), theirs(X)
    for f in (ours, theirs):  # warm both (imports, caches) before timing
        f(X[:5])
    return {
        "n": float(n),
        "train": float(len(model.gp_.X_train_)),
        "one_ours_ms": _median_ms(ours, X),
        "one_sklearn_ms": _median_ms(theirs, X),
        "batch_ours_ms": _best_ms(ours, X),
        "batch_sklearn_ms": _best_ms(theirs, X),
        "max_dtheta_rad": float(np.max(circular_error_rad(mu_a, mu_b))),
        "max_dsigma_rad": float(np.max(np.abs(sd_a - sd_b))),
        "max_dsigma_rel": float(np.max(np.abs(sd_a - sd_b) / sd_b)),
    }


def gps(model_path: Path) -> dict[str, Any]:
    fusion, _fine, _card = load(model_path)
    out = {"24-D GP (no θ_fine)": fusion.gp24_}
    if fusion.gp25_ is not None:
        out["25-D GP (with θ_fine)"] = fusion.gp25_
    return out


def rows(queries_n: int = 300, model: Path = DEFAULT_MODEL) -> list[Row]:
    out = []
    with one_core():
        for name, gp in gps(model).items():
            m = measure(gp, queries_n)
            agree = _agreement(name, m)
            out.append(
                Row(
                    "fusion",
                    f"{name}, {m['train']:.0f} training samples: θ ± σ of one query",
                    m["one_ours_ms"],
                    "ms",
                    f"sklearn predict(return_std=True) {m['one_sklearn_ms']:.3f} ms",
                    m["one_ours_ms"] / m["one_sklearn_ms"],
                    f"median of {queries_n}; {agree}",
                )
            )
            out.append(
                Row(
                    "fusion",
                    f"{name}: θ ± σ of {queries_n} queries at once",
                    m["batch_ours_ms"],
                    "ms",
                    f"sklearn {m['batch_sklearn_ms']:.2f} ms",
                    m["batch_ours_ms"] / m["batch_sklearn_ms"],
                    "best of 3, one core",
                )
            )
    return out


def _agreement(name: str, m: dict[str, float]) -> str:
    """The largest differences from scikit-learn's answer, checked (a failed check ends the run)."""
    agree = f"max Δθ {m['max_dtheta_rad']:.1e} rad, Δσ {m['max_dsigma_rad']:.1e} rad = {m['max_dsigma_rel']:.0e} σ"
    if m["max_dtheta_rad"] > 1e-6 or m["max_dsigma_rel"] > 1e-5:
        raise AssertionError(f"{name}: GPFusion and sklearn disagree ({agree})")
    return agree


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", type=Path, default=DEFAULT_MODEL)
    ap.add_argument("--queries", type=int, default=300, help="queries timed (default 300)")
    args = ap.parse_args()
    print("| GP | one query, ours ms | sklearn ms | ratio | batch ours ms | sklearn ms | ratio | agreement |")
    print("|---|---:|---:|---:|---:|---:|---:|---|")
    with one_core():
        for name, gp in gps(args.model).items():
            m = measure(gp, args.queries)
            print(
                f"| {name} | {m['one_ours_ms']:.3f} | {m['one_sklearn_ms']:.3f} "
                f"| {m['one_ours_ms'] / m['one_sklearn_ms']:.2f} | {m['batch_ours_ms']:.2f} "
                f"| {m['batch_sklearn_ms']:.2f} | {m['batch_ours_ms'] / m['batch_sklearn_ms']:.2f} "
                f"| {_agreement(name, m)} |"
            )


if __name__ == "__main__":
    main()
