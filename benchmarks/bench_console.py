"""Console benchmark: frame-to-browser latency and update rate of the live view, in headless chromium.

    .venv/bin/python benchmarks/bench_console.py [--seconds 20] [--strides 4 8] [--view-hz 15] [--query Q] [--gpu]
    .venv/bin/python benchmarks/bench_console.py --keys 12 [--query '?fixedDpr=0.5'] [--baseline REV]

Runs the live loop on the simulated box-choice scenario (15 Hz sensor, the simulator's ground
truth as the perception, so the Read pipeline's cost does not blur the view's) with the console,
opens it in Debian's chromium (headless; software WebGL unless --gpu), and watches the page: a
MutationObserver notes the wall-clock time at which each frame's stamp ("frame #N @ T ms", sent
in the same atomic update as its point cloud, people and robot pose) appears in the page.

- latency: from the frame's capture (the world's state it shows) to the browser showing it;
  "sent" is the part until the console hands it to viser (render, pipeline, update loop);
- rate: distinct frames the browser showed per second; the console's and the sensor's rates;
- kB/s: websocket bytes the browser received.

``--keys N``: N presses of the hotkeys M (look at the participant) and N (neutral) in turn, each
timed from the browser's keydown to the 3D view's pixels showing the robot's head moved, in parts:
keydown -> the console has the command (its stamp, ``t_press_ns``) -> the robot's motion starts
(the cue's ``started``) -> the console hands viser the robot with its head moved
(``LiveScene.update_robot``, with a frame or alone) -> visible: the first render whose pixels of the
head's blue gaze bar differ from those before the key (sampled from the canvas after each render).
``--baseline REV`` measures REV's code too (a git worktree), each code in child processes, taking
turns, side by side.

Not a test: numbers depend on the machine (two shared cores here, and the browser renders in
software). See docs/console.md for measured figures.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
if "--code" in sys.argv:  # a child measuring another tree's code (--baseline): its packages first
    sys.path.insert(0, str(Path(sys.argv[sys.argv.index("--code") + 1]).resolve()))

from benchmarks._common import Row, code_trees  # noqa: E402
from pipelines.study.protocol import load_protocol, protocol_cues  # noqa: E402
from viewer.access import Access  # noqa: E402
from viewer.scene import NO_GPU_DPR, start_server, stop_server  # noqa: E402
from woz.console import Console  # noqa: E402
from woz.live import LiveConfig, LiveLoop  # noqa: E402
from woz.perception import TruthPerception  # noqa: E402
from woz.sources import SimSource  # noqa: E402

NO_GPU_QUERY = f"?fixedDpr={NO_GPU_DPR:g}"  # what the console prints for a browser without a GPU
MOVED_RAD = 1e-3
PIXELS_MOVED = 2
PER_CHILD = 10
"""Presses per console started: with 20 a console, only 24 of 40 presses timed anything (a cue that
does not complete, or a head that does not move, times nothing); with 10, all of them did."""
"""The head has visibly moved when more of its gaze bar's pixels than this differ from before the key."""

OBSERVE = """
window.__frames = [];
new MutationObserver(ms => {
  const now = performance.timeOrigin + performance.now();
  for (const m of ms) {
    const t = (m.target.textContent || "").match(/frame #(\\d+) @ (\\d+) ms/);
    if (t) { window.__frames.push([now, +t[1], +t[2]]); }
  }
}).observe(document, {subtree: true, childList: true, characterData: true});
"""


KEYS = """
window.__keys = [];
document.addEventListener("keydown", e => window.__keys.push(performance.timeOrigin + e.timeStamp), true);
"""

PIXELS = """
// After each render of the 3D view (an animation frame callback that drew), how many pixels of the
// robot's gaze bar (blue, (60, 60, 255) shaded) differ from those of a reference render, taken when
// window.__takeRef is set: [time, differing, bar pixels] (differing -1: no reference yet). Only a
// box around the bar at the reference is read back (the whole view at the reference itself): the
// first few degrees of a turn move the bar within it, and reading the whole view after every render
// would cost the page's main thread ~4 ms a render, which the console's own page never spends.
// viser's canvas keeps its drawing buffer (preserveDrawingBuffer): it reads back.
window.__px = [];
window.__takeRef = false;
(() => {
  const MARGIN = 48;  // px around the bar at the reference
  const getContext = HTMLCanvasElement.prototype.getContext;
  const gls = [];  // the page's WebGL canvases (the first one only tests for WebGL: 0×0)
  let drew = false;
  HTMLCanvasElement.prototype.getContext = function (type, ...rest) {
    const ctx = getContext.call(this, type, ...rest);
    if (ctx && !gls.includes(this) && (type === "webgl2" || type === "webgl")) {
      gls.push(this);
      for (const fn of ["drawArrays", "drawElements", "drawArraysInstanced", "drawElementsInstanced"]) {
        const f = ctx[fn];
        if (f) ctx[fn] = function (...a) { drew = true; return f.apply(this, a); };
      }
    }
    return ctx;
  };
  // A render is read back at the start of the next animation frame (reading it at once would make
  // the page wait for the software renderer), and timed at the end of the callback that drew it
  // (react-three-fiber's loop is an animation frame callback).
  const c2 = document.createElement("canvas");
  let g2 = null, ref = null, box = null, drawnAt = null;
  const barMask = (gl, x, y, w, h) => {
    if (c2.width !== w || c2.height !== h || g2 === null) {
      c2.width = w; c2.height = h; g2 = c2.getContext("2d", {willReadFrequently: true});
    }
    g2.drawImage(gl, x, y, w, h, 0, 0, w, h);
    const d = g2.getImageData(0, 0, w, h).data;
    const mask = new Uint8Array(w * h);
    for (let i = 0, p = 0; i < d.length; i += 4, p++) {
      const b = d[i + 2];
      if (b > 60 && b > 3 * d[i] && b > 3 * d[i + 1]) mask[p] = 1;
    }
    return mask;
  };
  const sample = () => {
    const gl = gls.reduce((a, c) => (a === null || c.width * c.height > a.width * a.height ? c : a), null);
    if (gl === null || gl.width === 0 || gl.height === 0) return;
    if (window.__takeRef) {
      const W = gl.width, H = gl.height, whole = barMask(gl, 0, 0, W, H);
      let x0 = W, y0 = H, x1 = -1, y1 = -1;
      for (let p = 0; p < whole.length; p++) {
        if (!whole[p]) continue;
        const x = p % W, y = (p / W) | 0;
        x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y);
      }
      window.__takeRef = false;
      if (x1 < 0) { ref = box = null; return; }
      const x = Math.max(0, x0 - MARGIN), y = Math.max(0, y0 - MARGIN);
      box = [x, y, Math.min(W, x1 + MARGIN + 1) - x, Math.min(H, y1 + MARGIN + 1) - y];
      ref = barMask(gl, ...box);
      window.__px.push([drawnAt, 0, ref.reduce((a, v) => a + v, 0)]);
      return;
    }
    if (ref === null) { window.__px.push([drawnAt, -1, 0]); return; }
    const mask = barMask(gl, ...box);
    let n = 0, diff = 0;
    for (let p = 0; p < mask.length; p++) { n += mask[p]; if (mask[p] !== ref[p]) diff++; }
    window.__px.push([drawnAt, diff, n]);
  };
  const raf = window.requestAnimationFrame.bind(window);
  window.requestAnimationFrame = cb => raf(t => {
    if (drawnAt !== null) { sample(); drawnAt = null; }
    drew = false;
    try { cb(t); } finally { if (drew) drawnAt = performance.timeOrigin + performance.now(); }
  });
})();
"""

FREE = """
name = "bench"
conditions = ["JA"]
always_cues = ["stop"]

[[stages]]
id = "free"
advance = "manual"
cues = ["mutual_gaze", "neutral"]
"""


class _Timed(Console):
    """The console, noting when each frame is handed to viser."""

    sent: dict[int, int]

    def _update_client(self, a: Any, frame: Any, *rest: Any) -> None:
        super()._update_client(a, frame, *rest)
        if frame is not None:
            self.sent.setdefault(frame.frame, time.time_ns())


def run(
    seconds: float, stride: int, view_hz: float, chromium: str, query: str = "", gpu: bool = False
) -> dict[str, float]:
    from playwright.sync_api import sync_playwright

    tmp = Path(tempfile.mkdtemp(prefix="bench-console-"))
    p = load_protocol("ch6-box-choice")
    src = SimSource("box-choice", seed=0, condition="JA", rate_hz=15.0, mute=True)
    cfg = LiveConfig(p, protocol_cues(p), "JA", tmp, cloud_stride=stride)
    loop = LiveLoop(cfg, src, src.robot, TruthPerception())
    server = start_server("127.0.0.1", 0)
    console = _Timed(server, loop, Access("127.0.0.1"), view_hz=view_hz)
    console.sent = {}
    loop.start()
    console.start()
    received: list[int] = []
    try:
        with sync_playwright() as pw:
            b = pw.chromium.launch(
                executable_path=chromium,
                args=["--headless", "--no-sandbox", "--disable-background-networking"]
                + ([] if gpu else ["--disable-gpu"]),
            )
            page = b.new_page(viewport={"width": 1280, "height": 800})
            page.add_init_script(OBSERVE)
            page.on("websocket", lambda ws: ws.on("framereceived", lambda d: received.append(len(d))))
            page.goto(f"http://127.0.0.1:{server.get_port()}/{query}")
            page.get_by_text("frame #").wait_for(timeout=120_000)
            time.sleep(3.0)  # past the first, largest updates
            page.evaluate("window.__frames = []")
            n0, t0, t0_ns = len(received), time.monotonic(), time.time_ns()
            sensor = [loop.status().sensor_hz]
            while time.monotonic() - t0 < seconds:
                time.sleep(1.0)
                sensor.append(loop.status().sensor_hz)
            frames = page.evaluate("window.__frames")
            span = time.monotonic() - t0
            kb = sum(received[n0:]) / 1e3 / span
            sent_hz = sum(t >= t0_ns for t in list(console.sent.values())) / span
            b.close()
    finally:
        console.stop()
        loop.stop()
        stop_server(server)
        shutil.rmtree(tmp, ignore_errors=True)
    shown: dict[int, tuple[float, int]] = {}
    for now_ms, frame, t_ms in frames:
        shown.setdefault(int(frame), (float(now_ms), int(t_ms)))
    lat = np.array([now - t for now, t in shown.values()])
    sent = np.array([(console.sent[f] / 1e6 - t) for f, (_now, t) in shown.items() if f in console.sent])
    span_s = (max(v[0] for v in shown.values()) - min(v[0] for v in shown.values())) / 1e3 if len(shown) > 1 else 1
    return {
        "points": float(len(range(0, 480, stride)) * len(range(0, 640, stride))),
        "browser_hz": (len(shown) - 1) / max(span_s, 1e-9),
        "sensor_hz": float(np.median(sensor)),
        "sent_hz": sent_hz,
        "lat_p50_ms": float(np.percentile(lat, 50)) if len(lat) else float("nan"),
        "lat_p95_ms": float(np.percentile(lat, 95)) if len(lat) else float("nan"),
        "sent_p50_ms": float(np.percentile(sent, 50)) if len(sent) else float("nan"),
        "kB_s": kb,
    }


def key_to_visible(presses: int, stride: int, view_hz: float, chromium: str, query: str = "") -> dict[str, list[float]]:
    """``presses`` hotkey presses, each timed in parts (ms; the module docstring): a dict of lists."""
    from playwright.sync_api import sync_playwright

    import viewer.scene

    handed: list[tuple[int, float, float]] = []  # (when, pan, tilt): each robot pose handed to viser
    update_robot = viewer.scene.LiveScene.update_robot

    def timed(self: Any, f: Any, *a: Any, **k: Any) -> None:
        update_robot(self, f, *a, **k)
        handed.append((time.time_ns(), f.head_pan_rad, f.head_tilt_rad))

    viewer.scene.LiveScene.update_robot = timed  # type: ignore[method-assign]
    tmp = Path(tempfile.mkdtemp(prefix="bench-console-keys-"))
    (tmp / "bench.toml").write_text(FREE)
    p = load_protocol(tmp / "bench.toml")
    src = SimSource("box-choice", seed=0, condition="JA", rate_hz=15.0, mute=True)
    loop = LiveLoop(LiveConfig(p, protocol_cues(p), "JA", tmp, cloud_stride=stride), src, src.robot, TruthPerception())
    server = start_server("127.0.0.1", 0)
    console = Console(server, loop, Access("127.0.0.1"), view_hz=view_hz)
    parts: dict[str, list[float]] = {k: [] for k in ("to_server", "to_started", "to_sent", "to_visible", "total")}
    loop.start()
    console.start()
    try:
        with sync_playwright() as pw:
            b = pw.chromium.launch(
                executable_path=chromium,
                args=["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"],
            )
            page = b.new_page(viewport={"width": 1280, "height": 800})
            page.add_init_script(KEYS + PIXELS)
            page.goto(f"http://127.0.0.1:{server.get_port()}/{query}")
            page.get_by_text("frame #").wait_for(timeout=120_000)
            time.sleep(3.0)
            for i in range(presses):
                one = _press(page, loop, handed, "m" if i % 2 == 0 else "n")
                for k, v in (one or {}).items():
                    parts[k].append(v)
            b.close()
    finally:
        console.stop()
        loop.stop()
        stop_server(server)
        viewer.scene.LiveScene.update_robot = update_robot  # type: ignore[method-assign]
        shutil.rmtree(tmp, ignore_errors=True)
    return parts


def _press(page: Any, loop: LiveLoop, handed: list[tuple[int, float, float]], key: str) -> dict[str, float] | None:
    """One key press timed in parts (ms), or None when its cue did not complete (nobody to look at)
    or the head's pixels did not change."""
    n = len(loop.status().timings)
    page.evaluate("document.activeElement && document.activeElement.blur(); window.__takeRef = true")
    time.sleep(0.3)  # (a render or more: the head at rest)
    page.keyboard.press(key)
    t_end = time.monotonic() + 15
    cue = None
    while time.monotonic() < t_end:
        ts = loop.status().timings
        if len(ts) > n and ts[0].outcome != "running":
            cue = ts[0]
            break
        time.sleep(0.05)
    time.sleep(1.0)  # the last updates reach the page
    if cue is None or cue.outcome != "completed" or cue.start_ms is None:
        return None
    press_ns = cue.t_press_ns
    before = [h for h in handed if h[0] < press_ns]
    pose0 = before[-1][1:] if before else (0.0, 0.0)
    moved = [h for h in handed if h[0] >= press_ns and max(abs(h[1] - pose0[0]), abs(h[2] - pose0[1])) > MOVED_RAD]
    key_ms = page.evaluate("window.__keys")[-1]
    if not moved:
        return None
    press_ms, sent_ms = press_ns / 1e6, moved[0][0] / 1e6
    # the first render after the head was handed to viser whose bar differs from the one before the key
    # (nothing else in the view is that blue: while the head rests, every render's bar is the same)
    seen = [t for t, diff, _n in page.evaluate("window.__px") if t >= sent_ms and diff > PIXELS_MOVED]
    if not seen:
        return None
    seen_ms = seen[0]
    return {
        "to_server": press_ms - key_ms,
        "to_started": cue.start_ms,
        "to_sent": sent_ms - (press_ms + cue.start_ms),
        "to_visible": seen_ms - sent_ms,
        "total": seen_ms - key_ms,
    }


def keys_side_by_side(
    presses: int, stride: int, view_hz: float, chromium: str, query: str, baseline: str | None
) -> dict[str, dict[str, list[float]]]:
    """``--keys`` for this checkout and (``baseline``: a git revision) that revision's code, in child
    processes taking turns, at most ``PER_CHILD`` presses each: {which: parts}."""
    import json
    import subprocess

    rounds = max(2, -(-presses // PER_CHILD))
    with code_trees(baseline) as codes:
        got: dict[str, dict[str, list[float]]] = {k: {} for k in codes}
        for r in range(rounds):
            for which, code in codes.items():
                n = presses // rounds + (presses % rounds if r == 0 else 0)
                cmd = [sys.executable, __file__, "--code", str(code), "--measure-keys", str(n)]
                cmd += ["--strides", str(stride), "--view-hz", str(view_hz), "--chromium", chromium]
                out = subprocess.run([*cmd, f"--query={query}"], check=True, capture_output=True, text=True)
                for k, v in json.loads(out.stdout.strip().splitlines()[-1]).items():
                    got[which].setdefault(k, []).extend(v)
        return got


def rows(seconds: float = 10.0, stride: int = 8, view_hz: float = 15.0, query: str = NO_GPU_QUERY) -> list[Row]:
    """The live view in headless chromium at one cloud stride, at the console's URL for a browser
    without a GPU, as this one is (nothing without chromium)."""
    chromium = shutil.which("chromium") or "/usr/bin/chromium"
    if not Path(chromium).exists():
        return []
    r = run(seconds, stride, view_hz, chromium, query)
    return [
        Row(
            "console",
            f"live view: frames shown per second, cloud stride {stride} (of {r['points']:.0f} depth pixels), "
            f"URL /{query}",
            r["browser_hz"],
            "Hz",
            f"sensor {r['sensor_hz']:.1f} Hz",
            r["browser_hz"] / r["sensor_hz"] if r["sensor_hz"] else None,
            f"console at {view_hz:g} Hz sent {r['sent_hz']:.1f} Hz, {seconds:g} s, {r['kB_s']:.0f} kB/s",
        ),
        Row(
            "console",
            "live view: capture → shown in the browser",
            r["lat_p50_ms"],
            "ms",
            f"capture → handed to viser {r['sent_p50_ms']:.0f} ms",
            r["sent_p50_ms"] / r["lat_p50_ms"] if r["lat_p50_ms"] else None,
            f"median, p95 {r['lat_p95_ms']:.0f} ms",
        ),
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--strides", type=int, nargs="+", default=[4, 8])
    ap.add_argument("--view-hz", type=float, default=15.0)
    ap.add_argument("--chromium", default=shutil.which("chromium") or "/usr/bin/chromium")
    ap.add_argument("--query", default="", help=f"URL query of the page: {NO_GPU_QUERY} is the console's no-GPU URL")
    ap.add_argument("--gpu", action="store_true", help="let chromium use the machine's GPU (default: software WebGL)")
    ap.add_argument("--keys", type=int, default=0, help="time N hotkey presses to the head moving in the 3D view")
    ap.add_argument("--baseline", metavar="REV", help="with --keys: also measure the code of this git revision")
    ap.add_argument("--measure-keys", type=int, default=0, help=argparse.SUPPRESS)  # a child process's presses
    ap.add_argument("--code", type=Path, default=ROOT, help=argparse.SUPPRESS)  # (read before the imports)
    args = ap.parse_args()
    if args.measure_keys:
        import json

        print(json.dumps(key_to_visible(args.measure_keys, args.strides[-1], args.view_hz, args.chromium, args.query)))
        return
    if args.keys:
        stride = args.strides[-1]
        got = keys_side_by_side(args.keys, stride, args.view_hz, args.chromium, args.query, args.baseline)
        print(f"key press → robot visibly moving, {args.keys} presses each, stride {stride}, URL /{args.query}")
        print("| part, median ms (min-max) | " + " | ".join(got) + " |\n|---|" + "--:|" * len(got))
        print("| presses timed | " + " | ".join(str(len(p.get("total", []))) for p in got.values()) + " |")
        for k in ("to_server", "to_started", "to_sent", "to_visible", "total"):
            vs = [p.get(k) or [] for p in got.values()]
            cells = [f"{np.median(v):.0f} ({min(v):.0f}-{max(v):.0f})" if v else "-" for v in vs]
            print(f"| {k} | " + " | ".join(cells) + " |")
        return
    print(
        f"live view in headless chromium ({'GPU' if args.gpu else 'software WebGL'}), {args.seconds:g} s each, "
        f"console at {args.view_hz:g} Hz, sensor 15 Hz, URL /{args.query}"
    )
    print()
    print(
        "| cloud stride | depth pixels | browser Hz | sent Hz | sensor Hz | capture→browser p50 / p95 ms "
        "| capture→sent p50 ms | kB/s |"
    )
    print("|---|--:|--:|--:|--:|--:|--:|--:|")
    for stride in args.strides:
        r = run(args.seconds, stride, args.view_hz, args.chromium, args.query, args.gpu)
        print(
            f"| {stride} | {r['points']:.0f} | {r['browser_hz']:.1f} | {r['sent_hz']:.1f} | {r['sensor_hz']:.1f} | "
            f"{r['lat_p50_ms']:.0f} / {r['lat_p95_ms']:.0f} | {r['sent_p50_ms']:.0f} | {r['kB_s']:.0f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
