"""Rerun's web viewer in a page of ours that keeps its time cursor on the frame being coded.

Rerun 0.41's own web-viewer page cannot be driven from Python (``ViewerClient`` answers
*Unimplemented* against it), and ``rr.serve_web_viewer`` always listens on every interface. So
this module serves its own small page, on loopback only: it loads the viewer's wasm (served by
``rerun --serve-web --bind 127.0.0.1`` on a loopback port, and passed through here), connects it to
the recording's gRPC server, and moves its time cursor whenever the coder moves. The page learns
the coder's frame from ``/cursor`` (a long poll) and hands the viewer the same encoded
``ViewerControlRequest`` (``set_time_cursor``, paused) that ``ViewerClient.set_time`` sends a native
viewer, through ``WebHandle.viewer_control`` — the wasm viewer's end of the Viewer Control API.

With an access token (the coding page's, off loopback) the page listens on the coding page's
address instead, and the token is its only way in: the page itself is served for ``?token=``
and sets a cookie (HttpOnly, SameSite=Strict); every other request (the viewer's files,
``/cursor``, and the viewer's gRPC-web calls, passed through to the recording's gRPC server on
127.0.0.1) needs that cookie, else 403. The viewer then connects to ``rerun+http://<the page's
own host and port>/proxy``: Rerun's web viewer sends its gRPC-web requests to that origin
(``POST /rerun.…Service/Method``), so they come here, and their streamed answers are forwarded
chunk by chunk as they arrive.

The field numbers below are those of ``rerun/v1alpha1/viewer_control.proto`` in rerun-sdk 0.41
(read from the descriptor built into ``rerun_bindings``): ``ViewerControlRequest.set_time_cursor``
= 6; ``SetTimeCursorRequest``: ``timeline`` = 2 (``Timeline.name`` = 1), ``time`` = 3
(``TimelineTime.time`` = 1), ``play_state`` = 5 (``PAUSED`` = 1); ``GetStateResponse.recordings`` =
3, ``ViewerRecording.current_time`` = 3, ``TimeCursor.time`` = 3. They are pinned with the SDK.
"""

from __future__ import annotations

import contextlib
import ctypes
import hmac
import http.client
import http.cookies
import http.server
import importlib.util
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.parse
from pathlib import Path

LOOPBACK = "127.0.0.1"
ASSETS = ("/re_viewer.js", "/re_viewer_bg.wasm", "/favicon.ico")
# not passed on to the gRPC server, or back: the connection's own headers, and what is ours
HOP_BY_HOP = {"connection", "keep-alive", "proxy-connection", "transfer-encoding", "te", "trailer", "upgrade"}
NOT_FORWARDED = HOP_BY_HOP | {"host", "cookie", "origin", "referer", "content-length"}

PAGE = """<!doctype html>
<html><head><meta charset="utf-8"><title>gazewoz coding: Rerun</title>
<style>html,body{margin:0;height:100%;overflow:hidden;background:#0d1011}
canvas{position:absolute;top:0;left:0;width:100%;height:100%}
#status{position:absolute;right:8px;bottom:4px;color:#888;font:12px sans-serif;z-index:2}</style>
</head><body><canvas id="rerun"></canvas><div id="status">loading the Rerun viewer…</div>
<script src="re_viewer.js"></script>
<script>
"use strict";
// null: through this page's own origin (the token-gated pass-through to the gRPC server)
const GRPC = __GRPC__ || `rerun+http://${location.host}/proxy`, TIMELINE = __TIMELINE__;
const status = document.getElementById("status");
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
const utf8 = new TextEncoder();
function varint(n) {
  const out = []; let v = BigInt(n);
  do { let b = Number(v & 0x7fn); v >>= 7n; if (v) b |= 0x80; out.push(b); } while (v);
  return out;
}
const bytesField = (num, bytes) => [...varint((num << 3) | 2), ...varint(bytes.length), ...bytes];
// ViewerControlRequest{set_time_cursor: {timeline: {name}, time: {time: frame}, play_state: PAUSED}}
function setTimeRequest(frame) {
  const req = [...bytesField(2, bytesField(1, [...utf8.encode(TIMELINE)])), ...bytesField(3, [0x08, ...varint(frame)]),
               0x28, 0x01];
  return new Uint8Array(bytesField(6, req));
}
function fields(buf) {  // protobuf wire format: [[field, value]], values of length-delimited fields as bytes
  const out = []; let i = 0;
  const rv = () => {
    let r = 0n, s = 0n, c;
    do { c = buf[i++]; r |= BigInt(c & 0x7f) << s; s += 7n; } while (c & 0x80);
    return r;
  };
  while (i < buf.length) {
    const key = Number(rv()), f = key >> 3, t = key & 7;
    if (t === 0) out.push([f, rv()]);
    else if (t === 2) { const n = Number(rv()); out.push([f, buf.subarray(i, i + n)]); i += n; }
    else if (t === 5) i += 4; else if (t === 1) i += 8; else break;
  }
  return out;
}
const sub = (buf, num) => (fields(buf).find(([f]) => f === num) || [])[1];
let handle = null, want = null, applied = null, seq = 0, lastError = "";
// The viewer's own time cursor on the active timeline, read from its GetStateResponse (null: none yet)
function viewerTime() {
  if (!handle) return null;
  let state;
  try { state = handle.viewer_state(); } catch (e) { return null; }  // busy painting a frame: ask again
  for (const [f, rec] of fields(state)) {
    if (f !== 3) continue;
    const cursor = sub(rec, 3), t = cursor && sub(cursor, 3);
    if (t !== undefined) return Number(BigInt.asIntN(64, sub(t, 1) || 0n));  // proto3 leaves out a time of 0
  }
  return null;
}
window.gazewozRerun = { viewerTime, state: () => ({ want, applied, seq, lastError }) };
async function followCoder() {
  for (;;) {
    try {
      const r = await fetch(`cursor?after=${seq}`, { cache: "no-store" });
      if (r.ok) { const j = await r.json(); seq = j.seq; want = j.frame; } else await sleep(1000);
    } catch (e) { await sleep(1000); }
  }
}
async function driveViewer() {
  for (;;) {
    if (handle && want !== null && want !== applied) {
      const target = want;
      try {
        await handle.viewer_control(setTimeRequest(target));
        if (viewerTime() === target) { applied = target; lastError = ""; status.textContent = `frame ${target + 1}`; }
      } catch (e) { lastError = String(e && e.message || e); }  // e.g. the recording has not arrived yet
    }
    await sleep(applied === want ? 50 : 200);
  }
}
(async () => {
  try {
    await wasm_bindgen("./re_viewer_bg.wasm");
    const q = new URLSearchParams(location.search);
    handle = new wasm_bindgen.WebHandle({
      url: [GRPC], manifest_url: null, render_backend: q.get("renderer"), video_decoder: null,
      hide_welcome_screen: true, enable_history: false, notebook: false, persist: false,
      fallback_token: null, theme: null,
    });
    await handle.start(document.getElementById("rerun"));
    status.textContent = "waiting for the recording…";
  } catch (e) { lastError = String(e); status.textContent = "the Rerun viewer failed: " + lastError; return; }
  followCoder(); driveViewer();
})();
</script></body></html>
"""


def _free_loopback_port() -> int:
    with socket.socket() as s:
        s.bind((LOOPBACK, 0))
        return int(s.getsockname()[1])


class WebViewerPage:
    """Serves the page on ``127.0.0.1:port``, or with a ``token`` on ``host``:``port`` behind that
    token (see the module's docstring); ``set_frame`` moves every open page's viewer to that frame.
    The gRPC server (``grpc_url``) and the viewer's file server stay on 127.0.0.1 either way."""

    def __init__(
        self, grpc_url: str, port: int, timeline: str = "frame", host: str = LOOPBACK, token: str | None = None
    ) -> None:
        self.grpc_url, self.timeline, self.token = grpc_url, timeline, token
        grpc = urllib.parse.urlsplit(grpc_url.replace("rerun+http://", "http://", 1))
        self.grpc_port = int(grpc.port or 9876)
        self.cookie_name = ""  # set below, once the port is known
        self._cookie = secrets.token_urlsafe(24)  # what the page's cookie holds: not the token itself
        self._cond = threading.Condition()
        self._frame, self._seq = 0, 0
        self._stopping = False
        self.files: dict[str, tuple[int, bytes, str]] = {}  # the viewer's files, once fetched
        self.asset_port = _free_loopback_port()
        # the viewer's wasm and js, as Rerun serves them; this server passes them through
        self.assets = subprocess.Popen(
            [rerun_binary(), "--serve-web", "--bind", LOOPBACK, "--web-viewer-port", str(self.asset_port), grpc_url],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env={**os.environ, "RERUN_APP_ONLY": "true"},  # as rr.spawn does: no analytics prompt
            start_new_session=True,  # its own process group: closed as a whole
            preexec_fn=_die_with_parent,
        )
        page = self
        try:
            self._server = _server_for(host if token is not None else LOOPBACK, port, _handler(page))
        except OSError:
            _stop_group(self.assets)
            raise
        self._server.daemon_threads = True
        self.port = int(self._server.server_address[1])
        self.cookie_name = f"gazewoz_rerun_{self.port}"  # cookies are per host, not per port
        if token is None:
            self.url = f"http://{LOOPBACK}:{self.port}/"
        else:
            shown = LOOPBACK if host in ("", "0.0.0.0", "::") else host
            netloc = f"[{shown}]:{self.port}" if ":" in shown else f"{shown}:{self.port}"
            self.url = f"http://{netloc}/?token={urllib.parse.quote(token, safe='')}"
        self._thread = threading.Thread(target=self._server.serve_forever, name="rerun-web-page", daemon=True)
        self._thread.start()

    def set_frame(self, frame: int) -> None:
        with self._cond:
            if frame != self._frame or self._seq == 0:
                self._frame, self._seq = int(frame), self._seq + 1
                self._cond.notify_all()

    def cursor(self, after: int, timeout_s: float = 10.0) -> tuple[int, int]:
        """(seq, frame) once seq > after, or the current one after ``timeout_s``."""
        with self._cond:
            self._cond.wait_for(lambda: self._seq > after or self._stopping, timeout_s)
            return self._seq, self._frame

    def page(self) -> bytes:
        grpc = None if self.token is not None else self.grpc_url  # with a token: through this page only
        html = PAGE.replace("__GRPC__", json.dumps(grpc)).replace("__TIMELINE__", json.dumps(self.timeline))
        return html.encode()

    def token_ok(self, given: str | None) -> bool:
        return self.token is not None and given is not None and hmac.compare_digest(given.encode(), self.token.encode())

    def cookie_ok(self, header: str | None) -> bool:
        if self.token is None:
            return True  # loopback, no token: nothing to check
        jar = http.cookies.SimpleCookie()
        with contextlib.suppress(http.cookies.CookieError):
            jar.load(header or "")
        got = jar.get(self.cookie_name)
        return got is not None and hmac.compare_digest(got.value.encode(), self._cookie.encode())

    def set_cookie(self) -> str:
        return f"{self.cookie_name}={self._cookie}; Path=/; HttpOnly; SameSite=Strict"

    def close(self) -> None:
        with self._cond:
            self._stopping = True
            self._cond.notify_all()
        self._server.shutdown()
        self._server.server_close()
        _stop_group(self.assets)


def rerun_binary() -> str:
    """The Rerun binary itself: the ``rerun`` on the PATH is a Python wrapper that runs it as a child
    of its own, which would outlive the wrapper's end (the binary would keep its port)."""
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin is not None:
        exe = Path(spec.origin).with_name("rerun.exe" if sys.platform.startswith("win") else "rerun")
        if exe.exists():
            return str(exe)
    return shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))


def _die_with_parent() -> None:
    """In the child, before exec: SIGTERM it when gazewoz dies, even by SIGKILL (Linux only)."""
    with contextlib.suppress(Exception):
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def _stop_group(proc: subprocess.Popen[bytes]) -> None:
    """SIGTERM the child's process group, then SIGKILL it if it is still there after 5 s."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, sig)
        try:
            proc.wait(5.0)
            return
        except subprocess.TimeoutExpired:
            continue


def _server_for(
    host: str, port: int, handler: type[http.server.BaseHTTPRequestHandler]
) -> http.server.ThreadingHTTPServer:
    class Server(http.server.ThreadingHTTPServer):
        address_family = socket.AF_INET6 if ":" in host else socket.AF_INET

    return Server((host, port), handler)


class _Handler(http.server.BaseHTTPRequestHandler):
    """The page's requests: the page itself, the cursor's long poll, the viewer's files and its gRPC-web calls."""

    page: WebViewerPage  # set by ``_handler``
    protocol_version = "HTTP/1.1"

    def log_message(self, format: str, *args: object) -> None:
        pass  # quiet: the coder's terminal is for the coding tool

    def _send(self, code: int, body: bytes, ctype: str, cookie: str | None = None) -> None:
        with contextlib.suppress(ConnectionError):  # the page was closed meanwhile
            self.send_response(code)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            if cookie is not None:
                self.send_header("Set-Cookie", cookie)
            self.end_headers()
            self.wfile.write(body)

    def _refused(self) -> None:
        self._send(403, b"this page needs its access token", "text/plain")

    def do_GET(self) -> None:
        url = urllib.parse.urlsplit(self.path)
        admitted = self.page.cookie_ok(self.headers.get("Cookie"))
        if url.path in ("/", "/index.html"):
            given = urllib.parse.parse_qs(url.query).get("token", [None])[0]
            if self.page.token_ok(given):
                self._send(200, self.page.page(), "text/html; charset=utf-8", cookie=self.page.set_cookie())
            elif admitted and (given is None or self.page.token is None):  # a wrong token is refused
                self._send(200, self.page.page(), "text/html; charset=utf-8")
            else:
                self._refused()
        elif not admitted:
            self._refused()
        elif url.path == "/cursor":
            after = urllib.parse.parse_qs(url.query).get("after", ["0"])[0]
            seq, frame = self.page.cursor(int(after) if after.isdigit() else 0)
            self._send(200, json.dumps({"seq": seq, "frame": frame}).encode(), "application/json")
        elif url.path in self.page.files:
            self._send(*self.page.files[url.path])
        elif url.path in ASSETS:
            self._pass_through(url.path)
        else:
            self._send(404, b"not found", "text/plain")

    def do_POST(self) -> None:
        """The viewer's gRPC-web calls (``POST /rerun.…/Method``), to the gRPC server and back."""
        if self.page.token is None:
            self._send(404, b"not found", "text/plain")  # without a token the viewer goes there itself
        elif not self.page.cookie_ok(self.headers.get("Cookie")):
            self._refused()
        else:
            self._grpc_pass_through()

    def _grpc_pass_through(self) -> None:
        length = self.headers.get("Content-Length", "")
        if not length.isdigit():  # fetch sends a whole body; no streamed uploads here
            self._send(411, b"a Content-Length is needed", "text/plain")
            return
        body = self.rfile.read(int(length))
        headers = {k: v for k, v in self.headers.items() if k.lower() not in NOT_FORWARDED}
        conn = http.client.HTTPConnection(LOOPBACK, self.page.grpc_port, timeout=10)
        try:
            conn.request("POST", self.path, body=body, headers=headers)
            if conn.sock is not None:
                conn.sock.settimeout(None)  # a stream may be quiet for as long as the coder is
            r = conn.getresponse()
        except (OSError, http.client.HTTPException):
            conn.close()
            self._send(502, b"the Rerun gRPC server is not available", "text/plain")
            return
        # the answer is a stream (the recording, for as long as the page is open): each piece
        # goes on as it arrives, re-chunked, so the viewer sees the data without waiting for an end
        self.close_connection = True  # until the stream has ended well: a broken one ends the connection
        with contextlib.closing(conn), contextlib.suppress(OSError, http.client.HTTPException):
            self.send_response(r.status)
            for k, v in r.getheaders():
                if k.lower() not in HOP_BY_HOP | {"content-length", "date", "server"}:
                    self.send_header(k, v)
            self.send_header("Transfer-Encoding", "chunked")
            self.end_headers()
            while chunk := r.read1(65536):
                self.wfile.write(b"%x\r\n%s\r\n" % (len(chunk), chunk))
            self.wfile.write(b"0\r\n\r\n")
            self.close_connection = r.will_close

    def _pass_through(self, path: str) -> None:
        deadline = time.monotonic() + 20.0  # the asset server may still be starting
        while True:
            conn = http.client.HTTPConnection(LOOPBACK, self.page.asset_port, timeout=30)
            try:
                conn.request("GET", path)
                r = conn.getresponse()
                break
            except OSError:
                conn.close()
                if time.monotonic() > deadline or self.page.assets.poll() is not None:
                    self._send(502, b"the Rerun web viewer's files are not available", "text/plain")
                    return
                time.sleep(0.2)
        with contextlib.closing(conn):
            got = (r.status, r.read(), r.getheader("Content-Type", "application/octet-stream"))
        if got[0] == 200:
            self.page.files[path] = got
        self._send(*got)


def _handler(page: WebViewerPage) -> type[http.server.BaseHTTPRequestHandler]:
    return type("Handler", (_Handler,), {"page": page})
