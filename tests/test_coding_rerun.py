"""The coding workstation's Rerun side: what it listens on, and a web viewer that follows the coder.

Participants' images must not be open to the network: ``gazewoz code`` runs as a subprocess and,
while it serves, every listening socket of it and of the processes it started (the Rerun viewer,
the web viewer's file server) is read from the system; with ``--host 127.0.0.1`` each must be on
127.0.0.1 or ::1, and off loopback only the coding page (behind its token) may be elsewhere.

And with ``--rerun web`` the viewer in the browser (Rerun's wasm viewer, in headless chromium
through SwiftShader) shows the frame being coded: its own time cursor, read from the viewer's
state, is on the coder's frame when the page opens and after every move.
"""

from __future__ import annotations

import ipaddress
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import psutil
import pytest

from .coding_helpers import JA_FRAME, coding_session
from .conftest import ROOT
from .test_woz_browser import UI_TIMEOUT_MS, _open, browser  # noqa: F401 - the browser fixture
from .woz_helpers import banner, stop, url_in, wait_until


def _free_port_pair() -> int:
    """A port P with P and P+1 free (gRPC and the web page)."""
    for _ in range(50):
        with socket.socket() as a, socket.socket() as b:
            a.bind(("127.0.0.1", 0))
            p = int(a.getsockname()[1])
            try:
                b.bind(("127.0.0.1", p + 1))
            except OSError:
                continue
            return p
    raise AssertionError("no two free ports in a row")


def _start(session: Path, *args: str) -> tuple[subprocess.Popen[str], list[str]]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "woz.cli", "code", str(session), "--coder", "c1", "--port", "0", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    lines = banner(proc)
    if not url_in(lines, "gazewoz coding: "):
        stop(proc, 9)
        raise AssertionError(proc.stderr.read() if proc.stderr else "no URL printed")
    return proc, lines


def _listening(pid: int) -> dict[tuple[str, int], int]:
    """Every listening TCP/UDP socket of ``pid`` and its descendants: (address, port) -> pid."""
    found: dict[tuple[str, int], int] = {}
    root = psutil.Process(pid)
    for p in [root, *root.children(recursive=True)]:
        try:
            conns = p.net_connections(kind="inet")
        except psutil.NoSuchProcess:
            continue
        for c in conns:
            if c.status == psutil.CONN_LISTEN or (c.type == socket.SOCK_DGRAM and not c.raddr):
                found[(c.laddr.ip, c.laddr.port)] = p.pid
    return found


def _loopback(ip: str) -> bool:
    return ipaddress.ip_address(ip.split("%")[0]).is_loopback


def _has_lavapipe() -> bool:
    return bool(list(Path("/usr/share/vulkan/icd.d").glob("lvp_icd.*.json")))


@pytest.fixture
def session(tmp_path: Path) -> Iterator[Path]:
    yield coding_session(tmp_path / "p03.mcap")


@pytest.mark.parametrize("mode", ["web", "headless", "none"])
def test_nothing_listens_beyond_loopback(session: Path, mode: str) -> None:
    if mode == "headless" and not _has_lavapipe():
        pytest.skip("no Vulkan for the headless Rerun viewer: apt-get install mesa-vulkan-drivers")
    port = _free_port_pair()
    proc, lines = _start(session, "--rerun", mode, "--rerun-port", str(port), "--seconds", "120")
    try:
        time.sleep(1.0)  # anything started late (the web viewer's file server) is up by now
        sockets = _listening(proc.pid)
    finally:
        stop(proc, 2, timeout_s=90)
    assert proc.returncode == 0
    page_port = int(url_in(lines, "gazewoz coding: ").split(":")[2].split("/")[0])
    ports = {p for _, p in sockets}
    assert page_port in ports  # the scan sees what the command serves
    if mode == "web":
        assert {port, port + 1} <= ports, sockets  # gRPC and the viewer's page
    elif mode == "headless":
        assert port in ports, sockets  # the viewer's gRPC server
    else:
        assert ports == {page_port}, sockets  # no Rerun at all
    wide = {k: v for k, v in sockets.items() if not _loopback(k[0])}
    assert not wide, f"listening beyond loopback: {wide}"


def test_off_loopback_only_the_page_with_its_token(session: Path) -> None:
    port = _free_port_pair()
    proc, lines = _start(
        session, "--host", "0.0.0.0", "--rerun", "web", "--rerun-port", str(port), "--seconds", "120"
    )  # fmt: skip
    try:
        time.sleep(1.0)
        sockets = _listening(proc.pid)
    finally:
        stop(proc, 2, timeout_s=90)
    url = url_in(lines, "gazewoz coding: ")
    page_port = int(url.split(":")[2].split("/")[0])
    assert any(x.startswith("  access token: ") for x in lines)  # the page off loopback needs its token
    assert {port, port + 1} <= {p for _, p in sockets}
    wide = {k for k in sockets if not _loopback(k[0])}
    assert wide == {("0.0.0.0", page_port)}, sockets  # Rerun stays on loopback
    assert any(f"-L {port}:127.0.0.1:{port} -L {port + 1}:127.0.0.1:{port + 1}" in x for x in lines), lines


def _viewer_time(page: Any) -> int | None:
    """The web viewer's own time cursor on its active timeline (None until it has one)."""
    t = page.evaluate("window.gazewozRerun ? window.gazewozRerun.viewerTime() : null")
    return None if t is None else int(t)


def test_web_viewer_follows_the_coder(browser: Any, session: Path) -> None:  # noqa: F811
    port = _free_port_pair()
    proc, lines = _start(session, "--rerun", "web", "--rerun-port", str(port), "--seconds", "600")
    try:
        rerun_url = url_in(lines, "  Rerun: ")
        assert rerun_url.startswith(f"http://127.0.0.1:{port + 1}/"), lines
        coding, _ = _open(browser, url_in(lines, "gazewoz coding: "))
        coding.get_by_text("frame 1 / 90").wait_for(timeout=UI_TIMEOUT_MS)
        viewer = browser.new_page(viewport={"width": 900, "height": 600})
        viewer.goto(rerun_url)
        # opens on the coder's frame (frame 1 is index 0), paused: not on the newest data
        wait_until(lambda: _viewer_time(viewer) == 0, 180, "the web viewer on frame 1")
        coding.bring_to_front()
        coding.evaluate("document.activeElement && document.activeElement.blur()")
        for _ in range(5):
            coding.keyboard.press("ArrowRight")
        coding.get_by_text("frame 6 / 90").wait_for(timeout=UI_TIMEOUT_MS)
        wait_until(lambda: _viewer_time(viewer) == 5, 60, "the web viewer on frame 6")
        coding.keyboard.press("PageDown")  # next cue: the JA cue
        coding.get_by_text(f"frame {JA_FRAME + 1} / 90").wait_for(timeout=UI_TIMEOUT_MS)
        wait_until(lambda: _viewer_time(viewer) == JA_FRAME, 60, "the web viewer on the JA cue's frame")
        coding.keyboard.press("ArrowLeft")  # and back
        wait_until(lambda: _viewer_time(viewer) == JA_FRAME - 1, 60, "the web viewer one frame back")
        time.sleep(1.0)
        assert _viewer_time(viewer) == JA_FRAME - 1  # it stays there (paused, not playing on)
        viewer.close()
        coding.close()
    finally:
        stop(proc, 2, timeout_s=90)
    assert proc.returncode == 0
