"""``gazewoz hye ...``: the head-yaw estimation framework (Read): datasets, models, estimates."""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from .cli import UserError, add_command, add_group, add_population

DEFAULT_MODEL = Path(__file__).resolve().parents[1] / "pipelines" / "models" / "hye_gp.joblib"
CSV_COLUMNS = [
    "t_ns",
    "frame",
    "person",
    "x_m",
    "y_m",
    "yaw_deg",
    "yaw_std_deg",
    "looking",
    "p_looking",
    "target",
    "fine_deg",
    "fpye_deg",
    "fpye_prime_deg",
]


def register(sub: argparse._SubParsersAction) -> None:
    s = add_group(
        sub,
        "hye",
        "head-yaw estimation (Read): datasets, models, estimates",
        "The thesis' head-yaw estimation framework: person and head segmentation, FPYE, HSS, fusion.",
    )
    p = add_command(s, "collect", collect)
    p.add_argument("inputs", metavar="SESSION", nargs="*", type=Path, help="sessions with ground truth (.mcap)")
    p.add_argument("--simulate", metavar="SCENARIO", help="simulate this scenario instead of reading sessions")
    p.add_argument("--seconds", type=float, default=60.0, help="with --simulate: seconds per seed (default 60)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0], help="with --simulate: seeds (default 0)")
    add_population(p, "train", "with --simulate: identities (default train)")
    p.add_argument("--out", required=True, type=Path, help="dataset file to write (.npz)")

    p = add_command(s, "train", train)
    p.add_argument("dataset", metavar="DATASET", type=Path, help="dataset from `gazewoz hye collect` (.npz)")
    p.add_argument("--out", required=True, type=Path, help="model file to write (.joblib; a .json card beside it)")
    p.add_argument("--max-samples", type=int, default=1000, help="GP training samples kept (default 1000)")

    p = add_command(s, "evaluate", evaluate)
    p.add_argument(
        "--train",
        type=Path,
        help="dataset for Table 5.1's cross-validation (default: simulate 60 s of hye-training, train identities)",
    )
    p.add_argument(
        "--eval",
        type=Path,
        help="held-out dataset for Table 5.2 and the heatmaps (default: simulate hye-eval-walk, test identities)",
    )
    p.add_argument("--seconds", type=float, default=90.0, help="simulated seconds of the default evaluation walk")
    p.add_argument("--model", type=Path, default=None, help="model for the GP column (default: the one shipped)")
    p.add_argument("--out-dir", required=True, type=Path, help="folder for the CSV, markdown and PNG files")

    p = add_command(s, "debug", debug)
    _input_args(p)
    p.add_argument("--out", required=True, type=Path, help="Rerun recording to write (.rrd); open it with `rerun`")
    p.add_argument("--max-frames", type=int, default=None, help="stop after this many frames")

    p = add_command(s, "estimate", estimate)
    _input_args(p)
    p.add_argument("--out", required=True, type=Path, help="CSV file to write")
    p.add_argument("--filter", action="store_true", help="smooth each person's θ over time (constant-rate Kalman)")
    p.add_argument(
        "--landmarks",
        type=Path,
        default=None,
        help='JSON {"robot": [x, y, z], "left_object": [...], ...} in the sensor frame, for `target`',
    )


def _input_args(p: argparse.ArgumentParser) -> None:
    """What reading a recording through the pipeline needs (estimate, debug)."""
    p.add_argument("input", metavar="INPUT", type=Path, help="session (.mcap), ROS 1 .bag or rosbag2 directory")
    p.add_argument("--model", type=Path, default=None, help="model file (default: the one shipped)")
    p.add_argument("--camera", default=None, help="camera of a session to read (default: the first)")
    p.add_argument("--depth-topic", help="for bags: depth image topic (default: detected)")
    p.add_argument("--depth-info-topic", help="for bags: its CameraInfo (default: same frame_id)")


def collect(args: argparse.Namespace) -> int:
    """Build a training set: pipeline features of every detected person paired with ground truth.

    Reads sessions that carry ground truth (/gazewoz/sim/truth), or simulates a scenario in
    memory with --simulate (the thesis' training acquisition is `hye-training`). Each row keeps
    the person's identity, so that evaluation can be done on people the model never saw.
    """
    from tqdm import tqdm

    from pipelines.session import Session
    from pipelines.session.model_io import save_dataset
    from pipelines.sim.run import SimConfig, Simulation
    from pipelines.training import Dataset, session_frames
    from pipelines.training import collect as collect_frames

    if bool(args.simulate) == bool(args.inputs):
        raise UserError("give sessions or --simulate SCENARIO (one of the two)")
    parts = []
    if args.simulate:
        for seed in args.seeds:
            try:
                sim = Simulation(SimConfig(args.simulate, args.seconds, seed, args.population))
            except ValueError as e:
                raise UserError(str(e)) from None
            frames = tqdm(
                sim.truth_frames(),
                total=sim.n_frames * len(sim.scenario.rigs),
                unit="frame",
                desc=f"{args.simulate} seed {seed}",
                leave=False,
                disable=None,
            )
            parts.append(collect_frames(frames))
    for path in args.inputs:
        with Session.open(path) as s:
            if "/gazewoz/sim/truth" not in s.topics:
                raise UserError(f"{path}: has no ground truth (/gazewoz/sim/truth)")
            parts.append(
                collect_frames(tqdm(session_frames(s), unit="frame", desc=path.name, leave=False, disable=None))
            )
    data = Dataset.concat(parts)
    save_dataset(data, args.out)
    print(f"collected {len(data)} samples of {len(set(data.identity.tolist()))} identities -> {args.out}")
    return 0


def train(args: argparse.Namespace) -> int:
    """Fit the GP fusion on a dataset and write the model with its JSON model card."""
    import numpy as np

    from pipelines.s5_fusion import FEATURES_24
    from pipelines.session.model_io import load_dataset, save_model
    from pipelines.training import Dataset, fit_fusion

    data = load_dataset(Dataset, args.dataset)
    model = fit_fusion(data, max_samples=args.max_samples)
    card = {
        "kind": "GPFusion (24-D: FPYE, FPYE', x, y, 20 x HSS)",
        "features": list(FEATURES_24),
        "hyperparameters": model.get_params(),
        "kernel": str(model.kernel_),
        "training_samples": int(min(len(data), args.max_samples)),
        "dataset": str(args.dataset),
        "training_identities": sorted({int(i) for i in np.unique(data.identity)}),
    }
    save_model(model, args.out, card)
    print(
        f"trained on {card['training_samples']} samples of {len(card['training_identities'])} identities "
        f"({card['kernel']}) -> {args.out}"
    )
    return 0


def _simulated(scenario: str, seconds: float, seed: int, population: str) -> Any:
    from tqdm import tqdm

    from pipelines.sim.run import SimConfig, Simulation
    from pipelines.training import collect as collect_frames

    sim = Simulation(SimConfig(scenario, seconds, seed, population))  # type: ignore[arg-type]
    return collect_frames(
        tqdm(
            sim.truth_frames(),
            total=sim.n_frames * len(sim.scenario.rigs),
            unit="frame",
            desc=scenario,
            leave=False,
            disable=None,
        )
    )


def _heatmap_png(grid: Any, beta_edges: Any, x_edges: Any, title: str, path: Path, vmax: float = 30.0) -> None:
    """A Fig. 5.16-style heatmap: β across, x_person down, colour = MAE (0 to vmax °), grey = no estimate."""
    import cv2
    import numpy as np

    cw, ch, left, top = 48, 36, 70, 50
    h, w = grid.shape
    img = np.full((top + h * ch + 60, left + w * cw + 20, 3), 255, np.uint8)
    vals = np.clip(np.nan_to_num(grid, nan=0) / vmax * 255, 0, 255).astype(np.uint8)
    colours = cv2.applyColorMap(vals.reshape(-1, 1), cv2.COLORMAP_TURBO).reshape(h, w, 3)
    for i in range(h):
        for j in range(w):
            y0, x0 = top + i * ch, left + j * cw
            c = (200, 200, 200) if np.isnan(grid[i, j]) else tuple(int(v) for v in colours[i, j])
            cv2.rectangle(img, (x0, y0), (x0 + cw - 1, y0 + ch - 1), c, -1)
            if not np.isnan(grid[i, j]):
                cv2.putText(img, f"{grid[i, j]:.0f}", (x0 + 8, y0 + 24), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1)
        x_mid = (x_edges[i] + x_edges[i + 1]) / 2
        cv2.putText(img, f"{x_mid:.2f}", (8, top + i * ch + 24), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1)
    for j in range(w):
        cv2.putText(
            img,
            f"{beta_edges[j]:+.0f}",
            (left + j * cw + 4, top + h * ch + 18),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.4,
            (0, 0, 0),
            1,
        )
    cv2.putText(
        img,
        f"{title}: MAE deg (0-{vmax:.0f}), grey = no estimate",
        (8, 22),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.5,
        (0, 0, 0),
        1,
    )
    cv2.putText(
        img,
        "beta (deg) ->   rows: x_person (m)",
        (left, top + h * ch + 44),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.45,
        (0, 0, 0),
        1,
    )
    if not cv2.imwrite(str(path), img):
        raise UserError(f"{path}: cannot write")


def evaluate(args: argparse.Namespace) -> int:
    """Reproduce thesis Table 5.1 and Table 5.2 and the error heatmaps on held-out synthetic people.

    Table 5.1: 5-fold cross-validated RMS of the GP fusion per feature subset, folds grouped by
    person. Table 5.2: mean absolute error at 0 / 0.5 / 1 m offsets in the θ = 0, -10..0, 0..10
    and -10..10° bands for FPYE, FPYE' and GP fusion, on identities the model never saw.
    Heatmaps: β across, x_person down. Writes table51.csv, table52.csv, tables.md and
    heatmap_*.png into --out-dir. The fine estimator and Bayesian fusion are not built yet, so
    their columns are absent rather than invented.
    """
    import numpy as np

    from pipelines.angles import circular_error_rad
    from pipelines.evaluation import band_table, cv_rms, heatmap
    from pipelines.s5_fusion import FEATURES_24
    from pipelines.session.model_io import load_dataset, load_model
    from pipelines.training import Dataset

    model, card = load_model(args.model or DEFAULT_MODEL, list(FEATURES_24))
    train_ds = load_dataset(Dataset, args.train) if args.train else _simulated("hye-training", 60, 0, "train")
    eval_ds = load_dataset(Dataset, args.eval) if args.eval else _simulated("hye-eval-walk", args.seconds, 11, "test")
    seen = set(card.get("training_identities", [])) & set(eval_ds.identity.tolist())
    if seen:
        print(f"warning: {len(seen)} evaluation identities were in the model's training set")
    args.out_dir.mkdir(parents=True, exist_ok=True)
    try:
        t51 = cv_rms(train_ds.X, train_ds.yaw_rad, train_ds.identity)
    except ValueError as e:
        raise UserError(f"{args.train or 'the training set'}: {e}") from None
    methods = {"FPYE": eval_ds.X[:, 0], "FPYE'": eval_ds.X[:, 1], "GP fusion": model.predict(eval_ds.X)}
    rows = band_table(eval_ds.yaw_rad, eval_ds.y_m, methods)
    with open(args.out_dir / "table51.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["features", "cv_rms_deg"])
        w.writerows([k, f"{v:.2f}"] for k, v in t51.items())
    with open(args.out_dir / "table52.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["method", "offset_m", "band", "n", "mae_deg"])
        w.writerows([r.method, r.offset_m, r.band, r.n, f"{r.mae_deg:.2f}"] for r in rows)
    bands = list(dict.fromkeys(r.band for r in rows))
    md = [
        "# Head-yaw evaluation",
        "",
        f"Training set: {len(train_ds)} samples of "
        f"{len(np.unique(train_ds.identity))} identities; evaluation: {len(eval_ds)} samples of "
        f"{len(np.unique(eval_ds.identity))} held-out identities; model: {card.get('kernel', '')}.",
        "",
        "## Table 5.1: 5-fold CV RMS (°), folds grouped by person",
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
    for off in sorted({r.offset_m for r in rows}):
        for band in bands:
            cells = {r.method: r for r in rows if r.offset_m == off and r.band == band}
            vals = " | ".join("–" if np.isnan(cells[m].mae_deg) else f"{cells[m].mae_deg:.1f}" for m in methods)
            md.append(f"| {off:.1f} m | {band} | {vals} | {next(iter(cells.values())).n} |")
    beta_edges, x_edges = np.arange(-37.5, 40, 5.0), np.arange(1.0, 3.26, 0.25)
    for name, est in methods.items():
        err = np.degrees(circular_error_rad(est, eval_ds.yaw_rad))
        slug = name.lower().replace("'", "_prime").replace(" ", "_")
        _heatmap_png(
            heatmap(err, eval_ds.beta_rad, eval_ds.x_m, beta_edges, x_edges),
            beta_edges,
            x_edges,
            name,
            args.out_dir / f"heatmap_{slug}.png",
        )
        md.append(f"\n![{name}](heatmap_{slug}.png)")
    (args.out_dir / "tables.md").write_text("\n".join(md) + "\n")
    print("\n".join(md[4:]))
    return 0


@contextlib.contextmanager
def _session(args: argparse.Namespace) -> Iterator[Any]:
    """The input as a session: a .mcap directly, a bag through an import into a temporary file."""
    from pipelines.session import Session
    from pipelines.session.ros_import import ImportTopics, import_recording

    if args.input.is_file() and args.input.suffix == ".mcap":
        with Session.open(args.input) as s:
            yield s
        return
    with tempfile.TemporaryDirectory(prefix="gazewoz-") as tmp:
        topics = ImportTopics(depth=args.depth_topic, depth_info=args.depth_info_topic)
        rep = import_recording(args.input, Path(tmp) / "input.mcap", topics=topics)
        with Session.open(rep.out) as s:
            yield s


def _cell(v: Any, fmt: str) -> str:
    return "" if v is None else format(v, fmt)


def _camera(args: argparse.Namespace, session: Any) -> str:
    cameras = session.cameras()
    if not cameras:
        raise UserError(f"{args.input}: no depth stream")
    camera = args.camera or cameras[0]
    if camera not in cameras:
        raise UserError(f"{args.input}: no camera {camera!r} (has {', '.join(cameras)})")
    return camera


def debug(args: argparse.Namespace) -> int:
    """Log a recording through the pipeline to Rerun, for visual debugging of the estimator.

    Per frame: the depth image, the scene's points, each person's and head's points, and
    FPYE / FPYE' / fused (and, for simulated sessions, true) yaw arrows from the head; as time
    series θ, θ ± std, FPYE, FPYE' and the ground truth. Open the file with `rerun FILE.rrd`.
    """
    from tqdm import tqdm

    from pipelines.pipeline import Models, State, step
    from pipelines.s1_points import to_sensor
    from pipelines.s5_fusion import FEATURES_24
    from pipelines.session.model_io import load_model
    from pipelines.training import session_frames
    from viewer.rerun_log import log_debug

    with _session(args) as s:
        model, _card = load_model(args.model or DEFAULT_MODEL, list(FEATURES_24))
        camera = _camera(args, s)
        models = Models(fusion=model)
        total = len(s.depth(camera)) if args.max_frames is None else min(args.max_frames, len(s.depth(camera)))

        def frames() -> Iterator[Any]:
            state = State()
            for i, (depth, pose, truths) in enumerate(session_frames(s, [camera])):
                if i >= total:
                    return
                state, est = step(models, state, depth, pose)
                yield depth, to_sensor(depth, pose, stride=4).xyz_m, est, truths

        n = log_debug(
            args.out,
            tqdm(frames(), total=total, unit="frame", leave=False, disable=None),
            recording_id=f"{args.input.name}:{camera}",
        )
    print(f"logged {n} frames of {args.input} ({camera}) -> {args.out}; open it with: rerun {args.out}")
    return 0


def estimate(args: argparse.Namespace) -> int:
    """Estimate head yaw, Looking and gaze target of every person in every depth frame, to CSV.

    Columns: t_ns, frame, person, x_m, y_m, yaw_deg, yaw_std_deg, looking (1/0), p_looking,
    target (robot / left_object / right_object / other; empty without --landmarks), fine_deg,
    fpye_deg, fpye_prime_deg. An empty cell means not available (e.g. fine_deg until the fine
    estimator lands). A frame with nobody in it gives no row.
    """
    import numpy as np
    from tqdm import tqdm

    from pipelines.pipeline import Models, run
    from pipelines.s5_fusion import FEATURES_24
    from pipelines.session.model_io import load_model

    landmarks: dict[str, tuple[float, float, float]] = {}
    if args.landmarks:
        try:
            landmarks = {str(k): tuple(float(x) for x in v) for k, v in json.loads(args.landmarks.read_text()).items()}
        except (OSError, ValueError, TypeError) as e:
            raise UserError(f"{args.landmarks}: not a landmarks JSON file ({e})") from None
    tmp = args.out.with_name(f".{args.out.name}.partial")
    rows = 0
    with _session(args) as s:
        model, _card = load_model(args.model or DEFAULT_MODEL, list(FEATURES_24))
        camera = _camera(args, s)
        frames = tqdm(s.depth_with_pose(camera), total=len(s.depth(camera)), unit="frame", leave=False, disable=None)
        deg = np.degrees
        try:
            with open(tmp, "w", newline="") as f:
                w = csv.writer(f)
                w.writerow(CSV_COLUMNS)
                for e in run(frames, Models(fusion=model, landmarks_m=landmarks, temporal_filter=args.filter)):
                    w.writerow(
                        [
                            e.t_ns,
                            e.frame,
                            e.person,
                            f"{e.x_m:.3f}",
                            f"{e.y_m:.3f}",
                            _cell(None if e.yaw_rad is None else deg(e.yaw_rad), ".2f"),
                            _cell(None if e.yaw_std_rad is None else deg(e.yaw_std_rad), ".2f"),
                            "" if e.looking is None else int(e.looking),
                            _cell(e.p_looking, ".3f"),
                            e.target,
                            _cell(None if e.fine_rad is None else deg(e.fine_rad), ".2f"),
                            _cell(None if e.fpye_rad is None else deg(e.fpye_rad), ".2f"),
                            _cell(None if e.fpye_prime_rad is None else deg(e.fpye_prime_rad), ".2f"),
                        ]
                    )
                    rows += 1
            os.replace(tmp, args.out)
        finally:
            tmp.unlink(missing_ok=True)
    print(f"{rows} person-frames from {args.input} ({camera}) -> {args.out}")
    return 0
