"""Coding workstation benchmark: key press to the next frame shown, and opening an hour.

    .venv/bin/python benchmarks/bench_coding.py [--presses 60] [--hour-frames 108000] [--baseline REV]

1. Key press → next frame shown (target ≤ 30 ms median): a simulated ja-drinks session (640×480
   colour frames, JPEG as recorded: ``gazewoz sim record``) is opened by the workstation and its page
   in Debian's chromium (headless, a 1600×900 window: the picture as a coder sees it); in the page, a
   → key press is dispatched and the time noted; the frame image's new source is awaited, then its
   decoding (``img.decode()``): that is "shown". After each press the page is checked to show the
   next frame's index. With ``--baseline REV`` the same is measured, in the same run and on the same
   session, with the code of git revision REV (a worktree), alternating the two.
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

from benchmarks._common import Row, code_trees  # noqa: E402

T0 = 1_767_225_600_000_000_000
WINDOW = (1600, 900)
FIRST_FRAME = 0
SCENARIO = "ja-drinks"  # its participant moves from the first frame on: every frame's picture differs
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
  while (tSrc === null && performance.now() - t0 < 2000) { await new Promise(r => setTimeout(r, 1)); }
  if (tSrc === null) { seen.disconnect(); return [NaN, NaN, NaN]; }  // the same picture: nothing to show
  await img.decode();
  const shown = performance.now() - t0;
  seen.disconnect();
  return [shown, tSrc, tText === null ? tSrc : tText];
}"""
SHOWN_WIDTH = "Math.max(...[...document.querySelectorAll('img')].map(i => i.clientWidth))"
"""How wide the page shows the frame (CSS px)."""


def write_session(path: Path, n: int) -> Path:
    """A session of ``n`` tiny frames (what opening an hour costs does not depend on the images)."""
    from pipelines.messages import CameraIntrinsics, ColorFrame, DepthFrame
    from pipelines.session import SessionMetadata, SessionWriter

    k = CameraIntrinsics(16, 12, 13.0, 13.0, 7.5, 5.5)
    rgb = np.zeros((k.height, k.width, 3), np.uint8)
    meta = SessionMetadata(participant_id="B01", protocol="bench", condition="JA", start_time_ns=T0)
    with SessionWriter(path, meta, jpeg_quality=90, compression="lz4") as w:
        for i in range(n):
            t = T0 + round(i * 1e9 / 30.0)
            w.write(DepthFrame(t, np.full((k.height, k.width), 2000 + i % 500, np.uint16), k), block=True)
            w.write(ColorFrame(t, rgb, k), block=True)
    return path


def sim_session(path: Path, frames: int) -> Path:
    """A simulated session of at least ``frames`` 640×480 frames, recorded as a lab would."""
    import subprocess

    seconds = (FIRST_FRAME + frames) / 30.0 + 1.0
    cmd = [sys.executable, "-m", "gazewoz", "sim", "record", SCENARIO, "--seconds", f"{seconds:.1f}"]
    subprocess.run([*cmd, "--out", str(path)], cwd=ROOT, check=True, capture_output=True, text=True)
    return path


Measured = tuple[list[list[float]], list[float], float]
"""Per press (shown, new source, text changed: ms), the server's ms per step, the picture's width (px)."""


def bench_keypress(session: Path, presses: int, window: tuple[int, int] = WINDOW) -> Measured:
    """Key presses in the page, with the ``coding`` package that is first on ``sys.path`` (this
    checkout's, or a baseline's in a child process)."""
    from playwright.sync_api import sync_playwright

    from coding.app import CodingApp
    from coding.workstation import Workstation
    from pipelines.annotation.codes import load_scheme
    from viewer.access import Access
    from viewer.scene import start_server, stop_server

    ws = Workstation(session, "bench", load_scheme())
    ws.goto(FIRST_FRAME)
    server = start_server("127.0.0.1", 0, label="gazewoz coding")
    app = CodingApp(server, ws, Access("127.0.0.1"))
    app.start()
    server_ms: list[float] = []
    step = ws.step

    def timed_step(n: int) -> int:  # the server's part: read, hand to viser (and decode, re-encode, if it does)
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
            page = b.new_page(viewport={"width": window[0], "height": window[1]})
            page.goto(f"http://127.0.0.1:{server.get_port()}/")
            page.get_by_text(f"frame {FIRST_FRAME + 1} / {ws.timeline.n_frames}").wait_for(timeout=120_000)
            time.sleep(1.0)
            for i in range(presses):
                out.append([float(v) for v in page.evaluate(PRESS)])
                page.get_by_text(f"frame {FIRST_FRAME + i + 2} / ").wait_for(timeout=10_000)  # the right frame came
            width = float(page.evaluate(SHOWN_WIDTH))
            b.close()
    finally:
        app.stop()
        stop_server(server)
        ws.close()
    return out, server_ms, width


def keypress_side_by_side(session: Path, presses: int, baseline: str | None, rounds: int = 2) -> dict[str, Measured]:
    """Key press → shown for this checkout and (``baseline``: a git revision) that revision's code, in
    child processes taking turns on the same session: {which: (per press, server ms, picture width px)}."""
    import json
    import subprocess

    with code_trees(baseline) as codes:
        got: dict[str, Measured] = {k: ([], [], 0.0) for k in codes}
        for _ in range(rounds):
            for which, code in codes.items():
                cmd = [sys.executable, __file__, "--measure", str(session), "--code", str(code)]
                cmd += ["--presses", str(presses // rounds)]
                r = subprocess.run(cmd, check=True, capture_output=True, text=True)
                per, server, width = json.loads(r.stdout.strip().splitlines()[-1])
                got[which] = (got[which][0] + per, got[which][1] + server, width)
        return got


def bench_open(tmp: Path, n: int) -> tuple[float, float, float]:
    from coding.workstation import Workstation
    from pipelines.annotation.codes import load_scheme

    t = time.perf_counter()
    session = write_session(tmp / "hour.mcap", n)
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
            ms, server_ms, width = bench_keypress(sim_session(tmp / "session.mcap", presses + 5), presses)
            shown = np.array([m[0] for m in ms if np.isfinite(m[0])])
            out.append(
                Row(
                    "coding",
                    f"key press → next 640×480 frame shown in the browser, {width:.0f} px wide",
                    float(np.median(shown)),
                    "ms",
                    f"of which the server {np.median(server_ms):.1f} ms",
                    float(np.median(server_ms) / np.median(shown)),
                    f"median of {len(shown)}, p95 {np.percentile(shown, 95):.0f} ms; target ≤ 30 ms",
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


def measure_child(args: argparse.Namespace) -> None:
    """``--measure SESSION --code DIR``: one round of key presses with DIR's code, as JSON on stdout."""
    import json

    sys.path.insert(0, str(args.code))
    for name in [m for m in sys.modules if m.split(".")[0] in ("coding", "viewer", "pipelines", "gazewoz")]:
        del sys.modules[name]  # DIR's packages, not this checkout's
    print(json.dumps(bench_keypress(args.measure, args.presses)))


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--presses", type=int, default=60)
    ap.add_argument("--hour-frames", type=int, default=108_000)
    ap.add_argument("--baseline", metavar="REV", help="also measure key presses with the code of this git revision")
    ap.add_argument("--measure", type=Path, help=argparse.SUPPRESS)  # a child process's session
    ap.add_argument("--code", type=Path, default=ROOT, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.measure is not None:
        return measure_child(args)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        session = sim_session(tmp / "session.mcap", args.presses + 5)
        got = keypress_side_by_side(session, args.presses, args.baseline)
        written, best, med = bench_open(tmp, args.hour_frames)
    print(f"| measure ({WINDOW[0]}×{WINDOW[1]} window) | " + " | ".join(got) + " | target |")
    print("|---|" + "---:|" * len(got) + "---:|")

    def line(what: str, values: list[float], target: str = "") -> None:
        print(f"| {what} | " + " | ".join(f"{v:.1f}" for v in values) + f" | {target} |")

    per = {k: np.array(v[0]) for k, v in got.items()}
    line("picture width, px", [v[2] for v in got.values()])
    line("presses that changed the picture", [np.isfinite(m[:, 0]).sum() for m in per.values()])
    line(
        f"key press → next frame decoded, median of {args.presses}, ms",
        [np.nanmedian(m[:, 0]) for m in per.values()],
        "≤ 30",
    )
    line("key press → next frame decoded, p95, ms", [np.nanpercentile(m[:, 0], 95) for m in per.values()])
    line("key press → the image's new source, median, ms", [np.nanmedian(m[:, 1]) for m in per.values()])
    line("key press → the frame number's text changes, median, ms", [np.nanmedian(m[:, 2]) for m in per.values()])
    line("of which the server (read the frame, hand it to viser), median, ms", [np.median(v[1]) for v in got.values()])
    opened = f"best / median of 3: {best:.2f} / {med:.2f} s (target ≤ 3 s; writing it took {written:.0f} s)"
    print(f"\nopen a {args.hour_frames:,}-frame session to its first frame, {opened}")


if __name__ == "__main__":
    main()
