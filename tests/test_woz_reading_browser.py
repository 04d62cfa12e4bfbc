"""The console's Reading and Health panels in a real browser (Playwright driving Debian's chromium,
headless): the P(Looking) and θ timeline, "head not in view" as its own state, an alert when the
participant comes into and goes out of the view (recorded in the session, once each), and the rate
of the depth topic being recorded. Skipped as ``test_woz_browser`` is."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from .test_woz_browser import browser  # noqa: F401 (the fixture)
from .woz_helpers import UI_TIMEOUT_MS, console_on, free_protocol, in_control, live_loop, read, wait_until


def test_timeline_head_not_in_view_enter_and_leave_alerts_and_topic_rates(browser: Any, tmp_path: Path) -> None:  # noqa: F811
    from .test_woz_live import PipelineParticipant, pipeline_view

    views = {"whole": pipeline_view(0.0), "cut": pipeline_view(-28.0)}
    now = {"view": "cut"}  # the head cut by the image's edge until the test lets it in
    perception = PipelineParticipant(lambda s: views[now["view"]])
    perception.start()
    with live_loop(tmp_path, free_protocol(tmp_path), perception=perception, rate_hz=5.0, cloud_stride=8) as loop:
        with console_on(loop) as (_, port):
            page = in_control(browser, f"http://127.0.0.1:{port}/")
            page.get_by_text("HEAD NOT IN VIEW").first.wait_for(timeout=UI_TIMEOUT_MS)
            assert page.get_by_text("last 30 s").count() == 1  # the timeline's chart
            assert page.locator(".uplot canvas").count() >= 1
            # the Health panel: the depth topic is being written at the sensor's rate
            wait_until(lambda: _hz(page, "/camera/depth/image_raw") > 2.0, 60, "the depth topic's rate")
            page.get_by_text("simulated robot: always connected").first.wait_for(timeout=UI_TIMEOUT_MS)
            now["view"] = "whole"
            _alert(page, "participant in view")
            page.get_by_text(re.compile(r"^(LOOKING|NOT LOOKING)$")).first.wait_for(timeout=UI_TIMEOUT_MS)
            now["view"] = "cut"
            _alert(page, "participant out of view (head cut by the image's left edge)")
            page.get_by_role("button", name="Reconnect robot").click(timeout=UI_TIMEOUT_MS)
            page.get_by_text("reconnect: simulated robot: always connected").first.wait_for(timeout=UI_TIMEOUT_MS)
            samples = loop.status().reading
            assert {s.state for s in samples} >= {"head not in view"} and any(s.p_looking is not None for s in samples)
            page.close()
        session = loop.session_path
    notes = [m.value for m in read(session, ["/gazewoz/protocol"]) if m.kind == "note"]
    alerts = [n for n in notes if n.startswith("participant ")]
    assert alerts == ["participant in view", "participant out of view (head cut by the image's left edge)"]
    assert "robot reconnect: simulated robot: always connected" in notes


def _hz(page: Any, topic: str) -> float:
    """The rate the Health panel shows for ``topic`` (0 when it shows none)."""
    for row in page.locator("tr").all_inner_texts():
        cells = [c.strip() for c in row.split("\t")]
        if cells and cells[0] == topic:
            return float(cells[1])
    return 0.0


def _alert(page: Any, text: str) -> None:
    """Wait for the notification that says ``text`` (not the log's line)."""
    page.get_by_role("alert").filter(has_text=text).first.wait_for(timeout=UI_TIMEOUT_MS)
