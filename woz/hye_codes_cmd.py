"""``gazewoz hye`` on coded sessions: labels from codes, adapting a model to them, scoring it against them."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Any

from pipelines.cli import UserError, add_command
from pipelines.read.model import DEFAULT_MODEL, load


def add_coder_choice(p: argparse.ArgumentParser) -> None:
    """``--coder NAME`` or ``--consensus``: whose codes are the labels."""
    who = p.add_mutually_exclusive_group()
    who.add_argument("--coder", default=None, help="this coder's codes only")
    who.add_argument(
        "--consensus",
        action="store_true",
        help="the coders' majority, frames where they tie dropped (the default when several coded a session)",
    )


def add_adapt(s: argparse._SubParsersAction) -> None:
    """``hye adapt``: a model adapted to a lab's coders."""
    p = add_command(s, "adapt", adapt)
    p.add_argument(
        "inputs",
        metavar="SESSION",
        nargs="+",
        type=Path,
        help="coded sessions (.mcap, codes in their sidecars), or datasets of `hye collect --labels codes` (.npz)",
    )
    p.add_argument("--out", required=True, type=Path, help="model file to write (.joblib; a .json card beside it)")
    p.add_argument("--model", type=Path, default=None, help="the model to adapt (default: the one shipped)")
    add_coder_choice(p)
    p.add_argument(
        "--theta",
        action="store_true",
        help="also correct θ from the weak labels (off by default: it made θ worse on the adaptation benchmark)",
    )
    p.add_argument(
        "--C",
        type=float,
        default=None,
        help="inverse regularisation of the Looking calibrator (default: chosen by cross-validation over sessions)",
    )


def base_models(path: Path | None) -> tuple[Any, Any, dict[str, Any], str]:
    """(base fusion, fine forest, card, "<sha256> <path>") of the model to collect with or adapt:
    an adapted model's own base, since adaptation starts again from it."""
    from pipelines.read.adapt import AdaptedFusion
    from pipelines.session.model_io import file_sha256

    p = path or DEFAULT_MODEL
    fusion, fine, card = load(path)
    if fusion is None:
        raise UserError(f"{p}: a fine forest alone; give a model from `gazewoz hye train`")
    base = fusion.base if isinstance(fusion, AdaptedFusion) else fusion
    return base, fine, card, f"{file_sha256(p)} {p}"


def coded_dataset(inputs: list[Path], model: Path | None, coder: str | None) -> tuple[Any, Any, Any, dict]:
    """The coded sessions' labels (and datasets' rows) under the base model: (dataset, base, fine,
    base card). Bad input: ``UserError``; object codes the scene does not place: a warning."""
    from pipelines.read.labels import CodedDataset, coded_session
    from pipelines.read.pipeline import Models
    from pipelines.session.model_io import load_dataset
    from pipelines.session.sidecar import refuse_repeats, session_id
    from pipelines.sim.layout import session_layout

    base, fine, card, record = base_models(model)
    for path in inputs:
        if not path.exists():
            raise UserError(f"{path}: no such file")
        if path.suffix not in (".mcap", ".npz"):
            raise UserError(f"{path}: neither a coded session (.mcap) nor a dataset of `hye collect --labels codes`")
    refuse_repeats([(p, session_id(p)) for p in inputs if p.suffix == ".mcap"])
    parts = []
    for path in inputs:
        if path.suffix == ".npz":
            part = load_dataset(CodedDataset, path)
            if part.base_model.partition(" ")[0] != record.partition(" ")[0]:
                raise UserError(f"{path}: collected with another model than {record.partition(' ')[2]}")
        else:
            try:
                part = coded_session(path, Models(fusion=base, fine=fine), coder, lambda s: session_layout(s)[0])
            except ValueError as e:
                raise UserError(str(e)) from None
        if part.n_unplaced:
            print(
                f"warning: {path}: {part.n_unplaced} object codes whose object the scene does not place: "
                "used as Not Looking, without a θ label",
                file=sys.stderr,
            )
        parts.append(part)
    data = CodedDataset.concat(parts)
    if len(data) == 0:
        raise UserError(f"{' '.join(map(str, inputs))}: no coded frame has an estimate of the participant's head")
    return dataclasses.replace(data, base_model=record), base, fine, card


def collect_codes(args: argparse.Namespace) -> int:
    """``hye collect --labels codes``: the participant's features labelled by the codes, to .npz."""
    from pipelines.session.model_io import save_dataset

    data, _base, _fine, _card = coded_dataset(args.inputs, args.model, args.coder)
    save_dataset(data, args.out)
    print(f"{_counts_line(data)} -> {args.out}")
    return 0


def _counts_line(data: Any) -> str:
    c = data.counts()
    return (
        f"{len(data)} labelled frames of {len(data.sessions)} session{'s' * (len(data.sessions) != 1)} "
        f"(Looking {c['robot']}, object "
        f"{c['object']}, other {c['other']}); not used: {c['dropped_disagreement']} where coders disagree, "
        f"{c['no_estimate']} without an estimate of the head"
    )


def adapt(args: argparse.Namespace) -> int:
    """Adapt a head-yaw model to a lab's own participants from its coders' codes.

    The coded frames are labels (see docs/read.md, "Adapting to your participants"): a Looking code
    says the head faces the robot, an object code gives the direction to that object (a weak θ
    label; people also turn their eyes), other says Not Looking. Uncoded frames carry nothing;
    where several coders tie (disagree), the frame is dropped. The model's P(Looking) is
    recalibrated to the coders (a logistic regression on its θ, σ, angle features and position);
    with --theta, θ itself is corrected too (a Gaussian process on its residuals, each label at its
    own noise) where there are enough θ labels. The written model serves `hye estimate --model`, the console
    (`woz --model`) and the coding prefill as the shipped one does; its card records what it was
    adapted from (sessions, coders, frames per label, frames dropped).
    """
    from pipelines.read.adapt import adapt as fit_adapted
    from pipelines.session.model_io import file_sha256, save_model

    if args.C is not None and not args.C > 0:
        raise UserError(f"--C {args.C:g}: the calibrator's inverse regularisation must be above 0")
    data, base, fine, card = coded_dataset(args.inputs, args.model, args.coder)
    try:
        adapted, record = fit_adapted(base, data, yaw=args.theta, C=args.C)
    except ValueError as e:
        raise UserError(f"{' '.join(map(str, args.inputs))}: cannot recalibrate Looking: {e}") from None
    base_path = args.model or DEFAULT_MODEL
    card = {k: v for k, v in card.items() if k not in ("format", "gazewoz", "versions")}
    card["adapted"] = {"base_model": str(base_path), "base_sha256": file_sha256(base_path), **record}
    save_model({"fusion": adapted, "fine": fine}, args.out, card)
    print(_counts_line(data))
    why = "" if not args.theta else f" ({record['yaw_not_adapted_because']})"
    yaw = "θ corrected" if record["yaw_adapted"] else f"θ as the base model gives it{why}"
    print(f"P(Looking) recalibrated to the coders; {yaw} -> {args.out}")
    return 0


def evaluate_codes(args: argparse.Namespace) -> int:
    """``hye evaluate --codes``: the estimator's Looking against the coders'."""
    import numpy as np

    from pipelines.read.evaluation import codes_agreement, write_codes_agreement
    from pipelines.read.prefill import looking_against_codes
    from pipelines.session.sidecar import refuse_repeats, session_id
    from viewer.figures import roc_png

    for path in args.codes:
        if not path.is_file():
            raise UserError(f"{path}: no such file")
    refuse_repeats([(path, session_id(path)) for path in args.codes])
    rows, pooled = [], []
    for path in args.codes:
        try:
            p, decided, coded, coders = looking_against_codes(path, args.model)
            a = codes_agreement(p, coded, decided)
        except ValueError as e:
            raise UserError(str(e) if str(e).startswith(str(path)) else f"{path}: {e}") from None
        rows.append((path.name, "+".join(coders), a))
        pooled.append((p, decided, coded))
    p, decided, coded = (np.concatenate(x) for x in zip(*pooled, strict=True))
    a = codes_agreement(p, coded, decided)
    rows.insert(0, ("all", "", a))
    args.out_dir.mkdir(parents=True, exist_ok=True)
    write_codes_agreement(args.out_dir, rows)
    print(
        f"{len(args.codes)} sessions, {a.n_frames} frames with an estimate and the coders' code ({a.n_looking} Looking)"
    )
    print(f"L/!L agreement {a.percent:.1f} %, Cohen's κ {a.kappa:.3f} (P(Looking) >= 0.5)")
    if np.isfinite(a.auc):
        k = int(np.argmin(np.abs(a.thresholds - a.best_threshold)))
        roc_png(a.fpr, a.tpr, a.auc, (float(a.fpr[k]), float(a.tpr[k]), a.best_threshold), args.out_dir / "roc.png")
        print(
            f"ROC AUC {a.auc:.3f}; best κ {a.best_kappa:.3f} at P(Looking) >= {a.best_threshold:.2f} "
            f"(agreement {a.best_percent:.1f} %)"
        )
    else:
        print("the coders used one class only (Looking or Not Looking): no ROC, no threshold to choose")
    print(f"-> {args.out_dir}")
    return 0
