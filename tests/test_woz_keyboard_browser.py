"""A short protocol run from the keyboard alone in a real browser (Playwright driving Debian's
chromium, headless): Start, a cue, a choice and an event marker by their keys, the stage's own cue
cancelled (Delete) before it fires, the wizard's own line said (Enter in its box), and control
taken by a second wizard (Shift+T); then the session file says each of them, with its time, in
order. The cue library lays the cues out in a grid. Skipped as ``test_woz_browser`` is."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from pipelines.messages import CueCommand, CueEvent
from pipelines.study.cues import FREE_LINE, builtin_cue_libraries
from woz.live.config import LOG_TOPIC, MARKER_TOPIC

from .test_woz_browser import FAST, browser  # noqa: F401 (browser: the fixture)
from .woz_helpers import UI_TIMEOUT_MS, in_control, open_page, read, wait_until, woz_process

KEYS_PROTOCOL = """
name = "keys"
conditions = ["JA"]
always_cues = ["stop"]
cue_library = "cues.toml"

[choices]
answer = ["yes", "no"]

[[markers]]
label = "smiles"

[[stages]]
id = "intro"
advance = "manual"
cues = ["mutual_gaze", "ja_right", "pi_static", "pi_dynamic"]

[[stages]]
id = "ja"
advance = "event"
event = "cue_done"
on_enter = ["ja_left"]

[[stages]]
id = "outro"
advance = "manual"
"""
# the stage's JA cue waits for the participant in the interaction zone for 10 minutes: it cannot fire first
GRID = """
[grid]
columns = 2
rows = [["pi_static", "pi_dynamic"]]
"""


def _body(page: Any) -> str:
    return page.inner_text("body")


def test_a_short_protocol_from_the_keyboard_alone(browser: Any, tmp_path: Path) -> None:  # noqa: F811
    cues = builtin_cue_libraries()["default"].read_text()
    ja_gate = '[cues.params]\nside = "left"'
    held = '[cues.gate]\ncondition = "in_zone"\nhold_ms = 600000\ntimeout_s = 600\n' + ja_gate
    (tmp_path / "cues.toml").write_text(cues.replace(ja_gate, held, 1) + GRID)
    protocol = tmp_path / "keys.toml"
    protocol.write_text(KEYS_PROTOCOL)
    rec = tmp_path / "sessions"
    with woz_process(["--protocol", str(protocol), "--port", "0", "--gate-ja", "--record-dir", str(rec), *FAST]) as run:
        page = in_control(browser, run.url)
        # the grid: the two arrows cues side by side in one row (a button group), the others one a row
        page.keyboard.press("Home")  # Start
        wait_until(lambda: "advance by hand" in _body(page), 60, "the first stage")
        page.get_by_role("button", name=re.compile(r"^Arrows: Dynamic")).wait_for(timeout=UI_TIMEOUT_MS)
        boxes = page.get_by_role("button", name=re.compile(r"^Arrows: (Static|Dynamic)")).evaluate_all(
            "bs => bs.map(b => { const r = b.getBoundingClientRect(); return [r.x, r.y, r.width]; })"
        )  # (both at once: the page still moves while it fills)
        (x0, y0, w0), (x1, y1, _w1) = boxes
        assert abs(y0 - y1) < 2 and x1 >= x0 + w0, boxes
        page.get_by_text(re.compile(r"^P\d+ participant:")).wait_for(timeout=UI_TIMEOUT_MS)
        page.keyboard.press("m")  # Look at participant
        wait_until(lambda: "mutual_gaze" in _body(page), 60, "the cue in the timing table")
        page.keyboard.press("Shift+Q")  # answer = yes
        page.get_by_text("choices: answer=yes").wait_for(timeout=UI_TIMEOUT_MS)
        page.keyboard.press("Shift+1")  # the marker "smiles"
        page.get_by_text(re.compile(r"marker: smiles")).first.wait_for(timeout=UI_TIMEOUT_MS)
        page.keyboard.press("PageDown")  # to the JA stage: its cue waits behind the gate
        wait_until(lambda: "armed:" in _body(page), 60, "the stage's JA cue armed")
        page.keyboard.press("Delete")  # cancel it before it fires
        page.get_by_text("no cue armed").first.wait_for(timeout=UI_TIMEOUT_MS)
        line = page.locator("xpath=//label[normalize-space()='Line']/ancestor::div[.//input][1]//input")
        line.focus()
        # at a person's pace: viser's page sends a box's value at most every 50 ms, and a message that
        # follows within 50 ms replaces the one held back (an Enter right after a key loses that key)
        page.keyboard.type("Thank you, that is all.", delay=60)
        page.wait_for_timeout(200)
        page.keyboard.press("Enter")  # said through the cue path
        wait_until(lambda: FREE_LINE in _body(page), 60, "the typed line in the timing table")
        other, _ = open_page(browser, run.url)
        other.get_by_text("Not in control").wait_for(timeout=UI_TIMEOUT_MS)
        other.keyboard.press("Shift+T")
        other.get_by_text("You are in control").wait_for(timeout=UI_TIMEOUT_MS)
        page.get_by_text("Not in control").wait_for(timeout=UI_TIMEOUT_MS)
        other.close()
        page.close()
    (session,) = rec.glob("*.mcap")
    w1 = "wizard W1"
    proto = read(session, ["/gazewoz/protocol"])
    start = next(m for m in proto if m.kind == "stage" and m.value == "intro")
    msgs = read(session)
    gaze = next(m for m in msgs if isinstance(m, CueCommand) and m.cue == "mutual_gaze")
    choice = next(m for m in proto if m.kind == "choice")
    (marker,) = read(session, [MARKER_TOPIC])
    cancel = next(m for m in proto if m.value == "cancel ja_left")
    ja = next(m for m in msgs if isinstance(m, CueCommand) and m.cue == "ja_left")
    said = next(m for m in msgs if isinstance(m, CueCommand) and m.cue == FREE_LINE)
    took = next(m for m in proto if m.value.startswith("control: wizard W2"))
    assert start.t_ns < gaze.t_ns < choice.t_ns < marker.t_ns < cancel.t_ns < said.t_ns < took.t_ns
    assert gaze.source == "operator" and choice.value == "answer=yes" and f"stage=intro; {w1}" in choice.detail
    assert marker.value == "smiles" and marker.detail.startswith("key=shift+1; stage=intro; " + w1)
    assert (ja.source, ja.gate) == ("script", "in_zone") and cancel.detail.startswith(f"cue={ja.cue_id}; script")
    ja_phases = [e.phase for e in msgs if isinstance(e, CueEvent) and e.cue_id == ja.cue_id]
    assert ja_phases == ["queued", "suppressed"]  # withdrawn before it fired
    assert any(m.value == "say: Thank you, that is all." for m in proto)
    log = read(session, [LOG_TOPIC])
    logged = next(m for m in log if m.value.startswith("marker: smiles"))
    assert logged.t_ns == marker.t_ns  # the page's log and the session agree on the key press's time
