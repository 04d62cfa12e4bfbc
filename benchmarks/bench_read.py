"""Read pipeline benchmark: speed per frame, and accuracy on held-out synthetic people.

    .venv/bin/python benchmarks/bench_read.py [--model pipelines/read/models/hye.joblib] [--seconds 90]

Speed (issue #4 target: <= 10 ms median on one core for a 640x480 frame with one person),
also as a ratio to the bare cost of deprojecting the same frame to points, in the same run:
the walk is run frame by frame as live, so the online background model is warm, and each
frame with one person is timed together with deprojecting it; also without the background.
Accuracy: the evaluation walk (hye-eval-walk) of the *test* identities: mean absolute error
of θ at 0 / 0.5 / 1 m lateral offsets near θ = 0, Looking accuracy inside the interaction
zone (x 1.2-3 m) of the elevator foyer, where people do look at the robot, and the error with
the head pitched down (box-choice, looking at the boxes).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # `python benchmarks/bench_read.py`

from benchmarks._common import Row, one_core
from pipelines.angles import circular_error_rad
from pipelines.read.model import DEFAULT_MODEL, load
from pipelines.read.pipeline import Models, State, step
from pipelines.read.s1_points import deproject
from pipelines.read.s5_fusion import YawTrack, filter_yaw
from pipelines.sim.run import SimConfig, Simulation


def walk_frames(seconds: float) -> list[tuple]:
    """The evaluation walk's frames of its first sensor: (depth, camera pose)."""
    sim = Simulation(SimConfig("hye-eval-walk", seconds=seconds, seed=1))
    return [(d, T) for d, T, _t in sim.truth_frames() if d.camera == "sensor1"]


def speed(models: Models, seconds: float = 40.0, frames: list[tuple] | None = None) -> tuple[float, float, int, float]:
    """(median ms, ratio to deprojection, frames timed, share of them where θ_fine ran)."""
    frames = walk_frames(seconds) if frames is None else frames
    state = State()
    t_step, t_dep, fine = [], [], 0
    for rep in range(2):  # the first pass warms caches; the second is timed
        state = State()
        for depth, pose in frames:
            t0 = time.perf_counter()
            state, est = step(models, state, depth, pose)
            t1 = time.perf_counter()
            deproject(depth, 1)
            t2 = time.perf_counter()
            if rep == 1 and len(est) == 1 and est[0].yaw_rad is not None and state.frame > 30:
                t_step.append(t1 - t0)
                t_dep.append(t2 - t1)
                fine += est[0].fine_rad is not None
    return float(np.median(t_step) * 1e3), float(np.median(t_step) / np.median(t_dep)), len(t_step), fine / len(t_step)


def evaluate(
    models: Models, scenario: str, seconds: float, seed: int, unknown: list[tuple] | None = None
) -> list[tuple]:
    """(truth, estimated θ, p_looking, std, camera, track) for every matched person-frame; the matched
    ones the pipeline left unknown (a head not seen whole) go to ``unknown`` as (truth, why)."""
    sim = Simulation(SimConfig(scenario, seconds=seconds, seed=seed, population="test"))
    states: dict[str, State] = {}
    out = []
    for depth, pose, truths in sim.truth_frames():
        states[depth.camera], est = step(models, states.get(depth.camera, State()), depth, pose)
        for e in est:
            here = [t for t in truths if t.in_view and t.role == "participant"]
            if (e.yaw_rad is None and not e.head_status) or not here:
                continue
            t = min(here, key=lambda t: np.hypot(t.x_m - e.x_m, t.y_m - e.y_m))
            if np.hypot(t.x_m - e.x_m, t.y_m - e.y_m) >= 0.35:
                continue
            if e.yaw_rad is not None:
                out.append((t, e.yaw_rad, e.p_looking, e.yaw_std_rad, depth.camera, e.person))
            elif unknown is not None:
                unknown.append((t, e.head_status))
    return out


def lag_frames(rows: list[tuple], est: list[float] | np.ndarray, max_lag: int = 4) -> int:
    """The shift (frames) that best aligns estimates with the truth of earlier frames, per track."""
    seqs: dict[tuple[str, int], list[tuple[float, float]]] = {}
    for r, e in zip(rows, est, strict=True):
        seqs.setdefault((r[4], r[5]), []).append((r[0].yaw_rad, float(e)))
    errs = []
    for k in range(max_lag + 1):
        e = [circular_error_rad(s[i][1], s[i - k][0]) for s in seqs.values() for i in range(max_lag, len(s))]
        errs.append(float(np.mean(e)))
    return int(np.argmin(errs))


def real_data(models: Models, shared: Path) -> None:
    """What the pipeline gives on the real recordings of ../shared/data (one frame each)."""
    import tempfile

    from pipelines.session import Session
    from pipelines.session.biwi import read_depth, read_pose
    from pipelines.session.ros_import import import_recording

    bags = {
        "2019-05-03-12-42-18.bag": "frontal (~0°)",
        "2019-05-03-12-42-30.bag": "turned ~20-40° to his right (θ < 0)",
        "2019-05-03-12-41-38.bag": "near profile, ~70-90° to his right (θ < 0)",
    }
    frames = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, seen in bags.items():
            with Session.open(import_recording(shared / "ros1-person-2m" / name, Path(tmp) / f"{name}.mcap").out) as s:
                frames.append((name, seen, s.depth()[0], None))
    biwi = shared / "biwi-frame"
    truth = np.degrees(read_pose(biwi / "frame_00100_pose.bin").theta_rad)
    biwi_depth = read_depth(biwi / "frame_00100_depth.bin")
    frames.append(("Biwi frame_00100", f"θ = {truth:.1f}° (ground truth)", biwi_depth, None))
    print("| recording | head, as seen | x m | θ ° ± std | θ_fine ° | FPYE ° | FPYE' ° |")
    print("|---|---|---|---|---|---|---|")
    cell = lambda v: "–" if v is None else f"{np.degrees(v):+.1f}"  # noqa: E731
    for name, seen, depth, pose in frames:
        _, est = step(models, State(), depth, pose)
        ahead = [e for e in est if abs(e.y_m) < 0.4]  # the man in front of the robot; others sit far left
        for e in ahead:
            std = "" if e.yaw_std_rad is None else f" ± {np.degrees(e.yaw_std_rad):.1f}"
            print(
                f"| {name} | {seen} | {e.x_m:.2f} | {cell(e.yaw_rad)}{std} | {cell(e.fine_rad)} "
                f"| {cell(e.fpye_rad)} | {cell(e.fpye_prime_rad)} |"
            )
        if not ahead:
            print(f"| {name} | {seen} | nobody found | | | | |")


def rows(seconds: float = 8.0, model: Path = DEFAULT_MODEL) -> list[Row]:
    """The pipeline per frame (background model on and off) next to deprojecting the same frame, one core."""
    fusion, fine, _card = load(model)
    models = Models(fusion=fusion, fine=fine)
    out = []
    with one_core():
        frames = walk_frames(seconds)
        for name, m in (("background model on (default)", models), ("off", replace(models, background=False))):
            ms, ratio, n, fine_share = speed(m, frames=frames)
            out.append(
                Row(
                    "read",
                    f"pipeline per 640×480 frame, one person, {name}",
                    ms,
                    "ms",
                    f"bare deprojection {ms / ratio:.2f} ms",
                    ratio,
                    f"median of {n} frames, one core, θ_fine in {fine_share:.0%}; target ≤ 10 ms",
                )
            )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", type=Path, default=DEFAULT_MODEL)
    ap.add_argument("--seconds", type=float, default=90.0, help="simulated seconds of evaluation walk")
    ap.add_argument("--shared", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "data")
    parts = ("speed", "real", "walk", "looking", "pitch")
    ap.add_argument("--parts", nargs="+", choices=parts, default=list(parts), help="what to measure (default: all)")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    model, fine, _card = load(args.model)
    models = Models(fusion=model, fine=fine)
    print(f"# Read pipeline, model {args.model.name}, pinned to one core\n")
    variants = {"background model on (default)": models, "background model off": replace(models, background=False)}
    for name, m in variants.items() if "speed" in args.parts else ():
        ms, ratio, n, fine_share = speed(m)
        print(
            f"speed, {name}: {ms:.2f} ms median per 640x480 frame with one person = {ratio:.1f}x deprojecting it "
            f"({n} frames, θ_fine operating in {fine_share:.0%})"
        )
    print()
    if args.shared.is_dir() and "real" in args.parts:
        real_data(models, args.shared)
        print()
    if "walk" in args.parts:
        walk(models, args.seconds)
    if "looking" in args.parts:
        looking(models, args.seconds)
    if "pitch" in args.parts:
        pitched(models)


def walk(models: Models, seconds: float) -> None:
    rows = evaluate(models, "hye-eval-walk", seconds, seed=11)
    t = np.array([[r[0].y_m, np.degrees(r[0].yaw_rad), r[0].x_m, r[0].looking] for r in rows])
    err = np.degrees(circular_error_rad(np.array([r[1] for r in rows]), np.radians(t[:, 1])))
    print("| offset | θ band | frames | MAE ° |")
    print("|---|---|---|---|")
    for off in (0.0, 0.5, 1.0):
        for name, lo, hi in (("θ≈0 (±3°)", -3, 3), ("-10..10°", -10, 10), ("all", -90, 90)):
            sel = (np.abs(t[:, 0] - off) < 0.2) & (t[:, 1] >= lo) & (t[:, 1] <= hi)
            if sel.any():
                print(f"| {off:.1f} m | {name} | {sel.sum()} | {err[sel].mean():.1f} |")
    # the temporal filter, applied to each track's θ sequence exactly as step() does with it on
    filtered = np.empty(len(rows))
    tracks: dict[tuple[str, int], YawTrack | None] = {}
    for i, r in enumerate(rows):
        key = (r[4], r[5])
        tracks[key] = filter_yaw(tracks.get(key), r[0].t_ns, r[1], r[3])
        filtered[i] = tracks[key].yaw_rad
    ferr = np.degrees(circular_error_rad(filtered, np.radians(t[:, 1])))
    band = (t[:, 1] >= -10) & (t[:, 1] <= 10)
    print(
        f"\ntemporal filter, -10..10° band: MAE {err[band].mean():.1f}° unfiltered, {ferr[band].mean():.1f}° filtered; "
        f"all: {err.mean():.1f}° -> {ferr.mean():.1f}°; lag (frames, by best shift against the truth): "
        f"unfiltered {lag_frames(rows, [r[1] for r in rows])}, filtered {lag_frames(rows, filtered)}"
    )


def looking(models: Models, seconds: float) -> None:
    """Looking where people do look at the robot now and then (the walk's signs are not the robot).

    Two truths: the thesis' Looking (the head's θ inside ±10°, what coders and any head-yaw
    estimator see) and where the simulated eyes are (the robot or not), which head yaw cannot
    see for people who move their eyes more than their head."""
    unknown: list[tuple] = []
    look = evaluate(models, "elevator-foyer", seconds, seed=12, unknown=unknown)
    lt = np.array([[r[0].x_m, r[0].looking, r[2], abs(np.degrees(r[0].yaw_rad)) <= 10] for r in look])
    zone = (lt[:, 0] >= 1.2) & (lt[:, 0] <= 3.0)
    said = lt[:, 2] >= 0.5
    head = (said == lt[:, 3].astype(bool))[zone].mean()
    eyes = (said == lt[:, 1].astype(bool))[zone].mean()
    print(
        f"\nLooking accuracy, elevator-foyer, x 1.2-3 m, {zone.sum()} frames: {head:.1%} against the head's θ in "
        f"±10° (true in {lt[zone, 3].mean():.0%}); {eyes:.1%} against the eyes on the robot (true in "
        f"{lt[zone, 1].mean():.0%})"
    )
    cut = [why for t, why in unknown if 1.2 <= t.x_m <= 3.0]
    print(
        f"unknown (head not seen whole: no Looking decision) in x 1.2-3 m: {len(cut)} frames"
        + "".join(f"; {why}: {cut.count(why)}" for why in sorted(set(cut)))
    )


def pitched(models: Models) -> None:
    down = evaluate(models, "box-choice", 4 * 38.0, seed=5)  # four trials: four people, head- and eye-movers
    pitch = np.array([np.degrees(r[0].pitch_rad) for r in down])
    e2 = np.degrees(circular_error_rad(np.array([r[1] for r in down]), np.array([r[0].yaw_rad for r in down])))
    for name, sel in (("head level (|pitch| < 10°)", np.abs(pitch) < 10), ("pitched down > 20°", pitch > 20)):
        if sel.any():
            print(f"box-choice, {name}: MAE {e2[sel].mean():.1f}° over {sel.sum()} frames")


if __name__ == "__main__":
    main()
