"""Validation (not speed): the box-choice influence proportions the simulator plants, recovered by the analysis.

    .venv/bin/python benchmarks/validate_influence.py [--ja 10] [--control 6] [--seconds 400]

Records box-choice sessions in the synthetic world with the analysis tests' no-render recorder
(``tests/analysis_helpers.py``: the scenario unchanged, its cameras a flat wall), analyses them with
``--source truth`` and prints, per group, the recovered rate of each outcome next to the rate the
simulator plants (``BoxChoice.P_POSITIVE`` / ``P_REVERSE`` given Looking at the cue instant;
``P_SWITCH_CONTROL``), with the exact binomial test of the recovered count against it. The groups
use the state at the cue (``--window 0``), as the simulator does; the thesis' 1.5 s window is shown too.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _record(job: tuple[Path, str, int, float]) -> Path:
    from tests.analysis_helpers import fast_record

    out, condition, seed, seconds = job
    fast_record(out, "box-choice", seconds, seed=seed, condition=condition, participant_id=f"{condition}{seed}")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--ja", type=int, default=10, help="JA sessions (default 10)")
    ap.add_argument("--control", type=int, default=6, help="Control sessions (default 6)")
    ap.add_argument("--seconds", type=float, default=400.0, help="length of each (default 400: ~14 trials)")
    args = ap.parse_args()

    from scipy.stats import binomtest

    from pipelines.analysis.influence import GROUPS, group_rates
    from pipelines.analysis.inputs import load_study_session
    from pipelines.analysis.tables import analyze
    from pipelines.sim.scenarios import BoxChoice

    with tempfile.TemporaryDirectory() as d:
        jobs = [(Path(d) / f"ja-{s}.mcap", "JA", 10 + s, args.seconds) for s in range(args.ja)]
        jobs += [(Path(d) / f"control-{s}.mcap", "Control", 100 + s, args.seconds) for s in range(args.control)]
        with ProcessPoolExecutor(2) as ex:
            paths = list(ex.map(_record, jobs))
        sessions = [load_study_session(p, "truth") for p in paths]
        for window in (0.0, 1.5):
            res = analyze(sessions, window_s=window)
            print(f"\nwindow {window:g} s before the cue: {len(res.influence)} trials\n")
            print("| group | outcome | recovered | rate | planted | binomial p |")
            print("|---|---|--:|--:|--:|--:|")
            for g in GROUPS:
                r = group_rates(res.influence, g)
                looked = {"JA-L": True, "JA-!L": False}.get(g)
                for outcome, k, n in (
                    ("Positive", r.counts["Positive"], r.n_first_not_ja),
                    ("Reverse", r.counts["Reverse"], r.n_first_ja),
                ):
                    if looked is None:
                        planted = BoxChoice.P_SWITCH_CONTROL
                    else:
                        planted = (BoxChoice.P_POSITIVE if outcome == "Positive" else BoxChoice.P_REVERSE)[looked]
                    p = binomtest(k, n, planted).pvalue if n else float("nan")
                    rate = f"{100 * k / n:.0f} %" if n else "–"
                    print(f"| {g} | {outcome} | {k} / {n} | {rate} | {100 * planted:.0f} % | {p:.2f} |")


if __name__ == "__main__":
    main()
