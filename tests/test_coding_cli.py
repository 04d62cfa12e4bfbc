"""``gazewoz code`` without a browser: interchange round trips through the CLI, agreement as JSON
and tables, and one clear line with exit code 2 for every bad input (nothing written)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from coding.workstation import Workstation
from pipelines.codes import load_scheme
from pipelines.session.sidecar import find_sidecars, load_codes, sidecar_path
from woz.cli import main

from .coding_helpers import coding_session

SCHEME = load_scheme()


def _code(session: Path, coder: str, plan: list[tuple[str, int]]) -> None:
    ws = Workstation(session, coder, SCHEME)
    for key, n in plan:
        ws.hotkey(key)
        ws.step(n)
    ws.close()


@pytest.fixture
def coded(tmp_path: Path) -> Path:
    s = coding_session(tmp_path / "p03.mcap")
    _code(s, "ann", [("s", 30), ("a", 30), ("s", 29)])
    _code(s, "bob", [("s", 40), ("a", 20), ("d", 29)])  # differs on frames 30-39 and 60-89
    _code(s, "cy", [("s", 30), ("a", 30), ("d", 29)])
    return s


def test_agreement_json_and_tables(coded: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["code", "agreement", str(coded), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    rows = {(tuple(r["coders"]), r["group"], r["scope"]): r for r in report["pairwise"]}
    ab = rows[(("ann", "bob"), "gaze", "all")]
    assert ab["n_frames"] == 90 and ab["percent_agreement"] == pytest.approx(100 * 50 / 90)
    # ann: 30 robot, 30 left, 30 robot; bob: 40 robot, 20 left, 30 right (hand-computed kappa)
    po, pe = 50 / 90, (60 * 40 + 30 * 20 + 0 * 30) / 90**2
    assert ab["kappa"] == pytest.approx((po - pe) / (1 - pe))
    assert rows[(("ann", "cy"), "gaze", "stage=stage1")]["percent_agreement"] == 100.0
    assert rows[(("bob", "cy"), "looking", "all")]["percent_agreement"] == pytest.approx(100 * 80 / 90)
    assert {m["group"] for m in report["multi"]} >= {"gaze", "looking"}
    assert main(["code", "agreement", str(coded)]) == 0
    assert "Fleiss" in capsys.readouterr().out


def test_export_import_round_trips(coded: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    before = {c: load_codes(p) for c, p in find_sidecars(coded).items()}
    for fmt in ("csv", "eaf"):
        out = tmp_path / f"codes.{fmt}"
        assert main(["code", "export", str(coded), "--format", fmt, "--out", str(out), "--consensus"]) == 0
        copy = coding_session(tmp_path / f"copy-{fmt}.mcap")
        assert main(["code", f"import-{fmt}", str(copy), str(out)]) == 0
        assert "consensus: skipped" in capsys.readouterr().out
        after = {c: load_codes(p) for c, p in find_sidecars(copy).items()}
        assert set(after) == set(before)
        for c in before:
            for g in ("gaze", "point", "pickup"):
                assert np.array_equal(after[c].tracks[g].code, before[c].tracks[g].code), (fmt, c, g)
    out = tmp_path / "boris.csv"
    assert main(["code", "export", str(coded), "--format", "boris", "--out", str(out), "--coder", "ann"]) == 0
    lines = out.read_text().splitlines()
    assert lines[0].startswith("Observation id,") and sum(",START," in x for x in lines) == 3  # robot, left, robot


def test_bad_input_one_line_exit_2(coded: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    lonely = coding_session(tmp_path / "lonely.mcap")
    _code(lonely, "ann", [("s", 5)])
    csv = tmp_path / "codes.csv"
    main(["code", "export", str(coded), "--format", "csv", "--out", str(csv)])
    capsys.readouterr()
    bad = tmp_path / "bad.csv"
    bad.write_text("t_ns,frame,coder,group,code,source\n1,0,ann,gaze,robot,manual\n")
    other = coding_session(tmp_path / "other.mcap", n_frames=60)
    cases = [
        (["code", "agreement", str(tmp_path / "nope.mcap")], "no such file"),
        (["code", "agreement", str(lonely)], "at least two coders"),
        (["code", "export", str(coded), "--format", "csv", "--out", str(tmp_path / "x.csv"), "--coder", "zed"], "zed"),
        (["code", "import-csv", str(coded), str(csv)], "exists; --replace"),
        (["code", "import-csv", str(other), str(bad)], "bad.csv"),
        (["code", "open", str(coded), "--coder", "consensus"], "reserved"),
        (["code", "open", str(coded), "--coder", "a b"], "coder name"),
        (["code", "open", str(coded), "--coder", "ann", "--scheme", str(tmp_path / "none.toml")], "none.toml"),
    ]
    for argv, message in cases:
        before = sorted(p.name for p in tmp_path.iterdir())
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and message in err and "Traceback" not in err, (argv, err)
        assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written
    assert load_codes(sidecar_path(coded, "ann")).names("gaze")[0] == "robot"  # nothing lost
