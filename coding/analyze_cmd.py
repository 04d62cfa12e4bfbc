"""``gazewoz analyze``: sessions and codes in, the thesis' tables, figures and an HTML report out.

The computation and the tables are ``pipelines.analysis``; the figures ``viewer.figures``. See
docs/analysis.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pipelines.analysis.coders import coding_summary
from pipelines.analysis.report import estimate_codes, influence_rates, read_survey, write_tables
from pipelines.analysis.report_html import write_report
from pipelines.cli import UserError, add_command
from viewer.figures import analysis_figures


def register(sub: argparse._SubParsersAction) -> None:
    from pipelines.analysis.inputs import GAZE_SOURCES, WINDOW_S
    from pipelines.analysis.measures import MIN_DWELL_S

    p = add_command(sub, "analyze", analyze)
    p.add_argument("sessions", type=Path, nargs="+", metavar="SESSION", help="recorded sessions (.mcap)")
    p.add_argument("--out", type=Path, required=True, help="folder for the tables, figures and report.html")
    p.add_argument(
        "--source",
        choices=GAZE_SOURCES,
        default="codes",
        help="gaze per frame: the coders' consensus (default), the simulator's ground truth, or the Read "
        "pipeline's estimates",
    )
    p.add_argument("--survey", type=Path, default=None, help="Likert answers: CSV with `participant` + one column each")
    p.add_argument("--min-dwell", type=float, default=MIN_DWELL_S, help=f"fixation minimum (s, default {MIN_DWELL_S})")
    p.add_argument(
        "--window", type=float, default=WINDOW_S, help=f"L/!L window before a JA cue (s, default {WINDOW_S})"
    )
    p.add_argument("--ja-object", default="left_object", help="the JA box where no cue says (default left_object)")
    p.add_argument("--model", type=Path, default=None, help="head-yaw model for --source estimates")
    p.add_argument("--camera", default=None, help="camera whose frames are analysed (default: the first)")


def analyze(args: argparse.Namespace) -> int:
    """Gaze measures, look statistics, influence and their statistics from sessions (thesis ch.4-7).

    Writes to --out: measures.csv (participant,condition,stage,measure,value: the §4.2
    measures in %, per stage and stage group pre / cue-issuing / post), looks.csv (§5.1),
    influence.csv (§6.2 choices, group, outcome), displacement.csv (ch.7), tests.csv (RM-ANOVA
    and planned contrasts, Fisher exact tests, Likert t-tests with --survey, mixed ANOVA: F or t,
    df, p), PNG figures (Figs. 5.5, 5.6, 4.8-4.10, 6.4, 7.4) and report.html with them embedded,
    headed by the coders and their κ (or a warning for --source estimates). --source codes uses the
    coders' consensus (one coder's codes when only one coded).
    """
    from pipelines.analysis.inputs import load_study_session
    from pipelines.analysis.tables import analyze as run
    from pipelines.session import SessionError
    from pipelines.session.sidecar import refuse_repeats, session_id

    if args.min_dwell < 0 or args.window < 0:
        raise UserError("--min-dwell and --window must not be negative")
    if args.out.exists() and not args.out.is_dir():
        raise UserError(f"{args.out}: exists and is not a folder")
    for path in args.sessions:
        if not path.is_file():
            raise UserError(f"{path}: no such file")
    refuse_repeats([(path, session_id(path)) for path in args.sessions])
    survey = read_survey(args.survey) if args.survey is not None else None
    sessions = []
    for path in args.sessions:
        try:
            codes = estimate_codes(path, args.model, args.camera) if args.source == "estimates" else None
            sessions.append(load_study_session(path, args.source, frame_codes=codes, camera=args.camera))
        except ValueError as e:
            raise UserError(str(e)) from None
        except SessionError:
            raise
    try:
        res = run(sessions, min_dwell_s=args.min_dwell, window_s=args.window, ja_object=args.ja_object, survey=survey)
    except ValueError as e:
        raise UserError(str(e)) from None
    if not res.units and not res.displacement:
        raise UserError(f"{args.sessions[0]}: no participant found to analyse")
    args.out.mkdir(parents=True, exist_ok=True)
    write_tables(args.out, res)
    rates = influence_rates(res)
    figures = analysis_figures(args.out, res, rates)
    coding = coding_summary(sessions, args.source)
    write_report(args.out, res, rates, figures, args.source, [p.name for p in args.sessions], coding)
    print(
        f"{len(res.units)} participants, {len(res.measures)} measures, {len(res.influence)} choice pairs, "
        f"{len(res.displacement)} passers-by, {len(res.tests)} tests -> {args.out}"
    )
    return 0
