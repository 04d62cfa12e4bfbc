"""The console in a real browser (Playwright driving Debian's chromium, headless).

End to end: ``gazewoz woz`` serves the console; the browser triggers JA-left by its button and by
its hotkey; the simulated robot's joint states move as the cue prescribes, and the cues and their
timing are read back from the session file. And access: a browser without the token is sent
nothing of the session, the token admits, an observer is read-only, one wizard is in control.

Skipped (with the reason) only where chromium is missing and CI is not set; under CI it must run.
Never ``playwright install``: the browser is the system's (``apt-get install chromium``).
"""

from __future__ import annotations

import os
import re
import shutil
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from pipelines.messages import CueCommand, CueEvent
from pipelines.robot_model import aim

from .woz_helpers import (  # (UI_TIMEOUT_MS and _open: the coding page's browser tests import them from here)
    UI_TIMEOUT_MS,
    check_ja_motion,
    console_on,
    free_protocol,
    in_control,
    live_loop,
    read,
    wait_until,
    woz_process,
)
from .woz_helpers import open_page as _open

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    if not Path(CHROMIUM).exists():
        if os.environ.get("CI"):
            pytest.fail(f"chromium not found at {CHROMIUM} (CI must run the browser test: apt-get install chromium)")
        pytest.skip(f"chromium not found at {CHROMIUM}: apt-get install chromium (or run scripts/test.sh)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        if os.environ.get("CI"):
            raise
        pytest.skip("playwright is not installed (pip install -e '.[test]')")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


SHARE = "svg.tabler-icon-share"
"""viser's Share button (its icon)."""


def _timing_row(page: Any, cue: str) -> list[str]:
    """The cue-timing table's rows for ``cue`` (newest first), as cell texts."""
    rows = page.locator("tr").all_inner_texts()
    return [r for r in rows if r.split("\t")[0].strip().rstrip(" ⧗") == cue]


def test_ja_left_by_button_and_by_hotkey_end_to_end(browser: Any, tmp_path: Path) -> None:
    rec = tmp_path / "sessions"
    args = ["--protocol", str(free_protocol(tmp_path)), "--port", "0", "--record-dir", str(rec)]
    args += ["--pipeline-hz", "4", "--view-hz", "5", "--cloud-stride", "8", "--autostart"]
    with woz_process(args) as run:
        assert run.url.startswith("http://127.0.0.1:"), run.url
        page = in_control(browser, run.url)
        page.get_by_text(re.compile(r"^P\d+ participant:")).wait_for(timeout=UI_TIMEOUT_MS)  # the pipeline tracks them

        def press(how: str) -> None:
            for _attempt in range(3):
                n = len(_timing_row(page, "ja_left"))
                page.get_by_text(re.compile(r"^P\d+ participant:")).wait_for(timeout=UI_TIMEOUT_MS)
                if how == "button":
                    page.get_by_role("button", name=re.compile(r"^JA left")).click(timeout=UI_TIMEOUT_MS)
                else:
                    page.evaluate("document.activeElement && document.activeElement.blur()")  # Enter would click it
                    page.keyboard.press("j")
                rows = wait_until(
                    lambda n=n: (
                        [r for r in _timing_row(page, "ja_left")[:1] if "running" not in r]
                        if len(_timing_row(page, "ja_left")) > n
                        else None
                    ),
                    120,
                    f"JA left by {how}",
                )
                if "completed" in rows[0]:
                    return
                # the simulated participant leaves between trials (every 37 s): try again when back
                assert "no participant tracked" in rows[0], rows
            raise AssertionError(f"JA left by {how} never completed")

        press("button")
        press("hotkey")
        assert "Looking" in page.inner_text("body") or "no estimate" in page.inner_text("body")
        page.close()
    (path,) = rec.glob("*.mcap")
    msgs = read(path)
    done = {m.cue_id for m in msgs if isinstance(m, CueEvent) and m.phase == "completed"}
    cmds = [m for m in msgs if isinstance(m, CueCommand) and m.cue == "ja_left" and m.cue_id in done]
    assert [c.source for c in cmds] == ["operator", "operator"]
    from pipelines.sim.people import population
    from pipelines.sim.scenarios import ROBOT_HEAD_M, SCENARIOS

    scn = SCENARIOS["box-choice"](population("test"), 0, 1.0)
    obj_pan = aim(ROBOT_HEAD_M, scn.targets["left_object"].position_m)[0]
    for c in cmds:
        check_ja_motion(msgs, c.cue_id, obj_pan)
    assert f"session: {path}" in run.out


def test_without_the_token_a_browser_gets_nothing_of_the_session(browser: Any, tmp_path: Path) -> None:
    from viewer.access import Access
    from viewer.scene import console_url

    access = Access("127.0.0.1", token="wizard-Token-1-abcdef", observer_token="observer-Token-2-abcdef")
    with live_loop(tmp_path, free_protocol(tmp_path), rate_hz=3.0, cloud_stride=8) as loop:
        with console_on(loop, access) as (console, port):
            stranger, got = _open(browser, f"http://127.0.0.1:{port}/")
            stranger.get_by_text("needs its access token").wait_for(timeout=UI_TIMEOUT_MS)
            time.sleep(3.0)
            assert stranger.locator(SHARE).count() == 0  # viser's Share would tunnel the page out
            body = stranger.inner_text("body")
            for secret in ("STOP", "REC", "Protocol", "Cue timing", "Camera", "participant", "free"):
                assert secret not in body
            unadmitted = sum(got)
            assert unadmitted < 100_000, unadmitted  # the bare client: no clouds, no images
            assert console.clients == {}
            stranger.get_by_role("textbox").fill("wrong")
            stranger.get_by_role("button", name="Enter").click(timeout=UI_TIMEOUT_MS)
            stranger.get_by_text("Wrong token").wait_for(timeout=UI_TIMEOUT_MS)
            assert "STOP" not in stranger.inner_text("body") and console.clients == {}
            stranger.get_by_role("textbox").fill("wizard-Token-1-abcdef")
            stranger.get_by_role("button", name="Enter").click(timeout=UI_TIMEOUT_MS)
            stranger.get_by_text("You are in control").wait_for(timeout=UI_TIMEOUT_MS)
            assert stranger.locator(SHARE).count() == 0
            (first,) = console.clients

            # one wizard in control at a time: the second sees who is, its controls disabled
            wizard2, got2 = _open(browser, console_url("127.0.0.1", port, "wizard-Token-1-abcdef"))
            wizard2.get_by_text(f"in control: browser #{first}").wait_for(timeout=UI_TIMEOUT_MS)
            assert wizard2.get_by_role("button", name=re.compile(r"^JA left")).is_disabled(timeout=UI_TIMEOUT_MS)
            assert sum(got2) > 5 * unadmitted  # the admitted browser is sent the scene and the images
            wizard2.get_by_role("button", name="Take control").click(timeout=UI_TIMEOUT_MS)
            wizard2.get_by_text("You are in control").wait_for(timeout=UI_TIMEOUT_MS)
            stranger.get_by_text("Not in control").wait_for(timeout=UI_TIMEOUT_MS)
            assert console.controller != first
            stranger.close()
            wizard2.close()

            # the URL printed for browsers without a GPU: the token still admits, the 3D view draws half size
            observer, _ = _open(browser, console_url("127.0.0.1", port, "observer-Token-2-abcdef", fixed_dpr=0.5))
            observer.get_by_text("Observer (read only)").wait_for(timeout=UI_TIMEOUT_MS)
            assert observer.get_by_role("button", name=re.compile("STOP")).count() == 0
            # the 3D view: the widest canvas with a drawing buffer (an empty 2D overlay lies over it)
            view = (
                "[...document.querySelectorAll('canvas')].filter(c => c.width > 0)"
                ".sort((a, b) => b.clientWidth - a.clientWidth)[0]"
            )
            observer.wait_for_function(f"!!{view}", timeout=UI_TIMEOUT_MS)
            drawn, css = observer.evaluate(f"(() => {{ const c = {view}; return [c.width, c.clientWidth]; }})()")
            assert css > 300 and abs(drawn - 0.5 * css) <= 1, (drawn, css)
            wait_until(lambda: list(console.clients.values()) == ["observer"], 30, "the wizards to leave")
            observer.close()


def test_a_timed_out_gated_cue_offers_retry_fire_now_and_skip_and_fire_now_makes_it(
    browser: Any, tmp_path: Path
) -> None:
    from .test_woz_live import ScriptedLooking, _short_gate_protocol

    looking = ScriptedLooking(lambda s: (0.1, None))  # never looking: the gate times out
    looking.start()
    protocol = _short_gate_protocol(tmp_path)
    with live_loop(tmp_path, protocol, perception=looking, gate_entry_cues=True, rate_hz=5.0, cloud_stride=8) as loop:
        with console_on(loop) as (_, port):
            page = in_control(browser, f"http://127.0.0.1:{port}/")
            choices = [page.get_by_role("button", name=n) for n in ("Retry (arm again)", "Fire now", "Skip this cue")]
            assert all(not c.is_visible() for c in choices)  # nothing to decide yet
            page.get_by_role("button", name=re.compile(r"^Next stage")).click(timeout=UI_TIMEOUT_MS)
            page.get_by_text("Timed out:", exact=True).wait_for(timeout=UI_TIMEOUT_MS)
            for c in choices:
                c.wait_for(state="visible", timeout=UI_TIMEOUT_MS)
            assert loop.status().stage_id == "ja"
            choices[1].click(timeout=UI_TIMEOUT_MS)  # fire now
            wait_until(lambda: loop.status().stage_id == "after", 60, "the fired JA cue to end its stage")
            choices[1].wait_for(state="hidden", timeout=UI_TIMEOUT_MS)
            page.close()
        session = loop.session_path
    msgs = read(session)
    ja = [m for m in msgs if isinstance(m, CueCommand) and m.cue == "ja_left"]
    assert [(m.source, m.gate) for m in ja] == [("script", "when_looking"), ("operator", "none")]
    assert [e.phase for e in msgs if isinstance(e, CueEvent) and e.cue_id == ja[1].cue_id][-1] == "completed"
    notes = [m.value for m in read(session, ["/gazewoz/protocol"]) if m.kind == "note"]
    assert "gate timeout: fire" in notes


FAST = ["--looking", "truth", "--pipeline-hz", "4", "--view-hz", "5", "--cloud-stride", "8"]
"""A console that leaves the shared cores to the browser."""


def test_in_token_mode_nothing_runs_or_is_recorded_until_an_admitted_wizard_presses_start(
    browser: Any, tmp_path: Path
) -> None:
    rec = tmp_path / "sessions"
    token = "start-test-token-0123456789"
    with woz_process(["--port", "0", "--record-dir", str(rec), "--token", token, *FAST]) as run:
        assert "token%3D" in run.url, run.url
        time.sleep(4.0)  # long enough for ch.6's first stage and its Neutral cue, were it running
        assert not list(rec.glob("*.mcap"))
        page = in_control(browser, run.url)
        page.get_by_text("Not started:").wait_for(timeout=UI_TIMEOUT_MS)
        assert not list(rec.glob("*.mcap"))  # admitted, but not started: still nothing
        t_start = time.time_ns()
        page.get_by_role("button", name=re.compile(r"^Start")).click(timeout=UI_TIMEOUT_MS)
        page.get_by_text("Waiting for the participant").first.wait_for(timeout=UI_TIMEOUT_MS)  # ch.6's first stage
        page.evaluate("document.activeElement && document.activeElement.blur()")
        page.keyboard.press("End")  # pause by its key
        page.get_by_text("PAUSED", exact=False).first.wait_for(timeout=UI_TIMEOUT_MS)
        page.get_by_role("button", name=re.compile(r"^Resume")).wait_for(timeout=UI_TIMEOUT_MS)
        page.keyboard.press("Home")  # and resume
        page.get_by_role("button", name=re.compile(r"^Pause")).wait_for(timeout=UI_TIMEOUT_MS)
        page.close()
    (path,) = rec.glob("*.mcap")
    assert f"session: {path}" in run.out
    msgs = read(path)
    proto = read(path, ["/gazewoz/protocol"])
    assert (proto[0].kind, proto[0].value) == ("note", "protocol started")
    assert all(m.t_ns >= t_start for m in msgs if isinstance(m, CueCommand | CueEvent)) and proto[0].t_ns >= t_start
    assert [m.value for m in proto if m.value in ("paused", "resumed")] == ["paused", "resumed"]


def test_refused_keys_are_said_to_that_wizard_logged_and_recorded(browser: Any, tmp_path: Path) -> None:
    """A key from a wizard not in control, a cue key the stage does not allow, Next stage after the
    end: each is said in that wizard's page, in the log, and in the session with its reason."""

    def key(page: Any, k: str) -> None:
        page.evaluate("document.activeElement && document.activeElement.blur()")
        page.keyboard.press(k)

    with live_loop(tmp_path, free_protocol(tmp_path), rate_hz=3.0, cloud_stride=8) as loop:
        with console_on(loop) as (_, port):
            w1 = in_control(browser, f"http://127.0.0.1:{port}/")
            w2, _ = _open(browser, f"http://127.0.0.1:{port}/")
            w2.get_by_text("Not in control").wait_for(timeout=UI_TIMEOUT_MS)
            key(w2, "j")
            w2.get_by_text("not in control (W1 is): take control first").first.wait_for(timeout=UI_TIMEOUT_MS)
            w2.close()
            key(w1, "PageDown")
            wait_until(lambda: loop.status().stage_id == "after", 30, "the stage 'after'")
            key(w1, "j")  # JA left: not a cue of the stage 'after'
            w1.get_by_text("JA left: not allowed in stage after").first.wait_for(timeout=UI_TIMEOUT_MS)
            key(w1, "PageDown")
            wait_until(lambda: loop.status().finished, 30, "the end")
            key(w1, "PageDown")
            w1.get_by_text("next stage: the protocol has already ended").first.wait_for(timeout=UI_TIMEOUT_MS)
            w1.get_by_text(re.compile(r"refused: next stage: the protocol has already ended")).first.wait_for(
                timeout=UI_TIMEOUT_MS
            )  # the log panel
            w1.close()
        session = loop.session_path
    msgs = read(session)
    refused = [(m.value, m.detail) for m in read(session, ["/gazewoz/protocol"]) if m.value.startswith("refused")]
    assert refused[0][0] == "refused: JA left" and refused[0][1].startswith("not in control (W1 is)")
    assert "wizard W2 (browser #" in refused[0][1]
    assert refused[-1][0] == "refused: next stage" and refused[-1][1].startswith("the protocol has already ended")
    assert "wizard W1 (browser #" in refused[-1][1]
    (cmd,) = [m for m in msgs if isinstance(m, CueCommand) and m.cue == "ja_left"]
    (event,) = [e for e in msgs if isinstance(e, CueEvent) and e.cue_id == cmd.cue_id]
    assert event.phase == "suppressed" and event.detail.startswith("not allowed in stage after; wizard W1 (browser #")


def test_the_session_records_who_was_there_who_had_control_and_who_gave_each_command(
    browser: Any, tmp_path: Path
) -> None:
    with live_loop(tmp_path, free_protocol(tmp_path), rate_hz=3.0, cloud_stride=8) as loop:
        with console_on(loop) as (console, port):
            w1 = in_control(browser, f"http://127.0.0.1:{port}/")
            (id1,) = console.clients
            w2, _ = _open(browser, f"http://127.0.0.1:{port}/")
            w2.get_by_text("Not in control").wait_for(timeout=UI_TIMEOUT_MS)
            (id2,) = set(console.clients) - {id1}
            w2.get_by_role("button", name="Take control").click(timeout=UI_TIMEOUT_MS)
            w2.get_by_text("You are in control").wait_for(timeout=UI_TIMEOUT_MS)
            w2.get_by_role("button", name=re.compile(r"^Look at participant")).click(timeout=UI_TIMEOUT_MS)
            wait_until(lambda: any(t.cue == "mutual_gaze" for t in loop.status().timings), 30, "the cue")
            w2.locator("xpath=//label[normalize-space()='Note']/ancestor::div[.//input][1]//input").fill("audit note")
            w2.get_by_role("button", name="Add note").click(timeout=UI_TIMEOUT_MS)
            w2.get_by_role("button", name=re.compile(r"^Next stage")).click(timeout=UI_TIMEOUT_MS)
            wait_until(lambda: loop.status().stage_id == "after", 30, "the next stage")
            w2.close()
            wait_until(lambda: console.controller == id1, 30, "control to pass back to W1")
            w1.close()
            wait_until(lambda: console.clients == {}, 30, "both to leave")
            loop.sync()
        session = loop.session_path
    a, b = f"wizard W1 (browser #{id1})", f"wizard W2 (browser #{id2})"
    proto = read(session, ["/gazewoz/protocol"])
    notes = [(m.value, m.detail) for m in proto if m.kind == "note"]
    assert (f"admitted: {a}, in control", f"present: {a} (in control)") in notes
    assert (f"admitted: {b}", f"present: {a} (in control); {b}") in notes
    assert (f"control: {b} took control from {a}", f"present: {a}; {b} (in control)") in notes
    assert (f"left: {b}; control passes to {a}", f"present: {a} (in control)") in notes
    assert (f"left: {a}; nobody in control", "present: nobody") in notes
    assert ("audit note", b) in notes
    assert [m.detail for m in proto if m.kind == "stage"][-1] == f"from free by operator; {b}"
    msgs = read(session)
    (cmd,) = [m for m in msgs if isinstance(m, CueCommand) and m.cue == "mutual_gaze"]
    first = next(e for e in msgs if isinstance(e, CueEvent) and e.cue_id == cmd.cue_id)
    assert first.detail.endswith(b), first.detail


def test_a_head_out_of_view_shows_as_unknown_and_the_gate_says_so(browser: Any, tmp_path: Path) -> None:
    """The participant's head cut by the image's edge: the page shows Looking as unknown (never "not
    looking 0.00"), and an armed gate says what it waits on."""
    from pipelines.study.cues import GateConfig

    from .test_woz_live import PipelineParticipant, pipeline_view

    cut = pipeline_view(-28.0)
    perception = PipelineParticipant(lambda s: cut)
    perception.start()
    with live_loop(tmp_path, free_protocol(tmp_path), perception=perception, rate_hz=5.0, cloud_stride=8) as loop:
        with console_on(loop) as (_, port):
            page = in_control(browser, f"http://127.0.0.1:{port}/")
            page.get_by_text("Looking ? (head cut by the image's left edge)").first.wait_for(timeout=UI_TIMEOUT_MS)
            loop.trigger("ja_left", gated=True, gate=GateConfig("looking", 0.8, 300.0, 60.0, "cancel"))
            page.get_by_text("Looking unknown: head cut by the image's left edge").first.wait_for(timeout=UI_TIMEOUT_MS)
            assert page.get_by_text("not looking").count() == 0
            page.close()
