"""The trial controls in a real browser (Playwright driving Debian's chromium, headless): Pause holds
the stage's timer, Resume lets it run, Back and Restart stage move the protocol, Next participant
opens a second session file in the next condition of the assignment, all without restarting the
console; the session says what the wizard did. Skipped as ``test_woz_browser`` is."""

from __future__ import annotations

import re
import time
from pathlib import Path
from typing import Any

from pipelines.session import Session
from pipelines.study.assignment import assign
from pipelines.study.protocol import load_protocol

from .test_woz_browser import FAST, browser  # noqa: F401 (browser: the fixture)
from .woz_helpers import UI_TIMEOUT_MS, in_control, read, wait_until, woz_process

TRIALS_PROTOCOL = """
name = "trials"
conditions = ["A", "B"]
always_cues = ["stop"]

[[stages]]
id = "intro"
title = "Introduction"
advance = "manual"

[[stages]]
id = "task"
title = "The task"
advance = "timer"
duration_s = 600.0

[[stages]]
id = "outro"
title = "Debriefing"
advance = "manual"
"""


def _left(page: Any) -> float | None:
    """The stage timer the page shows ("599.3 s left"), or None when it shows none."""
    m = re.search(r"(\d+\.\d) s left", page.inner_text("body"))
    return float(m.group(1)) if m else None


def _click(page: Any, name: str) -> None:
    page.get_by_role("button", name=re.compile(name)).click(timeout=UI_TIMEOUT_MS)


def test_pause_resume_back_restart_and_next_participant_from_the_page(browser: Any, tmp_path: Path) -> None:  # noqa: F811
    protocol = tmp_path / "trials.toml"
    protocol.write_text(TRIALS_PROTOCOL)
    rec = tmp_path / "sessions"
    args = ["--protocol", str(protocol), "--port", "0", "--record-dir", str(rec), "--participant", "1", "--seed", "3"]
    with woz_process([*args, *FAST]) as run:
        page = in_control(browser, run.url)
        page.get_by_text("▶ Introduction").first.wait_for(timeout=UI_TIMEOUT_MS)  # the script, before Start
        _click(page, r"^Start")
        _click(page, r"^Next stage")
        wait_until(lambda: _left(page), 60, "the task's timer")
        _click(page, r"^Pause")
        page.get_by_text("PAUSED", exact=False).first.wait_for(timeout=UI_TIMEOUT_MS)
        held = _left(page)
        time.sleep(2.5)
        assert _left(page) == held  # the timer does not advance while paused
        _click(page, r"^Resume")
        wait_until(lambda: (_left(page) or held) < held - 0.5, 60, "the timer to run again")  # type: ignore[operator]
        _click(page, r"Back one stage")
        wait_until(lambda: _left(page) is None, 60, "back in the introduction (no timer)")
        page.get_by_text("▶ Introduction").first.wait_for(timeout=UI_TIMEOUT_MS)
        _click(page, r"^Next stage")
        wait_until(lambda: (_left(page) or 600) < 598.5, 60, "the task's timer to run 1.5 s")
        _click(page, r"Restart stage")
        wait_until(lambda: (_left(page) or 0) > 599.0, 60, "the timer to be full again")
        _click(page, r"^Pause")
        _click(page, r"^Next participant")
        page.get_by_text("Not started:").wait_for(timeout=UI_TIMEOUT_MS)
        _click(page, r"^Start")
        second = wait_until(lambda: len(list(rec.glob("*.mcap"))) == 2, 60, "the second session file")
        assert second
        page.get_by_text("▶ Introduction").first.wait_for(timeout=UI_TIMEOUT_MS)
        page.close()
    p = load_protocol(protocol)
    expected = [a.condition for a in assign(p, 2, 3)]
    assert expected[0] != expected[1]  # a block of two holds both conditions
    files = sorted(rec.glob("*.mcap"))  # named <date>-<time>-...: in the order they began
    meta = []
    for f in files:
        with Session.open(f) as s:
            meta.append((s.metadata.participant_id, s.metadata.condition))
    assert meta == [("P01", expected[0]), ("P02", expected[1])]
    proto = read(files[0], ["/gazewoz/protocol"])
    w1 = "wizard W1"
    stages = [(m.value, m.detail.split(" (browser")[0]) for m in proto if m.kind == "stage"]
    assert stages == [
        ("intro", "start"),
        ("task", f"from intro by operator; {w1}"),
        ("intro", f"from task by back; {w1}"),
        ("task", f"from intro by operator; {w1}"),
        ("task", f"from task by restart; {w1}"),
    ]
    said = [m.value for m in proto if m.kind == "note" and m.value in ("paused", "resumed", "session ended")]
    assert said == ["paused", "resumed", "paused", "session ended"]
    assert all(w1 in m.detail for m in proto if m.value in ("paused", "resumed"))
    assert [m.value for m in read(files[1], ["/gazewoz/protocol"]) if m.kind == "condition"] == [expected[1]]
