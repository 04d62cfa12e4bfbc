"""The coding page's adjudication mode in a real browser (Playwright driving Debian's chromium,
headless): ``gazewoz code SESSION --adjudicate --by lead`` walks two disagreement episodes by key,
takes coder 1's codes for one and names a code for the other, undoes and redoes that, and the
consensus sidecar holds both decisions with who decided them; the coders' sidecars are untouched."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from coding.agreement_cmd import consensus_path
from pipelines.session.sidecar import sidecar_path

from .coding_helpers import coding_session
from .test_agreement_cli import _code
from .test_coding_browser import _start
from .test_woz_browser import UI_TIMEOUT_MS, _open, browser  # noqa: F401 - the browser fixture
from .woz_helpers import stop, wait_until


def _says(page: Any, text: str) -> None:
    wait_until(lambda: text in page.inner_text("body"), UI_TIMEOUT_MS / 1000, repr(text))


def _on_frame(page: Any, frame: int) -> None:
    """The cursor is on ``frame`` (1-based), as the Adjudicate tab says."""
    _says(page, f"cursor: frame {frame} / 90")


def test_walk_two_episodes_by_key_and_decide_them(browser: Any, tmp_path: Path) -> None:  # noqa: F811
    session = coding_session(tmp_path / "p03.mcap")
    _code(session, "ann", [("s", 30), ("a", 30), ("s", 29)])
    _code(session, "bob", [("s", 40), ("a", 20), ("d", 29)])  # differ at 30-39 and 60-89
    coders = {c: hashlib.sha256(sidecar_path(session, c).read_bytes()).hexdigest() for c in ("ann", "bob")}
    proc, url = _start(session, "--adjudicate", "--by", "lead", "--rerun", "none")
    try:
        page, _ = _open(browser, url)
        _says(page, "episode 1 / 2 · gaze · frames 31–40 · ann: left_object · bob: robot · undecided")
        _on_frame(page, 31)  # the cursor on the episode's first frame
        page.evaluate("document.activeElement && document.activeElement.blur()")
        page.keyboard.press("1")  # take coder 1's (ann's) codes
        _says(page, "decided: left_object (by lead)")
        page.keyboard.press("e")  # the next undecided episode
        _says(page, "episode 2 / 2 · gaze · frames 61–90 · ann: robot · bob: right_object · undecided")
        _on_frame(page, 61)
        page.keyboard.press("f")  # the scheme's key for "other": named outright
        _says(page, "decided: other (by lead)")
        page.keyboard.press("Control+z")
        _says(page, "↶ undone: episode 2 is undecided")
        page.keyboard.press("Control+Shift+z")
        _says(page, "↷ redone: episode 2 is other (by lead)")
        page.keyboard.press("Shift+E")
        _says(page, "all 2 episodes are decided")
        page.close()
    finally:
        out, err = stop(proc, 2, timeout_s=90)
    assert proc.returncode == 0, err
    assert "(2 of 2 episodes decided, 0 open)" in out
    doc = json.loads(consensus_path(session).read_text())
    decisions = [
        (d["first_frame"], d["last_frame"], d["coder"], d["code"], d["decided_by"])
        for d in doc["adjudication"]["decisions"]
    ]
    assert decisions == [(30, 39, "ann", "left_object", "lead"), (60, 89, None, "other", "lead")]
    assert doc["adjudication"]["open_episodes"] == 0
    assert {c: hashlib.sha256(sidecar_path(session, c).read_bytes()).hexdigest() for c in coders} == coders
    assert not sidecar_path(session, "lead").exists()  # the adjudicator's own sidecar is never written
