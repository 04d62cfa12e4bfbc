"""A study's results written out: tidy CSV tables (raw data, 6 significant digits) and one session's
analysis for batch; the HTML report for people is ``pipelines.analysis.report_html``.

The computation is ``pipelines.analysis.tables``; ``gazewoz analyze`` (``coding/analyze_cmd.py``)
reads the inputs with ``pipelines.analysis.inputs`` and this module, draws the figures with
``viewer.figures`` and writes all of it. See docs/analysis.md.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pipelines.errors import UserError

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

    codes = estimate_codes(path, model, None) if source == "estimates" else None
    res = run([load_study_session(path, source, frame_codes=codes)], min_dwell_s=min_dwell_s, window_s=window_s)
    rows = tidy_results(res)
    write_csv(out, TIDY_COLUMNS, rows)
    return len(rows)


def estimate_codes(path: Path, model: Path | None, camera: str | None) -> np.ndarray:
    """Per-frame gaze codes proposed by the Read pipeline (as the coding workstation's prefill)."""
    from pipelines.annotation.codes import UNCODED, load_scheme
    from pipelines.read.prefill import compute_prefill
    from pipelines.session import Session
    from pipelines.session.timeline import open_timeline
    from pipelines.sim.layout import session_layout

    scheme = load_scheme("thesis")
    with Session.open(path) as s:
        tl = open_timeline(s, camera)
        pre = compute_prefill(s, tl, scheme, session_layout(s)[0], model)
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


def _fmt(x: Any) -> str:
    if isinstance(x, float):
        return "" if math.isnan(x) else f"{x:.6g}"
    if x is None:
        return ""
    return str(x)


def write_csv(path: Path, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    from pipelines.session.atomic import atomic_write

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([_fmt(x) for x in r])
    data = buf.getvalue().encode("utf-8")
    atomic_write(path, lambda f: f.write(data))


def write_tables(out: Path, res: Any) -> None:
    """measures.csv, looks.csv, influence.csv, displacement.csv and tests.csv in ``out``."""
    write_csv(
        out / "measures.csv",
        ("participant", "condition", "stage", "measure", "value"),
        [(r.participant, r.condition, r.stage, r.measure, r.value) for r in res.measures],
    )
    write_csv(
        out / "looks.csv",
        ("participant", "condition", "n_looks", "mean_look_s", "looking_s", "interaction_s", "percent_looking"),
        [
            (s.participant, s.condition, s.n_looks, s.mean_look_s, s.looking_s, s.coded_s, s.percent_looking)
            for s in res.looks
        ],
    )
    write_csv(
        out / "influence.csv",
        ("participant", "condition", "group", "choice1", "choice2", "ja_object", "looking_at_cue", "outcome"),
        [
            (r.participant, r.condition, r.group, r.choice1, r.choice2, r.ja_object, r.looking_at_cue, r.outcome)
            for r in res.influence
        ],
    )
    write_csv(
        out / "displacement.csv",
        ("participant", "condition", "entry_m", "pass_m", "final_m"),
        [(d.participant, d.condition, *d.values) for d in res.displacement],
    )
    write_csv(
        out / "tests.csv",
        ("family", "test", "effect", "statistic", "df1", "df2", "p", "n", "mean_difference", "report", "detail"),
        [
            (fam, t.test, t.effect, t.statistic, t.df1, t.df2, t.p, t.n, t.mean_difference, t.report(), t.detail)
            for fam, t in res.tests
        ],
    )


def influence_rates(res: Any) -> list[Any]:
    """Each group's outcome rates (thesis Fig. 6.4), and the JA group's; none without choices."""
    from pipelines.analysis.influence import GROUPS, group_rates

    return [group_rates(res.influence, g) for g in (*GROUPS, "JA")] if res.influence else []
