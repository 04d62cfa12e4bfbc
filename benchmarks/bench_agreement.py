"""Agreement benchmark (issue #6 target: agreement over 100 sessions <= 2 s).

    .venv/bin/python benchmarks/bench_agreement.py [--sessions 100] [--frames 10000] [--coders 3]

Synthetic sessions coded with the thesis scheme (3 frame groups + the Looking view = 4 groups):
a true state track of runs (0.3-3 s at 30 fps), each coder copying it with a short reaction lag
and 10 % of runs miscoded, the first and last frames of some sessions left uncoded. Strata: stage
(4 stages per session) and condition (one per session). Timed: pooling the sessions (``concat``)
plus the whole report (every pair, Fleiss, Krippendorff, overall and per stage / condition), best
of 5 runs. Then our Cohen's κ next to scikit-learn's ``cohen_kappa_score`` on the same pooled data.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # `python benchmarks/bench_agreement.py`

from benchmarks._common import Row
from pipelines.annotation.agreement import cohen_kappa, concat
from pipelines.annotation.agreement_report import agreement_report, concat_strata
from pipelines.annotation.codes import CoderCodes, Track, load_scheme


def kappa_vs_sklearn(coders: Sequence[CoderCodes], group: str) -> tuple[int, float, float, float, float]:
    """(frames both coded, our κ, scikit-learn's κ, our seconds, scikit-learn's) for the first two coders."""
    from sklearn.metrics import cohen_kappa_score

    g = coders[0].scheme.group(group)
    a, b = coders[0].tracks[group].code, coders[1].tracks[group].code
    both = (a >= 0) & (b >= 0)
    t0 = time.perf_counter()
    ours = cohen_kappa(a, b, len(g.codes))
    t1 = time.perf_counter()
    theirs = cohen_kappa_score(a[both], b[both], labels=list(range(len(g.codes))))
    t2 = time.perf_counter()
    return int(both.sum()), float(ours), float(theirs), t1 - t0, t2 - t1


def synthetic(n_sessions: int, n_frames: int, n_coders: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    scheme = load_scheme("thesis")
    sessions, strata = [], []
    for s in range(n_sessions):
        coders = []
        truths = {}
        for g in scheme.frame_groups:
            lengths = rng.integers(10, 90, size=n_frames // 10 + 1)
            starts = np.cumsum(lengths)
            run = np.searchsorted(starts, np.arange(n_frames), side="right")
            truths[g.name] = (rng.integers(0, len(g.codes), size=len(lengths))[run], run)
        for c in range(n_coders):
            tracks = {}
            for g in scheme.frame_groups:
                truth, run = truths[g.name]
                lag = int(rng.integers(0, 4))
                code = np.concatenate([truth[:1].repeat(lag), truth[: n_frames - lag]]).astype(np.int16)
                wrong = rng.random(run[-1] + 1) < 0.10
                code = np.where(wrong[run], (code + 1) % len(g.codes), code).astype(np.int16)
                if rng.random() < 0.3:
                    code[: int(rng.integers(0, 100))] = -1
                tracks[g.name] = Track(code, np.zeros(n_frames, np.int8))
            coders.append(CoderCodes(f"coder{c}", scheme, n_frames, tracks))
        sessions.append(coders)
        stage = np.array(["GL", "S1", "S2", "S3"], dtype=object)[np.arange(n_frames) * 4 // n_frames]
        strata.append({"stage": stage, "condition": ["JA", "noJA"][s % 2]})
    return sessions, strata


def rows(n_sessions: int = 100, n_frames: int = 10_000, n_coders: int = 3, repeats: int = 3) -> list[Row]:
    """The whole agreement report over many sessions, and Cohen's κ next to scikit-learn's."""

    sessions, strata = synthetic(n_sessions, n_frames, n_coders)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        coders = concat(sessions)
        agreement_report(coders, concat_strata(strata, [s[0].n_frames for s in sessions]))
        best = min(best, time.perf_counter() - t0)
    g = coders[0].scheme.frame_groups[0]
    _frames, ours, theirs, ours_s, theirs_s = kappa_vs_sklearn(coders, g.name)
    t0, t1, t2 = 0.0, ours_s, ours_s + theirs_s
    n = coders[0].n_frames
    return [
        Row(
            "agreement",
            f"agreement report, {n_sessions} sessions × {n_frames:,} frames, {n_coders} coders",
            best,
            "s",
            note=f"best of {repeats}; target ≤ 2 s for 100 sessions",
        ),
        Row(
            "agreement",
            f"Cohen's κ of two coders over {n:,} frames ({g.name})",
            (t1 - t0) * 1e3,
            "ms",
            f"sklearn cohen_kappa_score {(t2 - t1) * 1e3:.1f} ms",
            (t1 - t0) / (t2 - t1),
            f"|Δκ| = {abs(ours - theirs):.0e}",
        ),
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sessions", type=int, default=100)
    ap.add_argument("--frames", type=int, default=10_000)
    ap.add_argument("--coders", type=int, default=3)
    args = ap.parse_args()
    sessions, strata = synthetic(args.sessions, args.frames, args.coders)

    times = {"concat": [], "report": [], "total": []}
    for _ in range(5):
        t0 = time.perf_counter()
        coders = concat(sessions)
        st = concat_strata(strata, [s[0].n_frames for s in sessions])
        t1 = time.perf_counter()
        report = agreement_report(coders, st)
        t2 = time.perf_counter()
        times["concat"].append(t1 - t0)
        times["report"].append(t2 - t1)
        times["total"].append(t2 - t0)
    n = coders[0].n_frames
    print(
        f"{args.sessions} sessions x {args.frames:,} frames = {n:,} frames, {args.coders} coders, groups: "
        f"{', '.join(report.groups)}; scopes: {len(report.scopes)}; "
        f"{len(report.pairwise)} pairwise + {len(report.multi)} multi-coder rows"
    )
    print()
    print("| step | best of 5 (s) | median (s) |")
    print("|---|---:|---:|")
    for k, v in times.items():
        print(f"| {k} | {min(v):.3f} | {np.median(v):.3f} |")
    print(f"\ntarget <= 2 s: {'met' if min(times['total']) <= 2.0 else 'NOT met'}")

    print("\nCohen's κ, scope all, frames both coded: gazewoz vs scikit-learn")
    print()
    print("| group | coders | frames | gazewoz κ | sklearn κ | abs diff | gazewoz (ms) | sklearn (ms) |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    scheme = coders[0].scheme
    for g in scheme.frame_groups:
        frames, ours, theirs, ours_s, theirs_s = kappa_vs_sklearn(coders, g.name)
        print(
            f"| {g.name} | {coders[0].coder} × {coders[1].coder} | {frames:,} | {ours:.6f} | "
            f"{theirs:.6f} | {abs(ours - theirs):.1e} | {ours_s * 1e3:.1f} | {theirs_s * 1e3:.1f} |"
        )


if __name__ == "__main__":
    main()
