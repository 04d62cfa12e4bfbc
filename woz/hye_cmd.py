"""``gazewoz hye ...``: the head-yaw estimation framework (Read): datasets, models, estimates."""

from __future__ import annotations

import argparse
import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from pipelines.cli import UserError, add_command, add_group, add_population
from pipelines.read.model import DEFAULT_MODEL, fine_sha256, load
from woz.hye_codes_cmd import add_adapt, add_coder_choice, collect_codes, evaluate_codes


def register(sub: argparse._SubParsersAction) -> None:
    s = add_group(
        sub,
        "hye",
        "head-yaw estimation (Read): datasets, models, estimates",
        "The thesis' head-yaw estimation framework: person and head segmentation, FPYE, HSS, fusion.",
    )
    _add_collect(s)
    _add_training(s)
    add_adapt(s)
    _add_evaluate(s)
    _add_estimates(s)


def _add_collect(s: argparse._SubParsersAction) -> None:
    """``hye collect``: training data from sessions with ground truth, or simulated."""
    p = add_command(s, "collect", collect)
    p.add_argument(
        "inputs", metavar="SESSION", nargs="*", type=Path, help="sessions with ground truth, or coded ones (.mcap)"
    )
    p.add_argument(
        "--labels",
        choices=("truth", "codes"),
        default="truth",
        help="truth: the simulator's ground truth (default); codes: the sessions' coders' codes",
    )
    p.add_argument("--model", type=Path, help="with --labels codes: the model whose answers to keep (default: shipped)")
    add_coder_choice(p)
    p.add_argument("--simulate", metavar="SCENARIO", help="simulate this scenario instead of reading sessions")
    p.add_argument("--seconds", type=float, default=60.0, help="with --simulate: seconds per seed (default 60)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0], help="with --simulate: seeds (default 0)")
    add_population(p, "train", "with --simulate: identities (default train)")
    p.add_argument(
        "--fine",
        type=Path,
        default=None,
        help="fine forest for θ_fine: a `hye train-fine` file or a model (default: the shipped model's)",
    )
    p.add_argument("--no-fine", action="store_true", help="leave θ_fine out (NaN) instead")
    p.add_argument("--out", required=True, type=Path, help="dataset file to write (.npz)")


def _add_training(s: argparse._SubParsersAction) -> None:
    """``hye train-fine`` and ``hye train``: the fine forest and the fusion."""
    p = add_command(s, "train-fine", train_fine)
    p.add_argument(
        "datasets", metavar="DATASET", type=Path, nargs="+", help="datasets from `gazewoz hye collect` (.npz)"
    )
    p.add_argument("--out", required=True, type=Path, help="forest file to write (.joblib; a .json card beside it)")
    p.add_argument("--trees", type=int, default=12, help="trees per forest (default 12)")

    p = add_command(s, "train", train)
    p.add_argument(
        "datasets", metavar="DATASET", type=Path, nargs="+", help="datasets from `gazewoz hye collect` (.npz)"
    )
    p.add_argument("--out", required=True, type=Path, help="model file to write (.joblib; a .json card beside it)")
    p.add_argument("--max-samples", type=int, default=2000, help="training samples kept per GP (default 2000)")
    p.add_argument(
        "--fine", type=Path, default=None, help="the fine forest the dataset was collected with (default: as recorded)"
    )
    p.add_argument("--method", choices=("gp", "bayes"), default="gp", help="fusion the model answers with (default gp)")
    p.add_argument(
        "--near-yaw-deg",
        type=float,
        default=30.0,
        help="training range |θ| of the near-frontal twin GPs (default 30; 0: none)",
    )
    p.add_argument(
        "--gate-deg", type=float, default=20.0, help="the twins answer where the full-range GP says |θ| <= this (20)"
    )
    p.add_argument(
        "--signature-weight",
        type=float,
        default=20**-0.5,
        help="weight of each HSS value in the GPs' isotropic distance (default 1/sqrt(20): HSS counts as one input)",
    )
    p.add_argument(
        "--no-mirror", action="store_true", help="train the near-frontal twins without their samples' mirror images"
    )


def _add_evaluate(s: argparse._SubParsersAction) -> None:
    """``hye evaluate``: Tables 5.1 and 5.2 and the heatmaps."""
    p = add_command(s, "evaluate", evaluate)
    p.add_argument(
        "--train",
        type=Path,
        help="dataset for Table 5.1's cross-validation (default: simulate 60 s of hye-training-standing, train ids)",
    )
    p.add_argument(
        "--eval",
        type=Path,
        help="held-out dataset for Table 5.2 and the heatmaps (default: simulate hye-eval-walk, test identities)",
    )
    p.add_argument("--seconds", type=float, default=90.0, help="simulated seconds of the default evaluation walk")
    p.add_argument("--model", type=Path, default=None, help="model for the GP column (default: the one shipped)")
    p.add_argument("--out-dir", required=True, type=Path, help="folder for the CSV, markdown and PNG files")
    p.add_argument(
        "--codes",
        type=Path,
        nargs="+",
        metavar="SESSION",
        default=None,
        help="instead: the estimator's Looking against these coded sessions' coders (their consensus)",
    )


def _add_estimates(s: argparse._SubParsersAction) -> None:
    """``hye debug`` and ``hye estimate``: a session or bag through the pipeline."""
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


def _fine_for_collect(args: argparse.Namespace) -> tuple[Any, str]:
    """The forest θ_fine is collected with, and its record "<sha256> <path>" ("" for none)."""
    if args.no_fine:
        return None, ""
    path = args.fine or DEFAULT_MODEL
    if args.fine is None and not DEFAULT_MODEL.exists():
        return None, ""
    _fusion, fine, card = load(path)
    if fine is None:
        raise UserError(f"{path}: holds no fine forest (use --no-fine, or a `hye train-fine` file)")
    return fine, f"{fine_sha256(path, card)} {path}"


def collect(args: argparse.Namespace) -> int:
    """Build a training set: pipeline features of every detected person paired with ground truth.

    With --labels codes, the labels are instead the coded sessions' codes (their coders' consensus,
    or --coder's): a dataset for `hye adapt` (see its help), with the features and answers of --model.

    Reads sessions that carry ground truth (/gazewoz/sim/truth), or simulates a scenario in
    memory with --simulate (the thesis' training acquisition is `hye-training`). Each row keeps
    the person's identity, so that evaluation can be done on people the model never saw. θ_fine
    comes from --fine (default: the forest of the shipped model); labelled depth patches for
    training a new forest (`hye train-fine`) are collected too.
    """
    import numpy as np
    from tqdm import tqdm

    from pipelines.read.training import Dataset, session_frames
    from pipelines.read.training import collect as collect_frames
    from pipelines.session import Session
    from pipelines.session.model_io import save_dataset
    from pipelines.sim.run import SimConfig, Simulation

    if args.labels == "codes":
        if args.simulate or not args.inputs:
            raise UserError("--labels codes reads coded sessions: give them (not --simulate)")
        return collect_codes(args)
    if args.coder or args.consensus:
        raise UserError("--coder and --consensus choose whose codes are the labels: they need --labels codes")
    if bool(args.simulate) == bool(args.inputs):
        raise UserError("give sessions or --simulate SCENARIO (one of the two)")
    fine, fine_record = _fine_for_collect(args)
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
            parts.append(collect_frames(frames, fine, fine_record, seed))
    for path in args.inputs:
        with Session.open(path) as s:
            if "/gazewoz/sim/truth" not in s.topics:
                raise UserError(f"{path}: has no ground truth (/gazewoz/sim/truth)")
            frames = tqdm(session_frames(s), unit="frame", desc=path.name, leave=False, disable=None)
            parts.append(collect_frames(frames, fine, fine_record))
    data = Dataset.concat(parts)
    save_dataset(data, args.out)
    operating = float(np.isfinite(data.X[:, 0]).mean()) if len(data) else 0.0
    print(
        f"collected {len(data)} samples of {len(set(data.identity.tolist()))} identities (θ_fine in "
        f"{operating:.0%}) and {len(data.patch_X)} depth patches -> {args.out}"
    )
    return 0


def train_fine(args: argparse.Namespace) -> int:
    """Fit the fine forest (head-patch classifier, head-centre and θ regressor) on datasets' patches.

    The forest file is what `hye collect --fine` reads to compute θ_fine for the fusion's training set.
    """
    import numpy as np

    from pipelines.read.s4_fine import FEATURE_BANK, FineConfig
    from pipelines.read.training import Dataset, fit_fine
    from pipelines.session.model_io import load_dataset, save_model

    names = " ".join(map(str, args.datasets))
    try:
        parts = [load_dataset(Dataset, p) for p in args.datasets]
        forest = fit_fine(parts, n_estimators=args.trees)
    except ValueError as e:
        raise UserError(f"{names}: {e}") from None
    patch_Y = np.concatenate([p.patch_Y for p in parts])
    identities = np.concatenate([p.patch_identity for p in parts])
    card = {
        "kind": "FineForest",
        "features": FEATURE_BANK,
        "hyperparameters": forest.get_params(),
        "config": FineConfig().__dict__,
        "training_patches": len(patch_Y),
        "head_patch_fraction": float(np.mean(patch_Y[:, 0])),
        "datasets": [str(p) for p in args.datasets],
        "training_identities": sorted({int(i) for i in np.unique(identities)}),
    }
    save_model(forest, args.out, card)
    print(f"fine forest on {len(patch_Y)} patches of {len(card['training_identities'])} identities -> {args.out}")
    return 0


def train(args: argparse.Namespace) -> int:
    """Fit the fusion (GP and Bayesian) on a dataset and write the model with its JSON model card.

    The model bundles the fine forest the dataset's θ_fine was computed with (found by the path
    recorded in the dataset, or --fine, and checked by its sha256), so that one file serves
    `hye estimate`, `hye debug` and the console.
    """
    import numpy as np

    from pipelines.read.s4_fine import FEATURE_BANK
    from pipelines.read.s5_fusion import FEATURES_25
    from pipelines.read.training import Dataset, fit_fusion
    from pipelines.session.model_io import load_dataset, save_model

    try:
        data = Dataset.concat([load_dataset(Dataset, p) for p in args.datasets])
    except ValueError as e:
        raise UserError(f"{' '.join(map(str, args.datasets))}: {e}") from None
    fine = None
    sha = ""
    if data.fine_model:
        sha, _, recorded = data.fine_model.partition(" ")
        path = args.fine or Path(recorded)
        if not path.exists():
            raise UserError(f"{path}: no such file (the fine forest the datasets were collected with; give --fine)")
        _f, fine, card = load(path)
        if fine_sha256(path, card) != sha:
            raise UserError(f"{path}: not the fine forest the datasets were collected with (sha256 differs)")
    near = args.near_yaw_deg if args.near_yaw_deg > 0 else None
    model = fit_fusion(
        data,
        max_samples=args.max_samples,
        method=args.method,
        near_yaw_deg=near,
        gate_deg=args.gate_deg,
        signature_weight=args.signature_weight,
        mirror=not args.no_mirror,
    )
    card = {
        "kind": "HyeFusion (GP and Bayesian fusion of the 25-D vector)",
        "features": list(FEATURES_25),
        "hyperparameters": model.get_params(),
        "kernel_24d": str(model.gp24_.kernel_),
        "kernel_25d": str(model.gp25_.kernel_) if model.gp25_ is not None else None,
        "kernel_24d_near": str(model.gp24_near_.kernel_) if model.gp24_near_ is not None else None,
        "kernel_25d_near": str(model.gp25_near_.kernel_) if model.gp25_near_ is not None else None,
        "fine_var_deg2": float(np.degrees(np.sqrt(model.fine_var_rad2_)) ** 2),
        "fine_fraction": model.fine_fraction_,
        "fine_sha256": sha,
        "fine_features": FEATURE_BANK if fine is not None else None,
        "training_samples": len(data),
        "datasets": [str(p) for p in args.datasets],
        "training_identities": sorted({int(i) for i in np.unique(data.identity)}),
    }
    save_model({"fusion": model, "fine": fine}, args.out, card)
    print(
        f"trained on {len(data)} samples of {len(card['training_identities'])} identities, θ_fine in "
        f"{model.fine_fraction_:.0%} (σ_fine {np.sqrt(card['fine_var_deg2']):.1f}°) -> {args.out}"
    )
    return 0


def _simulated(scenario: str, seconds: float, seed: int, population: str, fine: Any = None) -> Any:
    from tqdm import tqdm

    from pipelines.read.training import collect as collect_frames
    from pipelines.sim.run import SimConfig, Simulation

    sim = Simulation(SimConfig(scenario, seconds, seed, population))  # type: ignore[arg-type]
    frames = tqdm(
        sim.truth_frames(), total=sim.n_frames * len(sim.scenario.rigs), unit="frame", desc=scenario, leave=False
    )
    return collect_frames(frames, fine, seed=seed)


def evaluate(args: argparse.Namespace) -> int:
    """Reproduce thesis Table 5.1 and Table 5.2 and the error heatmaps on held-out synthetic people.

    Table 5.1: 5-fold cross-validated RMS of the GP fusion per feature subset (25-D, 24-D, 5-D,
    3-D), folds grouped by person, on the samples where θ_fine operated. Table 5.2: mean absolute
    error at 0 / 0.5 / 1 m offsets in the θ = 0, -10..0, 0..10 and -10..10° bands for the fine
    estimator, FPYE, FPYE', Bayesian and GP fusion, on identities the model never saw ("–"
    where a method did not operate). Heatmaps: β across, x_person down, grey where a method did
    not operate. Writes table51.csv, table52.csv, tables.md and heatmap_*.png into --out-dir.

    --codes SESSION... instead measures the estimator against human coders on coded sessions:
    per frame that both the estimator and the coders (their consensus; one coder's codes when
    only one coded it) have, L/!L agreement and Cohen's κ, the ROC of P(Looking) against the
    coders and the threshold whose κ with them is highest. Writes codes_agreement.csv (pooled
    and per session), roc.csv and roc.png into --out-dir.
    """
    import numpy as np

    from pipelines.angles import circular_error_rad
    from pipelines.read.evaluation import band_table, cv_rms, heatmap, tables_markdown, write_tables
    from pipelines.read.training import Dataset
    from pipelines.session.model_io import load_dataset
    from viewer.figures import yaw_error_heatmap_png

    if args.codes is not None:
        return evaluate_codes(args)
    model, fine, card = load(args.model)
    if model is None:
        raise UserError(f"{args.model}: a fine forest alone; evaluate a model from `gazewoz hye train`")
    sha = card.get("fine_sha256", "")
    if args.train:
        train_ds = load_dataset(Dataset, args.train)
    else:
        train_ds = _simulated("hye-training-standing", 60, 0, "train", fine)
    if args.eval:
        eval_ds = load_dataset(Dataset, args.eval)
        if eval_ds.fine_model.partition(" ")[0] != sha:
            raise UserError(f"{args.eval}: its θ_fine comes from another fine forest than the model's; collect again")
    else:
        eval_ds = _simulated("hye-eval-walk", args.seconds, 11, "test", fine)
    seen = set(card.get("training_identities", [])) & set(eval_ds.identity.tolist())
    if seen:
        print(f"warning: {len(seen)} evaluation identities were in the model's training set")
    args.out_dir.mkdir(parents=True, exist_ok=True)
    try:
        t51 = cv_rms(train_ds.X, train_ds.yaw_rad, train_ds.identity)
    except ValueError as e:
        raise UserError(f"{args.train or 'the training set'}: {e}") from None
    fused = model.predict_methods(eval_ds.X)
    methods = {
        "Fine": eval_ds.X[:, 0],
        "FPYE": eval_ds.X[:, 1],
        "FPYE'": eval_ds.X[:, 2],
        "Bayesian fusion": fused["bayes"][0],
        "GP fusion": fused["gp"][0],
    }
    rows = band_table(eval_ds.yaw_rad, eval_ds.y_m, methods)
    write_tables(args.out_dir, t51, rows)
    summary = (
        f"Training set: {len(train_ds)} samples of "
        f"{len(np.unique(train_ds.identity))} identities; evaluation: {len(eval_ds)} samples of "
        f"{len(np.unique(eval_ds.identity))} held-out identities; θ_fine operated in "
        f"{np.isfinite(eval_ds.X[:, 0]).mean():.0%} of them; model: {card.get('kind', '')}."
    )
    md = tables_markdown(summary, t51, rows, list(methods))
    beta_edges, x_edges = np.arange(-37.5, 40, 5.0), np.arange(1.0, 3.26, 0.25)
    for name, est in methods.items():
        err = np.degrees(circular_error_rad(est, eval_ds.yaw_rad))
        slug = name.lower().replace("'", "_prime").replace(" ", "_")
        yaw_error_heatmap_png(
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

    from pipelines.read.perception import debug_frames
    from pipelines.read.pipeline import Models
    from viewer.rerun_log import log_debug

    with _session(args) as s:
        model, fine, _card = load(args.model)
        camera = _camera(args, s)
        models = Models(fusion=model, fine=fine)
        total = len(s.depth(camera)) if args.max_frames is None else min(args.max_frames, len(s.depth(camera)))
        n = log_debug(
            args.out,
            tqdm(debug_frames(s, camera, models, total), total=total, unit="frame", leave=False, disable=None),
            recording_id=f"{args.input.name}:{camera}",
        )
    print(f"logged {n} frames of {args.input} ({camera}) -> {args.out}; open it with: rerun {args.out}")
    return 0


def estimate(args: argparse.Namespace) -> int:
    """Estimate head yaw, Looking and gaze target of every person in every depth frame, to CSV.

    Columns: t_ns, frame, person, x_m, y_m, yaw_deg, yaw_std_deg, looking (1/0), p_looking,
    target (robot / left_object / right_object / other; empty without --landmarks), fine_deg,
    fpye_deg, fpye_prime_deg, head_status. An empty cell means not available (fine_deg where the
    fine estimator does not operate: beyond its range or too few head pixels). A head the camera
    does not see whole (cut by the image's edge, or too few points) is unknown: yaw, looking,
    p_looking and target are empty and head_status says why. A frame with nobody in it gives no row.
    """
    from tqdm import tqdm

    from pipelines.read.estimates import read_landmarks, write_estimates
    from pipelines.read.pipeline import Models

    landmarks = read_landmarks(args.landmarks)
    tmp = args.out.with_name(f".{args.out.name}.partial")
    with _session(args) as s:
        model, fine, _card = load(args.model)
        camera = _camera(args, s)
        frames = tqdm(s.depth_with_pose(camera), total=len(s.depth(camera)), unit="frame", leave=False, disable=None)
        try:
            with open(tmp, "w", newline="") as f:
                models = Models(fusion=model, fine=fine, landmarks_m=landmarks, temporal_filter=args.filter)
                rows = write_estimates(f, frames, models)
            os.replace(tmp, args.out)
        finally:
            tmp.unlink(missing_ok=True)
    print(f"{rows} person-frames from {args.input} ({camera}) -> {args.out}")
    return 0
