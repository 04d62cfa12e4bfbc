"""Adapting Read to a shifted population from coded minutes (issue #22).

    .venv/bin/python benchmarks/bench_adapt.py [--minutes 1 3 10] [--cache DIR] [--quick]
    .venv/bin/python benchmarks/bench_adapt.py --head-share | --workstation | --ablation | --oracle

The shipped model never saw the simulator's ``shifted-*`` people (other head and face shapes,
hair, glasses, mostly eye-movers; ``pipelines.sim.people``). Box-choice sessions of
``shifted-adapt`` people are coded by two simulated coders (``pipelines.sim.coders``: 3 % of the
frames near a look's change flipped, ±2 frames of boundary jitter, independent noise); their
consensus (ties dropped) adapts the model (``pipelines.read.adapt``) from the first 1, 3 and 10
coded minutes. Evaluated on ``shifted-test`` people never used for adapting, and on the original
``test`` people: the participant's L/!L against the truth (agreement, Cohen's κ) with the shipped
and each adapted model side by side, next to the coders' own κ with each other; θ's MAE within
±10° at 0 and 1 m from the sensor's axis on a hye-eval-walk session of each population. Then the
workstation loop: on one shifted-test session, the share of the prefill's L/!L proposals a coder
changes in each third, proposing from the shipped model, and after adapting on the first third
and on the first two (``prefill.proposals``).

Each session goes through the pipeline once (``perception.participant_rows``, kept in --cache):
an adapted model answers the same features (``AdaptedFusion`` is a function of them), so no
second pass is needed. --head-share measures ``labels.HEAD_SHARE`` and its spread on the
training identities instead; --oracle learns Looking from the simulator's truth of the adapting
people (labels no coder can beat) to show what any recalibration of these features can reach.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # `python benchmarks/bench_adapt.py`

from benchmarks._common import Row, fmt
from pipelines.annotation.agreement import cohen_kappa
from pipelines.annotation.codes import CoderCodes, Track, load_scheme
from pipelines.read.adapt import adapt
from pipelines.read.labels import CodedDataset, frame_labels, label_rows
from pipelines.read.model import DEFAULT_MODEL, load
from pipelines.read.perception import ParticipantRows, facing_yaw_rad, landmarks, participant_rows
from pipelines.read.pipeline import Models
from pipelines.read.prefill import answers, proposals
from pipelines.sim.coders import simulated_coder, target_codes

FPS = 30
SCHEME = load_scheme()


@dataclass(frozen=True, eq=False)
class Recorded:
    """One simulated session as the benchmark needs it: the participant's rows (shipped model) and,
    per depth frame, the participant's truth (code -1, looking -1 where nobody is in view)."""

    rows: ParticipantRows
    t_ns: np.ndarray
    code: np.ndarray
    looking: np.ndarray
    yaw_rad: np.ndarray
    y_m: np.ndarray


def record(
    scenario: str, population: str, seconds: float, seed: int, cache: Path, model: Path, rig: int = 0
) -> Recorded:
    """Simulate a session in memory and read one camera's stream (``rig``) with the shipped model
    (cached by its parameters)."""
    from tqdm import tqdm

    import pipelines.sim.people as people
    from pipelines.session.model_io import file_sha256
    from pipelines.sim.run import SimConfig, Simulation

    # the people's shapes are part of what is cached: a change to their ranges simulates afresh
    shapes = file_sha256(Path(people.__file__))[:8]
    key = f"{scenario}-{population}-{seconds:g}s-seed{seed}-rig{rig}-{file_sha256(model)[:8]}-{shapes}"
    path = cache / f"{key}.npz"
    if path.exists():
        with np.load(path) as z:
            rows = ParticipantRows(
                z["r_t_ns"], z["r_X"], z["r_yaw"], z["r_std"], z["r_p"], tuple(z["r_target"].tolist()),
                tuple(z["r_names"].tolist()), z["r_marks"],
            )  # fmt: skip
            return Recorded(rows, z["t_ns"], z["code"], z["looking"], z["yaw"], z["y"])
    fusion, fine, _ = load(model)
    sim = Simulation(SimConfig(scenario, seconds, seed, population))  # type: ignore[arg-type]
    layout = sim.scenario.layout()
    lut = target_codes(SCHEME.looking_group)  # type: ignore[arg-type]
    truth: list[tuple[int, int, int, float, float]] = []

    camera = sim.scenario.rigs[rig].name  # one camera: the participant's rows are one stream

    def frames():  # the pipeline's frames, noting the participant's truth of each on the way
        for depth, pose, truths in sim.truth_frames():
            if depth.camera != camera:
                continue
            here = [t for t in truths if t.role == "participant" and t.in_view]
            if here:
                t = min(here, key=lambda t: np.hypot(t.x_m, t.y_m))
                truth.append((depth.t_ns, lut.get(t.gaze_target, lut["other"]), int(t.looking), t.yaw_rad, t.y_m))
            else:
                truth.append((depth.t_ns, -1, -1, np.nan, np.nan))
            yield depth, pose

    n = sim.n_frames
    rows = participant_rows(
        tqdm(frames(), total=n, desc=key, unit="frame", leave=False, disable=None),
        Models(fusion=fusion, fine=fine),
        lambda T: landmarks(layout, T) if layout.objects else {},
    )
    t = np.array(truth, dtype=object)
    rec = Recorded(
        rows,
        t[:, 0].astype(np.int64),
        t[:, 1].astype(np.int16),
        t[:, 2].astype(np.int8),
        t[:, 3].astype(float),
        t[:, 4].astype(float),
    )
    cache.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        path, r_t_ns=rows.t_ns, r_X=rows.X, r_yaw=rows.yaw_rad, r_std=rows.std_rad, r_p=rows.p_looking,
        r_target=np.array(rows.target, dtype=str), r_names=np.array(rows.landmark_names, dtype=str),
        r_marks=rows.landmark_yaw_rad, t_ns=rec.t_ns, code=rec.code, looking=rec.looking, yaw=rec.yaw_rad, y=rec.y_m,
    )  # fmt: skip
    return rec


def coders(rec: Recorded, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Two simulated coders' codes of a session, with independent noise."""
    a = simulated_coder(rec.code, np.random.default_rng([seed, 1]))
    b = simulated_coder(rec.code, np.random.default_rng([seed, 2]))
    return a, b


def _codes(name: str, code: np.ndarray) -> CoderCodes:
    g = SCHEME.looking_group
    assert g is not None
    empty = CoderCodes.empty(name, SCHEME, len(code))
    return CoderCodes(name, SCHEME, len(code), {**empty.tracks, g.name: Track(code, np.zeros(len(code), np.int8))})


def adapt_data(recs: list[Recorded], seeds: list[int], minutes: float) -> tuple[CodedDataset, float]:
    """The coders' consensus of the sessions' first ``minutes`` of coded frames, as labels; and the
    coders' κ (L/!L) with each other on them."""
    budget = int(minutes * 60 * FPS)
    parts, ka = [], []
    for rec, seed in zip(recs, seeds, strict=True):
        if budget <= 0:
            break
        a, b = coders(rec, seed)
        coded = np.flatnonzero(rec.code >= 0)
        if len(coded) > budget:  # this session's later frames are not coded yet
            a, b = a.copy(), b.copy()
            a[coded[budget]:] = -1  # fmt: skip
            b[coded[budget]:] = -1  # fmt: skip
        budget -= min(len(coded), budget)
        code, dropped, _ = frame_labels([_codes("a", a), _codes("b", b)])
        d = label_rows(rec.rows, rec.t_ns, code, SCHEME)
        parts.append(dataclasses.replace(d, sessions=(f"seed {seed}",), coders=("a+b",), n_dropped=dropped))
        ka.append((_looking(a), _looking(b)))
    la, lb = (np.concatenate(x) for x in zip(*ka, strict=True))
    return CodedDataset.concat(parts), cohen_kappa(la, lb, 2)


def _looking(code: np.ndarray) -> np.ndarray:
    g = SCHEME.looking_group
    assert g is not None
    lut = np.array([int(bool(c.looking)) for c in g.codes] + [-1], np.int8)
    return lut[code]


def looking_scores(recs: list[Recorded], fusion: object) -> tuple[float, float, int]:
    """(agreement %, Cohen's κ, frames) of the participant's L/!L with the truth, over the frames
    where the truth has a participant and the pipeline a θ."""
    dec, tru = [], []
    for rec in recs:
        p, _yaw, _target = answers(rec.rows, fusion)  # type: ignore[arg-type]
        f = np.searchsorted(rec.t_ns, rec.rows.t_ns)
        use = np.isfinite(p) & (rec.looking[f] >= 0)
        dec.append((p[use] >= 0.5).astype(np.int8))
        tru.append(rec.looking[f][use])
    d, t = np.concatenate(dec), np.concatenate(tru)
    return 100 * float(np.mean(d == t)), cohen_kappa(d, t, 2), len(d)


def ceilings(recs: list[Recorded]) -> tuple[float, float]:
    """The best agreement (%) any one |θ| threshold reaches with the truth's L/!L: with the true θ
    (what a perfect head-yaw estimator could do: the eyes move too) and with the shipped model's θ̂."""
    true, est, looking = [], [], []
    for rec in recs:
        f = np.searchsorted(rec.t_ns, rec.rows.t_ns)
        use = rec.rows.known & (rec.looking[f] >= 0)
        true.append(np.abs(np.degrees(rec.yaw_rad[f][use])))
        est.append(np.abs(np.degrees(rec.rows.yaw_rad[use])))
        looking.append(rec.looking[f][use] == 1)
    t, e, lk = (np.concatenate(x) for x in (true, est, looking))
    grid = np.arange(0.5, 20.0, 0.25)
    return tuple(100 * max(float(np.mean((a < g) == lk)) for g in grid) for a in (t, e))  # type: ignore[return-value]


def yaw_mae(recs: list[Recorded], fusion: object) -> dict[str, float]:
    """θ's MAE (degrees) for true |θ| <= 10° at 0 and 1 m from the sensor's axis (±0.2 m)."""
    from pipelines.angles import circular_error_rad

    errs, ys = [], []
    for rec in recs:
        _p, yaw, _t = answers(rec.rows, fusion)  # type: ignore[arg-type]
        f = np.searchsorted(rec.t_ns, rec.rows.t_ns)
        true = rec.yaw_rad[f]
        err = np.degrees(circular_error_rad(yaw, true))
        keep = np.isfinite(err) & (np.abs(np.degrees(true)) <= 10)
        errs.append(err[keep])
        ys.append(rec.y_m[f][keep])
    err, y = np.concatenate(errs), np.concatenate(ys)
    out = {}
    for off in (0, 1):
        sel = np.abs(np.abs(y) - off) < 0.2
        out[f"{off} m"] = float(np.mean(err[sel])) if sel.any() else float("nan")
        out[f"{off} m n"] = int(sel.sum())
    return out


def workstation_loop(rec: Recorded, seed: int, base: object) -> list[tuple[str, float, float]]:
    """Per third of the session: (which, % of L/!L proposals the coder changes from the shipped model,
    % after adapting on the thirds before)."""
    code, _ = coders(rec, seed)
    truth_l = _looking(code)
    coded = np.flatnonzero(code >= 0)
    thirds = np.array_split(coded, 3)
    out = []
    for k in (1, 2):
        so_far = code.copy()
        so_far[thirds[k][0] :] = -1  # the coder has coded the thirds before this one
        try:
            fitted, _ = adapt(base, label_rows(rec.rows, rec.t_ns, so_far, SCHEME))  # type: ignore[arg-type]
        except ValueError as e:  # the thirds before hold too few frames of a class
            print(f"workstation loop, {k} third(s) coded: {e}", file=sys.stderr)
            continue
        shares = []
        for fusion in (None, fitted):
            pre = proposals(rec.rows, SCHEME, rec.t_ns, fusion)  # type: ignore[arg-type]
            proposed = _looking(pre.code)
            sel = np.zeros(len(code), bool)
            sel[thirds[k]] = True
            sel &= proposed >= 0
            shares.append(100 * float(np.mean(proposed[sel] != truth_l[sel])))
        out.append((f"third {k + 1}", *shares))
    return out


def workstation_timing(cache: Path, model: Path, n: int = 36_000) -> list[tuple[str, float]]:
    """Seconds of the coding page's adapt on a 20-minute session (``n`` frames): the shifted sessions'
    participant rows laid end to end (repeated as needed), each frame coded by a simulated coder; the
    base model's answer once, then an adapt after 1, 3, 10 and 19 coded minutes
    (``coding.adapting.Adapter``)."""
    from coding.adapting import Adapter

    recs = [record("box-choice", "shifted-adapt", 80.0, s, cache, model) for s in range(9)]
    parts, codes = [], []
    while sum(len(r.t_ns) for r in parts) < n:
        for seed, rec in enumerate(recs):
            code = coders(rec, seed)[0]
            parts.append(rec.rows)
            codes.append(code[np.searchsorted(rec.t_ns, rec.rows.t_ns)])  # each row is one frame here

    def joined(name: str) -> np.ndarray:
        return np.concatenate([getattr(r, name) for r in parts])[:n]

    t_ns = np.arange(n, dtype=np.int64) * 33_333_333
    rows = ParticipantRows(
        t_ns, joined("X"), joined("yaw_rad"), joined("std_rad"), joined("p_looking"),
        tuple(np.concatenate([r.target for r in parts])[:n]), (), np.zeros((n, 0)),
    )  # fmt: skip
    code = np.concatenate(codes)[:n]
    fusion, _fine, _ = load(model)
    adapter = Adapter(rows, base=fusion)
    t0 = time.perf_counter()
    adapter.warm()
    out = [("base model's answer for the rows, once", time.perf_counter() - t0)]
    coded = np.flatnonzero(code >= 0)
    for minutes in (1, 3, 10, 19):
        so_far = code.copy()
        so_far[coded[min(len(coded) - 1, minutes * 60 * FPS)] :] = -1
        t0 = time.perf_counter()
        adapter.fit(SCHEME, t_ns, so_far)
        out.append((f"adapt after {minutes} coded min, proposals for all {n} frames", time.perf_counter() - t0))
    return out


def ablation(cache: Path, model: Path) -> list[tuple[str, float, float, float]]:
    """Why the calibrator leaves out the head-to-shoulder signature and the position: its L/!L
    agreement (%) on the frames it was fitted on (10 coded minutes of shifted-adapt people) and
    on the held-out shifted-test and test people, with and without those inputs (C = 0.01)."""
    from pipelines.read.adapt import LookingCalibrator, look_features
    from pipelines.read.s5_fusion import N_HSS

    recs = [record("box-choice", "shifted-adapt", 80.0, s, cache, model) for s in range(9)]
    data, _ = adapt_data(recs, list(range(9)), 10.0)
    held = {
        "shifted-test": [record("box-choice", "shifted-test", 180.0, 100 + s, cache, model) for s in range(2)],
        "test": [record("box-choice", "test", 180.0, 200, cache, model)],
    }
    inputs = {
        "θ̂, σ̂ and the angles (as shipped)": lambda X, y, sd: look_features(X, y, sd),
        "... and the position": lambda X, y, sd: np.column_stack([look_features(X, y, sd), X[:, 3:5]]),
        "... and the signature": lambda X, y, sd: np.column_stack([look_features(X, y, sd), X[:, 3:5], X[:, -N_HSS:]]),
    }
    out = []
    for name, f in inputs.items():
        cal = LookingCalibrator(0.01).fit(f(data.X, data.yaw_rad, data.std_rad), data.looking)
        fitted = 100 * float(np.mean(cal.predict(f(data.X, data.yaw_rad, data.std_rad)) == data.looking))
        scores = []
        for recs_ in held.values():
            hit = []
            for rec in recs_:
                fr = np.searchsorted(rec.t_ns, rec.rows.t_ns)
                use = rec.rows.known & (rec.looking[fr] >= 0)
                r = rec.rows
                hit.append(cal.predict(f(r.X[use], r.yaw_rad[use], r.std_rad[use])) == (rec.looking[fr][use] == 1))
            scores.append(100 * float(np.mean(np.concatenate(hit))))
        out.append((name, fitted, *scores))
    return out


def oracle(cache: Path, model: Path) -> list[tuple[str, float, float]]:
    """What no choice of labels can beat: Looking learnt from the simulator's **true** L/!L and θ of
    the 10 minutes of shifted-adapt people (codes are noisier than this), scored on the held-out
    shifted-test people. (what, agreement % on the frames it was fitted on, on shifted-test)."""
    from sklearn.ensemble import HistGradientBoostingClassifier
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    from pipelines.read.adapt import look_features

    def truth(recs: list[Recorded]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        X, F, lk, yaw = [], [], [], []
        for rec in recs:
            fr = np.searchsorted(rec.t_ns, rec.rows.t_ns)
            use = rec.rows.known & (rec.looking[fr] >= 0)
            r = rec.rows
            X.append(r.X[use])
            F.append(np.column_stack([look_features(r.X[use], r.yaw_rad[use], r.std_rad[use]), r.X[use][:, 3:]]))
            lk.append(rec.looking[fr][use] == 1)
            yaw.append(rec.yaw_rad[fr][use])
        return tuple(np.concatenate(a) for a in (X, F, lk, yaw))  # type: ignore[return-value]

    Xa, Fa, la, ya = truth([record("box-choice", "shifted-adapt", 80.0, s, cache, model) for s in range(9)])
    Xt, Ft, lt, _ = truth([record("box-choice", "shifted-test", 180.0, 100 + s, cache, model) for s in range(2)])
    n_look = look_features(Xa[:1], ya[:1], ya[:1]).shape[1]
    # no early stopping: its random validation split moves held-out agreement by ±4 points
    boosted = HistGradientBoostingClassifier(max_depth=3, early_stopping=False)
    out = []
    for name, cols, clf in (
        ("logistic, the calibrator's inputs", slice(0, n_look), LogisticRegression(C=1.0, max_iter=2000)),
        ("logistic, every feature", slice(None), LogisticRegression(C=1.0, max_iter=2000)),
        ("gradient boosting, every feature", slice(None), boosted),
    ):
        p = make_pipeline(StandardScaler(), clf).fit(Fa[:, cols], la)
        hit = [100 * float(np.mean(p.predict(F[:, cols]) == lk)) for F, lk in ((Fa, la), (Ft, lt))]
        out.append((name, *hit))
    # the fusion itself refitted on the true θ of the adapting people, at its best |θ̂| threshold
    base, _, _ = load(model)
    refit = type(base)(**base.get_params()).fit(Xa, ya)  # type: ignore[attr-defined]
    grid = np.radians(np.arange(0.5, 20.0, 0.25))
    best = lambda th, lk: 100 * max(float(np.mean((np.abs(th) < g) == lk)) for g in grid)  # noqa: E731
    name = "fusion refitted on the true θ, best |θ̂| threshold"
    out.append((name, best(refit.predict(Xa), la), best(refit.predict(Xt), lt)))
    return out


def head_share(seconds: float = 120.0) -> tuple[float, float, int]:
    """(share, spread in degrees, frames): least squares θ ≈ share x the head-to-object direction over
    the frames where a training identity's eyes are on an object (box-choice, truth only)."""
    from pipelines.sim.run import SimConfig, Simulation

    sim = Simulation(SimConfig("box-choice", seconds, 1, "train"))
    layout = sim.scenario.layout()
    th, obj = [], []
    for _depth, pose, truths in sim.truth_frames():
        for m in truths:
            if m.role == "participant" and m.in_view and m.gaze_target in layout.objects:
                th.append(m.yaw_rad)
                head = (m.head_x_m, m.head_y_m, m.head_z_m)
                obj.append(facing_yaw_rad(head, landmarks(layout, pose)[m.gaze_target]))
    t, o = np.array(th), np.array(obj)
    share = float(np.sum(t * o) / np.sum(o**2))
    return share, float(np.degrees(np.std(t - share * o))), len(t)


def run(minutes: list[float], cache: Path, model: Path, quick: bool = False) -> list[Row]:
    fusion, _fine, _ = load(model)
    n_adapt = 2 if quick else 9
    secs = 60.0 if quick else 80.0
    test_secs = 60.0 if quick else 180.0
    adapt_recs = [record("box-choice", "shifted-adapt", secs, s, cache, model) for s in range(n_adapt)]
    shifted = [record("box-choice", "shifted-test", test_secs, 100 + s, cache, model) for s in range(1 if quick else 2)]
    original = [record("box-choice", "test", test_secs, 200, cache, model)]
    walk_secs = 30.0 if quick else 60.0
    # hye-eval-walk's sensor1 and sensor3 stand 0 and 1 m to the side of the people's path
    walks = {
        pop: [record("hye-eval-walk", pop, walk_secs, seed, cache, model, rig) for rig in (0, 2)]
        for pop, seed in (("shifted-test", 111), ("test", 211))
    }
    out: list[Row] = []
    models: dict[str, object] = {"shipped": None}
    for m in minutes:
        data, k_coders = adapt_data(adapt_recs, list(range(n_adapt)), m)
        t0 = time.perf_counter()
        fitted, record_ = adapt(fusion, data)
        took = time.perf_counter() - t0
        models[f"adapted {m:g} min"] = fitted
        if m == max(minutes):  # θ corrected too (hye adapt --theta), to show what it does
            models[f"adapted {m:g} min, --theta"] = adapt(fusion, data, yaw=True)[0]
        c = data.counts()
        out.append(
            Row(
                "adapt",
                f"fit on {m:g} coded min ({c['robot']} L, {c['object']} object, {c['other']} other)",
                took,
                "s",
                note=f"coders' κ {k_coders:.3f}; θ corrected: {record_['yaw_adapted']}",
            )
        )
    for pop, recs in (("shifted-test", shifted), ("test", original)):
        base_pct, base_k, n = looking_scores(recs, None)
        best_true, best_est = ceilings(recs)
        out.append(Row("adapt", f"{pop} L/!L ceiling: best |θ| threshold, true θ", best_true, "%"))
        out.append(Row("adapt", f"{pop} L/!L ceiling: best |θ̂| threshold, shipped θ̂", best_est, "%"))
        for name, fitted in models.items():
            pct, k, _ = looking_scores(recs, fitted)
            out.append(Row("adapt", f"{pop} L/!L agreement, {name}", pct, "%", f"κ {k:.3f}", note=f"{n} frames"))
        maes = {name: yaw_mae([*recs, *walks[pop]], fitted) for name, fitted in models.items()}
        for name, mae in maes.items():
            n = f"{mae['0 m n']} / {mae['1 m n']} frames"
            out.append(
                Row("adapt", f"{pop} θ MAE |θ|≤10°, 0 m, {name}", mae["0 m"], "°", f"1 m: {fmt(mae['1 m'])}°", note=n)
            )
        del base_pct, base_k
    for third, before, after in workstation_loop(shifted[0], 100, fusion):
        out.append(
            Row("adapt", f"prefill L/!L changed, {third}, after adapting", after, "%", f"shipped {fmt(before)} %")
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, nargs="+", default=[1.0, 3.0, 10.0])
    ap.add_argument("--cache", type=Path, default=Path("/tmp/gazewoz-bench-adapt"))
    ap.add_argument("--model", type=Path, default=DEFAULT_MODEL)
    ap.add_argument("--quick", action="store_true", help="fewer and shorter sessions (a smoke run, not the figures)")
    ap.add_argument("--head-share", action="store_true", help="measure labels.HEAD_SHARE and its spread")
    ap.add_argument("--workstation", action="store_true", help="time the coding page's adapt on a 20-minute session")
    ap.add_argument("--ablation", action="store_true", help="the calibrator with the signature and position as inputs")
    ap.add_argument("--oracle", action="store_true", help="Looking learnt from the truth instead of codes")
    args = ap.parse_args()
    if args.head_share:
        s, spread, n = head_share()
        print(f"HEAD_SHARE {s:.3f}, spread {spread:.2f}° over {n} frames (box-choice, training identities)")
        return
    if args.ablation:
        print(f"{'calibrator inputs':40} {'fitted on':>10} {'shifted-test':>13} {'test':>8}")
        for name, *pct in ablation(args.cache, args.model):
            print(f"{name:40} " + " ".join(f"{p:9.1f} %" for p in pct))
        return
    if args.oracle:
        print(f"{'learnt from the truth of 10 shifted-adapt minutes':52} {'fitted on':>10} {'shifted-test':>13}")
        for name, *pct in oracle(args.cache, args.model):
            print(f"{name:52} " + " ".join(f"{p:9.1f} %" for p in pct))
        return
    if args.workstation:
        for what, seconds in workstation_timing(args.cache, args.model):
            print(f"{what:62} {seconds:8.2f} s")
        return
    for r in run(args.minutes, args.cache, args.model, args.quick):
        print(f"{r.measure:62} {r.value_text:>10}  {r.versus:>18}  {r.note}")


if __name__ == "__main__":
    main()
