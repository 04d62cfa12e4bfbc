"""Agreement with a ±N-frame boundary tolerance, and on the JA-window Looking decisions (issue #23)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.annotation.agreement import (
    cohen_kappa,
    differing,
    disagreement,
    percent_agreement,
    tolerate,
    tolerated,
)
from pipelines.annotation.agreement_report import WINDOW_GROUP, agreement_report
from pipelines.annotation.codes import CoderCodes, Track, WindowDecision, load_scheme

SCHEME = load_scheme("thesis")


def _coder(name: str, gaze: list[int] | np.ndarray, windows: tuple[WindowDecision, ...] = ()) -> CoderCodes:
    n = len(gaze)
    tracks = {g.name: Track.empty(n) for g in SCHEME.frame_groups}
    tracks["gaze"] = Track(np.asarray(gaze, np.int16), np.zeros(n, np.int8))
    return CoderCodes(name, SCHEME, n, tracks, windows=windows)


def _row(report, group: str = "gaze", scope: str = "all"):  # type: ignore[no-untyped-def]
    return next(r for r in report.pairwise if r.group == group and r.scope == scope)


labels = st.lists(st.integers(-1, 3), min_size=1, max_size=60)


@st.composite
def two_coders(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray]:
    a = draw(labels)
    b = draw(st.lists(st.integers(-1, 3), min_size=len(a), max_size=len(a)))
    return np.array(a), np.array(b)


@st.composite
def shifted(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, int]:
    """Runs of different codes, and the same runs with every boundary moved by at most k frames."""
    k = draw(st.integers(1, 4))
    n_runs = draw(st.integers(2, 6))
    codes = [draw(st.integers(0, 3))]
    for _ in range(n_runs - 1):
        codes.append(draw(st.integers(0, 3).filter(lambda c, last=codes[-1]: c != last)))
    lengths = [draw(st.integers(2 * k + 1, 3 * k + 4)) for _ in codes]
    a = np.repeat(codes, lengths)
    bounds = np.cumsum(lengths)[:-1]
    moved = bounds + np.array([draw(st.integers(-k, k)) for _ in bounds])
    b = np.repeat(codes, np.diff(np.concatenate([[0], moved, [len(a)]])))
    return a, b, k


@settings(max_examples=150, deadline=None)
@given(two_coders())
def test_tolerance_zero_is_frame_exact(ab: tuple[np.ndarray, np.ndarray]) -> None:
    a, b = ab
    assert not tolerated(a, b, 0).any()
    assert tolerate(a, b, 0).tolist() == b.tolist()
    assert differing([a, b], 0).tolist() == disagreement([a, b]).tolist()
    n = len(a)
    report = agreement_report([_coder("a", a), _coder("b", b)], tolerance=0)
    assert report.to_json() == agreement_report([_coder("a", a), _coder("b", b)]).to_json()
    row = _row(report)
    assert row.percent_agreement == pytest.approx(percent_agreement(a, b), nan_ok=True)
    assert row.kappa == pytest.approx(cohen_kappa(a, b, 4), nan_ok=True)
    assert row.n_frames == int(((a >= 0) & (b >= 0)).sum()) and report.tolerance == 0 and n == report.n_frames


@settings(max_examples=150, deadline=None)
@given(two_coders())
def test_agreement_never_falls_as_the_tolerance_grows(ab: tuple[np.ndarray, np.ndarray]) -> None:
    a, b = ab
    before, frames, open_before = -1.0, None, None
    for n in range(6):
        pa = percent_agreement(a, tolerate(a, b, n))
        if not np.isnan(pa):
            assert pa >= before
            before = pa
        row = _row(agreement_report([_coder("a", a), _coder("b", b)], tolerance=n))
        assert frames is None or row.n_frames == frames  # the same frames count, only more of them agree
        frames = row.n_frames
        still = differing([a, b], n)
        assert open_before is None or not (still & ~open_before).any()
        open_before = still
        # tolerance is symmetric in the coders: the same frames are tolerated whoever is first
        assert tolerated(a, b, n).tolist() == tolerated(b, a, n).tolist()


@settings(max_examples=150, deadline=None)
@given(shifted())
def test_a_pure_boundary_shift_is_full_agreement_from_its_size(abk: tuple[np.ndarray, np.ndarray, int]) -> None:
    a, b, k = abk
    for n in (k, k + 1, k + 3):
        row = _row(agreement_report([_coder("a", a), _coder("b", b)], tolerance=n))
        assert row.percent_agreement == 100.0
        assert row.kappa == pytest.approx(1.0)
        assert not differing([a, b], n).any()


@settings(max_examples=150, deadline=None)
@given(two_coders(), st.integers(0, 8), st.integers(0, 60))
def test_tolerated_is_its_definition_frame_by_frame(ab: tuple[np.ndarray, np.ndarray], n: int, cut: int) -> None:
    a, b = ab
    cut = min(cut, len(a))
    lengths = [cut, len(a) - cut]  # two pooled sessions: windows stop at the cut
    expected = []
    for i in range(len(a)):
        lo, hi = (0, cut) if i < cut else (cut, len(a))
        near = range(max(i - n, lo), min(i + n + 1, hi))
        differ = a[i] >= 0 and b[i] >= 0 and a[i] != b[i]
        expected.append(bool(differ and any(b[j] == a[i] for j in near) and any(a[j] == b[i] for j in near)))
    assert tolerated(a, b, n, lengths).tolist() == expected


def test_a_blip_inside_a_run_stays_a_disagreement() -> None:
    a = np.array([1, 1, 1, 1, 1, 2, 2, 2])
    b = np.array([1, 1, 3, 1, 1, 1, 2, 2])  # frame 2: a blip; frame 5: a boundary one frame late
    assert tolerated(a, b, 1).tolist() == [False] * 5 + [True, False, False]
    assert tolerated(a, b, 7)[2] == np.False_  # a never coded 3: no tolerance makes it agree
    assert tolerate(a, b, 1).tolist() == [1, 1, 3, 1, 1, 2, 2, 2]  # counted on the first coder's code
    assert differing([a, b], 1).tolist() == [False, False, True] + [False] * 5


def test_uncoded_frames_are_never_tolerated_into_agreement() -> None:
    a = np.array([0, 0, 1, 1, -1])
    b = np.array([0, -1, 0, 1, 1])
    assert tolerated(a, b, 1).tolist() == [False, False, True, False, False]
    row = _row(agreement_report([_coder("a", a), _coder("b", b)], tolerance=1))
    assert row.n_frames == 3 and row.percent_agreement == 100.0


def test_tolerance_does_not_reach_across_pooled_sessions() -> None:
    s1 = [_coder("a", [0, 0]), _coder("b", [0, 1])]
    s2 = [_coder("a", [1, 1]), _coder("b", [1, 1])]
    report = agreement_report([s1, s2], tolerance=1)
    assert _row(report).percent_agreement == 75.0  # frame 1 would pass with session 2's frame 2 next to it
    one = agreement_report([_coder("a", [0, 0, 1, 1]), _coder("b", [0, 1, 1, 1])], tolerance=1)
    assert _row(one).percent_agreement == 100.0


def test_report_says_which_tolerance_and_multi_rows_stay_frame_exact() -> None:
    a, b, c = [0, 0, 0, 1, 1, 1], [0, 0, 1, 1, 1, 1], [0, 0, 0, 0, 1, 1]
    coders = [_coder("a", a), _coder("b", b), _coder("c", c)]
    exact, loose = agreement_report(coders), agreement_report(coders, tolerance=1)
    assert loose.tolerance == 1 and json.loads(loose.to_json())["tolerance_frames"] == 1
    assert "±1 frames" in loose.to_markdown() and "frame-exact" in exact.to_markdown()
    # a × b and a × c: boundaries one frame apart; b × c: two frames apart, two frames still differ
    assert [r.percent_agreement for r in loose.pairwise if r.group == "gaze"] == pytest.approx([100, 100, 400 / 6])
    assert loose.to_dict()["multi"] == exact.to_dict()["multi"]
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="tolerance"):
            agreement_report(coders, tolerance=bad)  # type: ignore[arg-type]


def _window(cue_t_ns: int, looking: bool, last: int = 5) -> WindowDecision:
    return WindowDecision(cue_t_ns, "ja_left", looking, last - 4, last)


def test_ja_window_decisions_are_a_group_of_cues() -> None:
    gaze = [1] * 30
    ann = (_window(100, True), _window(200, False, 15), _window(300, True, 25), _window(400, False, 28))
    bob = (_window(100, True), _window(200, True, 15), _window(300, True, 25))  # cue 400 not decided
    report = agreement_report([_coder("ann", gaze, ann), _coder("bob", gaze, bob)])
    assert list(report.groups)[-1] == WINDOW_GROUP and report.unit(WINDOW_GROUP) == "cue"
    row = _row(report, WINDOW_GROUP)
    assert row.n_frames == 3 and row.percent_agreement == pytest.approx(200 / 3)
    assert row.confusion == ((0, 1), (0, 2))  # rows ann: !L, L; columns bob
    po, pe = 2 / 3, (1 * 0 + 2 * 3) / 9
    assert row.kappa == pytest.approx((po - pe) / (1 - pe))
    # per stratum: the cue's window's last frame says which stage it is in
    stage = np.array(["A"] * 20 + ["B"] * 10, dtype=object)
    staged = agreement_report([_coder("ann", gaze, ann), _coder("bob", gaze, bob)], {"stage": stage})
    assert _row(staged, WINDOW_GROUP, "stage=A").n_frames == 2 and _row(staged, WINDOW_GROUP, "stage=B").n_frames == 1
    md = report.to_markdown()
    assert "## ja_window (JA-window Looking decisions, one per cue)" in md and "| cues |" in md
    doc = json.loads(report.to_json())
    assert {"name": WINDOW_GROUP, "codes": ["not_looking", "looking"], "unit": "cue"} in doc["groups"]


def test_ja_windows_pool_over_sessions_and_with_three_coders() -> None:
    gaze = [1] * 30
    s1 = [_coder(n, gaze, (_window(100, True),)) for n in ("a", "b", "c")]
    s2 = [_coder(n, gaze, (_window(100, look),)) for n, look in (("a", True), ("b", False), ("c", True))]
    report = agreement_report([s1, s2])
    rows = [r for r in report.pairwise if r.group == WINDOW_GROUP]
    assert [r.n_frames for r in rows] == [2, 2, 2]  # the same cue time in two sessions is two cues
    assert [r.percent_agreement for r in rows] == [50.0, 100.0, 50.0]
    multi = next(r for r in report.multi if r.group == WINDOW_GROUP)
    assert multi.n_frames == 2 and multi.percent_agreement == 50.0


def test_no_window_decisions_no_window_group() -> None:
    report = agreement_report([_coder("a", [0, 1]), _coder("b", [0, 1])])
    assert WINDOW_GROUP not in report.groups
