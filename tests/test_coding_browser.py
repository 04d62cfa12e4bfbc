"""The coding workstation in a real browser (Playwright driving Debian's chromium, headless), with
a headless native Rerun viewer (Vulkan through Mesa's lavapipe: apt-get install mesa-vulkan-drivers).

End to end: ``gazewoz code`` serves the page and drives the viewer; 10 frames are coded with
hotkeys; the sidecar holds the codes, the Rerun recording's code track holds the same, and the
viewer's time cursor is on the frame being coded. And access: without the token a browser is
sent nothing of the recording; a blind coder's page never shows the condition or the cues.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from pipelines.session.sidecar import load_codes, sidecar_path

from .coding_helpers import JA_FRAME, coding_session, damage_chunk
from .conftest import ROOT
from .test_coding import track_from_rrd
from .test_woz_browser import UI_TIMEOUT_MS, _open, browser  # noqa: F401 - the browser fixture
from .woz_helpers import banner, stop, url_in, wait_until


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _start(session: Path, *args: str) -> tuple[subprocess.Popen[str], str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "gazewoz", "code", str(session), "--port", "0", "--seconds", "600", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    url = url_in(banner(proc), "gazewoz coding: ")
    if not url:
        stop(proc, 9)
        raise AssertionError(proc.stderr.read() if proc.stderr else "no URL printed")
    return proc, url


def _canvas_shown(page: Any) -> bool:
    """Whether viser's 3D canvas is displayed."""
    shown = "[...document.querySelectorAll('canvas')].some(c => getComputedStyle(c).display !== 'none')"
    return bool(page.evaluate(shown))


@pytest.fixture
def session(tmp_path: Path) -> Iterator[Path]:
    yield coding_session(tmp_path / "p03.mcap")


def test_code_ten_frames_with_hotkeys_sidecar_and_rerun(browser: Any, session: Path, tmp_path: Path) -> None:  # noqa: F811
    from rerun.experimental import ViewerClient

    if not list(Path("/usr/share/vulkan/icd.d").glob("lvp_icd.*.json")):
        if os.environ.get("CI"):
            pytest.fail("no Vulkan for the headless Rerun viewer: apt-get install mesa-vulkan-drivers")
        pytest.skip("no Vulkan for the headless Rerun viewer: apt-get install mesa-vulkan-drivers")

    rrd, rerun_port = tmp_path / "alice.rrd", _free_port()
    proc, url = _start(
        session, "--coder", "alice", "--rerun", "headless", "--rerun-port", str(rerun_port), "--rrd", str(rrd)
    )
    try:
        page, _ = _open(browser, url)
        page.get_by_text("frame 1 / 90").wait_for(timeout=UI_TIMEOUT_MS)
        assert _canvas_shown(page) is False  # no --scene: the empty 3D canvas is left out (speed)
        page.evaluate("document.activeElement && document.activeElement.blur()")
        page.keyboard.press("s")  # robot
        for _ in range(4):
            page.keyboard.press("ArrowRight")
        page.keyboard.press("a")  # left object, from frame 5 on
        for _ in range(5):
            page.keyboard.press("ArrowRight")
        page.get_by_text("frame 10 / 90").wait_for(timeout=UI_TIMEOUT_MS)
        page.keyboard.press("d")  # right object at frame 10
        page.get_by_text("gaze: right_object").wait_for(timeout=UI_TIMEOUT_MS)
        body = page.inner_text("body")
        assert "stage stage1" in body and "condition JA" in body and "robot looks ahead" in body
        viewer = ViewerClient(f"rerun+http://127.0.0.1:{rerun_port}/proxy")
        wait_until(
            lambda: any(r.current_time == 9 for r in viewer.get_state().recordings), 60, "Rerun's cursor on frame 10"
        )
        page.keyboard.press("PageDown")  # next cue: the JA cue
        page.get_by_text(f"frame {JA_FRAME + 1} / 90").wait_for(timeout=UI_TIMEOUT_MS)
        wait_until(
            lambda: any(r.current_time == JA_FRAME for r in viewer.get_state().recordings), 60, "Rerun following"
        )
        page.close()
    finally:
        out, err = stop(proc, 2, timeout_s=90)
    assert proc.returncode == 0, err
    codes = load_codes(sidecar_path(session, "alice"))
    names = codes.names("gaze")
    assert list(names[:10]) == ["robot"] * 4 + ["left_object"] * 5 + ["right_object"]
    assert all(n is None for n in names[10:])
    assert "gaze 10" in out
    assert track_from_rrd(rrd, "/codes/alice/gaze", 90) == list(codes.tracks["gaze"].code)


def test_token_and_blind(browser: Any, session: Path) -> None:  # noqa: F811
    proc, url = _start(
        session, "--coder", "cy", "--blind", "--scene", "--rerun", "none", "--token", "tok-1234567890abc"
    )
    try:
        stranger, got = _open(browser, url.split("?")[0])
        stranger.get_by_text("needs its access token").wait_for(timeout=UI_TIMEOUT_MS)
        body = stranger.inner_text("body")
        assert "frame 1" not in body and "p03.mcap" not in body
        assert sum(got) < 100_000  # no images sent
        stranger.close()
        page, got = _open(browser, url)  # the printed URL carries the token
        page.get_by_text("frame 1 / 90").wait_for(timeout=UI_TIMEOUT_MS)
        assert sum(got) > 100_000 or page.locator("img").count() > 0
        assert _canvas_shown(page) is True  # --scene draws into it
        page.evaluate("document.activeElement && document.activeElement.blur()")
        for _ in range(JA_FRAME):
            page.keyboard.press("ArrowRight")
        page.get_by_text(f"frame {JA_FRAME + 1} / 90").wait_for(timeout=UI_TIMEOUT_MS)
        body = page.inner_text("body")
        for secret in ("condition", "ja_left", "robot looks", "next cue", "cue **"):
            assert secret not in body, secret
        page.close()
    finally:
        stop(proc, 2, timeout_s=90)
    assert not sidecar_path(session, "cy").exists()  # moving alone codes nothing


def test_blind_page_is_sent_nothing_derived_from_the_answer(browser: Any, session: Path) -> None:  # noqa: F811
    proc, url = _start(session, "--coder", "cy", "--blind", "--rerun", "none")
    try:
        page = browser.new_page(viewport={"width": 1000, "height": 760})
        sent: list[bytes] = []  # everything the server sends this browser
        page.on(
            "websocket",
            lambda ws: ws.on("framereceived", lambda m: sent.append(m if isinstance(m, bytes) else m.encode())),
        )
        page.goto(url)
        page.get_by_text("frame 1 / 90").wait_for(timeout=UI_TIMEOUT_MS)
        page.evaluate("document.activeElement && document.activeElement.blur()")
        for _ in range(7):
            page.keyboard.press("Shift+ArrowRight")
        for _ in range(6):
            page.keyboard.press("ArrowRight")  # past the choice (frame 51) to just after the JA cue (frame 76)
        page.get_by_text(f"frame {JA_FRAME + 2} / 90").wait_for(timeout=UI_TIMEOUT_MS)
        body = page.inner_text("body")
        for secret in ("choice", "JA", "ja_", "condition", "left_object", "cue", "robot looks"):
            assert secret not in body, secret
        assert "stage #3" in body  # the stage by number
        wire = b"".join(sent)
        for secret in (b"choice1", b"ja_left", b"left_object", b"condition", b"JA windows"):
            assert secret not in wire, secret
        page.close()
    finally:
        stop(proc, 2, timeout_s=90)


def test_a_damaged_chunk_shows_one_line_and_the_page_goes_on(browser: Any, session: Path) -> None:  # noqa: F811
    first, last = damage_chunk(session, 1)  # frames 16-30 (0.5 s of the recording) cannot be read
    assert (first, last) == (15, 29)
    proc, url = _start(session, "--coder", "ann", "--rerun", "none")
    try:
        page, _ = _open(browser, url)
        page.get_by_text("frame 1 / 90").wait_for(timeout=UI_TIMEOUT_MS)
        page.evaluate("document.activeElement && document.activeElement.blur()")
        page.keyboard.press("Shift+ArrowRight")
        page.keyboard.press("Shift+ArrowRight")  # into the damaged chunk
        page.get_by_text("frame 21 / 90").wait_for(timeout=UI_TIMEOUT_MS)
        line = page.get_by_text("damaged chunk")
        line.wait_for(timeout=UI_TIMEOUT_MS)
        text = line.inner_text()
        assert text.startswith("⚠ frame 21 cannot be shown: p03.mcap: damaged chunk at byte") and "\n" not in text
        assert page.inner_text("body").count("damaged chunk") == 1  # one line
        page.keyboard.press("Shift+ArrowRight")  # on to readable frames: the page still answers
        page.get_by_text("frame 31 / 90").wait_for(timeout=UI_TIMEOUT_MS)
        page.keyboard.press("ArrowRight")
        page.get_by_text("frame 32 / 90").wait_for(timeout=UI_TIMEOUT_MS)
        page.keyboard.press("s")
        page.get_by_text("gaze: robot").wait_for(timeout=UI_TIMEOUT_MS)
        assert "damaged chunk" not in page.inner_text("body")  # the line goes with the problem
        page.close()
    finally:
        _out, err = stop(proc, 2, timeout_s=90)
    assert proc.returncode == 0, err
    assert err.count("damaged chunk") == 1 and "Traceback" not in err, err  # logged once, in the terminal too
    assert load_codes(sidecar_path(session, "ann")).names("gaze")[31] == "robot"


def test_adapt_to_my_codes_by_hotkey_and_button(browser: Any, tmp_path: Path) -> None:  # noqa: F811
    from .synthetic import person_session

    session = person_session(tmp_path / "p05.mcap", [(2.0, 0.0, 0)] * 50)  # the participant faces the robot
    proc, url = _start(session, "--coder", "ann", "--prefill", "--rerun", "none")
    try:
        page, _ = _open(browser, url)
        page.get_by_text("frame 1 / 50").wait_for(timeout=UI_TIMEOUT_MS)
        assert "Adapt to my codes [U]" in page.inner_text("body")
        page.evaluate("document.activeElement && document.activeElement.blur()")
        page.keyboard.press("u")  # nothing coded yet: refused, in one line
        page.get_by_text("⚠ cannot adapt yet: 0 frames coded Looking and 0 Not Looking").wait_for(timeout=UI_TIMEOUT_MS)
        page.keyboard.press("s")  # robot, as proposed: confirmed
        page.keyboard.press("Shift+ArrowRight")
        page.keyboard.press("Shift+ArrowRight")  # held on frames 2-21
        page.get_by_text("frame 21 / 50").wait_for(timeout=UI_TIMEOUT_MS)
        page.keyboard.press("f")  # other, where robot is proposed: changed
        page.keyboard.press("Shift+ArrowRight")
        page.keyboard.press("Shift+ArrowRight")
        page.get_by_text("frame 41 / 50").wait_for(timeout=UI_TIMEOUT_MS)
        page.get_by_text("proposals: 50 % accepted (1 confirmed, 1 changed)").wait_for(timeout=UI_TIMEOUT_MS)
        page.get_by_role("button", name="Adapt to my codes [U]").click()
        # the result line in the panel (and, for a few seconds, in a notification)
        line = page.locator("p", has_text="adapted on 41 frames (L 20 / !L 21); re-proposed 9 uncoded frames")
        line.wait_for(timeout=UI_TIMEOUT_MS)
        assert line.inner_text().rstrip().endswith(" s") and "⚠" not in page.inner_text("body")
        page.get_by_text("since the last adapt: none decided yet").wait_for(timeout=UI_TIMEOUT_MS)
        page.close()
    finally:
        _out, err = stop(proc, 2, timeout_s=90)
    assert proc.returncode == 0, err
    assert "Traceback" not in err, err
    codes = load_codes(sidecar_path(session, "ann"))
    names = codes.names("gaze")
    assert list(names[:41]) == ["robot"] * 20 + ["other"] * 21 and all(n is None for n in names[41:])


def test_undo_redo_and_clear_by_hotkey(browser: Any, session: Path) -> None:  # noqa: F811
    proc, url = _start(session, "--coder", "ann", "--rerun", "none")
    try:
        page, _ = _open(browser, url)
        page.get_by_text("frame 1 / 90").wait_for(timeout=UI_TIMEOUT_MS)
        page.evaluate("document.activeElement && document.activeElement.blur()")
        page.keyboard.press("s")
        page.get_by_text("gaze: robot").wait_for(timeout=UI_TIMEOUT_MS)
        page.keyboard.press("Control+z")
        page.get_by_text("↶ undone: coded gaze robot, frame 1").wait_for(timeout=UI_TIMEOUT_MS)
        body = page.inner_text("body")
        assert "gaze: –" in body and "point: –" in body  # Ctrl+Z is not Z (points left)
        page.keyboard.press("Control+Shift+z")
        page.get_by_text("↷ redone: coded gaze robot, frame 1").wait_for(timeout=UI_TIMEOUT_MS)
        page.get_by_text("gaze: robot").wait_for(timeout=UI_TIMEOUT_MS)
        for _ in range(3):
            page.keyboard.press("ArrowRight")  # robot carried onto frames 2-4
        page.keyboard.press("m")
        page.keyboard.press("ArrowLeft")
        page.keyboard.press("ArrowLeft")
        page.get_by_text("marked frame 4: Clear uncodes frames 2–4").wait_for(timeout=UI_TIMEOUT_MS)
        page.keyboard.press("Delete")
        page.get_by_text("cleared, frames 2–4").wait_for(timeout=UI_TIMEOUT_MS)
        assert "gaze: –" in page.inner_text("body")
        page.close()
    finally:
        _out, err = stop(proc, 2, timeout_s=90)
    assert proc.returncode == 0, err
    names = load_codes(sidecar_path(session, "ann")).names("gaze")
    assert list(names[:5]) == ["robot", None, None, None, None]


def test_the_picture_fills_the_window_beside_the_controls_zooms_and_pages_the_ja_window(
    browser: Any,  # noqa: F811
    session: Path,
) -> None:
    proc, url = _start(session, "--coder", "ann", "--rerun", "none")
    frames = "[...document.querySelectorAll('img')].filter(i => i.naturalWidth < 10 * i.naturalHeight)"
    """Not the timeline's strip under the frame (10 or more times as wide as high)."""
    widest = f"Math.max(...{frames}.map(i => i.clientWidth))"
    natural = f"{frames}.filter(i => i.clientWidth > 500).map(i => i.naturalWidth)"
    try:
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.goto(url)
        page.get_by_text("frame 1 / 90").wait_for(timeout=UI_TIMEOUT_MS)
        assert page.evaluate(widest) >= 700  # the side panel showed it 366 px wide
        assert page.evaluate(natural) == [64]  # the session's 64×48 frames, scaled up by the page
        page.get_by_label("Zoom", exact=True).click()  # viser's dropdown: a combobox and its listbox
        page.get_by_role("option", name="2×", exact=True).click()
        wait_until(lambda: page.evaluate(natural) == [32], 10.0, "the zoomed frame")  # half the frame, its middle
        page.get_by_text("JA window", exact=True).click()
        page.get_by_text("frames 31–36 of 31–75 · page 1 / 8").wait_for(timeout=UI_TIMEOUT_MS)
        page.get_by_text("later ▶").click()
        page.get_by_text("frames 37–42 of 31–75 · page 2 / 8").wait_for(timeout=UI_TIMEOUT_MS)
        page.close()
    finally:
        _out, err = stop(proc, 2, timeout_s=90)
    assert proc.returncode == 0, err


STRIP = "[...document.querySelectorAll('img')].find(i => i.naturalWidth > 200 && i.naturalHeight < 200)"
PIXEL = (
    "([x, y]) => { const i = "
    + STRIP
    + """; if (!i) return null; const c = document.createElement('canvas');
  c.width = i.naturalWidth; c.height = i.naturalHeight; const g = c.getContext('2d'); g.drawImage(i, 0, 0);
  return [...g.getImageData(x, y, 1, 1).data].slice(0, 3); }"""
)
"""The strip's pixel (x, y) as the page has it: [r, g, b] (null while a new strip loads: no size yet)."""


def test_timeline_seek_code_a_marked_range_and_move_its_edge(browser: Any, session: Path) -> None:  # noqa: F811
    from coding.timeline_view import GAP, LABEL_PX, PALETTE, RIGHT_PX, ROW_H, Layout
    from coding.workstation import Workstation
    from pipelines.annotation.codes import load_scheme

    other = Workstation(session, "c2", load_scheme())
    other.hotkey("a")
    other.step(89)  # c2: left object on every frame
    other.close()
    proc, url = _start(session, "--coder", "ann", "--rerun", "none")
    try:
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.goto(url)
        page.get_by_text("frame 1 / 90").wait_for(timeout=UI_TIMEOUT_MS)
        strip_src = lambda: page.evaluate(f"({STRIP})?.src ?? null")  # noqa: E731 - null: a new one loading
        first = strip_src()
        seek = page.locator(".mantine-Slider-root").first  # the timeline's, under the strip
        box, shown = seek.bounding_box(), page.evaluate(f"JSON.stringify(({STRIP}).getBoundingClientRect())")
        assert box is not None
        strip = __import__("json").loads(shown)
        width = page.evaluate(f"({STRIP}).naturalWidth")
        scale = strip["width"] / width  # the strip's frames lie over the slider's track
        assert abs(strip["x"] + LABEL_PX * scale - box["x"]) < 8
        assert abs(strip["x"] + (width - RIGHT_PX) * scale - (box["x"] + box["width"])) < 8
        seek.click(position={"x": box["width"] / 2, "y": box["height"] / 2})  # click to seek: the middle
        page.get_by_text("frame 45 / 90").or_(page.get_by_text("frame 46 / 90")).wait_for(timeout=UI_TIMEOUT_MS)
        wait_until(lambda: strip_src() not in (None, first), 10.0, "the strip redrawn with the cursor")
        start = int(page.inner_text("body").split("frame ")[1].split(" /")[0]) - 1
        page.evaluate("document.activeElement && document.activeElement.blur()")
        page.keyboard.press("m")
        for _ in range(5):
            page.keyboard.press("ArrowRight")
        page.get_by_text("a code codes them").wait_for(timeout=UI_TIMEOUT_MS)
        before = strip_src()
        page.keyboard.press("d")  # right object, on the whole marked range
        page.get_by_text(f"coded gaze right_object, frames {start + 1}–{start + 6}").wait_for(timeout=UI_TIMEOUT_MS)
        page.get_by_text("differs from c2 (left_object)").wait_for(timeout=UI_TIMEOUT_MS)
        wait_until(lambda: strip_src() not in (None, before), 10.0, "the strip showing the range coded")
        lay = Layout(0, 89, width, LABEL_PX, RIGHT_PX)
        y = GAP + ROW_H // 2  # ann's gaze row
        x = lay.column(start + 2)
        wait_until(lambda: page.evaluate(PIXEL, [x, y]) == list(PALETTE[2]), 10.0, "right object's colour there")
        differs = page.evaluate(PIXEL, [x, GAP + 3 * (ROW_H + GAP) + ROW_H // 2])  # the row of red ticks
        assert differs[0] > 180 and differs[1] < 80, differs
        page.keyboard.press("Alt+ArrowRight")  # on the run's last frame: it grows by one
        page.get_by_text(f"moved the gaze boundary right, frame {start + 7}").wait_for(timeout=UI_TIMEOUT_MS)
        page.get_by_text(f"frame {start + 7} / 90").wait_for(timeout=UI_TIMEOUT_MS)
        assert page.url.startswith(url.split("?")[0])  # Alt+→ did not navigate the browser
        edges = page.locator(".multi-slider").first  # the gaze run's edge handles, under the seek slider
        track = edges.locator(".multi-slider-track-container").bounding_box()
        assert track is not None and abs(track["x"] + track["width"] - (box["x"] + box["width"])) < 12
        per_frame = track["width"] / 90  # boundaries 0..90 over the track
        thumb = edges.locator(".multi-slider-thumb").nth(1)
        edge_x = track["x"] + (start + 7) * per_frame  # the run's right edge: after frame start + 6

        def at_edge() -> Any:
            b = thumb.bounding_box()
            return b if b is not None and abs(b["x"] + b["width"] / 2 - edge_x) < 3 else None

        right = wait_until(at_edge, 10.0, "the handle at the run's edge")
        page.mouse.move(right["x"] + right["width"] / 2, right["y"] + right["height"] / 2)
        page.mouse.down()
        for k in range(1, 4):  # dragged three frames on, in steps: one edit
            page.mouse.move(right["x"] + right["width"] / 2 + k * per_frame, right["y"] + right["height"] / 2)
            time.sleep(0.2)
        page.mouse.up()
        page.get_by_text(f"moved the gaze edges, frames {start + 8}–{start + 10}").wait_for(timeout=UI_TIMEOUT_MS)
        page.keyboard.press("Control+z")  # the whole drag undone at once
        page.get_by_text(f"↶ undone: moved the gaze edges, frames {start + 8}–{start + 10}").wait_for(
            timeout=UI_TIMEOUT_MS
        )
        page.keyboard.press("Control+Shift+z")
        page.get_by_text("↷ redone: moved the gaze edges").wait_for(timeout=UI_TIMEOUT_MS)
        page.close()
    finally:
        _out, err = stop(proc, 2, timeout_s=90)
    assert proc.returncode == 0, err
    names = load_codes(sidecar_path(session, "ann")).names("gaze")
    assert list(names[start : start + 10]) == ["right_object"] * 10
    assert names[start - 1] is None and names[start + 10] is None
