"""Gaze measures (§4.2), looks (§5.1), influence (§6.2) on hand-made code sequences, values by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipelines.analysis import influence, measures
from pipelines.analysis.measures import GazeRecord, fixations, frame_durations, gaze_measures, look_stats

LO, RO, RB, OT = "left_object", "right_object", "robot", "other"


def _rec(codes: list[str | None], stages: list[str], ja: str | None = LO, ch: str | None = RO) -> GazeRecord:
    t = np.arange(len(codes)) * 0.1  # 10 Hz: every frame lasts 0.1 s
    return GazeRecord("P1", "JA", t, np.array(codes, dtype=object), np.array(stages, dtype=object), ja, ch)


def _table(rows: list[measures.MeasureRow]) -> dict[tuple[str, str], float]:
    return {(r.stage, r.measure): r.value for r in rows}


def test_frame_durations_follow_the_next_frame() -> None:
    d = frame_durations(np.array([0.0, 0.5, 0.6, 1.6]))
    assert d.tolist() == pytest.approx([0.5, 0.1, 1.0, 0.5])  # last: the median interval


def test_measures_by_hand() -> None:
    codes = [LO, LO, LO, RO, RO, RB, RB, RB, LO, LO]
    stages = ["IS"] * 5 + ["GL"] * 5
    got = _table(gaze_measures(_rec(codes, stages)))
    # IS: 0.3 s at LO (= JA, !CH), 0.2 s at RO (= CH, !JA), of 0.5 s; one saccade (to RO at frame 3).
    expect_is = {
        "%t(OBvs!OB)": 100.0,
        "%t(JAvsTotal)": 60.0,
        "%t(!JAvsTotal)": 40.0,
        "%t(CHvsTotal)": 40.0,
        "%t(!CHvsTotal)": 60.0,
        "%t(CHvs!CH)": 40.0,
        "%s(OBvs!OB)": 100.0,
        "%s(JAvsTotal)": 0.0,
        "%s(!JAvsTotal)": 100.0,
        "%s(CHvsTotal)": 100.0,
        "%s(!CHvsTotal)": 0.0,
        "%s(CHvs!CH)": 100.0,
    }
    for m, v in expect_is.items():
        assert got[("IS", m)] == pytest.approx(v), m
    # GL: 0.3 s robot, 0.2 s LO; saccades to the robot (frame 5) and to LO (frame 8).
    expect_gl = {
        "%t(OBvs!OB)": 40.0,
        "%t(JAvsTotal)": 40.0,
        "%t(!JAvsTotal)": 0.0,
        "%t(CHvsTotal)": 0.0,
        "%t(!CHvsTotal)": 40.0,
        "%t(CHvs!CH)": 0.0,
        "%s(OBvs!OB)": 50.0,
        "%s(JAvsTotal)": 50.0,
        "%s(!JAvsTotal)": 0.0,
        "%s(CHvsTotal)": 0.0,
        "%s(CHvs!CH)": 0.0,
    }
    for m, v in expect_gl.items():
        assert got[("GL", m)] == pytest.approx(v), m
    # Groups of §4.3.7: pre = IS (+IW, absent), cue-issuing = GL (+PG, absent); no AC, so no post.
    assert got[("pre", "%t(JAvsTotal)")] == pytest.approx(60.0)
    assert got[("cue-issuing", "%s(OBvs!OB)")] == pytest.approx(50.0)
    assert not any(s == "post" for s, _ in got)


def test_stage_groups_pool_frames() -> None:
    codes = [LO, LO, RB, RB, RO, RO, RO, RO]
    stages = ["IS", "IS", "IW", "IW", "AC", "AC", "AC", "AC"]
    got = _table(gaze_measures(_rec(codes, stages)))
    assert got[("pre", "%t(OBvs!OB)")] == pytest.approx(50.0)  # 0.2 of 0.4 s
    assert got[("post", "%t(CHvsTotal)")] == pytest.approx(100.0)
    assert ("cue-issuing", "%t(OBvs!OB)") not in got


def test_undefined_measures_give_no_row_and_no_ja_object_no_ja_measures() -> None:
    got = _table(gaze_measures(_rec([RB, RB, RB, RB], ["IS"] * 4, ja=None)))
    assert got[("IS", "%t(OBvs!OB)")] == 0.0
    assert ("IS", "%s(OBvs!OB)") not in got  # no saccade at all
    assert ("IS", "%t(CHvs!CH)") not in got  # no time at either object
    assert not any("JA" in m for _, m in got)


def test_uncoded_frames_count_nowhere() -> None:
    got = _table(gaze_measures(_rec([LO, None, None, RB], ["IS"] * 4)))
    assert got[("IS", "%t(OBvs!OB)")] == pytest.approx(50.0)


def test_minimum_dwell_drops_glances_and_merges_neighbours() -> None:
    t = np.arange(10) * 0.1
    f = fixations(np.array([LO, LO, LO, RO, RB, RB, RB, LO, LO, LO], dtype=object), t, min_dwell_s=0.25)
    assert [(x.code, x.first, x.last) for x in f] == [(LO, 0, 2), (RB, 4, 6), (LO, 7, 9)]
    f = fixations(np.array([LO, LO, LO, RO, LO, LO, LO], dtype=object), t[:7], min_dwell_s=0.25)
    assert [(x.code, x.first, x.last) for x in f] == [(LO, 0, 6)]
    assert f[0].length_s == pytest.approx(0.7)
    f = fixations(np.array([LO, LO, None, None, LO, LO], dtype=object), t[:6], min_dwell_s=0.1)
    assert len(f) == 1
    # a saccade count that does depend on the rule: with 0.05 s the glance at RO is one more saccade
    codes = [LO, LO, LO, RO, LO, LO, LO]
    rec = _rec(codes, ["IS"] * 7)
    assert _table(gaze_measures(rec, min_dwell_s=0.25)).get(("IS", "%s(OBvs!OB)")) is None
    assert _table(gaze_measures(rec, min_dwell_s=0.05))[("IS", "%s(CHvsTotal)")] == pytest.approx(50.0)


def test_look_stats_by_hand() -> None:
    codes = np.array([RB, RB, OT, RB, OT, OT, RB, RB, RB, None], dtype=object)
    s = look_stats("P", "default", codes, np.arange(10) * 0.1, min_dwell_s=0.15)
    assert s.n_looks == 2  # the one-frame look (0.1 s) is below the minimum dwell
    assert s.look_lengths_s == pytest.approx((0.2, 0.3))
    assert s.looking_s == pytest.approx(0.6) and s.coded_s == pytest.approx(0.9)
    assert s.percent_looking == pytest.approx(100 * 0.6 / 0.9)
    summary = measures.summarize_looks([s, look_stats("Q", "default", np.array([RB] * 5 + [OT] * 5), np.arange(10))])
    assert summary.looks_mean == pytest.approx(1.5) and summary.looks_sd == pytest.approx(math.sqrt(0.5))
    assert summary.length_mean_s == pytest.approx((0.2 + 0.3 + 5.0) / 3)
    assert summary.percent_mean == pytest.approx((100 * 0.6 / 0.9 + 50) / 2)


def test_looking_over_time() -> None:
    a = (np.arange(4) * 1.0, np.array([RB, RB, OT, OT], dtype=object))
    b = (np.arange(2) * 1.0 + 100, np.array([OT, RB], dtype=object))  # aligned at its own start
    grid, n_look, n_in = measures.looking_over_time([a, b], step_s=1.0)
    assert grid.tolist() == [0, 1, 2, 3]
    assert n_in.tolist() == [2, 2, 1, 1]
    assert n_look.tolist() == [1, 2, 0, 0]


def test_displacement_is_relative_to_entry() -> None:
    d = measures.Displacement.from_positions("p", "Dynamic", -0.4, 0.3, 0.25)
    assert d.values == pytest.approx((0.0, 0.7, 0.65))


def test_influence_outcomes_groups_and_normalised_rates() -> None:
    assert influence.outcome(RO, LO, LO) == "Positive"
    assert influence.outcome(LO, RO, LO) == "Reverse"
    assert influence.outcome(RO, RO, LO) == "Ignore"
    assert influence.outcome(LO, LO, LO) == "Reinforce"
    rows = []
    # Control: 6 chose JA first (1 reversed), 4 chose !JA first (1 moved to JA)
    for c1, c2 in [(LO, LO)] * 5 + [(LO, RO)] + [(RO, RO)] * 3 + [(RO, LO)]:
        rows.append(influence.influence_row("c", "Control", c1, c2, LO, False, None))
    # JA-L: 4 !JA first (3 Positive), 2 JA first (0 Reverse)
    for c1, c2 in [(RO, LO)] * 3 + [(RO, RO)] + [(LO, LO)] * 2:
        rows.append(influence.influence_row("l", "JA", c1, c2, LO, True, True))
    # JA-!L: 2 !JA first (0 Positive), 5 JA first (4 Reverse)
    for c1, c2 in [(RO, RO)] * 2 + [(LO, RO)] * 4 + [(LO, LO)]:
        rows.append(influence.influence_row("n", "JA", c1, c2, LO, True, False))
    ctl = influence.group_rates(rows, "Control")
    assert (ctl.n, ctl.n_first_ja, ctl.n_first_not_ja) == (10, 6, 4)
    assert ctl.positive_pct == pytest.approx(25.0) and ctl.reverse_pct == pytest.approx(100 / 6)
    assert ctl.first_ja_pct == pytest.approx(60.0)
    ja = influence.group_rates(rows, "JA")
    assert ja.counts == {"Positive": 3, "Reverse": 4, "Ignore": 3, "Reinforce": 3}
    tests = {t.effect: t for t in influence.influence_tests(rows)}
    from scipy.stats import fisher_exact

    t = tests["Positive: JA-L vs Control"]
    assert t.p == pytest.approx(fisher_exact([[3, 1], [1, 3]])[1])
    assert t.mean_difference == pytest.approx(75.0 - 25.0)
    t = tests["Reverse vs Positive: JA-!L"]
    assert t.p == pytest.approx(fisher_exact([[4, 1], [0, 2]])[1])
    with pytest.raises(ValueError, match="Looking"):
        influence.group_of(True, None)
