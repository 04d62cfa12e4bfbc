"""The coding workstation's Rerun side: what it listens on, and a web viewer that follows the coder.

Participants' images must not be open to the network: ``gazewoz code`` runs as a subprocess and,
while it serves, every listening socket of it and of the processes it started (the Rerun viewer,
the web viewer's file server) is read from the system; with ``--host 127.0.0.1`` each must be on
127.0.0.1 or ::1, and off loopback only the coding page and the Rerun page may be elsewhere, both
behind the one token (and the Rerun page the viewer's only way to its data).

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
import urllib.error
import urllib.request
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
        [sys.executable, "-m", "gazewoz", "code", str(session), "--coder", "c1", "--port", "0", *args],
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


TOKEN = "a-token-for-the-tests-0123456789"
GRPC_CALL = "/rerun.sdk_comms.v1alpha1.MessageProxyService/ReadMessages"  # what the web viewer asks for


def _get(url: str, cookie: str | None = None, post: bytes | None = None) -> tuple[int, dict[str, str], bytes]:
    """Status, headers and body of one request (an error status is an answer too)."""
    req = urllib.request.Request(url, data=post, headers={"Cookie": cookie} if cookie else {})
    if post is not None:
        req.add_header("Content-Type", "application/grpc-web+proto")
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            return r.status, dict(r.headers.items()), r.read()
    except urllib.error.HTTPError as e:
        return e.code, dict(e.headers.items()), e.read()


def test_off_loopback_rerun_only_through_the_page_with_its_token(session: Path) -> None:
    port = _free_port_pair()
    proc, lines = _start(
        session, "--host", "0.0.0.0", "--token", TOKEN, "--rerun", "web", "--rerun-port", str(port),
        "--seconds", "120",
    )  # fmt: skip
    try:
        time.sleep(1.0)
        sockets = _listening(proc.pid)
        web = f"http://127.0.0.1:{port + 1}"
        asked = {
            what: _get(web + path, post=b"" if what == "gRPC" else None)[0]
            for what, path in [
                ("page", "/"),
                ("page, wrong token", "/?token=" + "x" * len(TOKEN)),
                ("viewer js", "/re_viewer.js"),
                ("viewer wasm", "/re_viewer_bg.wasm"),
                ("cursor", "/cursor?after=0"),
                ("gRPC", GRPC_CALL),
            ]
        }
        status, headers, body = _get(f"{web}/?token={TOKEN}")
        cookie = headers.get("Set-Cookie", "")
        with_cookie = _get(web + "/cursor?after=0", cookie=cookie.split(";")[0])[0]
        wrong_cookie = _get(web + "/cursor?after=0", cookie=cookie.split("=")[0] + "=forged")[0]
    finally:
        stop(proc, 2, timeout_s=90)
    url = url_in(lines, "gazewoz coding: ")
    page_port = int(url.split(":")[2].split("/")[0])
    assert any(x.startswith("  access token: ") for x in lines)  # the page off loopback needs its token
    wide = {k for k in sockets if not _loopback(k[0])}
    assert wide == {("0.0.0.0", page_port), ("0.0.0.0", port + 1)}, sockets  # the two pages, nothing else
    assert ("127.0.0.1", port) in sockets, sockets  # the recording's gRPC server: loopback only
    assert any(pid != proc.pid for pid in sockets.values()), sockets  # rerun --serve-web, on loopback too
    # without the token or its cookie, nothing: not the page, the viewer, the cursor nor the data
    assert asked == dict.fromkeys(asked, 403), asked
    # the Rerun page's address carries the token, as the coding page's does
    assert url_in(lines, "  Rerun: ") == f"http://127.0.0.1:{port + 1}/?token={TOKEN}", lines
    assert status == 200 and b"re_viewer.js" in body
    assert "HttpOnly" in cookie and "SameSite=Strict" in cookie, cookie
    assert TOKEN not in cookie  # the cookie is a secret of its own
    assert (with_cookie, wrong_cookie) == (200, 403)


def _viewer_time(page: Any) -> int | None:
    """The web viewer's own time cursor on its active timeline (None until it has one)."""
    t = page.evaluate("window.gazewozRerun ? window.gazewozRerun.viewerTime() : null")
    return None if t is None else int(t)


@pytest.mark.parametrize("where", ["loopback", "off loopback"])
def test_web_viewer_follows_the_coder(browser: Any, session: Path, where: str) -> None:  # noqa: F811
    port = _free_port_pair()
    wide = ["--host", "0.0.0.0", "--token", TOKEN] if where == "off loopback" else []
    proc, lines = _start(session, *wide, "--rerun", "web", "--rerun-port", str(port), "--seconds", "600")
    try:
        rerun_url = url_in(lines, "  Rerun: ")
        assert rerun_url.startswith(f"http://127.0.0.1:{port + 1}/"), lines
        coding, _ = _open(browser, url_in(lines, "gazewoz coding: "))
        coding.get_by_text("frame 1 / 90").wait_for(timeout=UI_TIMEOUT_MS)
        viewer = browser.new_page(viewport={"width": 900, "height": 600})
        grpc_calls: list[str] = []  # where the viewer asked for its data
        viewer.on("request", lambda r: grpc_calls.append(r.url) if "/rerun." in r.url else None)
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
        # off loopback the data came through the Rerun page (its token's cookie), not from the gRPC port
        origin = f"http://127.0.0.1:{port + (1 if wide else 0)}/"
        assert grpc_calls and all(u.startswith(origin) for u in grpc_calls), grpc_calls
        viewer.close()
        coding.close()
    finally:
        stop(proc, 2, timeout_s=90)
    assert proc.returncode == 0


def test_the_web_viewers_file_server_ends_with_the_command_even_when_killed(session: Path) -> None:
    """``--rerun web`` starts Rerun's file server as a child: it must end when the command ends, by
    Ctrl-C or by SIGKILL, and give its port back (a leftover would hold a port, and serve, forever)."""
    for sig in (2, 9):
        proc, _ = _start(session, "--rerun", "web", "--rerun-port", str(_free_port_pair()), "--seconds", "120")
        try:
            me = psutil.Process(proc.pid)
            wait_until(lambda: me.children(recursive=True), 30, "the file server to start")  # noqa: B023
            children = me.children(recursive=True)
            assert any("--serve-web" in " ".join(c.cmdline()) for c in children), [c.cmdline() for c in children]
        finally:
            stop(proc, sig, timeout_s=90)
        _, alive = psutil.wait_procs(children, timeout=10)
        assert not alive, f"signal {sig}: left running: {[c.cmdline() for c in alive]}"
