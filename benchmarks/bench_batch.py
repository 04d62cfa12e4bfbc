"""Batch benchmark: `gazewoz batch estimate` throughput with 1 and 2 workers, local pool and Dask.

    .venv/bin/python benchmarks/bench_batch.py [--sessions 4] [--seconds 4] [--engines local dask]

Records ``--sessions`` simulated box-choice sessions of ``--seconds`` each (one camera, 30 Hz),
then runs the estimate task over all of them, forced (never skipped), on each engine with 1 and
then 2 workers, and checks that every run wrote the same bytes. Throughput is timed from workers
that are up, with the model loaded (the process pool, or a LocalCluster of processes with one
thread each); their startup is given beside it. Speed-up = time with 1 worker / time with 2;
scaling efficiency = speed-up / 2. On a machine whose cores other work shares, it falls by that
share; with few sessions, by the last one running alone.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # `python benchmarks/bench_batch.py`

from benchmarks._common import Row
from pipelines.batch import TASKS, Task, output_path, warm
from woz.batch_cmd import dask_client, execute, process_pool

ROOT = Path(__file__).resolve().parents[1]


def record(folder: Path, n: int, seconds: float) -> list[Path]:
    """``n`` box-choice sessions of different seeds, recorded side by side."""
    paths = [folder / f"box-choice-{seed}.mcap" for seed in range(n)]
    cmd = [sys.executable, "-m", "gazewoz", "sim", "record", "box-choice", "--seconds", f"{seconds:g}"]
    procs = [
        subprocess.Popen(
            [*cmd, "--seed", str(seed), "--out", str(p)],
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for seed, p in enumerate(paths)
    ]
    for p in procs:
        _out, err = p.communicate()
        if p.returncode:
            raise RuntimeError(f"sim record failed: {err.strip()}")
    return paths


def run_once(sessions: list[Path], out: Path, engine: str, workers: int) -> tuple[float, float]:
    """(seconds to start the engine's workers and load the model in each, seconds to estimate every
    session on them)."""
    params = TASKS["estimate"].params(argparse.Namespace(model=None, camera=None, filter=False, landmarks=None))
    kind = TASKS["estimate"]
    tasks = [Task(kind, s, output_path(kind, s, out), params, force=True) for s in sessions]
    t0 = time.perf_counter()
    client = dask_client(None, workers) if engine == "dask" else None
    pool = process_pool(workers) if engine == "local" else None
    try:
        if client is not None:
            client.run(warm, params["model"])
        else:  # a pool starts its workers as tasks come: one warm-up each, long enough not to be taken twice
            for f in [pool.submit(warm, params["model"], 1.0) for _ in range(workers)]:
                f.result()
        t1 = time.perf_counter()
        results = list(execute(tasks, engine, workers, client=client, pool=pool))
        t2 = time.perf_counter()
    finally:
        if client is not None:
            cluster = client.cluster
            client.close()
            cluster.close()
        if pool is not None:
            pool.shutdown()
    failed = [r for r in results if r.status != "done"]
    if failed:
        raise RuntimeError(f"{engine}, {workers} workers: {failed[0].session}: {failed[0].error}")
    return t1 - t0, t2 - t1


def measure(
    n_sessions: int, seconds: float, engines: tuple[str, ...]
) -> tuple[int, dict[tuple[str, int], tuple[float, float]]]:
    """(depth frames in all, {(engine, workers): (startup seconds, task seconds)})."""
    from pipelines.session import Session

    with tempfile.TemporaryDirectory(prefix="gazewoz-bench-batch-") as d:
        sessions = record(Path(d), n_sessions, seconds)
        frames = 0
        for s in sessions:
            with Session.open(s) as ss:
                frames += len(ss.depth())
        times = {}
        reference: dict[str, bytes] = {}
        for engine in engines:
            for workers in (1, 2):
                out = Path(d) / f"{engine}-{workers}"
                times[engine, workers] = run_once(sessions, out, engine, workers)
                for s in sessions:
                    data = output_path(TASKS["estimate"], s, out).read_bytes()
                    if reference.setdefault(s.name, data) != data:
                        raise AssertionError(f"{s.name}: {engine} with {workers} workers wrote other bytes")
    return frames, times


def rows(n_sessions: int = 4, seconds: float = 4.0, engines: tuple[str, ...] = ("local", "dask")) -> list[Row]:
    frames, times = measure(n_sessions, seconds, engines)
    out = []
    what = f"{n_sessions} sessions × {seconds:g} s ({frames} frames)"
    for engine in engines:
        name = "local process pool" if engine == "local" else "Dask LocalCluster"
        (s1, t1), (s2, t2) = times[engine, 1], times[engine, 2]
        out.append(
            Row("batch", f"estimate {what}, {name}, 1 worker", frames / t1, "frames/s", note=f"+ {s1:.1f} s startup")
        )
        out.append(
            Row(
                "batch",
                f"estimate {what}, {name}, 2 workers",
                frames / t2,
                "frames/s",
                f"1 worker {frames / t1:.1f} frames/s",
                t1 / t2,
                f"scaling efficiency {t1 / t2 / 2:.0%}; + {s2:.1f} s startup; outputs identical to every other run",
            )
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sessions", type=int, default=4)
    ap.add_argument("--seconds", type=float, default=4.0, help="simulated seconds per session (default 4)")
    ap.add_argument("--engines", nargs="+", choices=("local", "dask"), default=["local", "dask"])
    args = ap.parse_args()
    print("| what | throughput | vs | speed-up | note |")
    print("|---|---:|---|---:|---|")
    for r in rows(args.sessions, args.seconds, tuple(args.engines)):
        print(f"| {r.measure} | {r.value_text} | {r.versus} | {r.ratio_text} | {r.note} |")


if __name__ == "__main__":
    main()
