"""``gazewoz analyze``: sessions and codes in, the thesis' tables, figures and an HTML report out.

The computation is ``pipelines.analysis.tables``; this module reads the inputs (sessions, a Likert
survey CSV), runs the Read pipeline for ``--source estimates``, and writes CSV, PNG (matplotlib)
and one self-contained HTML file. See docs/analysis.md.
"""

from __future__ import annotations

import argparse
import base64
import csv
import html
import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pipelines.cli import UserError, add_command

FIGURES = {
    "fig5_5_looking.png": "Fig. 5.5: Looking (white), Not Looking (black) per participant; grey: not interacting",
    "fig5_6_looking_over_time.png": "Fig. 5.6: participants Looking at the robot and still interacting over time",
    "fig4_measures.png": "Figs. 4.8-4.10: time at OB, JA / !JA and CH / !CH per stage (mean over participants)",
    "fig6_4_influence.png": "Fig. 6.4: normalised Positive and Reverse influence per group",
    "fig7_4_displacement.png": "Fig. 7.4: lateral displacement at Entry, Pass and Final per condition",
}


def register(sub: argparse._SubParsersAction) -> None:
    from pipelines.analysis.inputs import SOURCES, WINDOW_S
    from pipelines.analysis.measures import MIN_DWELL_S

    p = add_command(sub, "analyze", analyze)
    p.add_argument("sessions", type=Path, nargs="+", metavar="SESSION", help="recorded sessions (.mcap)")
    p.add_argument("--out", type=Path, required=True, help="folder for the tables, figures and report.html")
    p.add_argument(
        "--source",
        choices=SOURCES,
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
    df, p), PNG figures (Figs. 5.5, 5.6, 4.8-4.10, 6.4, 7.4) and report.html with them embedded.
    --source codes uses the coders' consensus (one coder's codes when only one coded).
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
            codes = _estimates(path, args.model, args.camera) if args.source == "estimates" else None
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
    write_all(args.out, res, args.source, [p.name for p in args.sessions])
    print(
        f"{len(res.units)} participants, {len(res.measures)} measures, {len(res.influence)} choice pairs, "
        f"{len(res.displacement)} passers-by, {len(res.tests)} tests -> {args.out}"
    )
    return 0


TIDY_COLUMNS = ("table", "participant", "condition", "stage", "measure", "value")


def tidy_results(res: Any) -> list[tuple[Any, ...]]:
    """Every per-participant row of the analysis as one long table (``TIDY_COLUMNS``): the §4.2
    measures, the §5.1 look statistics, the §6.2 choices and outcome, the ch.7 displacements.
    Sessions' tables concatenate; the tests across participants are `gazewoz analyze`'s."""
    rows: list[tuple[Any, ...]] = [
        ("measures", r.participant, r.condition, r.stage, r.measure, r.value) for r in res.measures
    ]
    for s in res.looks:
        for name in ("n_looks", "mean_look_s", "looking_s", "coded_s", "percent_looking"):
            rows.append(
                ("looks", s.participant, s.condition, "", name.replace("coded_s", "interaction_s"), getattr(s, name))
            )
    for r in res.influence:
        for name in ("group", "choice1", "choice2", "ja_object", "looking_at_cue", "outcome"):
            rows.append(("influence", r.participant, r.condition, "", name, getattr(r, name)))
    for d in res.displacement:
        for name, v in zip(("entry_m", "pass_m", "final_m"), d.values, strict=True):
            rows.append(("displacement", d.participant, d.condition, "", name, v))
    return rows


def analyze_one(path: Path, out: Path, source: str, min_dwell_s: float, window_s: float, model: Path | None) -> int:
    """One session's analysis as a tidy CSV at ``out`` (``gazewoz batch analyze``); rows written."""
    from pipelines.analysis.inputs import load_study_session
    from pipelines.analysis.tables import analyze as run

    codes = _estimates(path, model, None) if source == "estimates" else None
    res = run([load_study_session(path, source, frame_codes=codes)], min_dwell_s=min_dwell_s, window_s=window_s)
    rows = tidy_results(res)
    _csv(out, TIDY_COLUMNS, rows)
    return len(rows)


def _estimates(path: Path, model: Path | None, camera: str | None) -> np.ndarray:
    """Per-frame gaze codes proposed by the Read pipeline (as the coding workstation's prefill)."""
    from pipelines.annotation.codes import UNCODED, load_scheme
    from pipelines.session import Session
    from pipelines.session.timeline import open_timeline

    from .prefill import compute_prefill

    scheme = load_scheme("thesis")
    with Session.open(path) as s:
        tl = open_timeline(s, camera)
        pre, _people = compute_prefill(s, tl, scheme, model)
    names = np.array([*scheme.group(pre.group).names, None], dtype=object)
    return names[np.where(pre.code == UNCODED, -1, pre.code)]


def read_survey(path: Path) -> dict[str, dict[str, float]]:
    """Likert answers: a `participant` column and one column per question, values 1-7 (blank: none)."""
    if not path.is_file():
        raise UserError(f"{path}: no such file")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as e:
        raise UserError(f"{path}: cannot read ({e})") from None
    rows = list(csv.reader(io.StringIO(text)))
    if not rows or "participant" not in rows[0]:
        raise UserError(f"{path}: no `participant` column in the header")
    head = [h.strip() for h in rows[0]]
    k = head.index("participant")
    questions = [h for i, h in enumerate(head) if i != k and h]
    if not questions:
        raise UserError(f"{path}: no question columns besides `participant`")
    out: dict[str, dict[str, float]] = {}
    for n, row in enumerate(rows[1:], 2):
        if not any(c.strip() for c in row):
            continue
        if len(row) != len(head):
            raise UserError(f"{path}: line {n} has {len(row)} fields, the header {len(head)}")
        who = row[k].strip()
        if not who or who in out:
            raise UserError(f"{path}: line {n}: participant {who!r} is empty or repeated")
        answers = {}
        for i, h in enumerate(head):
            v = row[i].strip()
            if i == k or not h or not v:
                continue
            try:
                x = float(v)
            except ValueError:
                raise UserError(f"{path}: line {n}, {h!r}: {v!r} is not a number") from None
            if not (1 <= x <= 7 and x == int(x)):
                raise UserError(f"{path}: line {n}, {h!r}: {v} is not a 7-point Likert answer (1-7)")
            answers[h] = x
        out[who] = answers
    if not out:
        raise UserError(f"{path}: no answers in it")
    return out


# --------------------------------------------------------------------------------------------
# Output


def _fmt(x: Any) -> str:
    if isinstance(x, float):
        return "" if math.isnan(x) else f"{x:.6g}"
    if x is None:
        return ""
    return str(x)


def _csv(path: Path, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    from pipelines.session.interchange import atomic_write

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([_fmt(x) for x in r])
    data = buf.getvalue().encode("utf-8")
    atomic_write(path, lambda f: f.write(data))


def write_all(out: Path, res: Any, source: str, sessions: Sequence[str]) -> None:
    from pipelines.analysis.influence import GROUPS, group_rates

    _csv(
        out / "measures.csv",
        ("participant", "condition", "stage", "measure", "value"),
        [(r.participant, r.condition, r.stage, r.measure, r.value) for r in res.measures],
    )
    _csv(
        out / "looks.csv",
        ("participant", "condition", "n_looks", "mean_look_s", "looking_s", "interaction_s", "percent_looking"),
        [
            (s.participant, s.condition, s.n_looks, s.mean_look_s, s.looking_s, s.coded_s, s.percent_looking)
            for s in res.looks
        ],
    )
    _csv(
        out / "influence.csv",
        ("participant", "condition", "group", "choice1", "choice2", "ja_object", "looking_at_cue", "outcome"),
        [
            (r.participant, r.condition, r.group, r.choice1, r.choice2, r.ja_object, r.looking_at_cue, r.outcome)
            for r in res.influence
        ],
    )
    _csv(
        out / "displacement.csv",
        ("participant", "condition", "entry_m", "pass_m", "final_m"),
        [(d.participant, d.condition, *d.values) for d in res.displacement],
    )
    _csv(
        out / "tests.csv",
        ("family", "test", "effect", "statistic", "df1", "df2", "p", "n", "mean_difference", "report", "detail"),
        [
            (fam, t.test, t.effect, t.statistic, t.df1, t.df2, t.p, t.n, t.mean_difference, t.report(), t.detail)
            for fam, t in res.tests
        ],
    )
    rates = [group_rates(res.influence, g) for g in (*GROUPS, "JA")] if res.influence else []
    figures = make_figures(out, res, rates)
    _report(out, res, rates, figures, source, sessions)


def make_figures(out: Path, res: Any, rates: Sequence[Any]) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pipelines.analysis.measures import POINTS, looking_over_time

    made = []

    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110)
        plt.close(fig)
        data = buf.getvalue()
        from pipelines.session.interchange import atomic_write

        atomic_write(out / name, lambda f: f.write(data))
        made.append(name)

    units = [u for u in res.units if len(u.t_ns)]
    if units:
        step = 0.1
        coded = [(u, np.array([c is not None for c in u.code], bool)) for u in units]
        coded = [(u, m) for u, m in coded if m.any()]
        end = max(float(u.t_s[m][-1] - u.t_s[m][0]) for u, m in coded) if coded else 0.0
        grid = np.arange(0.0, end + step, step)
        img = np.full((len(coded), len(grid)), 0.6)  # grey: no longer (or not yet) in the interaction
        for i, (u, m) in enumerate(coded):
            rel = u.t_s[m] - u.t_s[m][0]
            codes = u.code[m]
            idx = np.clip(np.searchsorted(rel, grid, side="right") - 1, 0, len(rel) - 1)
            inside = grid <= rel[-1] + 1e-9
            img[i, inside] = np.array([1.0 if codes[j] == "robot" else 0.0 for j in idx[inside]])
        fig, ax = plt.subplots(figsize=(8, 0.3 * len(coded) + 1.2))
        ax.imshow(
            img, aspect="auto", cmap="gray", vmin=0, vmax=1, interpolation="nearest", extent=(0, end, len(coded), 0)
        )
        ax.set_yticks(np.arange(len(coded)) + 0.5, [u.participant for u, _ in coded], fontsize=7)
        ax.set_xlabel("time since the start of the interaction (s)")
        save(fig, "fig5_5_looking.png")
        g, n_look, n_in = looking_over_time([(u.t_s, u.code) for u, _ in coded], step_s=0.5)
        fig, ax = plt.subplots(figsize=(8, 3))
        ax.step(g, n_in, where="post", color="0.5", label="still interacting")
        ax.step(g, n_look, where="post", color="k", label="Looking at the robot")
        ax.set_xlabel("time since the start of the interaction (s)")
        ax.set_ylabel("participants")
        ax.legend()
        save(fig, "fig5_6_looking_over_time.png")
    stage_rows = [r for r in res.measures if r.stage not in ("pre", "cue-issuing", "post")]
    if stage_rows:
        stages = list(dict.fromkeys(r.stage for r in stage_rows))
        panels = [("%t(OBvs!OB)",), ("%t(JAvsTotal)", "%t(!JAvsTotal)"), ("%t(CHvsTotal)", "%t(!CHvsTotal)")]
        fig, axes = plt.subplots(1, 3, figsize=(12, 3.4), sharey=True)
        for ax, names in zip(axes, panels, strict=True):
            for cond in sorted({r.condition for r in stage_rows}):
                for name in names:
                    y = [
                        np.mean(
                            [r.value for r in stage_rows if r.stage == s and r.measure == name and r.condition == cond]
                            or [np.nan]
                        )
                        for s in stages
                    ]
                    ax.plot(stages, y, marker="o", label=f"{name} {cond}")
            ax.set_ylim(0, 100)
            ax.set_ylabel("% of time")
            ax.legend(fontsize=7)
        save(fig, "fig4_measures.png")
    if rates:
        shown = [r for r in rates if r.group != "JA" and r.n]
        fig, ax = plt.subplots(figsize=(6, 3.4))
        x = np.arange(len(shown))
        ax.bar(x - 0.2, [r.positive_pct for r in shown], 0.4, label="Positive (of Choice 1 = !JA)", color="0.3")
        ax.bar(x + 0.2, [r.reverse_pct for r in shown], 0.4, label="Reverse (of Choice 1 = JA)", color="0.7")
        ax.set_xticks(x, [f"{r.group}\n(n={r.n})" for r in shown])
        ax.set_ylabel("% of participants")
        ax.legend(fontsize=8)
        save(fig, "fig6_4_influence.png")
    if res.displacement:
        fig, ax = plt.subplots(figsize=(6, 3.4))
        for cond in sorted({d.condition for d in res.displacement}):
            v = np.array([d.values for d in res.displacement if d.condition == cond])
            ax.errorbar(
                POINTS,
                v.mean(axis=0),
                yerr=v.std(axis=0, ddof=1) if len(v) > 1 else None,
                marker="o",
                capsize=3,
                label=cond,
            )
        ax.set_ylabel("lateral displacement (m)")
        ax.legend()
        save(fig, "fig7_4_displacement.png")
    return made


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    h = "".join(f"<th>{html.escape(c)}</th>" for c in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(_fmt(c))}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><tr>{h}</tr>{body}</table>"


def _report(
    out: Path, res: Any, rates: Sequence[Any], figures: Sequence[str], source: str, sessions: Sequence[str]
) -> None:
    from pipelines.analysis.measures import summarize_looks
    from pipelines.session.interchange import atomic_write

    parts = [
        "<!doctype html><html><head><meta charset='utf-8'><title>gazewoz analysis</title><style>"
        "body{font-family:sans-serif;max-width:1100px;margin:2em auto}table{border-collapse:collapse;font-size:13px}"
        "td,th{border:1px solid #bbb;padding:2px 6px}img{max-width:100%}</style></head><body>",
        "<h1>gazewoz analysis</h1>",
        f"<p>{len(sessions)} sessions ({html.escape(', '.join(sessions))}); gaze from <b>{html.escape(source)}</b>; "
        f"{len(res.units)} participants. Definitions: docs/analysis.md.</p>",
    ]
    if res.looks:
        s = summarize_looks(res.looks)
        parts.append("<h2>Looks at the robot (§5.1)</h2>")
        parts.append(
            _table(
                ("participants", "looks x̄", "looks σ", "look length x̄ (s)", "σ (s)", "% Looking x̄", "σ"),
                [
                    (
                        s.n_participants,
                        s.looks_mean,
                        s.looks_sd,
                        s.length_mean_s,
                        s.length_sd_s,
                        s.percent_mean,
                        s.percent_sd,
                    )
                ],
            )
        )
    if rates:
        parts.append("<h2>Influence (§6.2)</h2>")
        parts.append(
            _table(
                (
                    "group",
                    "n",
                    "Positive",
                    "Reverse",
                    "Ignore",
                    "Reinforce",
                    "Choice 1 = JA %",
                    "Positive %",
                    "Reverse %",
                ),
                [
                    (
                        r.group,
                        r.n,
                        *(r.counts[o] for o in ("Positive", "Reverse", "Ignore", "Reinforce")),
                        r.first_ja_pct,
                        r.positive_pct,
                        r.reverse_pct,
                    )
                    for r in rates
                ],
            )
        )
    if res.tests:
        parts.append("<h2>Statistics</h2>")
        parts.append(
            _table(
                ("family", "effect", "result", "n", "mean difference"),
                [(f, t.effect, t.report(), t.n, t.mean_difference) for f, t in res.tests],
            )
        )
    for name in figures:
        data = base64.b64encode((out / name).read_bytes()).decode("ascii")
        parts.append(f"<h3>{html.escape(FIGURES[name])}</h3><img alt='{name}' src='data:image/png;base64,{data}'>")
    parts.append("</body></html>")
    text = "\n".join(parts).encode("utf-8")
    atomic_write(out / "report.html", lambda f: f.write(text))
