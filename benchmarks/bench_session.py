"""Session I/O benchmark: write and read 640x480 16UC1 depth + 640x480 JPEG colour at 30 Hz.

    .venv/bin/python benchmarks/bench_session.py [--frames 600] [--out-dir DIR]

Targets (issue #2): writing >= 3x real time on one core (>= 90 frame pairs/s); ``sample()``
of a random frame <= 5 ms median; sequential decode <= 1.5x the raw mcap library reading the
same file, measured side by side here. The whole process is pinned to one core.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from mcap.reader import make_reader

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # `python benchmarks/bench_session.py`

from benchmarks._common import Row, one_core
from pipelines.messages import CameraIntrinsics, ColorFrame, DepthFrame
from pipelines.session import Session, SessionMetadata, SessionWriter

T0_NS = 1_765_000_000_000_000_000
PERIOD_NS = 33_333_333


def scene(i: int, k: CameraIntrinsics, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A Kinect-like frame: wall at 3.5 m, floor, a person-sized blob at ~2 m, quantised and noisy."""
    v, u = np.mgrid[0 : k.height, 0 : k.width].astype(np.float32)
    z = np.full((k.height, k.width), 3.5, np.float32)
    floor = v > 300
    z[floor] = np.minimum(3.5, 1.1 * k.fy / (v[floor] - k.cy + 1e-3))
    cx = 320 + 80 * np.sin(i / 20)
    person = ((u - cx) / 60) ** 2 + ((v - 250) / 170) ** 2 < 1
    z[person] = 2.0 + 0.05 * ((u[person] - cx) / 60) ** 2
    z += rng.normal(0, 1.425e-3, z.shape).astype(np.float32) * z**2
    step = 2.85e-3 * z**2
    z = np.round(z / step) * step  # disparity quantisation
    depth = (z * 1000).astype(np.uint16)
    depth[rng.random(depth.shape) < 0.03] = 0
    rgb = np.zeros((k.height, k.width, 3), np.uint8)
    rgb[...] = (90, 90, 100)
    rgb[floor] = (120, 100, 80)
    rgb[person] = (200, 150, 120)
    rgb = np.clip(rgb + rng.normal(0, 6, rgb.shape), 0, 255).astype(np.uint8)
    return depth, rgb


def bench_write(path: Path, frames: list[tuple[np.ndarray, np.ndarray]], n: int, compression: str) -> float:
    k = CameraIntrinsics.kinect_v1()
    start = time.perf_counter()
    w = SessionWriter(path, SessionMetadata(source="benchmark"), compression=compression, jpeg_quality=90)
    for i in range(n):
        depth, rgb = frames[i % len(frames)]
        t = T0_NS + i * PERIOD_NS
        w.write(DepthFrame(t, depth, k), block=True)
        w.write(ColorFrame(t, rgb, k), block=True)
    stats = w.close()
    elapsed = time.perf_counter() - start
    assert stats.dropped_total == 0
    return n / elapsed


def bench_sample(path: Path, rng: np.random.Generator, n: int = 300) -> tuple[float, float]:
    with Session.open(path) as s:
        depth = s.depth()
        lo, hi = int(depth.t_ns[0]), int(depth.t_ns[-1])
        depth.sample(lo)  # the index is built once per stream; not part of a sample
        times = []
        for t in rng.integers(lo, hi, n):
            t0 = time.perf_counter()
            f = depth.sample(int(t))
            times.append(time.perf_counter() - t0)
            assert f is not None
    times_ms = np.array(times) * 1e3
    return float(np.median(times_ms)), float(np.percentile(times_ms, 95))


def read_raw(path: Path) -> int:
    with open(path, "rb") as f:
        return sum(len(m.data) for _s, _c, m in make_reader(f).iter_messages())


def read_session(path: Path) -> int:
    with Session.open(path) as s:
        return sum(1 for _ in s.messages())  # typed messages: DepthFrame arrays, ColorFrame JPEG, ...


def best_of(fn, path: Path, repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(path)
        best = min(best, time.perf_counter() - t0)
    return best


def rows(n_frames: int = 300, compressions: tuple[str, ...] = ("lz4", "zstd", "none")) -> list[Row]:
    """Write, sample and decode a session of ``n_frames`` pairs per compression, next to raw mcap, one core."""
    out = []
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        with one_core(), tempfile.TemporaryDirectory(prefix="gazewoz-bench-") as d:
            rng = np.random.default_rng(0)
            k = CameraIntrinsics.kinect_v1()
            frames = [scene(i, k, rng) for i in range(30)]
            for compression in compressions:
                path = Path(d) / f"bench-{compression}.mcap"
                rate = bench_write(path, frames, n_frames, compression)
                med, p95 = bench_sample(path, rng, 100)
                raw_s, ours_s = best_of(read_raw, path), best_of(read_session, path)
                mb = path.stat().st_size / 1e6
                what = f"{n_frames} pairs of 640×480 depth + JPEG colour, {compression}, {mb:.0f} MB"
                out += [
                    Row("session", f"write {what}", rate, "pairs/s", "real time 30 pairs/s", rate / 30, "target ≥ 3×"),
                    Row(
                        "session",
                        f"read (decode every message) {what}",
                        ours_s,
                        "s",
                        f"raw mcap library {raw_s:.3f} s",
                        ours_s / raw_s,
                        "best of 3; target ≤ 1.5×",
                    ),
                    Row("session", f"sample() a random frame, {compression}", med, "ms", note=f"median, p95 {p95:.2f}"),
                ]
    finally:
        cv2.setNumThreads(threads)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=600, help="frame pairs to write (default 600 = 20 s)")
    ap.add_argument("--out-dir", type=Path, default=None, help="where to write the files (default: a temp dir)")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    cv2.setNumThreads(1)
    rng = np.random.default_rng(0)
    k = CameraIntrinsics.kinect_v1()
    frames = [scene(i, k, rng) for i in range(30)]
    jpeg_kb = statistics.mean(len(cv2.imencode(".jpg", f[1][:, :, ::-1])[1]) for f in frames) / 1e3
    out = args.out_dir or Path(tempfile.mkdtemp(prefix="gazewoz-bench-"))
    out.mkdir(parents=True, exist_ok=True)
    cpus = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else "?"
    print(f"# session I/O, {args.frames} frame pairs of 640x480 16UC1 depth + JPEG colour (~{jpeg_kb:.0f} kB)")
    print(f"# pinned to CPU {cpus}; files in {out}\n")
    print(
        "| compression | file MB | write pairs/s | x real time | sample median ms | sample p95 ms "
        "| raw mcap read s | gazewoz decode s | decode / raw |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for compression in ("lz4", "zstd", "none"):
        path = out / f"bench-{compression}.mcap"
        path.unlink(missing_ok=True)
        rate = bench_write(path, frames, args.frames, compression)
        med, p95 = bench_sample(path, rng)
        raw_s = best_of(read_raw, path)
        ours_s = best_of(read_session, path)
        mb = path.stat().st_size / 1e6
        print(
            f"| {compression} | {mb:.0f} | {rate:.0f} | {rate / 30:.1f} | {med:.2f} | {p95:.2f} "
            f"| {raw_s:.2f} | {ours_s:.2f} | {ours_s / raw_s:.2f} |"
        )


if __name__ == "__main__":
    main()
