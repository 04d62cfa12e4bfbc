"""Shared by the WoZ console tests: a protocol that allows every cue, running a live loop, reading
its session back, checking a JA cue's motion against thesis §2.2.2, and starting a console (on a
live loop, or as a ``gazewoz woz`` process) with a browser page in control of it."""

from __future__ import annotations

import contextlib
import math
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipelines.messages import CueCommand, CueEvent, RobotState
from pipelines.session import Session
from pipelines.study.protocol import Protocol, load_protocol, protocol_cues

from .conftest import ROOT

UI_TIMEOUT_MS = 120_000  # software WebGL on two shared cores: a busy browser answers slowly

FREE_PROTOCOL = """
name = "free"
description = "One manual stage in which every cue is allowed (tests, piloting)"
conditions = ["JA", "Control"]
always_cues = ["stop"]

[choices]
choice1 = ["box1", "box2"]

[[stages]]
id = "free"
advance = "manual"
cues = ["mutual_gaze", "ja_left", "ja_right", "neutral", "ch6_choice1", "pi_responsive"]

[[stages]]
id = "after"
advance = "manual"
"""


def free_protocol(tmp_path: Path) -> Path:
    path = tmp_path / "free.toml"
    path.write_text(FREE_PROTOCOL)
    return path


def stop(p: subprocess.Popen[str], sig: int, timeout_s: float = 60) -> tuple[str, str]:
    """Send ``sig`` to a console process and wait for it to end; kill it (and fail) if it does not,
    so that no test leaves a console running."""
    p.send_signal(sig)
    try:
        return p.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        p.kill()
        p.communicate()
        raise AssertionError(f"the console did not stop on signal {sig} within {timeout_s:g} s") from None


def banner(p: subprocess.Popen[str]) -> list[str]:
    """The lines a console or coding page prints up to "Ctrl-C stops" (it is serving by then)."""
    assert p.stdout is not None
    lines = []
    for line in p.stdout:
        lines.append(line)
        if "Ctrl-C stops" in line:
            break
    return lines


def url_in(lines: list[str], prefix: str) -> str:
    """The URL printed after ``prefix`` ("gazewoz console: ", "gazewoz coding: "), or ""."""
    return next((x.split(": ", 1)[1].strip() for x in lines if x.startswith(prefix)), "")


def wait_until(cond: Callable[[], Any], timeout_s: float, what: str) -> Any:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        v = cond()
        if v:
            return v
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")


@contextlib.contextmanager
def live_loop(
    tmp_path: Path,
    protocol: Protocol | str | Path,
    *,
    condition: str = "JA",
    scenario: str = "box-choice",
    perception: Any = None,
    rate_hz: float = 15.0,
    **cfg: Any,
) -> Iterator[Any]:
    """A started live loop on the simulated box-choice scenario; stopped (session finished) on exit."""
    from woz.live import LiveConfig, LiveLoop
    from woz.perception import TruthPerception
    from woz.sources import SimSource

    p = protocol if isinstance(protocol, Protocol) else load_protocol(protocol)
    src = SimSource(scenario, seed=1, condition=condition, rate_hz=rate_hz, mute=True)
    loop = LiveLoop(
        LiveConfig(p, protocol_cues(p), condition, tmp_path / "sessions", participant="P01", **cfg),
        src,
        src.robot,
        perception if perception is not None else TruthPerception(),
    )
    loop.start()
    try:
        yield loop
    finally:
        loop.stop()


def open_page(browser: Any, url: str) -> tuple[Any, list[int]]:
    """A page on ``url``, and the bytes of every websocket frame it receives."""
    page = browser.new_page(viewport={"width": 1000, "height": 760})  # fewer pixels to rasterise in software
    received: list[int] = []
    page.on("websocket", lambda ws: ws.on("framereceived", lambda payload: received.append(len(payload))))
    page.goto(url)
    return page, received


def in_control(browser: Any, url: str) -> Any:
    """A page on the console at ``url``, once it says "You are in control" (the first wizard's)."""
    page, _ = open_page(browser, url)
    page.get_by_text("You are in control").wait_for(timeout=UI_TIMEOUT_MS)
    return page


@contextlib.contextmanager
def console_on(loop: Any, access: Any = None) -> Iterator[tuple[Any, int]]:
    """A console for ``loop`` on a free port (every browser a wizard unless ``access`` says otherwise):
    (console, port); the console and its server stopped on exit."""
    from viewer.access import Access
    from viewer.scene import start_server, stop_server
    from woz.console import Console

    server = start_server("127.0.0.1", 0)
    console = Console(server, loop, access if access is not None else Access("127.0.0.1"), view_hz=3.0)
    console.start()
    try:
        yield console, server.get_port()
    finally:
        console.stop()
        stop_server(server)


@dataclass
class WozProcess:
    """A ``gazewoz woz`` process serving its console at ``url``; ``out`` and ``err`` once it stopped."""

    proc: subprocess.Popen[str]
    url: str = ""
    out: str = ""
    err: str = ""


@contextlib.contextmanager
def woz_process(args: list[str]) -> Iterator[WozProcess]:
    """``gazewoz woz ARGS``, serving (its console's URL read from the banner); on exit stopped by
    SIGINT (never left running), and then it must have exited cleanly."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "gazewoz", "woz", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    run = WozProcess(proc)
    try:
        run.url = url_in(banner(proc), "gazewoz console: ")
        assert run.url, proc.stderr.read() if proc.stderr else ""
        yield run
    finally:
        run.out, run.err = stop(proc, signal.SIGINT, timeout_s=90)
    assert proc.returncode == 0, run.err


def read(path: Path, topics: list[str] | None = None) -> list[Any]:
    with Session.open(path) as s:
        return list(s.messages(topics))


def cue_record(msgs: list[Any], cue_id: str) -> tuple[CueCommand, list[CueEvent]]:
    cmd = next(m for m in msgs if isinstance(m, CueCommand) and m.cue_id == cue_id)
    return cmd, [m for m in msgs if isinstance(m, CueEvent) and m.cue_id == cue_id]


def check_ja_motion(
    msgs: list[Any], cue_id: str, object_pan_rad: float, side: str = "left"
) -> tuple[float, float, float]:
    """The recorded JA cue moved the head as §2.2.2 prescribes: to the participant, to the object's
    pan while lowered 20-30° from the mutual-gaze tilt, and back. Returns (gaze pan, gaze tilt,
    lowering) in radians."""
    _cmd, events = cue_record(msgs, cue_id)
    events = [e for e in events if e.phase != "queued"]  # a gated cue waited first
    phases = [e.phase for e in events]
    assert phases == ["sent", "acknowledged", "started", "completed"], phases
    lat = [e.latency_ns for e in events]
    assert lat == sorted(lat) and lat[0] >= 0
    t0, t1 = events[2].t_ns, events[-1].t_ns  # from the first motion to the end
    joints = [m for m in msgs if isinstance(m, RobotState) and t0 <= m.t_ns <= t1]
    assert len(joints) > 10
    pan = [m.position_rad("head_pan") for m in joints]
    tilt = [m.position_rad("head_tilt") for m in joints]
    extreme = max(range(len(pan)), key=lambda i: pan[i] if side == "left" else -pan[i])
    assert abs(pan[extreme] - object_pan_rad) < math.radians(1.5), (math.degrees(pan[extreme]), object_pan_rad)
    # the mutual-gaze pose: where the head holds before it turns to the object
    gaze = next(i for i in range(1, extreme) if abs(pan[i] - pan[i - 1]) < 1e-6 and abs(tilt[i] - tilt[i - 1]) < 1e-6)
    lowered = tilt[extreme] - tilt[gaze]
    assert math.radians(20) <= lowered <= math.radians(30), math.degrees(lowered)
    assert abs(pan[-1] - pan[gaze]) < math.radians(1) and abs(tilt[-1] - tilt[gaze]) < math.radians(1)  # back
    return pan[gaze], tilt[gaze], lowered
