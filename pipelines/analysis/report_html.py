"""report.html: the analysis as an analyst hands it on (``gazewoz analyze``, docs/analysis.md).

At the top: the sessions, where the gaze came from (a warning when it is the estimator's reads), the
coders whose codes were used and their Cohen's κ. Then the tables rounded for people (``fmt``), the
statistics (tests that could not be run listed with the reason), and the figures embedded, each with
the line that says what it lacks.
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipelines.analysis.coders import CodingSummary, PairAgreement, kappa_text
from pipelines.analysis.fmt import DASH, fmt_pct, fmt_stat

STYLE = (
    "body{font-family:sans-serif;max-width:1100px;margin:2em auto}table{border-collapse:collapse;font-size:13px}"
    "td,th{border:1px solid #bbb;padding:2px 6px}td.n{text-align:right}img{max-width:100%}"
    ".warn{border:2px solid #c60;background:#fff4e5;padding:.6em 1em}.note{color:#555;font-style:italic}"
)
SOURCE_TEXT = {
    "codes": "the coders' codes",
    "truth": "the simulator's ground truth",
    "estimates": "the Read pipeline's estimates",
}
UNITS = {"measures": (1, " pp"), "influence": (1, " pp"), "displacement": (2, " m"), "survey": (2, "")}


@dataclass(frozen=True)
class FigureEntry:
    """One of the report's figures: its PNG in the output folder (``""``: not drawn), caption, and a line
    saying what it cannot show and why (empty when it shows all it is about)."""

    name: str
    caption: str
    note: str = ""


def _cell(x: Any) -> str:
    if isinstance(x, float) and math.isnan(x):
        return f"<td class='n'>{DASH}</td>"
    cls = " class='n'" if isinstance(x, int | float) else ""
    return f"<td{cls}>{html.escape(str(x))}</td>"


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """Cells are shown as given: format numbers before (``fmt``); ints and NaN as they are."""
    h = "".join(f"<th>{html.escape(c)}</th>" for c in header)
    body = "".join("<tr>" + "".join(_cell(c) for c in r) + "</tr>" for r in rows)
    return f"<table><tr>{h}</tr>{body}</table>"


def _p(text: str, cls: str = "") -> str:
    return f"<p class='{cls}'>{text}</p>" if cls else f"<p>{text}</p>"


def estimates_warning(coding: CodingSummary | None) -> str:
    """The warning that heads a report of ``--source estimates``: the estimator's reads, not coded gaze."""
    text = (
        "<b>Gaze from the estimator, not from coders.</b> Every gaze number below is the Read pipeline's "
        "per-frame read of head yaw (P(Looking) ≥ 0.5 → robot, else the landmark nearest the facing "
        "direction), not coded gaze. They can be far from it: on simulated sessions the estimates gave "
        "%t(OBvs!OB) 0–0.4 % where the ground truth gave about 33 %. Use these numbers to check the "
        "estimator, not to report gaze; code the sessions "
        "(<code>gazewoz code</code>) and rerun with <code>--source codes</code>."
    )
    est = coding.estimator if coding is not None else None
    if est is not None:
        text += (
            f" Against the coders' consensus on these sessions ({est.n_frames:,} frames): Cohen's κ "
            f"{kappa_text(est.kappa)} on the gaze code, {kappa_text(est.kappa_looking)} on Looking, "
            f"{fmt_pct(est.percent)} % of frames the same."
        )
    elif coding is not None:
        text += " No session here is coded, so the estimates cannot be compared with coders."
    return f"<div class='warn'>⚠ {text}</div>"


def coders_section(coding: CodingSummary | None, source: str) -> list[str]:
    """Who coded, and their pairwise Cohen's κ (gaze code and Looking), pooled over sessions."""
    if source != "codes" or coding is None:
        return []
    out = ["<h2>Coders</h2>"]
    names = coding.all_coders
    how = "their majority vote per frame (ties: not coded)" if len(names) > 1 else "one coder's codes"
    rows = [(session, ", ".join(cs) or DASH) for session, cs in coding.coders]
    out.append(_p(f"Gaze from {len(names)} coder(s) ({html.escape(', '.join(names))}): {how}."))
    out.append(_table(("session", "coders"), rows))
    if coding.pairs:
        out.append(_p("Cohen's κ between coders over the frames both coded, pooled over the sessions both coded:"))
        out.append(_table(("coders", "sessions", "frames", "κ gaze", "agreement %", "κ Looking"), _pair_rows(coding)))
    else:
        out.append(_p("One coder per session: no agreement between coders to report.", "note"))
    return out


def _pair_rows(coding: CodingSummary) -> list[tuple[Any, ...]]:
    def row(p: PairAgreement) -> tuple[Any, ...]:
        return (
            f"{p.coders[0]} × {p.coders[1]}",
            p.sessions,
            p.n_frames,
            kappa_text(p.kappa),
            fmt_pct(p.percent),
            kappa_text(p.kappa_looking),
        )

    return [row(p) for p in coding.pairs]


def looks_section(looks: Sequence[Any]) -> list[str]:
    """Looks at the robot (thesis §5.1): how many, how long, % Looking, over participants."""
    from pipelines.analysis.measures import summarize_looks

    s = summarize_looks(looks)
    header = ("participants", "looks x̄", "looks σ", "look length x̄ (s)", "σ (s)", "% Looking x̄", "σ (pp)")
    two = [fmt_stat(x) for x in (s.looks_mean, s.looks_sd, s.length_mean_s, s.length_sd_s)]
    pct = [fmt_pct(s.percent_mean), fmt_pct(s.percent_sd)]
    return ["<h2>Looks at the robot (§5.1)</h2>", _table(header, [(s.n_participants, *two, *pct)])]


def influence_section(rates: Sequence[Any]) -> list[str]:
    """Influence (thesis §6.2): each group's outcomes; a rate nobody could have is a dash, explained."""
    header = ("group", "n", "Positive", "Reverse", "Ignore", "Reinforce", "Choice 1 = JA %", "Positive %", "Reverse %")
    rows = [
        (
            r.group,
            r.n,
            *(r.counts[o] for o in ("Positive", "Reverse", "Ignore", "Reinforce")),
            fmt_pct(r.first_ja_pct),
            fmt_pct(r.positive_pct),
            fmt_pct(r.reverse_pct),
        )
        for r in rates
    ]
    note = (
        f"{DASH}: nobody in the group to take the rate of (Positive % is of those whose Choice 1 was !JA, "
        "Reverse % of those whose Choice 1 was JA)."
    )
    return ["<h2>Influence (§6.2)</h2>", _table(header, rows), _p(note, "note")]


def tests_section(tests: Sequence[tuple[str, Any]]) -> list[str]:
    """The statistics run, rounded; below them the tests that could not be run, grouped by the reason."""
    run = [(f, t) for f, t in tests if math.isfinite(t.p)]
    out = ["<h2>Statistics</h2>"]
    if run:
        rows = [(f, t.effect, t.report(), t.n, _difference(f, t.mean_difference)) for f, t in run]
        out.append(_table(("family", "effect", "result", "n", "mean difference"), rows))
    by: dict[str, list[str]] = {}
    for f, t in tests:
        if not math.isfinite(t.p):
            by.setdefault(t.why_not or "undefined", []).append(f"{f}: {t.effect}")
    if by:
        out.append("<h3>Not tested</h3><ul>")
        out += [f"<li>{html.escape(why)}: {html.escape('; '.join(effects))}</li>" for why, effects in by.items()]
        out.append("</ul>")
    return out


def _difference(family: str, x: float) -> str:
    decimals, unit = UNITS.get(family, (2, ""))
    return DASH if math.isnan(x) else fmt_stat(x, decimals, sign=True) + unit


def figures_section(out: Path, figures: Sequence[FigureEntry]) -> list[str]:
    """The drawn figures embedded with their note; those not drawn in one line each, saying why."""
    parts: list[str] = []
    for f in figures:
        if not f.name:
            continue
        data = base64.b64encode((out / f.name).read_bytes()).decode("ascii")
        parts.append(f"<h3>{html.escape(f.caption)}</h3>")
        if f.note:
            parts.append(_p(html.escape(f.note), "note"))
        parts.append(f"<img alt='{f.name}' src='data:image/png;base64,{data}'>")
    missing = [f for f in figures if not f.name]
    if missing:
        parts.append("<h3>Figures not drawn</h3><ul>")
        parts += [f"<li>{html.escape(f.caption)}: {html.escape(f.note)}</li>" for f in missing]
        parts.append("</ul>")
    return parts


def write_report(
    out: Path,
    res: Any,
    rates: Sequence[Any],
    figures: Sequence[FigureEntry],
    source: str,
    sessions: Sequence[str],
    coding: CodingSummary | None = None,
) -> None:
    """report.html in ``out``: the head (sessions, source, coders and κ), the tables and the figures."""
    from pipelines.session.atomic import atomic_write

    parts = [
        f"<!doctype html><html><head><meta charset='utf-8'><title>gazewoz analysis</title><style>{STYLE}</style>"
        "</head><body>",
        "<h1>gazewoz analysis</h1>",
    ]
    if source == "estimates":
        parts.append(estimates_warning(coding))
    parts.append(
        _p(
            f"{len(sessions)} session(s) ({html.escape(', '.join(sessions))}); gaze from "
            f"<b>{html.escape(SOURCE_TEXT.get(source, source))}</b> (<code>--source {html.escape(source)}</code>); "
            f"{len(res.units)} participant(s). Definitions: docs/analysis.md."
        )
    )
    sections: list[tuple[bool, Callable[[], list[str]]]] = [
        (True, lambda: coders_section(coding, source)),
        (bool(res.looks), lambda: looks_section(res.looks)),
        (bool(rates), lambda: influence_section(rates)),
        (bool(res.tests), lambda: tests_section(res.tests)),
        (True, lambda: figures_section(out, figures)),
    ]
    for present, section in sections:
        if present:
            parts += section()
    parts.append("</body></html>")
    text = "\n".join(parts).encode("utf-8")
    atomic_write(out / "report.html", lambda f: f.write(text))
