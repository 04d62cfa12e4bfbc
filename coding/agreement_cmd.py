"""``gazewoz code agreement | disagreements | adjudicate``: agreement as coding studies report it
(per code group, ±N-frame boundary tolerance, the JA-window decisions), the disagreement episodes an
adjudicator walks, and the consensus sidecar their decisions make (``SESSION.codes.consensus.json``).

The computation is ``pipelines.annotation.agreement`` and ``pipelines.annotation.adjudication``;
``save_consensus`` / ``load_decisions`` here read and write the consensus sidecar (the page's
adjudication mode uses them too). See docs/coding.md.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from pipelines.annotation.adjudication import (
    CONSENSUS,
    Consensus,
    Decision,
    adjudicate,
    decisions_from_dict,
    disagreement_episodes,
    episodes_csv,
    is_current,
    read_choices,
    take,
)
from pipelines.cli import UserError, add_command

from .cli import _coders, _estimator

TOLERANCE_HELP = (
    "boundary tolerance, frames: a frame where two coders differ counts as agreement when each has the "
    "other's code within N frames of it (default 0: frame-exact)"
)


def register(group: argparse._SubParsersAction) -> None:
    p = add_command(group, "agreement", agreement)
    p.add_argument("sessions", type=Path, nargs="+", metavar="SESSION")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    p.add_argument("--tolerance", type=int, default=0, metavar="N", help=TOLERANCE_HELP)
    p.add_argument(
        "--estimator",
        nargs="?",
        const="",
        default=None,
        metavar="MODEL",
        help="add the head-yaw estimator as coder 'estimator' (its Looking and gaze target per frame; "
        "MODEL: a model file, default the shipped one)",
    )
    p = add_command(group, "disagreements", disagreements)
    p.add_argument("sessions", type=Path, nargs="+", metavar="SESSION")
    p.add_argument("--group", default=None, metavar="G", help="only this code group (default: every frame group)")
    p.add_argument("--tolerance", type=int, default=0, metavar="N", help=TOLERANCE_HELP)
    p.add_argument("--out", type=Path, default=None, metavar="FILE.csv", help="also write the episodes as CSV")
    p = add_command(group, "adjudicate", adjudicate_)
    p.add_argument("session", type=Path, metavar="SESSION")
    p.add_argument("--by", required=True, metavar="NAME", help="who decides (the adjudicator's name)")
    how = p.add_mutually_exclusive_group(required=True)
    how.add_argument("--take", metavar="CODER", help="take this coder's codes for every open episode")
    how.add_argument(
        "--episodes",
        type=Path,
        metavar="FILE.csv",
        help="decisions: a `disagreements --out` table with its `chosen` column filled in (a coder or a code)",
    )


def _tolerance(n: int) -> int:
    if n < 0:
        raise UserError(f"--tolerance must be 0 or more frames (got {n})")
    return n


def _sessions(paths: list[Path]) -> None:
    from pipelines.session.sidecar import refuse_repeats, session_id

    for path in paths:
        if not path.is_file():
            raise UserError(f"{path}: no such file")
    refuse_repeats([(path, session_id(path)) for path in paths])


def _two_coders(path: Path, what: str) -> tuple[Any, list[Any]]:
    tl, coders = _coders(path, None)
    if len(coders) < 2:
        raise UserError(f"{path}: {what} needs at least two coders (coded by: {coders[0].coder} only)")
    return tl, coders


def agreement(args: argparse.Namespace) -> int:
    """Agreement between coders: Cohen's κ per pair, Fleiss' κ and Krippendorff's α for 3+, per group.

    Per frame, over the frames both (all) coders coded; for every code group of the scheme and
    for Looking / Not Looking; overall, per stage and per condition, with percent agreement and
    confusion matrices. Several sessions pool their frames. --tolerance N: ±N frames of boundary
    tolerance (a frame where two coders differ counts as agreement when each has the other's code
    within N frames: they differ only in where the boundary lies) for the pairwise rows; the output
    says which tolerance was used. The JA-window Looking decisions (one per cue) are group
    `ja_window`, counted in cues. --json prints one object whose `pairwise` list has {coders, group,
    scope, kappa, percent_agreement, n_frames, confusion}. --estimator adds the head-yaw estimator
    as one more coder, "estimator": the Read pipeline's proposals of the coding page's --prefill
    (Looking, or where else the participant looks when the session's scene is known) on every frame
    it has an estimate for, so its κ with each coder is reported beside theirs with each other.
    """
    from pipelines.annotation.agreement_report import agreement_report

    tolerance = _tolerance(args.tolerance)
    _sessions(args.sessions)
    per_session, strata = [], []
    for path in args.sessions:
        tl, coders = _coders(path, None)
        if args.estimator is not None:
            coders.append(_estimator(path, tl, coders, Path(args.estimator) if args.estimator else None))
        per_session.append(coders)
        strata.append({"stage": tl.stage_labels(), "condition": tl.condition})
    names = {c.coder for cs in per_session for c in cs}
    if len(names) < 2:
        raise UserError(f"agreement needs at least two coders (found: {', '.join(sorted(names))})")
    try:
        report = agreement_report(per_session, strata, tolerance)
    except ValueError as e:
        raise UserError(str(e)) from None
    print(report.to_json() if args.json else report.to_markdown())
    return 0


def disagreements(args: argparse.Namespace) -> int:
    """List the disagreement episodes: runs of frames where the coders differ, with each one's code.

    One line per episode (group, frames, seconds from the first frame, every coder's code), session
    by session; --group G only that group; --tolerance N leaves out the frames where coders differ
    only in where a boundary lies within N frames. --out FILE.csv writes them as a table
    (session, group, first_frame, last_frame, first_t_ns, last_t_ns, n_frames, code.CODER per coder,
    and an empty `chosen` column): fill in `chosen` (a coder's name or a code) and hand it to
    `gazewoz code adjudicate SESSION --by NAME --episodes FILE.csv`.
    """
    from pipelines.session.atomic import atomic_write

    tolerance = _tolerance(args.tolerance)
    _sessions(args.sessions)
    found = [(path, *_two_coders(path, "disagreements")) for path in args.sessions]
    names = list(dict.fromkeys(c.coder for _, _, coders in found for c in coders))
    tables = []
    for path, tl, coders in found:
        try:
            episodes = disagreement_episodes(coders, tl.t_ns, args.group, tolerance)
        except ValueError as e:
            raise UserError(f"{path}: {e}") from None
        _print_episodes(path, tl, episodes, tolerance)
        tables.append(episodes_csv(episodes, names, session=path.name))
    if args.out is not None:
        text = tables[0] + "".join(t.split("\n", 1)[1] for t in tables[1:])  # one header
        atomic_write(args.out, lambda f: f.write(text.encode("utf-8")))
        print(f"-> {args.out}")
    return 0


def _print_episodes(path: Path, tl: Any, episodes: Any, tolerance: int) -> None:
    frames = sum(e.n_frames for e in episodes)
    print(f"{path.name}: {len(episodes)} disagreement episodes, {frames} frames (tolerance ±{tolerance} frames)")
    t0 = int(tl.t_ns[0]) if len(tl.t_ns) else 0
    for e in episodes:
        span = f"{(e.first_t_ns - t0) / 1e9:.2f}-{(e.last_t_ns - t0) / 1e9:.2f} s"
        codes = " | ".join(f"{c} {code or '-'}" for c, code in e.codes)
        print(f"  {e.group:<8} frames {e.first_frame}-{e.last_frame} ({span}): {codes}")


def adjudicate_(args: argparse.Namespace) -> int:
    """Decide disagreement episodes into the consensus sidecar SESSION.codes.consensus.json.

    --take CODER takes that coder's codes for every open episode (one the coder coded); --episodes
    FILE.csv takes the choices of a `disagreements --out` table whose `chosen` column names a coder
    or a code (rows left empty stay open). Frames where the coders agree are copied as agreed;
    every decision records who decided it (--by), between which coders and what each had coded.
    Decisions of earlier runs are kept while the coders' codes there are unchanged. Open
    (undecided) frames stay uncoded in the consensus. The session file is never written.
    """
    from pipelines.session.sidecar import check_coder

    try:
        by = check_coder(args.by)
    except ValueError as e:
        raise UserError(f"--by: {e}") from None
    _sessions([args.session])
    tl, coders = _two_coders(args.session, "adjudication")
    names = [c.coder for c in coders]
    if args.take is not None and args.take not in names:
        raise UserError(f"{args.session}: no codes of coder {args.take!r} (coded by: {', '.join(names)})")
    kept = _kept_decisions(args.session, tl, coders)
    now = time.time_ns()
    try:
        open_ = adjudicate(coders, tl.t_ns, kept).open
        if args.take is not None:
            new = take(open_, args.take, by, now)
        else:
            if not args.episodes.is_file():
                raise UserError(f"{args.episodes}: no such file")
            text = args.episodes.read_text(encoding="utf-8")
            new = read_choices(text, coders, tl.t_ns, by, session=args.session.name, decided_ns=now)
        result = adjudicate(coders, tl.t_ns, (*kept, *new))
    except ValueError as e:
        where = args.episodes if args.episodes is not None else args.session
        raise UserError(f"{where}: {e}") from None
    path = save_consensus(args.session, result, tl.ref)
    left = sum(e.n_frames for e in result.open)
    print(
        f"{len(new)} episodes decided by {by}, {len(kept)} kept from before; "
        f"{len(result.open)} still open ({left} frames) -> {path}"
    )
    return 0


def _kept_decisions(session: Path, tl: Any, coders: list[Any]) -> tuple[Decision, ...]:
    """The consensus sidecar's decisions still about the coders' codes as they are now."""
    kept, dropped = current_decisions(session, tl.ref, coders, tl.t_ns)
    if dropped:
        print(dropped_line(dropped))
    return kept


def current_decisions(session: Path, ref: Any, coders: Any, t_ns: Any) -> tuple[tuple[Decision, ...], int]:
    """The consensus sidecar's decisions still about these coders' codes as they are now, and how many
    of its decisions are not (recoded since, or taking a coder who is gone)."""
    before = load_decisions(session, ref)
    names = (None, *(c.coder for c in coders))
    kept = tuple(d for d in before if is_current(d, coders, t_ns) and d.coder in names)
    return kept, len(before) - len(kept)


def dropped_line(n: int) -> str:
    return f"{n} earlier decisions dropped: the coders have recoded those frames since"


def consensus_path(session: Path) -> Path:
    """Where the consensus of a session's coders is saved: beside the coders' sidecars."""
    return session.with_name(f"{session.stem}.codes.{CONSENSUS}.json")


def save_consensus(session: Path, consensus: Consensus, ref: Any) -> Path:
    """The consensus as a codes sidecar (readable by ``load_codes`` as coder ``consensus``) with its
    decisions under ``"adjudication"``, written atomically; returns its path."""
    from pipelines.session.atomic import atomic_path
    from pipelines.session.sidecar import save_codes

    path = consensus_path(session)
    with atomic_path(path) as tmp:
        save_codes(tmp, consensus.codes, ref)  # the coders' sidecar format, written by its one writer
        doc = json.loads(tmp.read_text(encoding="utf-8"))
        doc["adjudication"] = consensus.to_dict()
        tmp.write_text(json.dumps(doc, separators=(",", ":")) + "\n", encoding="utf-8")
    return path


def load_decisions(session: Path, ref: Any) -> tuple[Decision, ...]:
    """The decisions in a session's consensus sidecar (none without one); SessionError (one line)
    for a file made for another session, UserError for a damaged one."""
    from pipelines.session.sidecar import load_codes

    path = consensus_path(session)
    if not path.exists():
        return ()
    load_codes(path, ref)  # the same checks as a coder's sidecar: this session, these frames
    try:
        return decisions_from_dict(json.loads(path.read_text(encoding="utf-8")).get("adjudication", {}))
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        raise UserError(f"{path}: damaged adjudication ({type(e).__name__}: {e})") from None
