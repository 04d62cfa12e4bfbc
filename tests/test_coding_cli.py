"""``gazewoz code`` without a browser: interchange round trips through the CLI, agreement as JSON
and tables, and one clear line with exit code 2 for every bad input (nothing written)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from coding.workstation import Workstation
from gazewoz import main
from pipelines.annotation.codes import load_scheme
from pipelines.session.sidecar import find_sidecars, load_codes, sidecar_path

from .cli import assert_refused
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
        for p in find_sidecars(coded).values():
            p.unlink()
        assert main(["code", f"import-{fmt}", str(coded), str(out)]) == 0
        assert "consensus: skipped" in capsys.readouterr().out
        after = {c: load_codes(p) for c, p in find_sidecars(coded).items()}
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
    assert_refused(main, cases, tmp_path, capsys)
    assert load_codes(sidecar_path(coded, "ann")).names("gaze")[0] == "robot"  # nothing lost


def test_codes_never_cross_sessions(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Simulated sessions can share their first frame's time and their frame count: only the session's
    own id tells p03's codes from p04's, in sidecars, in every export, and in what is pooled."""
    import shutil

    p03, p04 = coding_session(tmp_path / "p03.mcap"), coding_session(tmp_path / "p04.mcap")
    _code(p03, "c1", [("s", 89)])
    _code(p04, "c2", [("a", 89)])
    from pipelines.session import Session

    with Session.open(p03) as a, Session.open(p04) as b:
        assert a.session_id != b.session_id and len(a.session_id) == 32
    assert json.loads(sidecar_path(p04, "c2").read_text())["session"]["session_id"] == Session.open(p04).session_id
    cases = []
    for fmt in ("csv", "eaf"):  # p04's exports, imported into p03
        out = tmp_path / f"p04_c2.{fmt}"
        assert main(["code", "export", str(p04), "--format", fmt, "--out", str(out)]) == 0
        cases.append((["code", f"import-{fmt}", str(p03), str(out)], "made for another session"))
    boris = tmp_path / "p04.boris.csv"
    assert main(["code", "export", str(p04), "--format", "boris", "--out", str(boris)]) == 0
    assert Session.open(p04).session_id in boris.read_text()
    capsys.readouterr()
    renamed = sidecar_path(p03, "x")  # p04's sidecar under p03's name
    shutil.copy(sidecar_path(p04, "c2"), renamed)
    copy = tmp_path / "p03-copy.mcap"
    shutil.copy(p03, copy)
    cases += [
        (["code", "export", str(p03), "--format", "csv", "--out", str(tmp_path / "x.csv")], "made for another session"),
        (["code", "open", str(p03), "--coder", "x", "--rerun", "none", "--seconds", "0"], "made for another session"),
        (["code", "agreement", str(p03), str(p03)], "given twice"),
        (["code", "agreement", str(p03), str(copy)], "same session as"),
        (["analyze", str(p03), str(copy), "--out", str(tmp_path / "an")], "same session as"),
    ]
    for argv, message in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and message in err and "Traceback" not in err, (argv, err)
    renamed.unlink()
    assert not (tmp_path / "an").exists()
    assert set(find_sidecars(p03)) == {"c1"} and load_codes(sidecar_path(p03, "c1")).names("gaze")[0] == "robot"


def test_sessions_and_sidecars_from_before_session_ids(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A file recorded before sessions had ids is named by its content (stable; another file's differs);
    a sidecar that named it the old way (participant@start) still opens and is upgraded on its next
    save, and one that names another session is refused."""
    import types

    import pipelines.session.writer as writer
    from pipelines.session import Session, SessionError

    monkeypatch.setattr(writer.uuid, "uuid4", lambda: types.SimpleNamespace(hex=""))  # as written before ids
    old03 = coding_session(tmp_path / "p03.mcap")
    old04 = coding_session(tmp_path / "p04.mcap", condition="NJA")
    monkeypatch.undo()
    with Session.open(old03) as a, Session.open(old04) as b, Session.open(old03) as again:
        assert a.metadata.session_id == "" and a.session_id.startswith("sha256:")
        assert a.session_id == again.session_id != b.session_id
        legacy, new_id = a.legacy_session_id, a.session_id
    _code(old03, "c1", [("s", 10)])
    path = sidecar_path(old03, "c1")
    doc = json.loads(path.read_text())
    assert doc["session"]["session_id"] == new_id
    for sid, ok in ((legacy, True), ("P04@1", False)):
        doc["session"]["session_id"] = sid
        path.write_text(json.dumps(doc))
        if not ok:
            with pytest.raises(SessionError, match="made for another session"):
                Workstation(old03, "c1", SCHEME)
            continue
        ws = Workstation(old03, "c1", SCHEME)
        assert ws.snapshot().names("gaze")[0] == "robot"
        ws.hotkey("a")
        ws.close()
        assert json.loads(path.read_text())["session"]["session_id"] == new_id


def test_agreement_counts_the_estimator_as_one_more_coder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from pipelines.read.prefill import compute_prefill
    from pipelines.session import Session
    from pipelines.session.timeline import open_timeline
    from pipelines.sim.layout import session_layout

    s = tmp_path / "drinks.mcap"
    assert main(["sim", "record", "ja-drinks", "--seconds", "3", "--seed", "2", "--out", str(s)]) == 0
    with Session.open(s) as ss:
        tl = open_timeline(ss)
        pre = compute_prefill(ss, tl, SCHEME, session_layout(ss)[0])
    _code(s, "ann", [("s", tl.n_frames - 1)])  # ann: the robot, every frame
    capsys.readouterr()
    assert main(["code", "agreement", str(s)]) == 2  # one coder alone has nobody to agree with
    assert main(["code", "agreement", str(s), "--estimator", "--json"]) == 0
    rows = {(tuple(r["coders"]), r["group"], r["scope"]): r for r in json.loads(capsys.readouterr().out)["pairwise"]}
    row = rows[(("ann", "estimator"), pre.group, "all")]
    # the estimator's codes are the prefill's proposals, on the frames it has an estimate for
    proposed = pre.code != -1
    robot = SCHEME.group(pre.group).names.index("robot")
    assert 0 < proposed.sum() and row["n_frames"] == int(proposed.sum())
    assert row["percent_agreement"] == pytest.approx(100 * float(np.mean(pre.code[proposed] == robot)))
    assert (("ann", "estimator"), "looking", "all") in rows
    (tmp_path / "junk.joblib").write_bytes(b"junk")
    assert main(["code", "agreement", str(s), "--estimator", str(tmp_path / "junk.joblib")]) == 2
    assert "not a gazewoz model" in capsys.readouterr().err
    _code(s, "estimator", [("s", 1)])
    assert main(["code", "agreement", str(s), "--estimator"]) == 2
    assert "the name the estimator's codes go by" in capsys.readouterr().err
