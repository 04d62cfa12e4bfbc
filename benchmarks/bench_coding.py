"""Coding workstation benchmark: key press to the next frame shown, and opening an hour.

    .venv/bin/python benchmarks/bench_coding.py [--presses 60] [--hour-frames 108000]

1. Key press → next frame shown (target ≤ 50 ms median): a session of 640×480 colour frames
   (JPEG, as recorded) is opened by the workstation and its page in Debian's chromium (headless);
   in the page, a → key press is dispatched and the time noted; the frame image's new source is
   awaited, then its decoding (``img.decode()``): that is "shown". After each press the page is
   checked to show the next frame's index.
2. Opening a one-hour session (108,000 frames at 30 Hz; target ≤ 3 s): the time from
   ``Workstation(...)`` to the first frame's image in memory, on a session written here with
   small images (the indexes and messages opened are the same whatever the image size).

Agreement over 100 sessions (target ≤ 2 s) is ``benchmarks/bench_agreement.py``.
Not a test: the figures depend on the machine (two shared cores here, software rendering).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._common import Row  # noqa: E402
from coding.app import CodingApp  # noqa: E402
from coding.workstation import Workstation  # noqa: E402
from pipelines.annotation.codes import load_scheme  # noqa: E402
from pipelines.messages import CameraIntrinsics, ColorFrame, DepthFrame  # noqa: E402
from pipelines.session import SessionMetadata, SessionWriter  # noqa: E402
from viewer.access import Access  # noqa: E402
from viewer.scene import start_server, stop_server  # noqa: E402

T0 = 1_767_225_600_000_000_000
VGA = CameraIntrinsics(640, 480, 525.0, 525.0, 319.5, 239.5)
TINY = CameraIntrinsics(16, 12, 13.0, 13.0, 7.5, 5.5)

PRESS = r"""async () => {
  const imgs = [...document.querySelectorAll('img')];
  const img = imgs.find(i => i.naturalWidth === 640) || imgs[0];
  const before = img.src;
  let tSrc = null, tText = null;
  const t0 = performance.now();
  const seen = new MutationObserver(ms => {
    const now = performance.now() - t0;
    for (const m of ms) {
      if (tSrc === null && m.target === img && img.src !== before) tSrc = now;
      if (tText === null && m.type !== 'attributes' && /frame \d+ \//.test(m.target.textContent || '')) tText = now;
    }
  });
  seen.observe(document.body, {subtree: true, childList: true, characterData: true, attributes: true});
  document.activeElement && document.activeElement.blur();
  const key = {key: 'ArrowRight', code: 'ArrowRight', bubbles: true};
  document.body.dispatchEvent(new KeyboardEvent('keydown', key));
  document.body.dispatchEvent(new KeyboardEvent('keyup', key));
  while (tSrc === null) { await new Promise(r => setTimeout(r, 1)); }
  await img.decode();
  const shown = performance.now() - t0;
  seen.disconnect();
  return [shown, tSrc, tText === null ? tSrc : tText];
}"""


def write_session(path: Path, n: int, k: CameraIntrinsics, rate_hz: float = 30.0) -> Path:
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0 : k.height, 0 : k.width]
    meta = SessionMetadata(participant_id="B01", protocol="bench", condition="JA", start_time_ns=T0)
    with SessionWriter(path, meta, jpeg_quality=90, compression="lz4") as w:
        for i in range(n):
            t = T0 + round(i * 1e9 / rate_hz)
            depth = np.full((k.height, k.width), 2000 + i % 500, np.uint16)
            rgb = np.stack([(xx + 3 * i) % 256, (yy + 5 * i) % 256, (xx + yy) % 256], -1)
            rgb = np.clip(rgb + rng.integers(-8, 8, rgb.shape), 0, 255).astype(np.uint8)  # noise: real JPEG sizes
            w.write(DepthFrame(t, depth, k), block=True)
            w.write(ColorFrame(t, rgb, k), block=True)
    return path


def bench_keypress(tmp: Path, presses: int) -> tuple[list[list[float]], list[float]]:
    from playwright.sync_api import sync_playwright

    session = write_session(tmp / "vga.mcap", presses + 5, VGA)
    ws = Workstation(session, "bench", load_scheme())
    server = start_server("127.0.0.1", 0, label="gazewoz coding")
    app = CodingApp(server, ws, Access("127.0.0.1"))
    app.start()
    server_ms: list[float] = []
    step = ws.step

    def timed_step(n: int) -> int:  # the server's part: read, decode, re-encode, hand to viser
        t = time.perf_counter()
        try:
            return step(n)
        finally:
            server_ms.append(1000 * (time.perf_counter() - t))

    ws.step = timed_step  # type: ignore[method-assign]
    out = []
    try:
        with sync_playwright() as p:
            b = p.chromium.launch(
                executable_path="/usr/bin/chromium",
                args=["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"],
            )
            page = b.new_page(viewport={"width": 1000, "height": 760})
            page.goto(f"http://127.0.0.1:{server.get_port()}/")
            page.get_by_text(f"frame 1 / {ws.timeline.n_frames}").wait_for(timeout=120_000)
            time.sleep(1.0)
            for i in range(presses):
                out.append([float(v) for v in page.evaluate(PRESS)])
                page.get_by_text(f"frame {i + 2} / ").wait_for(timeout=10_000)  # the right frame came
            b.close()
    finally:
        app.stop()
        stop_server(server)
        ws.close()
    return out, server_ms


def bench_open(tmp: Path, n: int) -> tuple[float, float, float]:
    t = time.perf_counter()
    session = write_session(tmp / "hour.mcap", n, TINY)
    written = time.perf_counter() - t
    times = []
    for _ in range(3):
        t = time.perf_counter()
        ws = Workstation(session, "bench", load_scheme())
        ws.image(0)
        times.append(time.perf_counter() - t)
        ws.close()
    return written, min(times), statistics.median(times)


def rows(presses: int = 20, hour_frames: int = 36_000) -> list[Row]:
    """Key press to frame shown (headless chromium; left out without one) and opening a long session."""
    out = []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        if presses and Path("/usr/bin/chromium").exists():  # what bench_keypress launches
            ms, server_ms = bench_keypress(tmp, presses)
            shown = np.array([m[0] for m in ms])
            out.append(
                Row(
                    "coding",
                    "key press → next 640×480 frame shown in the browser",
                    float(np.median(shown)),
                    "ms",
                    f"of which the server {np.median(server_ms):.1f} ms",
                    float(np.median(server_ms) / np.median(shown)),
                    f"median of {len(ms)}, p95 {np.percentile(shown, 95):.0f} ms; target ≤ 50 ms",
                )
            )
        written, best, _med = bench_open(tmp, hour_frames)
    minutes = hour_frames / 30 / 60
    out.append(
        Row(
            "coding",
            f"open a {hour_frames:,}-frame ({minutes:.0f} min) session to its first frame",
            best,
            "s",
            f"writing it {written:.1f} s",
            best / written,
            "best of 3; target ≤ 3 s for an hour (108,000)",
        )
    )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--presses", type=int, default=60)
    ap.add_argument("--hour-frames", type=int, default=108_000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        ms, server_ms = bench_keypress(tmp, args.presses)
        written, best, med = bench_open(tmp, args.hour_frames)
    shown, src, text = (np.array(x) for x in zip(*ms, strict=True))
    q = np.percentile(shown, [50, 95])
    print("| measure | value | target |")
    print("|---|---:|---:|")
    print(f"| key press → next 640×480 frame shown, median of {len(ms)} | {q[0]:.1f} ms | ≤ 50 ms |")
    print(f"| key press → next 640×480 frame shown, p95 | {q[1]:.1f} ms | |")
    print(f"| of which the server (read, decode, re-encode, hand to viser), median | {np.median(server_ms):.1f} ms | |")
    print(f"| key press → the page's frame number changes (a text update), median | {np.median(text):.1f} ms | |")
    print(f"| key press → the image's new source, median | {np.median(src):.1f} ms | |")
    print(
        f"| open a {args.hour_frames:,}-frame session to its first frame, best / median of 3 "
        f"| {best:.2f} / {med:.2f} s | ≤ 3 s |"
    )
    print(f"\n(writing that session took {written:.0f} s)")


if __name__ == "__main__":
    main()
