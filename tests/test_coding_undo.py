"""Undo, redo and clear on the coding workstation: exact round trips (codes and sources), the redo
tail, the history's sidecar across a restart, and a history that does not fit the codes set aside."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from coding import history
from coding.workstation import Workstation
from pipelines.annotation.codes import Track, load_scheme, prefill_codes
from pipelines.session import Session
from pipelines.session.sidecar import find_sidecars, load_codes, save_codes
from pipelines.session.timeline import open_timeline

from .coding_helpers import coding_session

SCHEME = load_scheme()
GAZE = SCHEME.group("gaze").names


@pytest.fixture
def session(tmp_path: Path) -> Path:
    return coding_session(tmp_path / "p03.mcap")


def _state(ws: Workstation) -> tuple[dict[str, tuple[list[int], list[int]]], dict[str, str], list[object]]:
    tracks = {g: (t.code.tolist(), t.source.tolist()) for g, t in ws.tracks.items()}
    return tracks, dict(ws.session_codes), list(ws.windows)


def _other_proposed(session: Path) -> Workstation:
    """A workstation whose prefill proposes "other" at every frame."""
    with Session.open(session) as s:
        t = open_timeline(s).t_ns
    pf = prefill_codes(SCHEME, t, t, np.full(len(t), 0.2), ["other"] * len(t), np.zeros(len(t)))
    return Workstation(session, "pat", SCHEME, prefill=pf)


def test_label_carry_confirm_clear_undo_redo_exactly(session: Path) -> None:
    ws = _other_proposed(session)
    states = [_state(ws)]
    ws.step(1)  # leaves frame 0 uncoded: its proposal is confirmed
    states.append(_state(ws))
    ws.hotkey("s")  # robot where other is proposed: prefill_changed
    states.append(_state(ws))
    ws.step(4)  # robot carried onto frames 2-5 (manual)
    states.append(_state(ws))
    ws.goto(4)
    ws.toggle_mark()
    ws.goto(1)
    ws.clear()  # frames 1-4 (from the cursor back to the mark), every group
    states.append(_state(ws))
    gaze = ws.tracks["gaze"]
    assert gaze.code[:7].tolist() == [3, -1, -1, -1, -1, 1, -1] and gaze.source[:6].tolist() == [1, 0, 0, 0, 0, 0]
    assert ws.mark is None
    lines = []
    for k in range(len(states) - 1, 0, -1):
        lines.append(ws.undo().line())  # type: ignore[union-attr]
        assert _state(ws) == states[k - 1]
        assert _state(ws)[0] == {
            g: (t.code.tolist(), t.source.tolist()) for g, t in load_codes(ws.sidecar).tracks.items()
        }
    assert lines == [
        "cleared, frames 2–5",
        "carried the codes on, frames 3–6",
        "coded gaze robot, frame 2",
        "confirmed the proposal, frame 1",
    ]
    assert ws.cursor == 0 and ws.undo() is None
    for k in range(1, len(states)):
        assert ws.redo() is not None and _state(ws) == states[k]
    assert ws.redo() is None and ws.cursor == 1  # the cleared range's first frame
    assert ws.tracks["gaze"].source[1] == 0  # cleared frames keep no source
    ws.undo()
    assert ws.tracks["gaze"].source[1] == 2  # prefill_changed, as it was
    ws.goto(50)
    ws.hotkey("a")  # a new edit after an undo: the undone clear can no longer be redone
    assert ws.redo() is None and ws.undo().what == "coded gaze left_object"  # type: ignore[union-attr]
    ws.close()


def test_holding_a_code_through_a_run_of_steps_is_one_edit(session: Path) -> None:
    ws = Workstation(session, "ana", SCHEME)
    ws.hotkey("s")
    for _ in range(5):
        ws.step(1)  # → pressed five times, then +10: one run
    ws.step(10)
    ws.goto(20)
    ws.hotkey("a")
    ws.step(3)  # after another edit: a run of its own
    ws.close()
    ws = Workstation(session, "ana", SCHEME)
    lines = [ws.undo().line() for _ in range(4)]  # type: ignore[union-attr]
    assert lines == [
        "carried the codes on, frames 22–24",
        "coded gaze left_object, frame 21",
        "carried the codes on, frames 2–16",
        "coded gaze robot, frame 1",
    ]
    assert ws.undo() is None and not ws.tracks["gaze"].coded.any()
    ws.redo()
    ws.redo()
    assert ws.cursor == 1 and ws.tracks["gaze"].code[:17].tolist() == [1] * 16 + [-1]
    ws.close()


def test_session_codes_windows_and_blind(session: Path) -> None:
    ws = Workstation(session, "cy", SCHEME, blind=True)  # undo is the same for a blind coder
    ws.label("gender", "female")
    ws.label("gender", "male")
    cue = ws.timeline.ja_cues[0]
    ws.decide_window(cue, True)
    ws.decide_window(cue, False)
    assert ws.clear() is None  # nothing coded at the cursor: no edit
    assert ws.undo().what.startswith("decided the window")  # type: ignore[union-attr]
    assert [w.looking for w in ws.windows] == [True]
    ws.undo()
    assert ws.windows == [] and ws.undo().line() == "set gender male"  # type: ignore[union-attr]
    assert ws.session_codes == {"gender": "female"} and load_codes(ws.sidecar).session_codes == {"gender": "female"}
    ws.undo()
    assert ws.session_codes == {} and ws.undo() is None
    ws.close()


def test_history_survives_a_restart_and_is_bounded(session: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(history, "LIMIT", 5)
    ws = Workstation(session, "ana", SCHEME)
    for f, key in enumerate("asdfas"):
        ws.goto(f * 10)
        ws.hotkey(key)
    ws.undo()
    ws.close()
    assert ws.history_file.name == "p03.codes.ana.history.json" and list(find_sidecars(session)) == ["ana"]
    ws = Workstation(session, "ana", SCHEME)  # a restart
    assert ws.history_warning is None and (len(ws.history.edits), ws.history.position) == (5, 4)
    assert ws.redo().frame == 50 and ws.tracks["gaze"].code[50] == 1  # type: ignore[union-attr]
    for _ in range(5):
        assert ws.undo() is not None
    assert ws.undo() is None  # the oldest edit went: its code stays
    assert [int(c) for c in ws.tracks["gaze"].code[::10][:6]] == [0, -1, -1, -1, -1, -1]
    ws.close()


@pytest.mark.parametrize("change", ["codes", "damaged"])
def test_a_history_that_does_not_fit_is_set_aside(session: Path, change: str, caplog: pytest.LogCaptureFixture) -> None:
    ws = Workstation(session, "ana", SCHEME)
    ws.hotkey("s")
    ws.close()
    if change == "codes":  # another program rewrites the codes: the history no longer leads to them
        codes = load_codes(ws.sidecar)
        tracks = dict(codes.tracks, gaze=Track(np.full(codes.n_frames, 2, np.int16), np.zeros(codes.n_frames, np.int8)))
        save_codes(ws.sidecar, type(codes)(codes.coder, codes.scheme, codes.n_frames, tracks), ws.timeline.ref)
    else:
        ws.history_file.write_text('{"format": "gazewoz.codes-history", "version": 1, "coder": ')
    with caplog.at_level(logging.WARNING, "gazewoz.coding"):
        ws = Workstation(session, "ana", SCHEME)
    assert len(caplog.records) == 1 and ws.history_warning == caplog.records[0].getMessage()
    assert ws.history_warning.startswith("p03.codes.ana.history.json: ")
    assert "set aside as p03.codes.ana.history.aside.json" in ws.history_warning and "\n" not in ws.history_warning
    assert not ws.history_file.exists() and ws.history_file.with_name("p03.codes.ana.history.aside.json").exists()
    assert ws.undo() is None and ws.tracks["gaze"].code[0] == (2 if change == "codes" else 1)  # the codes as they are
    ws.hotkey("f")  # a fresh history from here
    assert ws.undo() is not None and ws.history_file.exists()
    ws.close()


EDITS = st.lists(
    st.tuples(st.sampled_from(["label", "step", "clear", "window", "gender"]), st.integers(0, 89), st.integers(0, 89)),
    max_size=12,
)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(edits=EDITS, start=st.booleans())
def test_undo_all_gives_the_start_and_redo_all_the_end(session: Path, edits: list, start: bool) -> None:
    for p in session.parent.glob("p03.codes.*"):
        p.unlink()
    ws = _other_proposed(session)
    if start:  # codes from before any history
        ws.hotkey("d")
        ws.step(30)
        ws.history_file.unlink()
        ws.close()
        ws = _other_proposed(session)
    first = _state(ws)
    for what, a, b in edits:
        ws.goto(a)
        if what == "label":
            ws.label("gaze" if b % 2 else "point", GAZE[b % 4] if b % 2 else ("left", "none", "right")[b % 3])
        elif what == "step":
            ws.step(b - a)
        elif what == "clear":
            ws.clear(a, b)
        elif what == "window":
            ws.decide_window(ws.timeline.ja_cues[0], bool(b % 2))
        else:
            ws.label("gender", ("female", "male")[b % 2])
    last = _state(ws)
    ws.close()
    ws = _other_proposed(session)  # through the history's sidecar
    while ws.undo() is not None:
        pass
    assert _state(ws) == first
    while ws.redo() is not None:
        pass
    assert _state(ws) == last
    ws.close()
