"""A study's results from its sessions: the tables ``gazewoz analyze`` writes (docs/analysis.md).

``analyze`` turns loaded sessions (``pipelines.analysis.inputs``) into tidy rows:

- ``measures``: §4.2 gaze measures per participant, stage and stage group;
- ``looks``: §5.1 look statistics per participant;
- ``influence``: §6.2 choices, group and outcome per participant with a JA-box choice pair;
- ``displacement``: ch.7 Entry / Pass / Final lateral displacement per passer-by;
- ``tests``: the statistics the thesis reports on them (§4.3.7 RM-ANOVA and planned contrasts
  per measure in the JA condition, §6.2.7 Fisher tests and Likert t-tests, ch.7 mixed ANOVA).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from pipelines.analysis import stats
from pipelines.analysis.influence import GROUPS, InfluenceRow, influence_row, influence_tests
from pipelines.analysis.inputs import WINDOW_S, StudySession, Unit
from pipelines.analysis.measures import (
    GROUP_CONTRAST,
    MIN_DWELL_S,
    STAGE_GROUPS,
    Displacement,
    GazeRecord,
    LookStats,
    MeasureRow,
    gaze_measures,
    look_stats,
)
from pipelines.analysis.stats import TestResult

CONTROL_CONDITIONS = ("C", "Control", "control")
DEFAULT_JA_OBJECT = "left_object"
"""Box 2, on the robot's left: the JA box of §6.2.3, where a Control session has no cue to say."""


@dataclass(frozen=True)
class Results:
    measures: tuple[MeasureRow, ...]
    looks: tuple[LookStats, ...]
    influence: tuple[InfluenceRow, ...]
    displacement: tuple[Displacement, ...]
    tests: tuple[tuple[str, TestResult], ...]
    """(family, result): family is ``measures``, ``influence``, ``survey`` or ``displacement``."""
    units: tuple[Unit, ...]


def gaze_record(u: Unit) -> GazeRecord:
    ja = u.ja_object if u.condition not in CONTROL_CONDITIONS else None
    return GazeRecord(u.participant, u.condition, u.t_s, u.code, u.stage, ja, u.final_choice)


def _influence(u: Unit, window_s: float, ja_default: str) -> InfluenceRow | None:
    c1, c2 = u.choice("choice1"), u.choice("choice2")
    if c1 is None or c2 is None:
        return None
    cue = u.ja_cues[0] if u.ja_cues else None
    ja = u.ja_object or ja_default
    looking = u.looking_at_cue(cue, window_s) if cue is not None else None
    return influence_row(u.participant, u.condition, c1, c2, ja, cue is not None, looking)


def measure_tests(rows: Sequence[MeasureRow], groups: Sequence[str] = tuple(STAGE_GROUPS)) -> list[TestResult]:
    """§4.3.7 per measure, over the participants of the cued conditions with every stage group:
    the RM-ANOVA across (pre, cue-issuing, post), the planned contrast of cue-issuing against pre
    and post, and the contrast of post against cue-issuing. A measure with fewer than 2 such
    participants gives the three tests undefined, saying so (``needs ≥ 2 participants, has 1``)."""
    by: dict[str, dict[str, dict[str, float]]] = {}
    for r in rows:
        if r.condition in CONTROL_CONDITIONS or r.stage not in groups:
            continue
        by.setdefault(r.measure, {}).setdefault(r.participant, {})[r.stage] = r.value
    out = []
    for measure, per in by.items():
        complete = [p for p in sorted(per) if all(g in per[p] for g in groups)]
        x = np.array([[per[p][g] for g in groups] for p in complete]).reshape(len(complete), len(groups))
        out.append(_named(stats.rm_anova(x), f"{measure}: {' / '.join(groups)}"))
        if len(groups) == 3:
            out.append(stats.planned_contrast(x, GROUP_CONTRAST, f"{measure}: {groups[1]} vs {groups[0]}+{groups[2]}"))
            out.append(stats.planned_contrast(x, (0.0, -1.0, 1.0), f"{measure}: {groups[2]} vs {groups[1]}"))
    return out


def _named(r: TestResult, effect: str) -> TestResult:
    return replace(r, effect=effect)


def displacement_tests(rows: Sequence[Displacement]) -> list[TestResult]:
    """Ch.7: mixed ANOVA (condition between, Entry/Pass/Final within), LSD pairwise comparisons of
    the conditions, and Pass and Final against Entry (paired, over all passers-by). Without two
    conditions of two passers-by each, the ANOVA is one undefined row that says what it has."""
    conds = sorted({r.condition for r in rows})
    if not rows:
        return []
    if len(conds) < 2 or any(sum(r.condition == c for r in rows) < 2 for c in conds):
        has = ", ".join(f"{c}: {sum(r.condition == c for r in rows)}" for c in conds)
        why = f"needs ≥ 2 conditions with ≥ 2 passers-by each, has {has}"
        nan = math.nan
        return [TestResult("mixed_anova", "condition x point", nan, nan, nan, nan, len(rows), why_not=why)]
    x = np.array([r.values for r in rows])
    g = [r.condition for r in rows]
    m = stats.mixed_anova(x, g, "condition", "point")
    out = [m.between, m.within, m.interaction, *stats.pairwise_between(x, g, m.ms_between_error)]
    out.append(stats.paired_t(x[:, 0], x[:, 1], "Pass - Entry"))
    out.append(stats.paired_t(x[:, 0], x[:, 2], "Final - Entry"))
    return out


def survey_tests(influence: Sequence[InfluenceRow], answers: Mapping[str, Mapping[str, float]]) -> list[TestResult]:
    """§6.2.7's planned independent t-tests per Likert question: JA, JA-L and JA-!L against
    Control (one-sided, JA higher, as the thesis' p values are) and JA-L against JA-!L."""
    group = {r.participant: r.group for r in influence}
    questions = list(dict.fromkeys(q for a in answers.values() for q in a))
    out = []
    for q in questions:

        def values(gs: Sequence[str], q: str = q) -> list[float]:
            return [float(a[q]) for p, a in answers.items() if group.get(p) in gs and q in a and math.isfinite(a[q])]

        for a, b, alt in (
            (("Control",), ("JA-L", "JA-!L"), "greater"),
            (("Control",), ("JA-L",), "greater"),
            (("Control",), ("JA-!L",), "greater"),
            (("JA-!L",), ("JA-L",), "greater"),
        ):
            name = "JA" if len(b) == 2 else b[0]
            out.append(stats.independent_t(values(a), values(b), f"{q}: {name} vs {a[0]}", alternative=alt))
    return out


def analyze(
    sessions: Sequence[StudySession],
    *,
    min_dwell_s: float = MIN_DWELL_S,
    window_s: float = WINDOW_S,
    ja_object: str = DEFAULT_JA_OBJECT,
    survey: Mapping[str, Mapping[str, float]] | None = None,
) -> Results:
    units = [u for s in sessions for u in s.units]
    names = [u.participant for u in units]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup is not None:
        raise ValueError(f"participant {dup!r} appears twice (two sessions with one participant id?)")
    measures = [r for u in units for r in gaze_measures(gaze_record(u), min_dwell_s)]
    looks = [look_stats(u.participant, u.condition, u.code, u.t_s, min_dwell_s) for u in units]
    influence = [r for u in units if (r := _influence(u, window_s, ja_object)) is not None]
    displacement = [
        Displacement.from_positions(c.participant, c.condition, c.y_m["entry"], c.y_m["pass"], c.y_m["final"])
        for s in sessions
        for c in s.corridor
    ]
    tests: list[tuple[str, TestResult]] = [("measures", t) for t in measure_tests(measures)]
    if influence:  # a comparison without the participants it needs says so (``why_not``)
        tests += [("influence", t) for t in influence_tests(influence)]
    if survey:
        known = {r.participant for r in influence}
        missing = [p for p in survey if p not in known]
        if len(missing) == len(survey):
            raise ValueError(f"no survey participant is a participant with choices (e.g. {missing[0]!r})")
        tests += [("survey", t) for t in survey_tests(influence, survey)]
    tests += [("displacement", t) for t in displacement_tests(displacement)]
    return Results(tuple(measures), tuple(looks), tuple(influence), tuple(displacement), tuple(tests), tuple(units))


__all__ = ["GROUPS", "Results", "analyze", "displacement_tests", "measure_tests", "survey_tests"]
