"""The coding page's adjudication mode without a browser (coding.adjudicating): walking the episodes,
taking a coder's codes, naming a code, undo, reopening with the decisions kept, and no coder's
sidecar ever written; and ``gazewoz code SESSION --adjudicate`` refusing what it cannot do."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from coding.adjudicating import AdjudicatingWorkstation, adjudicate_texts, episode_key
from coding.agreement_cmd import consensus_path, load_decisions
from gazewoz import main
from pipelines.annotation.codes import load_scheme
from pipelines.session.sidecar import load_codes

from .cli import assert_refused
from .coding_helpers import coding_session
from .test_agreement_cli import _code, _recode

SCHEME = load_scheme()
ROBOT, LEFT, RIGHT, OTHER = (SCHEME.group("gaze").index(c) for c in ("robot", "left_object", "right_object", "other"))


@pytest.fixture
def coded(tmp_path: Path) -> Path:
    s = coding_session(tmp_path / "p03.mcap")
    _code(s, "ann", [("s", 30), ("a", 30), ("s", 29)])
    _code(s, "bob", [("s", 40), ("a", 20), ("d", 29)])  # differ at 30-39 (left / robot), 60-89 (robot / right)
    return s


def _files(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def test_walk_take_a_coder_name_a_code_and_reopen(coded: Path) -> None:
    before = _files(coded.parent)
    ws = AdjudicatingWorkstation(coded, "lead")
    assert [(e.first_frame, e.last_frame) for e in ws.episodes] == [(30, 39), (60, 89)]
    assert ws.cursor == 30 and ws.index == 0  # opens on the first undecided episode
    where = adjudicate_texts(ws)["adjudicate"]
    assert "**episode 1 / 2** · gaze · frames 31–40 · ann: left_object · bob: robot · **undecided**" in where
    assert "coders: 1 ann · 2 bob" in where and "decided 0 / 2" in where
    assert ws.disagreement_mask()[30:40].all() and not ws.disagreement_mask()[40:60].any()

    d = ws.take(1)  # key 1: ann's codes
    assert d.coder == "ann" and d.chosen == "left_object" and d.decided_by == "lead"
    assert "episode 1: ann's code, left_object, decided by lead" in ws.line
    assert [x.coder for x in load_decisions(coded, ws.timeline.ref)] == ["ann"]  # saved at once
    assert ws.next_episode() is ws.episodes[1] and ws.cursor == 60  # the cursor on its first frame
    ws.label("gaze", "other")  # the code's hotkey: named outright
    assert ws.next_episode() is None and ws.line == "all 2 episodes are decided"
    gaze = ws.tracks["gaze"].code  # the page shows the consensus as its own track
    assert (gaze[:30] == ROBOT).all() and (gaze[30:60] == LEFT).all() and (gaze[60:] == OTHER).all()
    assert "decided 2 / 2 (by lead 2) · open 0" in adjudicate_texts(ws)["adjudicate"]
    ws.close()

    doc = json.loads(consensus_path(coded).read_text())
    decisions = doc["adjudication"]["decisions"]
    assert [(x["first_frame"], x["coder"], x["code"], x["decided_by"]) for x in decisions] == [
        (30, "ann", "left_object", "lead"),
        (60, None, "other", "lead"),
    ]
    assert np.array_equal(load_codes(consensus_path(coded)).tracks["gaze"].code, gaze)
    after = _files(coded.parent)
    assert {k: v for k, v in after.items() if k != consensus_path(coded).name} == before  # nothing else written

    again = AdjudicatingWorkstation(coded, "lead")  # reopened: the decisions are kept and shown
    assert len(again.decisions) == 2 and again.line == "2 earlier decisions kept"
    assert "decided: **left_object** (by lead)" in adjudicate_texts(again)["adjudicate"]
    again.close()


def test_undo_redo_and_re_decide(coded: Path) -> None:
    ws = AdjudicatingWorkstation(coded, "lead")
    ws.take(2)  # bob: robot
    ws.take(1)  # re-decided: ann's left_object replaces it
    assert "re-decided: it was robot, by lead" in ws.line and len(ws.decisions) == 1
    ws.goto(50)  # outside every episode: the last one chosen stays
    assert ws.index == 0 and "cursor: frame 51 / 90, outside it" in adjudicate_texts(ws)["adjudicate"]
    ws.goto(75)  # the cursor entering the other episode chooses it
    assert ws.index == 1
    ws.undo_decision()  # back to bob's robot on episode 1; the cursor goes there
    assert ws.line == "↶ undone: episode 1 is robot (by lead)" and ws.cursor == 30 and ws.index == 0
    ws.undo_decision()
    assert ws.line == "↶ undone: episode 1 is undecided" and ws.decisions == []
    assert load_decisions(coded, ws.timeline.ref) == ()  # the sidecar follows the undo
    ws.undo_decision()
    assert ws.line.startswith("nothing to undo")
    ws.undo_decision(redo=True)
    assert ws.line == "↷ redone: episode 1 is robot (by lead)"
    assert [d.coder for d in load_decisions(coded, ws.timeline.ref)] == ["bob"]
    with pytest.raises(ValueError, match="no coder 3: the coders are 1 ann · 2 bob"):
        ws.take(3)
    ws.close()


def test_a_code_of_another_group_decides_that_groups_episode(tmp_path: Path) -> None:
    s = coding_session(tmp_path / "p04.mcap")
    _code(s, "ann", [("s", 0), ("x", 89)])  # point: none / left all through
    _code(s, "bob", [("f", 0), ("z", 89)])
    ws = AdjudicatingWorkstation(s, "lead")
    assert [e.group for e in ws.episodes] == ["gaze", "point"]
    ws.label("point", "right")  # on the gaze episode, Z/X/C decide the point episode at the cursor
    assert ws.index == 1 and ws.decisions[-1].episode.group == "point" and ws.decisions[-1].code == "right"
    with pytest.raises(ValueError, match="'nope' is not a code of group 'gaze'"):
        ws.label("gaze", "nope")
    ws.close()


def test_nothing_is_written_to_a_coders_sidecar(coded: Path) -> None:
    before = _files(coded.parent)
    ws = AdjudicatingWorkstation(coded, "ann")  # a coder adjudicating: still her sidecar is not touched
    assert ws.coder == "consensus" and ws.sidecar == consensus_path(coded)
    assert [o.coder for o in ws.others] == ["ann", "bob"]
    ws.goto(0)
    ws.step(10)  # a forward step carries nothing
    assert ws.cursor == 10 and not ws.tracks["point"].coded.any()
    for act, what in [
        (ws.clear, "clearing codes"),
        (lambda: ws.move_boundary(1), "moving a boundary"),
        (ws.toggle_mark, "marking a range"),
        (lambda: ws.code_range("gaze", "robot", 0, 5), "coding a range"),
        (lambda: ws.decide_window(ws.timeline.ja_cues[0], True), "a JA-window decision"),
        (lambda: ws.label("gender", "female"), "a session code"),
    ]:
        with pytest.raises(ValueError, match=f"adjudicating: {what} is not done here"):
            act()
    with pytest.raises(RuntimeError, match="never a coder's"):
        ws.save()
    assert _files(coded.parent) == before  # no decision yet: nothing at all written
    ws.goto(35)
    assert ws.hotkey("s")  # a code key: the episode's decision, in the consensus sidecar only
    ws.close()
    after = _files(coded.parent)
    assert {k: v for k, v in after.items() if k != consensus_path(coded).name} == before


def test_stale_decisions_are_dropped_with_a_line(coded: Path) -> None:
    ws = AdjudicatingWorkstation(coded, "lead")
    ws.take(1)
    ws.next_episode()
    ws.take(2)
    ws.close()
    _recode(coded, "bob", RIGHT)  # bob recodes everything right_object: frames 30-39 change, 60-89 do not
    again = AdjudicatingWorkstation(coded, "lead")
    assert again.line == "1 earlier decisions dropped: the coders have recoded those frames since"
    assert [(d.episode.first_frame, d.coder) for d in again.decisions] == [(60, "bob")]
    assert [again.is_decided(k) for k in range(3)] == [False, False, True]  # 0-29, 30-59 new; 60-89 kept
    assert again.cursor == 0 and "**undecided**" in adjudicate_texts(again)["adjudicate"]
    again.close()


def test_the_walking_key_is_one_the_scheme_leaves_free() -> None:
    assert episode_key(SCHEME) == "E"  # the thesis scheme codes "not picked up" with N


def test_adjudicate_refuses_bad_input(coded: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    lonely = coding_session(tmp_path / "lonely.mcap")
    _code(lonely, "ann", [("s", 5)])
    capsys.readouterr()
    s, run = str(coded), ["--rerun", "none", "--seconds", "0"]
    cases = [
        (["code", str(lonely), "--adjudicate", "--by", "lead", *run], "needs at least two coders (coded by: ann only)"),
        (["code", s, "--adjudicate", *run], "--adjudicate needs --by NAME"),
        (["code", s, "--adjudicate", "--by", "lead", "--blind", *run], "--adjudicate with --blind"),
        (["code", s, "--adjudicate", "--by", "lead", "--coder", "ann", *run], "--adjudicate with --coder"),
        (["code", s, "--adjudicate", "--by", "a b", *run], "--by: coder name 'a b'"),
        (["code", s, "--by", "lead", *run], "--by NAME is for --adjudicate"),
        (["code", s, *run], "--coder NAME is needed"),
    ]
    assert_refused(main, cases, tmp_path, capsys)
