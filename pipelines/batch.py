"""Batch tasks: what ``gazewoz batch KIND`` does to one session, whichever engine runs it.

A task is a pure function of (session path, parameters) to one output file: ``run_task(Task)``
returns a ``TaskResult`` and never raises, so an engine (a process pool, a Dask cluster) only has
to call it and collect what comes back. A task carries its ``TaskKind``, whose functions are
module-level, so a worker process gets them by reference whichever layer defines them. The
core's kinds are ``TASKS``; ``gazewoz batch`` (``woz/batch_cmd.py``) adds the ones that draw
(``debug``, Rerun) and grows one command per kind.

Up to date: next to each output, ``<output>.manifest.json`` records what it was made from: the
task kind, the gazewoz version, the sha256 of the session and of every other input file (the
model), the parameters, and the output's own sha256. A task whose manifest matches (and whose
output is still the one it describes) is skipped; anything else is redone. The output is
written atomically, then the manifest; a crash between the two leaves a manifest that does not
describe the output, so the task is redone.

One task per session, never chunks of frames: the pipeline's state (people tracks, the learned
background, the temporal filter) runs through a whole session, so splitting it would change the
results. Each task uses one core (BLAS and OpenCV threads limited to one): parallelism comes
from the engine's workers, and the results do not depend on how many threads a worker has.
"""

from __future__ import annotations

import argparse
import functools
import json
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

MANIFEST_FORMAT = 1
STATUSES = ("done", "skipped", "failed")

Params = dict[str, Any]


def no_inputs(_session: Path, _params: Mapping[str, Any]) -> dict[str, Path]:
    """A kind whose output depends on the session alone (and its parameters)."""
    return {}


@dataclass(frozen=True)
class TaskKind:
    """One kind of batch task: what ``gazewoz batch NAME`` runs on each session."""

    name: str
    suffix: str
    """The output's name after the session's stem, e.g. ``.estimates.csv``."""
    doc: str
    """The command's help: first line short, the rest long."""
    run: Callable[[Path, Path, Mapping[str, Any]], int]
    """(session, path to write, params) -> rows written; writes the output at that path."""
    add_arguments: Callable[[argparse.ArgumentParser], None]
    """The kind's own options (beyond the sessions and the engine's)."""
    params: Callable[[argparse.Namespace], Params]
    """The options as JSON values, checked once in the driver (bad ones raise ``UserError``)."""
    depends: Callable[[Path, Mapping[str, Any]], dict[str, Path]] = no_inputs
    """Input files besides the session whose content the output depends on: {param name: path}."""


@dataclass(frozen=True)
class Task:
    kind: TaskKind
    session: Path
    output: Path
    params: Params = field(default_factory=dict)
    force: bool = False


@dataclass(frozen=True)
class TaskResult:
    session: Path
    output: Path
    status: str
    """done, skipped or failed."""
    seconds: float
    rows: int | None = None
    error: str = ""


def output_path(kind: TaskKind, session: Path, out_dir: Path | None) -> Path:
    """Where a task writes: next to the session, or under ``out_dir``, as ``<stem><suffix>``."""
    return (out_dir or session.parent) / f"{session.stem}{kind.suffix}"


def manifest_path(output: Path) -> Path:
    return output.with_name(f"{output.name}.manifest.json")


def inputs_key(task: Task) -> dict[str, Any]:
    """Everything the output is a function of, by content: what the manifest must match."""
    from pipelines.session import software_version
    from pipelines.session.model_io import file_sha256

    files = task.kind.depends(task.session, task.params)
    return {
        "task": task.kind.name,
        "gazewoz": software_version(),
        "session_sha256": file_sha256(task.session),
        "files_sha256": {name: file_sha256(p) for name, p in sorted(files.items())},
        # file parameters count by their content above, not by where the file lies
        "params": {k: v for k, v in sorted(task.params.items()) if k not in files},
    }


def _up_to_date(output: Path, key: Mapping[str, Any]) -> int | None:
    """The rows of an output its manifest says is made from exactly ``key``; None if not so."""
    from pipelines.session.model_io import file_sha256

    try:
        manifest = json.loads(manifest_path(output).read_text())
        if manifest.get("format") != MANIFEST_FORMAT or manifest.get("inputs") != key:
            return None
        if file_sha256(output) != manifest["output"]["sha256"]:
            return None  # the output was edited or replaced since
        return int(manifest["output"]["rows"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _one_line(e: BaseException) -> str:
    from pipelines.errors import UserError
    from pipelines.session import SessionError

    text = (str(e).strip().splitlines() or [""])[0]
    # ours name the file and the problem already; anything else also says what kind of error it was
    return text if isinstance(e, SessionError | UserError) and text else f"{type(e).__name__}: {text}".rstrip(": ")


def run_task(task: Task) -> TaskResult:
    """Run one task (or skip it when up to date); never raises: a failure is a ``failed`` result."""
    from threadpoolctl import threadpool_limits

    from pipelines.session.atomic import atomic_path, atomic_write
    from pipelines.session.model_io import file_sha256

    t0 = time.perf_counter()
    try:
        kind = task.kind
        key = inputs_key(task)
        rows = None if task.force else _up_to_date(task.output, key)
        if rows is not None:
            return TaskResult(task.session, task.output, "skipped", time.perf_counter() - t0, rows)
        import cv2

        cv2.setNumThreads(1)
        task.output.parent.mkdir(parents=True, exist_ok=True)  # a worker may see a folder the driver did not make
        with threadpool_limits(1), atomic_path(task.output) as tmp:
            rows = kind.run(task.session, tmp, task.params)
        manifest = {
            "format": MANIFEST_FORMAT,
            "inputs": key,
            "output": {"file": task.output.name, "sha256": file_sha256(task.output), "rows": rows},
        }
        text = json.dumps(manifest, indent=2, sort_keys=True) + "\n"
        atomic_write(manifest_path(task.output), lambda f: f.write(text.encode()))
        return TaskResult(task.session, task.output, "done", time.perf_counter() - t0, rows)
    except Exception as e:
        return TaskResult(task.session, task.output, "failed", time.perf_counter() - t0, None, _one_line(e))


# --------------------------------------------------------------------------------------------
# The head-yaw task (the same code as `gazewoz hye estimate`)


@functools.lru_cache(maxsize=4)
def _models_cached(path: str, size: int, mtime_ns: int) -> tuple[Any, Any]:
    from pipelines.read.model import load

    fusion, fine, _card = load(Path(path))
    return fusion, fine


def cached_models(path: str) -> tuple[Any, Any]:
    """(fusion, fine forest) of a model file, loaded once per worker (again if the file changed)."""
    st = Path(path).stat()
    return _models_cached(path, st.st_size, st.st_mtime_ns)


def warm(model: str, seconds: float = 0.0) -> None:
    """Import and load what the head-yaw tasks need in this worker ahead of them (to time the tasks alone);
    then wait ``seconds``, so that a pool hands the next warm-up to another worker."""
    import time

    cached_models(model)
    time.sleep(seconds)


def camera_of(session: Any, path: Path, camera: str | None) -> str:
    from pipelines.errors import UserError

    cameras = session.cameras()
    if not cameras:
        raise UserError(f"{path}: no depth stream")
    if camera is not None and camera not in cameras:
        raise UserError(f"{path}: no camera {camera!r} (has {', '.join(cameras)})")
    return camera or cameras[0]


def model_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", type=Path, default=None, help="model file (default: the one shipped)")
    p.add_argument("--camera", default=None, help="camera of each session to read (default: its first)")


def model_params(args: argparse.Namespace) -> Params:
    from pipelines.read.model import DEFAULT_MODEL, load

    model = (args.model or DEFAULT_MODEL).resolve()
    fusion, _fine, _card = load(model)  # refuse a bad model once, up front, not once per session
    if fusion is None:
        from pipelines.errors import UserError

        raise UserError(f"{model}: a fine forest alone; use a model from `gazewoz hye train`")
    return {"model": str(model), "camera": args.camera}


def model_depends(_session: Path, params: Mapping[str, Any]) -> dict[str, Path]:
    return {"model": Path(params["model"])}


def _estimate_args(p: argparse.ArgumentParser) -> None:
    model_args(p)
    p.add_argument("--filter", action="store_true", help="smooth each person's θ over time (constant-rate Kalman)")
    p.add_argument(
        "--landmarks", type=Path, default=None, help="JSON of gaze targets in the sensor frame (see `hye estimate`)"
    )


def _estimate_params(args: argparse.Namespace) -> Params:
    from pipelines.read.estimates import read_landmarks

    # the landmarks' values, not their file, are the parameter: JSON lists, as the manifest keeps them
    landmarks = {k: list(v) for k, v in read_landmarks(args.landmarks).items()}
    return {**model_params(args), "filter": bool(args.filter), "landmarks": landmarks}


def _estimate(session: Path, out: Path, params: Mapping[str, Any]) -> int:
    from pipelines.read.estimates import write_estimates
    from pipelines.read.pipeline import Models
    from pipelines.session import Session

    fusion, fine = cached_models(params["model"])
    landmarks = {k: (float(v[0]), float(v[1]), float(v[2])) for k, v in params["landmarks"].items()}
    models = Models(fusion=fusion, fine=fine, landmarks_m=landmarks, temporal_filter=params["filter"])
    with Session.open(session) as s, open(out, "w", newline="") as f:
        return write_estimates(f, s.depth_with_pose(camera_of(s, session, params["camera"])), models)


def _analyze_args(p: argparse.ArgumentParser) -> None:
    from pipelines.analysis.inputs import GAZE_SOURCES, WINDOW_S
    from pipelines.analysis.measures import MIN_DWELL_S

    p.add_argument("--source", choices=GAZE_SOURCES, default="codes", help="gaze per frame (as `gazewoz analyze`)")
    p.add_argument("--min-dwell", type=float, default=MIN_DWELL_S, help=f"fixation minimum (s, default {MIN_DWELL_S})")
    p.add_argument(
        "--window", type=float, default=WINDOW_S, help=f"L/!L window before a JA cue (s, default {WINDOW_S})"
    )
    p.add_argument("--model", type=Path, default=None, help="head-yaw model for --source estimates")


def _analyze_params(args: argparse.Namespace) -> Params:
    from pipelines.errors import UserError

    if args.min_dwell < 0 or args.window < 0:
        raise UserError("--min-dwell and --window must not be negative")
    params: Params = {"source": args.source, "min_dwell_s": args.min_dwell, "window_s": args.window, "model": None}
    if args.source == "estimates":
        params["model"] = model_params(argparse.Namespace(model=args.model, camera=None))["model"]
    return params


def _analyze_depends(session: Path, params: Mapping[str, Any]) -> dict[str, Path]:
    """The coders' sidecars (with --source codes: a new label redoes the session), or the model."""
    from pipelines.session.sidecar import find_sidecars

    if params["source"] == "codes":
        return {f"codes:{coder}": p for coder, p in find_sidecars(session).items()}
    return {"model": Path(params["model"])} if params["model"] else {}


def _analyze(session: Path, out: Path, params: Mapping[str, Any]) -> int:
    from pipelines.analysis.report import analyze_one

    model = Path(params["model"]) if params["model"] else None
    return analyze_one(session, out, params["source"], params["min_dwell_s"], params["window_s"], model)


TASKS: dict[str, TaskKind] = {
    "estimate": TaskKind(
        "estimate",
        ".estimates.csv",
        """Head yaw, Looking and target of every person in every frame of many sessions, to CSV.

        Each SESSION.mcap gives SESSION.estimates.csv, with the columns of `gazewoz hye
        estimate` (t_ns, frame, person, x_m, y_m, yaw_deg, yaw_std_deg, looking, p_looking,
        target, fine_deg, fpye_deg, fpye_prime_deg, head_status), next to the session or under --out.""",
        _estimate,
        _estimate_args,
        _estimate_params,
        model_depends,
    ),
    "analyze": TaskKind(
        "analyze",
        ".analysis.csv",
        """The thesis' per-participant results of many sessions, one tidy SESSION.analysis.csv each.

        Columns table, participant, condition, stage, measure, value: the §4.2 gaze measures
        (table measures, in %), the §5.1 look statistics (looks), the §6.2 choices and outcome
        (influence) and the ch.7 displacements (displacement), as `gazewoz analyze` computes
        them; the files concatenate. With --source codes (the default) a session is redone when
        any coder's sidecar changes. The statistics across participants: `gazewoz analyze`.""",
        _analyze,
        _analyze_args,
        _analyze_params,
        _analyze_depends,
    ),
}
