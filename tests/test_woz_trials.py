"""The trial controls in the live loop (no browser): Back and Restart stage move the protocol, are
refused while a cue is still on the robot, re-issue the stage's entry cues, and are recorded on the
session's protocol topic with who gave them; the script view's text follows the run."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from pipelines.messages import CueCommand
from pipelines.study.protocol import load_protocol, protocol_cues
from woz.console_text import script_markdown
from woz.live import LiveStatus
from woz.trials import shown_buttons

from .test_woz_live import TIMED_PROTOCOL
from .woz_helpers import live_loop, read, wait_until

W1 = "wizard W1 (browser #1)"


def _tracked(loop) -> bool:
    return any(p.participant for p in loop.status().people)


def test_back_and_restart_move_the_stage_and_are_recorded_with_who_gave_them(tmp_path: Path) -> None:
    path = tmp_path / "timed.toml"
    path.write_text(TIMED_PROTOCOL)
    with live_loop(tmp_path, path, condition="A") as loop:
        wait_until(lambda: _tracked(loop), 10, "the participant to be tracked")
        loop.back_stage(W1)  # the first stage: nothing before it
        loop.advance_stage(W1)
        wait_until(lambda: loop.status().stage_id == "hold", 5, "the timer stage")
        time.sleep(1.0)
        loop.restart_stage(W1)
        # about 1 s was left: only the restart fills the 2 s timer again
        wait_until(lambda: (loop.status().remaining_s or 0) > 1.8, 0.5, "the timer to be full again")
        loop.back_stage(W1)
        wait_until(lambda: loop.status().stage_id == "ready", 5, "back to the first stage")
        assert loop.status().history == ()
        loop.advance_stage(W1)
        wait_until(lambda: loop.status().stage_id == "greet", 10, "the timer to run out")
        loop.restart_stage(W1)  # its entry cue (Look at participant) is on the robot: refused
        wait_until(lambda: loop.status().stage_id == "after", 20, "the greeting to be done")
        loop.back_stage(W1)  # the greeting again: its entry cue once more (done at once: the head is there)
        greeted = lambda: [t for t in loop.status().timings if t.cue == "mutual_gaze" and t.outcome == "completed"]  # noqa: E731
        wait_until(lambda: len(greeted()) == 2, 20, "the second greeting to be done")
        wait_until(lambda: loop.status().stage_id == "after", 5, "the stage after it")
        s = loop.status()
        session = loop.session_path
    assert s.history == ("ready", "hold", "greet")
    refused = [text for _seq, _origin, text in reversed(s.refusals)]
    assert refused[0] == "back: protocol 'timed': no stage before ready"
    assert refused[1].startswith("restart stage: Look at participant is under way: wait for it to end, or STOP")
    proto = read(session, ["/gazewoz/protocol"])
    stages = [(m.value, m.detail) for m in proto if m.kind == "stage"]
    assert stages == [
        ("ready", "start"),
        ("hold", f"from ready by operator; {W1}"),
        ("hold", f"from hold by restart; {W1}"),
        ("ready", f"from hold by back; {W1}"),
        ("hold", f"from ready by operator; {W1}"),
        ("greet", "from hold by timer"),
        ("after", "from greet by event cue_done"),
        ("greet", f"from after by back; {W1}"),
        ("after", "from greet by event cue_done"),
    ]
    notes = [(m.value, m.detail) for m in proto if m.value.startswith("refused")]
    assert [v for v, _d in notes] == ["refused: back", "refused: restart stage"] and all(W1 in d for _v, d in notes)
    greetings = [m for m in read(session) if isinstance(m, CueCommand) and m.cue == "mutual_gaze"]
    assert [m.source for m in greetings] == ["script", "script"]  # entered twice, its entry cue each time


def test_the_script_view_highlights_the_stage_now_and_lists_those_ahead() -> None:
    p = load_protocol("ch6-box-choice")
    lib = protocol_cues(p)
    before = script_markdown(p, lib, LiveStatus(condition="JA"))
    assert before.startswith("1. <span style='color:#06c'>▶ **Waiting for the participant**</span> · _first_")
    assert "Neutral (look away) [N]*" in before and "2. Participant moves to the circle · `settle` · 3 s" in before
    s = LiveStatus(condition="JA", started=True, paused=True, stage_id="stage1_left", history=("wait_entry", "face"))
    now = script_markdown(p, lib, s, n=3)
    first, *rest = now.splitlines()
    assert first == "<span style='color:#888'>↩ Back: Robot turns to the participant</span>"
    assert "▶ **Stage 1: look left**</span> · _PAUSED_ · `stage1_left` · on said" in now
    assert "says [5]*: “Thank you for coming." in now
    assert [x.split(" · ")[0] for x in rest if x[:1].isdigit()] == [
        "1. <span style='color:#06c'>▶ **Stage 1: look left**</span>",
        "2. Stage 1: left box wait",
        "3. Stage 1: look right",
    ]
    assert now.endswith("_… more stages follow_")
    # the JA condition gets the JA cue after Choice 1, the Control condition goes on without it
    after = LiveStatus(condition="JA", started=True, stage_id="choice1_wait")
    ja = script_markdown(p, lib, after, n=2)
    control = script_markdown(p, lib, LiveStatus(condition="Control", started=True, stage_id="choice1_wait"), n=2)
    assert ja != control
    tail = script_markdown(p, lib, LiveStatus(condition="JA", started=True, stage_id="choice2_wait"))
    assert tail.endswith("_then the end_")
    ended = LiveStatus(condition="JA", started=True, finished=True, history=("wait_entry", "close"))
    assert (
        script_markdown(p, lib, ended)
        == "_the protocol has ended_ · Back returns to **" + p.stage("close").title + "**"
    )


@pytest.mark.parametrize(
    ("status", "shown"),
    [
        (LiveStatus(), {"start"}),
        (LiveStatus(started=True, stage_id="a"), {"pause", "restart"}),
        (LiveStatus(started=True, stage_id="b", history=("a",)), {"pause", "restart", "back"}),
        (LiveStatus(started=True, stage_id="b", history=("a",), paused=True), {"resume", "restart", "back", "next"}),
        (LiveStatus(started=True, finished=True, history=("a",)), {"back", "next"}),
    ],
)
def test_a_wizard_sees_only_the_trial_buttons_that_can_act(status: LiveStatus, shown: set[str]) -> None:
    assert {k for k, v in shown_buttons(status).items() if v} == shown


def test_the_script_view_says_where_a_loop_goes_back_to(tmp_path: Path) -> None:
    from .test_protocol import GOOD, write

    text = GOOD.replace('id = "wait"\nadvance = "event"', 'id = "wait"\nnext = "one"\nadvance = "event"')
    p = load_protocol(write(tmp_path, text))
    s = LiveStatus(condition="A", started=True, stage_id="two", history=("one",))
    assert script_markdown(p, protocol_cues(p), s).endswith("_then back to two_")  # two, wait, one, then two again
