"""The coding page's timeline: the strip's pixels (codes, the cursor line, disagreement ticks, the
marked range, P(Looking)), its window around the cursor, and the edits it offers: moving the edge of
a run of one code and coding a marked range, each one edit that undo takes back exactly."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import viser
from hypothesis import given, settings
from hypothesis import strategies as st

from coding.edges import run_at, with_edges
from coding.page_text import codes_markdown
from coding.timeline_view import (
    CURSOR,
    DIFFERS,
    GAP,
    ROW_H,
    SELECTION,
    UNCODED_RGB,
    Layout,
    Row,
    add_timeline,
    draw,
    rows_of,
    window,
)
from coding.workstation import Workstation
from pipelines.annotation.codes import UNCODED, Track, load_scheme, prefill_codes
from pipelines.session import Session
from pipelines.session.sidecar import load_codes
from pipelines.session.timeline import open_timeline

from .coding_helpers import coding_session

SCHEME = load_scheme()
GAZE = SCHEME.group("gaze").names
RED, GREEN = (200, 0, 0), (0, 200, 0)


@pytest.fixture
def session(tmp_path: Path) -> Path:
    return coding_session(tmp_path / "p03.mcap")


def _row_y(k: int) -> int:
    """A pixel row inside the strip's row ``k``."""
    return GAP + k * (ROW_H + GAP) + ROW_H // 2


def test_known_tracks_give_known_colours_at_known_columns() -> None:
    # 11 frames over 101 columns from x = 20: frame f at column 20 + 10 f
    lay = Layout(0, 10, 20 + 101 + 9, 20, 9)
    codes = np.array([0, 0, 0, 1, 1, 1, -1, -1, 1, 0, 0])
    differs = np.zeros(11, bool)
    differs[7] = True
    img = draw([Row("me", codes, (RED, GREEN)), Row("differs", marks=differs)], lay, cursor=8)
    assert img.shape == (2 * (ROW_H + GAP) + GAP, 130, 3)
    assert [lay.column(f) for f in (0, 3, 10)] == [20, 50, 120]
    y = _row_y(0)
    assert tuple(img[y, 20]) == RED and tuple(img[y, 40]) == RED  # frames 0-2
    assert tuple(img[y, 50]) == GREEN and tuple(img[y, 70]) == GREEN  # frames 3-5
    assert tuple(img[y, 80]) == UNCODED_RGB and tuple(img[y, 90]) == UNCODED_RGB  # frames 6-7 uncoded
    assert tuple(img[y, 120]) == RED
    # the cursor (frame 8, column 100) is a black line over every row, 2 px wide
    assert all(tuple(img[_row_y(k), x]) == CURSOR for k in (0, 1) for x in (99, 100))
    assert tuple(img[y, 102]) == GREEN
    # the red tick: frame 7's columns (85..95, those nearer 7 than 6 or 8) and no others
    ticks = np.flatnonzero((img[_row_y(1), 20:121] == DIFFERS).all(axis=1)) + 20
    assert ticks.min() >= 85 and ticks.max() <= 95 and 90 in ticks
    assert tuple(img[y, 5]) != RED  # the label column holds no frames


def test_a_marked_frame_is_never_lost_between_columns_of_a_long_session() -> None:
    lay = Layout(0, 99_999, 500, 100, 0)  # 100,000 frames over 400 columns
    marks = np.zeros(100_000, bool)
    marks[12_345] = True  # one frame, not the one any column samples
    img = draw([Row("differs", marks=marks)], lay, cursor=-1)
    ticks = np.flatnonzero((img[_row_y(0)] == DIFFERS).all(axis=1))
    assert list(ticks) == [lay.column(12_345)]


def test_the_marked_range_is_tinted_and_p_looking_is_a_curve() -> None:
    lay = Layout(0, 10, 121, 20, 0)
    codes = np.zeros(11, int)
    p = np.array([0.0, 0.0, 1.0, 1.0, 0.5, np.nan, 0.0, 0.0, 0.0, 0.0, 0.0])
    img = draw([Row("me", codes, (RED,)), Row("P", curve=p)], lay, cursor=-1, selection=(6, 8))
    y = _row_y(0)
    assert tuple(img[y, 30]) == RED
    tinted = tuple(int(0.6 * a + 0.4 * b) for a, b in zip(RED, SELECTION, strict=True))
    assert tuple(img[y, 80]) == tinted and tuple(img[y, 100]) == tinted and tuple(img[y, 111]) == RED
    top, bottom = GAP + ROW_H + GAP, GAP + 2 * (ROW_H + GAP) - GAP - 1
    column = img[top : bottom + 1]
    filled = (column != UNCODED_RGB).any(axis=2).sum(axis=0)  # filled pixels per column (with the 0.5 dots)
    assert filled[lay.column(2)] == ROW_H  # P = 1: full
    assert filled[lay.column(5)] <= 1  # no estimate: empty but for the dotted line
    assert ROW_H // 2 - 1 <= filled[lay.column(4)] <= ROW_H // 2 + 2


@settings(max_examples=200, deadline=None)
@given(
    n=st.integers(2, 5000),
    span=st.one_of(st.none(), st.floats(0.1, 200.0)),
    moves=st.lists(st.integers(-400, 400), min_size=1, max_size=20),
)
def test_the_window_holds_the_cursor_and_moves_only_near_its_edge(n: int, span: float | None, moves: list[int]) -> None:
    cursor, shown = 0, None
    for m in moves:
        cursor = int(np.clip(cursor + m, 0, n - 1))
        got = window(n, 30.0, span, cursor, shown)
        size = n if span is None else max(2, min(n, round(span * 30.0)))
        assert got[1] - got[0] + 1 == size and 0 <= got[0] <= cursor <= got[1] <= n - 1
        if shown is not None and got != shown:  # it moved: the cursor was near an edge or outside
            margin = int(0.1 * size)
            assert not (shown[0] + margin <= cursor <= shown[1] - margin)
        shown = got


def test_rows_for_this_coder_the_others_and_the_prefill_none_of_them_blind(session: Path) -> None:
    a = Workstation(session, "ann", SCHEME)
    a.hotkey("a")
    a.step(20)
    a.close()
    with Session.open(session) as s:
        t = open_timeline(s).t_ns
    p = np.linspace(0.0, 1.0, len(t))
    pf = prefill_codes(SCHEME, t, t, p, ["other"] * len(t), np.zeros(len(t)))
    b = Workstation(session, "bob", SCHEME, prefill=pf)
    b.hotkey("s")
    b.step(5)
    rows, legend = rows_of(b)
    labels = [r.label for r in rows]
    assert labels == [
        *(f"bob {g}" for g in ("gaze", "point", "pickup")),
        "differs",
        *(f"ann {g}" for g in ("gaze", "point", "pickup")),
        "prefill",
        "P(Looking)",
    ]
    assert list(rows[3].marks[:7]) == [True] * 6 + [False]  # type: ignore[index]
    curve = rows[-1].curve
    assert curve is not None and np.allclose(curve, p)  # P(Looking), whichever code is proposed
    assert [g for g, _ in legend] == ["gaze", "point", "pickup"] and [c for c, _ in legend[0][1]] == list(GAZE)
    i = b.info()
    assert i.others_coded == (("ann", "left_object"),)
    assert "differs from ann (left_object)" in codes_markdown(i)
    b.close()
    blind = Workstation(session, "cy", SCHEME, blind=True)
    assert [r.label for r in rows_of(blind)[0]] == [f"cy {g}" for g in ("gaze", "point", "pickup")]
    blind.close()


def test_the_strip_and_seek_slider_follow_the_cursor_and_are_sent_only_when_changed(tmp_path: Path) -> None:
    session = coding_session(tmp_path / "long.mcap", n_frames=600)  # 20 s at 30 Hz
    ws = Workstation(session, "ann", SCHEME)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        view = add_timeline(server.gui, ws, 900, lambda f, skip=None: f, lambda edit: None)
        view.span = "5 s"
        view.redraw(ws)
        assert (view.slider.min, view.slider.max, view.slider.value) == (1, 150, 1)
        sent = view.sent
        view.redraw(ws)
        assert view.sent == sent  # nothing changed: nothing sent
        ws.goto(100)
        view.redraw(ws)
        assert view.sent == sent + 1 and view.slider.value == 101 and view.slider.max == 150
        ws.goto(400)  # out of the window: a new one around the cursor
        view.redraw(ws)
        assert (view.slider.min, view.slider.max, view.slider.value) == (326, 475, 401)
        before = view.last
        ws.hotkey("s")
        view.redraw(ws)
        assert view.last is not None and before is not None and not np.array_equal(view.last, before)
    finally:
        server.stop()
        ws.close()


def test_moving_a_boundary_extends_or_shrinks_the_run_and_undo_takes_it_back(session: Path) -> None:
    ws = Workstation(session, "ann", SCHEME)
    ws.hotkey("s")
    ws.step(4)  # robot on frames 0-3 (and 4, typed over next)
    ws.hotkey("a")
    ws.step(3)  # left object on 4-7
    assert ws.tracks["gaze"].code[:10].tolist() == [1] * 4 + [0] * 4 + [-1] * 2
    ws.goto(3)  # the robot run's last frame
    before = load_codes(ws.sidecar).tracks["gaze"]
    edit = ws.move_boundary(1)  # extends robot: frame 4 too
    assert edit is not None and edit.line() == "moved the gaze boundary right, frame 5"
    assert ws.tracks["gaze"].code[:10].tolist() == [1] * 5 + [0] * 3 + [-1] * 2 and ws.cursor == 4
    ws.move_boundary(1)  # on again: the edge follows the cursor
    assert ws.tracks["gaze"].code[:10].tolist() == [1] * 6 + [0] * 2 + [-1] * 2 and ws.cursor == 5
    ws.goto(6)  # left object's first frame: ← extends it back
    ws.move_boundary(-1)
    assert ws.tracks["gaze"].code[:10].tolist() == [1] * 5 + [0] * 3 + [-1] * 2 and ws.cursor == 5
    ws.goto(7)  # left object's last frame: ← shrinks it, the frame takes what follows (nothing)
    ws.move_boundary(-1)
    assert ws.tracks["gaze"].code[:10].tolist() == [1] * 5 + [0] * 2 + [-1] * 3 and ws.cursor == 6
    assert ws.tracks["gaze"].source[:10].tolist() == [0] * 10
    ws.goto(2)  # inside a run: no edge to move
    with pytest.raises(ValueError, match="no run of a code starts or ends at frame 3"):
        ws.move_boundary(1)
    for _ in range(4):
        ws.undo()
    after = load_codes(ws.sidecar).tracks["gaze"]
    assert after.code.tolist() == before.code.tolist() and after.source.tolist() == before.source.tolist()
    assert ws.cursor == 4  # on the first undone edit's frame
    ws.close()


def test_a_code_typed_on_a_marked_range_codes_it_all_as_one_edit(session: Path) -> None:
    ws = Workstation(session, "ann", SCHEME)
    ws.hotkey("s")  # frame 0 robot
    ws.goto(20)
    ws.toggle_mark()
    ws.goto(10)
    edit = ws.label("gaze", "right_object")  # frames 10-20, the mark to the cursor
    assert edit is not None and edit.line() == "coded gaze right_object, frames 11–21"
    assert ws.mark is None
    names = load_codes(ws.sidecar).names("gaze")
    assert names[0] == "robot" and all(n is None for n in names[1:10])
    assert list(names[10:21]) == ["right_object"] * 11 and names[21] is None
    assert ws.tracks["point"].code[10:21].tolist() == [-1] * 11  # only the group typed
    ws.hotkey("x")  # no mark now: the cursor's frame alone
    assert ws.tracks["point"].code[9:12].tolist() == [-1, 1, -1]
    ws.undo()
    ws.undo()
    assert list(load_codes(ws.sidecar).names("gaze")[1:]) == [None] * 89 and ws.cursor == 10
    ws.toggle_mark()
    with pytest.raises(ValueError, match="coded once per session"):
        ws.code_range("gender", "female")
    ws.label("gender", "female")  # a session code ignores the mark
    assert ws.session_codes == {"gender": "female"} and ws.mark == 10
    ws.close()


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.integers(-1, 2), min_size=1, max_size=40),
    st.data(),
)
def test_moving_a_runs_edges_gives_it_the_frames_between_and_its_neighbours_the_rest(
    codes: list[int], data: st.DataObject
) -> None:
    code = np.array(codes, np.int16)
    n = len(code)
    at = data.draw(st.integers(0, n - 1))
    f0, l0 = run_at(code, at)
    assert (code[f0 : l0 + 1] == code[at]).all()  # one code (or uncoded) throughout, and no longer
    assert f0 == 0 or code[f0 - 1] != code[at]
    assert l0 == n - 1 or code[l0 + 1] != code[at]
    first, last = sorted(data.draw(st.lists(st.integers(0, n - 1), min_size=2, max_size=2)))
    moved = with_edges(Track(code, np.full(n, 2, np.int8)), (f0, l0), first, last, 0)
    left = code[f0 - 1] if f0 > 0 else UNCODED
    right = code[l0 + 1] if l0 + 1 < n else UNCODED
    for f in range(n):
        given_up = f0 <= f <= l0 and not first <= f <= last
        want = code[at] if first <= f <= last else (left if f < first else right) if given_up else code[f]
        assert moved.code[f] == want, f
    assert (moved.source == np.where(moved.code != code, 0, 2)).all()  # changed frames only: manual


def test_dragging_an_edge_is_one_edit_from_where_the_drag_began(session: Path) -> None:
    ws = Workstation(session, "ann", SCHEME)
    ws.hotkey("s")
    ws.step(4)  # robot 0-3 (4 typed over next)
    ws.hotkey("a")
    ws.step(3)  # left object 4-7
    ws.goto(2)
    assert ws.run_at("gaze") == (0, 3)
    before = ws.tracks["gaze"].code.copy()
    n_edits = len(ws.history.edits)
    for last in (4, 5, 6, 2):  # the right handle dragged on, then back inside the run
        edit = ws.drag_edges("gaze", 0, last)
    assert edit is not None and edit.line() == "moved the gaze edges, frame 4"
    assert ws.tracks["gaze"].code[:10].tolist() == [1] * 3 + [0] * 5 + [-1] * 2  # frame 3 given to the left object
    assert len(ws.history.edits) == n_edits + 1 and ws.cursor == 2
    assert load_codes(ws.sidecar).tracks["gaze"].code[:10].tolist() == [1] * 3 + [0] * 5 + [-1] * 2
    ws.drag_edges("gaze", 0, 3)  # dragged back to where it began: nothing changed, nothing to undo
    assert ws.tracks["gaze"].code.tolist() == before.tolist() and len(ws.history.edits) == n_edits
    ws.drag_edges("gaze", 0, 8)
    ws.undo()  # an edit between: the next call is a drag of its own
    ws.drag_edges("gaze", 0, 5)
    assert len(ws.history.edits) == n_edits + 1
    ws.undo()
    assert ws.tracks["gaze"].code.tolist() == before.tolist()
    ws.goto(6)
    ws.drag_edges("gaze", 1, 7)  # the left object's run takes frames 1-3 from the robot
    assert ws.tracks["gaze"].code[:10].tolist() == [1] + [0] * 7 + [-1] * 2
    with pytest.raises(ValueError, match="coded once per session"):
        ws.drag_edges("gender", 0, 3)
    ws.close()


def test_the_edge_handles_stand_at_the_run_at_the_cursor_and_a_drag_moves_that_edge(tmp_path: Path) -> None:
    session = coding_session(tmp_path / "long.mcap", n_frames=600)
    ws = Workstation(session, "ann", SCHEME)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    done: list[object] = []
    try:
        view = add_timeline(server.gui, ws, 900, lambda f, skip=None: f, done.append)
        view.span = "5 s"  # frames 0-149
        ws.hotkey("s")
        ws.step(10)  # robot 0-10 (carried onto the frames stepped to)
        ws.goto(5)
        view.redraw(ws)
        gaze, point = view.edges["gaze"], view.edges["point"]
        assert (gaze.min, gaze.max, tuple(gaze.value)) == (0, 150, (0, 11))
        assert tuple(point.value) == (0, 150)  # uncoded throughout: the run reaches past the window's end
        view.drag(ws, "gaze", (0, 14))  # the right handle: robot to frame 13
        assert ws.tracks["gaze"].code[:16].tolist() == [1] * 14 + [-1] * 2
        ws.hotkey("x")  # point: none at frame 5 alone
        view.redraw(ws)
        assert tuple(point.value) == (5, 6)
        view.drag(ws, "point", (5, 9))  # its right edge on to frame 8
        assert ws.tracks["point"].code[:10].tolist() == [-1] * 5 + [1] * 4 + [-1]
        view.redraw(ws)
        assert tuple(gaze.value) == (0, 14) and tuple(point.value) == (5, 9) and ws.cursor == 5
        assert [e.what for e in ws.history.edits[-3:]] == [
            "moved the gaze edges",
            "coded point none",
            "moved the point edges",
        ]
    finally:
        server.stop()
        ws.close()
