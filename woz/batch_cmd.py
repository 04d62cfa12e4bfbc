"""``gazewoz batch KIND SESSIONS...``: one task per session on a local process pool or a Dask cluster.

The tasks themselves (and what "up to date" means) are ``pipelines.batch``; this module parses the
command, runs the tasks on an engine (``execute``), shows progress and prints the summary.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from pipelines.batch import TASKS as CORE_TASKS
from pipelines.batch import (
    Params,
    Task,
    TaskKind,
    TaskResult,
    cached_models,
    camera_of,
    model_args,
    model_depends,
    model_params,
    output_path,
    run_task,
)
from pipelines.cli import UserError, add_command, add_group

ENGINES = ("local", "dask")
# What a worker process needs, imported once in the fork server rather than once per worker.
_PRELOAD = [
    "pipelines.batch",
    "pipelines.read.estimates",
    "pipelines.read.pipeline",
    "pipelines.session",
    "sklearn.gaussian_process",
]


# The kind that draws: a Rerun recording of the pipeline (the same as `gazewoz hye debug`). Its
# functions are this module's, so a worker imports them from here.


def _debug_args(p: argparse.ArgumentParser) -> None:
    model_args(p)
    p.add_argument("--max-frames", type=int, default=None, help="stop each session after this many frames")


def _debug_params(args: argparse.Namespace) -> Params:
    if args.max_frames is not None and args.max_frames < 1:
        raise UserError(f"--max-frames must be at least 1, not {args.max_frames}")
    return {**model_params(args), "max_frames": args.max_frames}


def _debug(session: Path, out: Path, params: Mapping[str, Any]) -> int:
    from pipelines.read.perception import debug_frames
    from pipelines.read.pipeline import Models
    from pipelines.session import Session
    from viewer.rerun_log import log_debug

    fusion, fine = cached_models(params["model"])
    with Session.open(session) as s:
        camera = camera_of(s, session, params["camera"])
        frames = debug_frames(s, camera, Models(fusion=fusion, fine=fine), params["max_frames"])
        return log_debug(out, frames, recording_id=f"{session.name}:{camera}")


DEBUG = TaskKind(
    "debug",
    ".debug.rrd",
    """Log many sessions through the pipeline to Rerun, one SESSION.debug.rrd each.

    The recording of `gazewoz hye debug` (depth, clouds, yaw arrows, θ ± std), next to each
    session or under --out; open one with `rerun FILE.rrd`.""",
    _debug,
    _debug_args,
    _debug_params,
    model_depends,
)

TASKS: dict[str, TaskKind] = {"estimate": CORE_TASKS["estimate"], "debug": DEBUG, "analyze": CORE_TASKS["analyze"]}
"""Every kind of `gazewoz batch`, in the order of its commands."""


def register(sub: argparse._SubParsersAction) -> None:
    s = add_group(
        sub,
        "batch",
        "run the pipeline over many sessions, on this machine or a Dask cluster",
        "One task per session, on a local process pool (default) or Dask (--engine dask: a local cluster,\n"
        "or the one at --scheduler). Outputs go next to each session (or under --out); an output whose\n"
        "manifest (<output>.manifest.json) matches the session, the model, the gazewoz version and the\n"
        "options by content is skipped. A session that fails is reported and the others go on; the exit\n"
        "code is then 1.",
    )
    for kind in TASKS.values():
        p = add_command(s, kind.name, _command(kind))
        p.add_argument("sessions", metavar="SESSION", nargs="+", type=Path, help="sessions (.mcap)")
        p.add_argument("--engine", choices=ENGINES, default="local", help="local process pool (default) or dask")
        p.add_argument(
            "--scheduler", metavar="ADDRESS", default=None, help="with --engine dask: a running scheduler (tcp://...)"
        )
        p.add_argument(
            "--workers", type=int, default=None, help="worker processes (default: one per CPU; not with --scheduler)"
        )
        p.add_argument("--out", type=Path, default=None, help="folder for the outputs (default: next to each session)")
        p.add_argument("--force", action="store_true", help="redo every session, up to date or not")
        kind.add_arguments(p)


def _command(kind: TaskKind) -> Any:
    def command(args: argparse.Namespace) -> int:
        return batch(kind, args)

    command.__doc__ = kind.doc
    return command


def default_workers() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def _failed(task: Task, e: BaseException) -> TaskResult:
    return TaskResult(task.session, task.output, "failed", 0.0, None, f"{type(e).__name__}: {e}".splitlines()[0])


def process_pool(workers: int) -> Any:
    """The local engine's pool; workers come from a fork server (not a fork of this process and its threads)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(_PRELOAD)
    return ProcessPoolExecutor(max_workers=workers, mp_context=ctx)


def _local(tasks: Sequence[Task], workers: int, pool: Any = None) -> Iterator[TaskResult]:
    from concurrent.futures import as_completed
    from concurrent.futures.process import BrokenProcessPool

    broken: list[Task] = []
    with process_pool(min(workers, len(tasks))) if pool is None else contextlib.nullcontext(pool) as pool:
        futures = {pool.submit(run_task, t): t for t in tasks}
        for fut in as_completed(futures):
            try:
                yield fut.result()
            except BrokenProcessPool:  # a worker died (killed, out of memory, a crash in C)
                broken.append(futures[fut])
    # Which task killed the pool is unknown: run each of those again alone, so only it fails.
    for task in broken:
        with process_pool(1) as alone:
            try:
                yield alone.submit(run_task, task).result()
            except BrokenProcessPool as e:
                yield _failed(task, RuntimeError(f"the worker process died ({e})"))


def _dask(tasks: Sequence[Task], client: Any) -> Iterator[TaskResult]:
    from distributed import as_completed

    # pure=False: a task reads files that may change between runs, so never reuse a cached result
    futures = client.map(run_task, tasks, pure=False)
    which = {f.key: t for f, t in zip(futures, tasks, strict=True)}
    for fut in as_completed(futures):
        try:
            yield fut.result()
        except Exception as e:  # the worker died (KilledWorker) or the task could not be sent
            yield _failed(which[fut.key], e)
        fut.release()


def dask_client(scheduler: str | None, workers: int, processes: bool = True) -> Any:
    """A Dask client: to the scheduler at ``scheduler``, or to a new LocalCluster of ``workers``."""
    import logging

    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise UserError("--engine dask needs Dask: pip install 'gazewoz[dask]'") from None
    if scheduler is not None:
        try:
            return Client(scheduler, timeout="10s")
        except (OSError, ValueError, TimeoutError) as e:
            raise UserError(f"cannot reach the Dask scheduler at {scheduler} ({e})") from None
    import dask

    # Dask's statistical profiler samples every worker thread's stack each 10 ms; on the pipeline's
    # Python loops that doubled a task's time here, and a batch has no use for the profile.
    with dask.config.set({"distributed.worker.profile.enabled": False}):
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=processes,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        )
    return Client(cluster)


def execute(
    tasks: Sequence[Task],
    engine: str = "local",
    workers: int | None = None,
    scheduler: str | None = None,
    client: Any = None,
    pool: Any = None,
) -> Iterator[TaskResult]:
    """Run ``tasks`` and yield their results as they finish (in any order).

    ``engine`` "local": ``pool`` when given (a ``process_pool``, left open), else a new process
    pool of ``workers`` (default: one per CPU). "dask": ``client`` when given, else a client of
    the scheduler at ``scheduler``, else of a new LocalCluster of ``workers`` processes (closed
    at the end).
    """
    if not tasks:
        return
    n = workers or default_workers()
    if engine == "local":
        yield from _local(tasks, n, pool)
        return
    if engine != "dask":
        raise ValueError(f"engine must be one of {ENGINES}, not {engine!r}")
    own = client is None
    client = client or dask_client(scheduler, n)
    try:
        yield from _dask(tasks, client)
    finally:
        if own:
            cluster = client.cluster
            client.close()
            if cluster is not None:
                cluster.close()


def _check(kind: TaskKind, args: argparse.Namespace) -> list[Task]:
    """The tasks the command asks for; bad arguments raise ``UserError`` before anything runs."""
    if args.workers is not None and args.workers < 1:
        raise UserError(f"--workers must be at least 1, not {args.workers}")
    if args.scheduler is not None and args.engine != "dask":
        raise UserError("--scheduler is for --engine dask")
    if args.scheduler is not None and args.workers is not None:
        raise UserError("--workers is for a local pool or cluster; a --scheduler's cluster has its own workers")
    for s in args.sessions:
        if not s.exists():
            raise UserError(f"{s}: no such file")
        if not s.is_file() or s.suffix != ".mcap":
            raise UserError(f"{s}: not a session file (.mcap)")
    if args.out is not None:
        if args.out.exists() and not args.out.is_dir():
            raise UserError(f"{args.out}: not a folder")
    sessions = list(dict.fromkeys(s.resolve() for s in args.sessions))
    outputs: dict[Path, Path] = {}
    for s in sessions:
        out = output_path(kind, s, args.out.resolve() if args.out else None)
        if out in outputs:
            raise UserError(f"{s}: its output {out} would overwrite that of {outputs[out]}")
        outputs[out] = s
    params = kind.params(args)
    if args.out is not None:
        try:
            args.out.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise UserError(f"{args.out}: cannot create ({e.strerror})") from None
    return [Task(kind, s, out, params, args.force) for out, s in outputs.items()]


def _error(r: TaskResult) -> str:
    """The error without the session's name in front (it is in the session column)."""
    return r.error.removeprefix(f"{r.session}: ")


def summary_table(results: Iterable[TaskResult]) -> str:
    """The results as an aligned text table: session, status, seconds, rows, output or error."""
    head = ("session", "status", "seconds", "rows", "output / error")
    rows = [
        (
            str(r.session),
            r.status,
            f"{r.seconds:.1f}",
            "" if r.rows is None else str(r.rows),
            _error(r) if r.status == "failed" else str(r.output),
        )
        for r in results
    ]
    widths = [max(len(x) for x in col) for col in zip(head, *rows, strict=True)]
    right = (False, False, True, True, False)
    widths[-1] = 0  # the last column is not padded

    def fmt(row: Sequence[str]) -> str:
        return "  ".join(c.rjust(w) if r else c.ljust(w) for c, w, r in zip(row, widths, right, strict=True)).rstrip()

    return "\n".join([fmt(head), *(fmt(r) for r in rows)])


def batch(kind: TaskKind, args: argparse.Namespace) -> int:
    from tqdm import tqdm

    tasks = _check(kind, args)
    order = {t.session: i for i, t in enumerate(tasks)}
    results: list[TaskResult] = []
    t0 = time.perf_counter()
    client = dask_client(args.scheduler, args.workers or default_workers()) if args.engine == "dask" else None
    n = min(args.workers or default_workers(), len(tasks))
    where = f"local pool of {n}" if client is None else f"Dask at {client.scheduler.address}"
    with tqdm(total=len(tasks), unit="session", desc=f"batch {kind.name}", disable=None, file=sys.stderr) as bar:
        try:
            for r in execute(tasks, args.engine, args.workers, client=client):
                results.append(r)
                if r.status == "failed":
                    bar.write(f"gazewoz: failed: {r.session}: {_error(r)}", file=sys.stderr)
                bar.update()
        finally:
            if client is not None:
                cluster = client.cluster
                client.close()
                if cluster is not None:
                    cluster.close()
    results.sort(key=lambda r: order[r.session])
    print(summary_table(results))
    counts = {s: sum(r.status == s for r in results) for s in ("done", "skipped", "failed")}
    print(
        f"\n{len(results)} sessions: {counts['done']} done, {counts['skipped']} skipped, {counts['failed']} failed "
        f"in {time.perf_counter() - t0:.1f} s ({where})"
    )
    return 1 if counts["failed"] else 0


__all__ = ["ENGINES", "dask_client", "default_workers", "execute", "process_pool", "register", "summary_table"]
