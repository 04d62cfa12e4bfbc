"""gazewoz batch: the same outputs on the local pool and on Dask, up to date skipping, failures kept apart."""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import subprocess
import sys
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import joblib
import pytest

from pipelines.batch import Task, TaskKind, manifest_path, output_path, run_task
from pipelines.read.model import DEFAULT_MODEL
from woz.batch_cmd import TASKS

from .cli import gazewoz
from .conftest import ROOT

SESSIONS = (("box-choice", "1"), ("box-choice", "2"), ("ja-drinks", "3"))


@pytest.fixture(scope="module")
def sessions(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Three short simulated sessions (two seconds each, one camera), recorded side by side."""
    d = tmp_path_factory.mktemp("sessions")
    paths = [d / f"{name}-{seed}.mcap" for name, seed in SESSIONS]
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "gazewoz", "sim", "record", name, "--seconds", "2", "--seed", seed, "--out", str(p)],
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for (name, seed), p in zip(SESSIONS, paths, strict=True)
    ]
    for p in procs:
        _out, err = p.communicate()
        assert p.returncode == 0, err
    return paths


@pytest.fixture(scope="module")
def dask_client() -> Iterator[Any]:
    pytest.importorskip("distributed")
    from woz.batch_cmd import dask_client as make

    client = make(None, 2, processes=False)
    yield client
    cluster = client.cluster
    client.close()
    cluster.close()


def _params(kind: str, **options: Any) -> dict[str, Any]:
    defaults = {"model": None, "camera": None, "filter": False, "landmarks": None, "max_frames": None}
    return TASKS[kind].params(argparse.Namespace(**(defaults | options)))


def _tasks(kind: str, sessions: list[Path], out: Path, **options: Any) -> list[Task]:
    params = _params(kind, **options)
    return [Task(TASKS[kind], s, output_path(TASKS[kind], s, out), params) for s in sessions]


def _summary(stdout: str) -> dict[str, str]:
    """{session file name: status} from the summary table."""
    out = {}
    for line in stdout.splitlines()[1:]:
        cells = line.split()
        if len(cells) >= 2 and cells[0].endswith(".mcap"):
            out[Path(cells[0]).name] = cells[1]
    return out


def _rrd_content(path: Path) -> list[tuple[str, str]]:
    """What an .rrd holds, row by row, without what Rerun makes up per run (row ids, log times,
    the recording's start time, how rows are batched into chunks)."""
    from rerun.chunk import RrdReader

    rows = []
    for ch in RrdReader(path).stream():
        if str(ch.entity_path).startswith("/__"):
            continue
        rb = ch.to_record_batch()
        keep = [f.name for f in rb.schema if f.name not in ("rerun.controls.RowId", "log_time", "log_tick")]
        for i in range(rb.num_rows):
            row = {name: rb.column(name)[i].as_py() for name in keep}
            digest = hashlib.sha256(repr(sorted(row.items())).encode()).hexdigest()
            rows.append((str(ch.entity_path), digest))
    return sorted(rows)


def test_local_pool_and_dask_give_identical_outputs(sessions: list[Path], tmp_path: Path, dask_client: Any) -> None:
    from woz.batch_cmd import execute

    r = gazewoz("batch", "estimate", *sessions, "--workers", "2", "--out", tmp_path / "local")
    assert r.returncode == 0, r.stderr
    assert set(_summary(r.stdout).values()) == {"done"}, r.stdout
    results = list(execute(_tasks("estimate", sessions, tmp_path / "dask"), "dask", client=dask_client))
    assert sorted(x.status for x in results) == ["done"] * 3, results
    for s in sessions:
        a = (tmp_path / "local" / f"{s.stem}.estimates.csv").read_bytes()
        b = (tmp_path / "dask" / f"{s.stem}.estimates.csv").read_bytes()
        assert a == b and a.count(b"\n") > 10, s
        assert manifest_path(tmp_path / "local" / f"{s.stem}.estimates.csv").read_bytes() == (
            manifest_path(tmp_path / "dask" / f"{s.stem}.estimates.csv").read_bytes()
        )
    # and byte for byte what `gazewoz hye estimate` writes for one session
    r = gazewoz("hye", "estimate", sessions[0], "--out", tmp_path / "one.csv")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "one.csv").read_bytes() == (
        tmp_path / "local" / f"{sessions[0].stem}.estimates.csv"
    ).read_bytes()


def test_debug_recordings_hold_the_same_on_both_engines(sessions: list[Path], tmp_path: Path, dask_client: Any) -> None:
    from woz.batch_cmd import execute

    two = sessions[:2]
    r = gazewoz("batch", "debug", *two, "--max-frames", "4", "--workers", "2", "--out", tmp_path / "local")
    assert r.returncode == 0, r.stderr
    tasks = _tasks("debug", two, tmp_path / "dask", max_frames=4)
    assert [x.status for x in execute(tasks, "dask", client=dask_client)] == ["done", "done"]
    for s in two:
        a = _rrd_content(tmp_path / "local" / f"{s.stem}.debug.rrd")
        b = _rrd_content(tmp_path / "dask" / f"{s.stem}.debug.rrd")
        assert a == b and any(e == "/world/scene" for e, _ in a)


def test_skipped_when_up_to_date_redone_when_an_input_changes(sessions: list[Path], tmp_path: Path) -> None:
    s1, s2 = shutil.copy(sessions[0], tmp_path / "s1.mcap"), shutil.copy(sessions[1], tmp_path / "s2.mcap")
    s1, s2 = Path(s1), Path(s2)
    model = Path(shutil.copy(DEFAULT_MODEL, tmp_path / "m.joblib"))
    r = gazewoz("batch", "estimate", s1, s2, "--model", model, "--workers", "1")
    assert r.returncode == 0, r.stderr
    assert _summary(r.stdout) == {"s1.mcap": "done", "s2.mcap": "done"}, r.stdout
    out1 = tmp_path / "s1.estimates.csv"  # next to the session without --out
    first = out1.read_bytes()
    r = gazewoz("batch", "estimate", s1, s2, "--model", model)
    assert r.returncode == 0 and _summary(r.stdout) == {"s1.mcap": "skipped", "s2.mcap": "skipped"}, r.stdout

    def statuses(**options: Any) -> list[str]:
        params = _params("estimate", model=model, **options)
        return [
            run_task(Task(TASKS["estimate"], s, output_path(TASKS["estimate"], s, None), params)).status
            for s in (s1, s2)
        ]

    assert statuses() == ["skipped", "skipped"]
    joblib.dump(joblib.load(model), model, compress=1)  # the same model, other bytes: redone by content
    assert statuses() == ["done", "done"]
    assert statuses() == ["skipped", "skipped"]
    shutil.copy(sessions[2], s1)  # another recording under the same name
    assert statuses() == ["done", "skipped"]
    assert out1.read_bytes() != first
    assert statuses(filter=True) == ["done", "done"]  # other options
    assert statuses(filter=True) == ["skipped", "skipped"]
    out1.write_bytes(out1.read_bytes()[:-20])  # the output edited since
    assert statuses(filter=True) == ["done", "skipped"]
    manifest = json.loads(manifest_path(out1).read_text())
    assert manifest["inputs"]["params"] == {"camera": None, "filter": True, "landmarks": {}}
    assert set(manifest["inputs"]["files_sha256"]) == {"model"} and len(manifest["inputs"]["session_sha256"]) == 64


def test_a_damaged_session_fails_alone(sessions: list[Path], tmp_path: Path) -> None:
    good = [Path(shutil.copy(s, tmp_path / s.name)) for s in sessions[:2]]
    (tmp_path / "truncated.mcap").write_bytes(sessions[0].read_bytes()[:100_000])
    (tmp_path / "junk.mcap").write_bytes(b"not a session at all")
    r = gazewoz("batch", "estimate", good[0], tmp_path / "truncated.mcap", tmp_path / "junk.mcap", good[1])
    assert r.returncode == 1, r.stderr
    got = _summary(r.stdout)
    assert got == {good[0].name: "done", "truncated.mcap": "failed", "junk.mcap": "failed", good[1].name: "done"}
    assert "incomplete MCAP" in r.stdout and "not an MCAP" in r.stdout
    assert r.stderr.count("gazewoz: failed:") == 2
    for s in good:
        assert (tmp_path / f"{s.stem}.estimates.csv").stat().st_size > 100
    assert not list(tmp_path.glob("truncated.*.csv*")) and not list(tmp_path.glob("junk.*.csv*"))
    assert not list(tmp_path.glob(".*"))  # no temp files left


def _damaged_midway(src: Path, dst: Path) -> Path:
    """The session with a chunk in its second half destroyed: it opens, and fails part way through."""
    data = bytearray(src.read_bytes())
    for off in range(len(data) // 2, len(data) // 2 + 200_000, 997):
        data[off] ^= 0xFF
    dst.write_bytes(data)
    return dst


def test_outputs_are_atomic(sessions: list[Path], tmp_path: Path) -> None:
    s = Path(shutil.copy(sessions[0], tmp_path / "s.mcap"))
    params = _params("estimate")
    task = Task(TASKS["estimate"], s, output_path(TASKS["estimate"], s, None), params)
    assert run_task(task).status == "done"
    before = task.output.read_bytes(), manifest_path(task.output).read_bytes()
    _damaged_midway(sessions[0], s)  # the pipeline now fails after frames were written
    r = run_task(task)
    assert r.status == "failed" and "damaged chunk" in r.error, r
    assert (task.output.read_bytes(), manifest_path(task.output).read_bytes()) == before  # the old ones, whole
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.estimates.csv", "s.estimates.csv.manifest.json", "s.mcap"]
    # with no earlier output: nothing at all is left
    task.output.unlink()
    manifest_path(task.output).unlink()
    assert run_task(task).status == "failed"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.mcap"]


def test_a_new_task_kind_is_one_registry_entry(
    sessions: list[Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """How `batch analyze` will plug in; and a kind that fails half way leaves no output."""

    def frames(session: Path, out: Path, params: Mapping[str, Any]) -> int:
        from pipelines.session import Session

        with Session.open(session) as s:
            n = len(s.depth())
        out.write_text(f"{n} {params['word']}\n")
        if params["word"] == "fail":
            raise RuntimeError("broke half way")
        return n

    kind = TaskKind("frames", ".frames.txt", "Count frames.", frames, lambda p: None, lambda a: {"word": a.word})
    monkeypatch.setitem(TASKS, "frames", kind)
    s = Path(shutil.copy(sessions[0], tmp_path / "s.mcap"))
    t = Task(kind, s, output_path(kind, s, tmp_path / "out"), {"word": "hello"})
    (tmp_path / "out").mkdir()
    r = run_task(t)
    assert (r.status, r.rows) == ("done", 60) and t.output.read_text() == "60 hello\n"
    assert run_task(t).status == "skipped"
    r = run_task(Task(kind, s, t.output, {"word": "fail"}))
    assert r.status == "failed" and r.error == "RuntimeError: broke half way"
    assert t.output.read_text() == "60 hello\n" and len(list((tmp_path / "out").iterdir())) == 2
    from gazewoz import build_parser

    assert build_parser().parse_args(["batch", "frames", str(s), "--workers", "1"]).func.__doc__ == "Count frames."


def test_bad_arguments_one_line_exit_2(sessions: list[Path], tmp_path: Path) -> None:
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    twin_a = shutil.copy(sessions[0], tmp_path / "a" / "s.mcap")
    twin_b = shutil.copy(sessions[1], tmp_path / "b" / "s.mcap")
    (tmp_path / "notes.txt").write_text("x")
    (tmp_path / "junk.joblib").write_bytes(b"junk")
    s = sessions[0]
    cases = [
        (("estimate", tmp_path / "nope.mcap"), "no such file"),
        (("estimate", tmp_path / "notes.txt"), "not a session file"),
        (("estimate", s, "--workers", "0"), "--workers must be at least 1"),
        (("estimate", s, "--scheduler", "tcp://127.0.0.1:1"), "--scheduler is for --engine dask"),
        (("estimate", s, "--engine", "dask", "--scheduler", "tcp://x:1", "--workers", "2"), "--workers is for"),
        (("estimate", s, "--model", tmp_path / "junk.joblib"), "not a gazewoz model"),
        (("estimate", twin_a, twin_b, "--out", tmp_path / "o"), "would overwrite"),
        (("debug", s, "--max-frames", "0"), "--max-frames must be at least 1"),
        (("estimate", s, "--engine", "spark"), "invalid choice"),
        (("estimate", s, "--out", tmp_path / "notes.txt"), "not a folder"),
    ]
    for args, message in cases:
        r = gazewoz("batch", *args)
        assert r.returncode == 2, (args, r.stdout, r.stderr)
        assert message in r.stderr and len(r.stderr.strip().splitlines()) == 1, (args, r.stderr)
        assert r.stdout == "", (args, r.stdout)
    assert not (tmp_path / "o").exists()


def test_analyze_per_session_on_both_engines_and_redone_on_a_new_code(tmp_path: Path, dask_client: Any) -> None:
    from coding.workstation import Workstation
    from pipelines.annotation.codes import load_scheme
    from woz.batch_cmd import execute

    from .coding_helpers import coding_session

    coded = []
    for k in range(2):
        s = coding_session(tmp_path / f"p{k}.mcap")
        ws = Workstation(s, "ann", load_scheme())
        for key, n in (("s", 20 + 5 * k), ("a", 30), ("s", 10), ("d", 29)):
            ws.hotkey(key)
            ws.step(n)
        ws.close()
        coded.append(s)
    r = gazewoz("batch", "analyze", *coded, "--out", tmp_path / "local")
    assert r.returncode == 0, r.stderr
    params = TASKS["analyze"].params(argparse.Namespace(source="codes", min_dwell=0.1, window=1.5, model=None))
    tasks = [Task(TASKS["analyze"], s, output_path(TASKS["analyze"], s, tmp_path / "dask"), params) for s in coded]
    assert [x.status for x in execute(tasks, "dask", client=dask_client)] == ["done", "done"]
    for s in coded:
        a = (tmp_path / "local" / f"{s.stem}.analysis.csv").read_text()
        assert a == (tmp_path / "dask" / f"{s.stem}.analysis.csv").read_text()
        assert a.startswith("table,participant,condition,stage,measure,value\n") and "%t(OBvs!OB)" in a
        assert "looks,P03,JA,,n_looks," in a
    r = gazewoz("batch", "analyze", *coded, "--out", tmp_path / "local")
    assert set(_summary(r.stdout).values()) == {"skipped"}, r.stdout
    ws = Workstation(coded[0], "bob", load_scheme())  # a second coder: the consensus changes
    ws.hotkey("f")
    ws.close()
    r = gazewoz("batch", "analyze", *coded, "--out", tmp_path / "local")
    assert _summary(r.stdout) == {"p0.mcap": "done", "p1.mcap": "skipped"}, r.stdout
