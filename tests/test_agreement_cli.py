"""``gazewoz code agreement --tolerance``, ``disagreements`` and ``adjudicate`` on a coded session."""

from __future__ import annotations

import csv
import hashlib
import io
import json
from pathlib import Path

import numpy as np
import pytest

from coding.agreement_cmd import consensus_path
from coding.workstation import Workstation
from gazewoz import main
from pipelines.annotation.codes import CoderCodes, Track, load_scheme
from pipelines.session import Session
from pipelines.session.sidecar import find_sidecars, load_codes, save_codes, sidecar_path
from pipelines.session.timeline import open_timeline

from .cli import assert_refused, gazewoz
from .coding_helpers import coding_session

SCHEME = load_scheme()
ROBOT, LEFT, RIGHT = (SCHEME.group("gaze").index(c) for c in ("robot", "left_object", "right_object"))


def _code(session: Path, coder: str, plan: list[tuple[str, int]], window: bool | None = None) -> None:
    ws = Workstation(session, coder, SCHEME)
    for key, n in plan:
        ws.hotkey(key)
        ws.step(n)
    if window is not None:
        ws.decide_window(ws.timeline.ja_cues[0], looking=window)
    ws.close()


def _recode(session: Path, coder: str, code: int) -> None:
    with Session.open(session) as s:
        ref = open_timeline(s).ref
    path = sidecar_path(session, coder)
    old = load_codes(path)
    gaze = Track(np.full(old.n_frames, code, np.int16), np.zeros(old.n_frames, np.int8))
    save_codes(path, CoderCodes(coder, old.scheme, old.n_frames, {**old.tracks, "gaze": gaze}), ref)


@pytest.fixture
def coded(tmp_path: Path) -> Path:
    s = coding_session(tmp_path / "p03.mcap")
    _code(s, "ann", [("s", 30), ("a", 30), ("s", 29)], window=True)
    _code(s, "bob", [("s", 40), ("a", 20), ("d", 29)], window=False)  # boundary 10 frames late; 60-89 differ
    return s


def _gaze(report: dict, coders: tuple[str, str] = ("ann", "bob"), group: str = "gaze") -> dict:
    rows = [r for r in report["pairwise"] if r["group"] == group and r["scope"] == "all"]
    return next(r for r in rows if r["coders"] == list(coders))


def test_agreement_with_a_boundary_tolerance_and_the_windows(coded: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["code", "agreement", str(coded), "--json"]) == 0
    exact = json.loads(capsys.readouterr().out)
    assert main(["code", "agreement", str(coded), "--json", "--tolerance", "0"]) == 0
    assert json.loads(capsys.readouterr().out) == exact
    assert exact["tolerance_frames"] == 0 and _gaze(exact)["percent_agreement"] == pytest.approx(100 * 50 / 90)
    # 30-39: ann's boundary 10 frames earlier (N = 9 leaves its two ends, 30 and 39); 60-89 never
    for n, agreed in ((9, 58), (10, 60), (30, 60)):
        assert main(["code", "agreement", str(coded), "--json", "--tolerance", str(n)]) == 0
        loose = json.loads(capsys.readouterr().out)
        assert loose["tolerance_frames"] == n
        assert _gaze(loose)["percent_agreement"] == pytest.approx(100 * agreed / 90), n
        assert _gaze(loose)["n_frames"] == 90
    window = _gaze(exact, group="ja_window")
    assert window["n_frames"] == 1 and window["percent_agreement"] == 0.0 and window["confusion"] == [[0, 0], [1, 0]]
    assert main(["code", "agreement", str(coded), "--tolerance", "10"]) == 0
    md = capsys.readouterr().out
    assert "Boundary tolerance ±10 frames" in md and "## ja_window" in md and "| cues |" in md


def test_disagreements_listed_and_written(coded: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "episodes.csv"
    assert main(["code", "disagreements", str(coded), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "p03.mcap: 2 disagreement episodes, 40 frames (tolerance ±0 frames)" in text
    assert "frames 30-39" in text and "ann left_object | bob robot" in text
    rows = list(csv.DictReader(io.StringIO(out.read_text())))
    assert [(r["group"], r["first_frame"], r["last_frame"], r["code.ann"], r["code.bob"]) for r in rows] == [
        ("gaze", "30", "39", "left_object", "robot"),
        ("gaze", "60", "89", "robot", "right_object"),
    ]
    assert all(r["session"] == "p03.mcap" and r["chosen"] == "" for r in rows)
    assert main(["code", "disagreements", str(coded), "--group", "gaze", "--tolerance", "10"]) == 0
    text = capsys.readouterr().out
    assert "1 disagreement episodes, 30 frames (tolerance ±10 frames)" in text and "frames 60-89" in text
    assert main(["code", "disagreements", str(coded), "--group", "point"]) == 0
    assert "0 disagreement episodes" in capsys.readouterr().out


def test_adjudicate_take_and_episodes(coded: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    digest = hashlib.sha256(coded.read_bytes()).hexdigest()
    table = tmp_path / "episodes.csv"
    assert main(["code", "disagreements", str(coded), "--out", str(table)]) == 0
    rows = list(csv.DictReader(io.StringIO(table.read_text())))
    rows[0]["chosen"] = "ann"  # 30-39: ann's left_object; 60-89 left open
    with table.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    capsys.readouterr()
    assert main(["code", "adjudicate", str(coded), "--by", "eve", "--episodes", str(table)]) == 0
    assert "1 episodes decided by eve, 0 kept from before; 1 still open (30 frames)" in capsys.readouterr().out
    path = consensus_path(coded)
    assert path.name == "p03.codes.consensus.json" and "consensus" not in find_sidecars(coded)
    cons = load_codes(path)
    assert cons.coder == "consensus"
    gaze = cons.tracks["gaze"].code
    assert (gaze[:30] == ROBOT).all() and (gaze[30:60] == LEFT).all() and (gaze[60:] == -1).all()
    assert cons.windows == ()  # ann and bob decided the cue's window differently

    assert main(["code", "adjudicate", str(coded), "--by", "flo", "--take", "bob"]) == 0
    assert "1 episodes decided by flo, 1 kept from before; 0 still open (0 frames)" in capsys.readouterr().out
    doc = json.loads(path.read_text())
    decisions = doc["adjudication"]["decisions"]
    assert [(d["decided_by"], d["coder"], d["code"], d["first_frame"]) for d in decisions] == [
        ("eve", "ann", "left_object", 30),
        ("flo", "bob", "right_object", 60),
    ]
    assert decisions[0]["from_coders"] == ["ann", "bob"]
    assert decisions[0]["codes"] == {"ann": "left_object", "bob": "robot"}
    assert doc["adjudication"]["open_episodes"] == 0
    assert (load_codes(path).tracks["gaze"].code[60:] == RIGHT).all()
    # the consensus is not a coder: agreement still counts two
    assert main(["code", "agreement", str(coded), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["coders"] == ["ann", "bob"]

    _recode(coded, "bob", RIGHT)  # bob: right_object everywhere; only the decision on 60-89 still holds
    assert main(["code", "adjudicate", str(coded), "--by", "eve", "--take", "ann"]) == 0
    out = capsys.readouterr().out
    assert "1 earlier decisions dropped" in out and "2 episodes decided by eve, 1 kept from before" in out
    gaze = load_codes(path).tracks["gaze"].code
    assert (gaze[:30] == ROBOT).all() and (gaze[30:60] == LEFT).all() and (gaze[60:] == RIGHT).all()
    assert hashlib.sha256(coded.read_bytes()).hexdigest() == digest  # the recording is never written


def test_adjudicate_as_a_user_runs_it(coded: Path) -> None:
    r = gazewoz("code", "adjudicate", coded, "--by", "eve", "--take", "ann")
    assert r.returncode == 0, r.stderr
    assert "2 episodes decided by eve" in r.stdout
    gaze = load_codes(consensus_path(coded)).tracks["gaze"].code
    assert np.array_equal(gaze, load_codes(coded.with_name("p03.codes.ann.json")).tracks["gaze"].code)


def test_bad_input_one_line_exit_2(coded: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    lonely = coding_session(tmp_path / "lonely.mcap")
    _code(lonely, "ann", [("s", 5)])
    table = tmp_path / "episodes.csv"
    assert main(["code", "disagreements", str(coded), "--out", str(table)]) == 0
    bad_choice = tmp_path / "bad_choice.csv"
    bad_choice.write_text(table.read_text().replace(",\n", ",zed\n", 1))
    stale = tmp_path / "stale.csv"
    stale.write_text(table.read_text().replace(",30,39,", ",29,39,").replace(",\n", ",ann\n", 1))
    capsys.readouterr()
    s = str(coded)
    cases = [
        (["code", "agreement", s, "--tolerance", "-1"], "--tolerance must be 0 or more"),
        (["code", "disagreements", s, "--tolerance", "-2"], "--tolerance must be 0 or more"),
        (["code", "disagreements", str(lonely)], "at least two coders"),
        (["code", "disagreements", s, "--group", "gender"], "once per session"),
        (["code", "disagreements", s, "--group", "nope"], "no code group 'nope'"),
        (["code", "disagreements", s, s], "given twice"),
        (["code", "adjudicate", str(lonely), "--by", "eve", "--take", "ann"], "at least two coders"),
        (["code", "adjudicate", s, "--by", "eve", "--take", "zed"], "no codes of coder 'zed'"),
        (["code", "adjudicate", s, "--by", "a b", "--take", "ann"], "--by: coder name"),
        (["code", "adjudicate", s, "--by", "eve", "--episodes", str(tmp_path / "none.csv")], "no such file"),
        (["code", "adjudicate", s, "--by", "eve", "--episodes", str(bad_choice)], "'zed' is neither a coder"),
        (["code", "adjudicate", s, "--by", "eve", "--episodes", str(stale)], "not one disagreement episode"),
    ]
    assert_refused(main, cases, tmp_path, capsys)
