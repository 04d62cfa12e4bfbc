"""The wizard's annotation and cue actions in the live loop (no browser): event markers stamped at
the key press, the wizard's own line said as a cue, a stage's automatic cue cancelled before it
fires, and the whole log in the page and in the session."""

from __future__ import annotations

from pathlib import Path

from pipelines.messages import CueCommand, CueEvent
from pipelines.study.cues import FREE_LINE
from woz.audit import choice_keys, log_html
from woz.live.config import LOG_TOPIC, MARKER_TOPIC

from .test_woz_live import GATED_PROTOCOL, ScriptedLooking, _tracked
from .woz_helpers import FREE_PROTOCOL, cue_record, live_loop, read, wait_until

W1 = "wizard W1 (browser #1)"
MARKED_PROTOCOL = (
    FREE_PROTOCOL
    + """
[[markers]]
label = "smiles"

[[markers]]
label = "looks away"
key = "5"
"""
)


def test_a_stages_automatic_cue_is_cancelled_before_it_fires_and_the_session_says_who(tmp_path: Path) -> None:
    path = tmp_path / "gated.toml"
    path.write_text(GATED_PROTOCOL)
    looking = ScriptedLooking(lambda s: (0.1, None))  # never looking: the entry cue waits behind its gate
    with live_loop(tmp_path, path, perception=looking, gate_entry_cues=True) as loop:
        wait_until(lambda: _tracked(loop), 10, "the participant to be tracked")
        looking.start()
        loop.advance_stage(W1)
        wait_until(lambda: loop.status().armed_cue == "ja_left", 5, "the stage's JA cue to wait for Looking")
        t_key = loop.clock()
        loop.cancel_armed(W1, t_key)
        wait_until(lambda: loop.status().armed_cue == "", 5, "the JA cue to be withdrawn")
        loop.cancel_armed(W1)  # nothing left to cancel: refused aloud
        wait_until(lambda: loop.status().refusals, 5, "the refusal")
        s = loop.status()
        session = loop.session_path
    assert s.stage_id == "ja" and not s.gate_timeout  # withdrawn, not timed out: the wizard moves on by hand
    assert s.refusals[0][1:] == (W1, "cancel armed cue: no cue is armed")
    msgs = read(session)
    (cmd,) = [m for m in msgs if isinstance(m, CueCommand) and m.cue == "ja_left"]
    _cmd, events = cue_record(msgs, cmd.cue_id)
    assert [e.phase for e in events] == ["queued", "suppressed"]  # never sent to the robot
    assert events[1].detail == f"cancelled by the operator; {W1}"
    proto = read(session, ["/gazewoz/protocol"])
    (cancel,) = [m for m in proto if m.value == "cancel ja_left"]
    assert cancel.t_ns == t_key and cancel.detail == f"cue={cmd.cue_id}; script; stage=ja; {W1}"


def test_markers_are_stamped_at_the_key_press_and_the_wizards_line_is_said_as_a_cue(tmp_path: Path) -> None:
    path = tmp_path / "marked.toml"
    path.write_text(MARKED_PROTOCOL)
    with live_loop(tmp_path, path, autostart=False) as loop:
        wait_until(lambda: _tracked(loop), 10, "the participant to be tracked")
        loop.mark("1", origin=W1)  # no session yet: refused, as a note is
        loop.say("too early", origin=W1)
        wait_until(lambda: len(loop.status().refusals) == 2, 5, "the two refusals")
        loop.start_protocol(W1)
        wait_until(lambda: loop.status().stage_id == "free", 5, "the protocol to start")
        pressed = loop.clock()
        loop.sync()  # the marker is handled later than the key was pressed: it keeps the press's time
        loop.mark("5", pressed, W1)
        loop.mark("7", origin=W1)  # no marker on Shift+7 in this protocol
        said = loop.say("  Hello   there  ", origin=W1)
        loop.note("participant laughs", W1)
        for _ in range(60):  # more than the page's log used to hold (40 lines)
            loop.mark("1", origin=W1)
        done = lambda: next((t for t in loop.status().timings if t.cue_id == said and t.outcome != "running"), None)  # noqa: E731
        wait_until(done, 20, "the line to be said")
        wait_until(lambda: sum("marker: smiles" in x[2] for x in loop.status().log) == 60, 5, "every marker logged")
        s = loop.status()
        session = loop.session_path
    assert done().outcome == "completed"
    refused = [text for _seq, _origin, text in reversed(s.refusals)]
    assert refused == [
        "marker smiles: no session to record it in (press Start)",
        "Say this: the protocol has not started",
        "marker Shift+7: no marker on that key in this protocol",
    ]
    markers = read(session, [MARKER_TOPIC])
    assert (markers[0].t_ns, markers[0].value, markers[0].detail) == (
        pressed,
        "looks away",
        f"key=shift+5; stage=free; {W1}",
    )
    assert [m.value for m in markers] == ["looks away"] + ["smiles"] * 60
    msgs = read(session)
    (cmd,) = [m for m in msgs if isinstance(m, CueCommand) and m.cue == FREE_LINE]
    assert (cmd.cue_id, cmd.source) == (said, "operator")
    phases = [e.phase for e in msgs if isinstance(e, CueEvent) and e.cue_id == said]
    assert phases == ["sent", "acknowledged", "started", "completed"]
    proto = read(session, ["/gazewoz/protocol"])
    assert any(m.value == "say: Hello there" and m.detail == f"cue={said}; {W1}" for m in proto)
    # the whole log is in the page and in the session, the note and the markers with it
    logged = [(m.value, m.detail) for m in read(session, [LOG_TOPIC])]
    assert (f"note: participant laughs ({W1})", "info") in logged
    assert (f"marker: looks away ({W1})", "info") in logged
    assert (f"refused: marker Shift+7: no marker on that key in this protocol ({W1})", "warn") in logged
    page = log_html(s)
    assert page.count("marker: smiles") == 60 and "note: participant laughs" in page and "overflow-y:auto" in page
    assert all(text in {v for v, _level in logged} for _t, _level, text in s.log[:60])


def test_every_choice_value_has_its_own_shifted_letter() -> None:
    from pipelines.study.protocol import load_protocol

    keys = choice_keys(load_protocol("ch6-box-choice"))
    assert keys == {
        ("choice1", "box1"): "Q",
        ("choice1", "box2"): "W",
        ("choice2", "box1"): "E",
        ("choice2", "box2"): "R",
    }
