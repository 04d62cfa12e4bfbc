"""`gazewoz hye adapt` and `hye collect --labels codes` on coded simulated sessions, end to end."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from .cli import gazewoz
from .conftest import ROOT


@pytest.fixture(scope="module")
def coded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 14 s box-choice session (looks at the robot and at both boxes) coded by two simulated coders."""
    s = tmp_path_factory.mktemp("adapt") / "box.mcap"
    r = gazewoz("sim", "record", "box-choice", "--seconds", "14", "--seed", "3", "--out", str(s))
    assert r.returncode == 0, r.stderr
    for coder, seed in (("ann", "1"), ("bob", "2")):
        r = gazewoz("sim", "code", str(s), "--coder", coder, "--seed", seed)
        assert r.returncode == 0, r.stderr
    return s


def _estimates(path: Path) -> dict[str, list[str]]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return {k: [r[k] for r in rows] for k in rows[0]}


def test_an_adapted_model_serves_estimate_evaluate_and_the_prefill_and_its_card_says_what_it_learnt(
    coded: Path, tmp_path: Path
) -> None:
    from pipelines.annotation.codes import load_scheme
    from pipelines.read.adapt import AdaptedFusion
    from pipelines.read.model import load_models
    from pipelines.read.prefill import compute_prefill
    from pipelines.session import Session
    from pipelines.session.timeline import open_timeline
    from pipelines.sim.layout import session_layout

    model = tmp_path / "lab.joblib"
    r = gazewoz("hye", "adapt", str(coded), "--theta", "--out", str(model))
    assert r.returncode == 0, r.stderr
    card = json.loads(model.with_suffix(".json").read_text())
    a = card["adapted"]
    assert a["sessions"] == [str(coded)] and a["coders"] == ["ann+bob"] and card["format"] == 2
    f = a["frames"]
    assert f["robot"] > 100 and f["object"] > 30 and f["object_not_placed"] == 0
    labelled = f["robot"] + f["object"] + f["other"]
    assert labelled == f["coded"] - f["no_estimate"] and f"{labelled} labelled frames" in r.stdout
    assert a["yaw_adapted"] is False and "θ labels" in a["yaw_not_adapted_because"]  # 14 s is too little
    fusion, _fine, status = load_models(model)
    assert isinstance(fusion, AdaptedFusion) and status == "head-yaw model lab.joblib"

    shipped, adapted = tmp_path / "shipped.csv", tmp_path / "adapted.csv"
    assert gazewoz("hye", "estimate", str(coded), "--out", str(shipped)).returncode == 0
    r = gazewoz("hye", "estimate", str(coded), "--model", str(model), "--out", str(adapted))
    assert r.returncode == 0, r.stderr
    e0, e1 = _estimates(shipped), _estimates(adapted)
    assert e0["yaw_deg"] == e1["yaw_deg"]  # θ left as it was; P(Looking) recalibrated
    p0 = np.array([float(x) for x in e0["p_looking"] if x])
    p1 = np.array([float(x) for x in e1["p_looking"] if x])
    assert len(p0) == len(p1) > 100 and np.mean(np.abs(p0 - p1)) > 0.01

    from pipelines.session.metadata import SceneLayout
    from woz.perception import ReadPipeline

    console = ReadPipeline(SceneLayout(), model)  # what `gazewoz woz --model` reads with
    assert isinstance(console._loop.models.fusion, AdaptedFusion) and console.status == "head-yaw model lab.joblib"
    r = gazewoz("woz", "--model", str(tmp_path / "missing.joblib"))
    assert r.returncode == 2 and "no such model file" in r.stderr

    r = gazewoz("hye", "evaluate", "--codes", str(coded), "--model", str(model), "--out-dir", str(tmp_path / "ev"))
    assert r.returncode == 0, r.stderr
    assert "L/!L agreement" in r.stdout
    with Session.open(coded) as s:
        tl = open_timeline(s)
        pre = compute_prefill(s, tl, load_scheme(), session_layout(s)[0], model)
    assert (pre.code >= 0).sum() > 100


def test_a_dataset_of_collect_labels_codes_adapts_as_its_sessions_do(coded: Path, tmp_path: Path) -> None:
    from pipelines.read.model import load

    data = tmp_path / "codes.npz"
    r = gazewoz("hye", "collect", str(coded), "--labels", "codes", "--coder", "ann", "--out", str(data))
    assert r.returncode == 0, r.stderr
    assert "labelled frames" in r.stdout
    for name, src in (("from_npz", data), ("from_session", coded)):
        r = gazewoz("hye", "adapt", str(src), "--coder", "ann", "--out", str(tmp_path / f"{name}.joblib"))
        assert r.returncode == 0, r.stderr
    a, _, card_a = load(tmp_path / "from_npz.joblib")
    b, _, _ = load(tmp_path / "from_session.joblib")
    assert card_a["adapted"]["coders"] == ["ann"] and card_a["adapted"]["frames"]["dropped_disagreement"] == 0
    assert card_a["adapted"]["yaw_not_adapted_because"] == "not asked for (--theta)"
    np.testing.assert_allclose(a.looking.logistic_.coef_, b.looking.logistic_.coef_)
    np.testing.assert_allclose(a.looking.scaler_.mean_, b.looking.scaler_.mean_)


def _write_codes(session: Path, coder: str, scheme: dict, code_of_frame) -> None:
    from pipelines.annotation.codes import CoderCodes, Track, parse_scheme
    from pipelines.session import Session
    from pipelines.session.sidecar import save_codes, sidecar_path
    from pipelines.session.timeline import open_timeline

    sc = parse_scheme(scheme, "test")
    with Session.open(session) as s:
        tl = open_timeline(s)
    g = sc.frame_groups[0]
    code = np.array([code_of_frame(i) for i in range(tl.n_frames)], np.int16)
    empty = CoderCodes.empty(coder, sc, tl.n_frames)
    track = Track(code, np.zeros(tl.n_frames, np.int8))
    save_codes(
        sidecar_path(session, coder), CoderCodes(coder, sc, tl.n_frames, {**empty.tracks, g.name: track}), tl.ref
    )


def _scheme(*codes: tuple[str, bool | None]) -> dict:
    return {
        "name": "lab",
        "groups": [
            {
                "name": "gaze",
                "label": "Gaze",
                "codes": [
                    {"name": n, "label": n, "hotkey": "abcdefgh"[i], **({} if lk is None else {"looking": lk})}
                    for i, (n, lk) in enumerate(codes)
                ],
            }
        ],
    }


def test_bad_input_gets_one_line_and_exit_2_or_a_warning_for_the_part_it_skips(coded: Path, tmp_path: Path) -> None:
    uncoded = tmp_path / "uncoded.mcap"
    shutil.copy(coded, uncoded)

    def fails(*args: str) -> str:
        r = gazewoz("hye", *args)
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, (r.returncode, r.stderr)
        return r.stderr

    out = str(tmp_path / "m.joblib")
    assert "nobody has coded it yet" in fails("adapt", str(uncoded), "--out", out)
    assert "no codes of coder 'cy'" in fails("adapt", str(coded), "--coder", "cy", "--out", out)
    assert "no such file" in fails("adapt", str(tmp_path / "nope.mcap"), "--out", out)
    assert "neither a coded session" in fails("adapt", str(ROOT / "README.md"), "--out", out)
    assert "must be above 0" in fails("adapt", str(coded), "--C", "-1", "--out", out)
    assert "give them (not --simulate)" in fails(
        "collect", "--labels", "codes", "--simulate", "box-choice", "--out", out
    )
    assert "need --labels codes" in fails("collect", str(coded), "--coder", "ann", "--out", out)

    # Looking codes only: nothing says where Looking ends
    _write_codes(uncoded, "cy", _scheme(("robot", True), ("other", False)), lambda i: 0)
    assert "cannot recalibrate Looking" in fails("adapt", str(uncoded), "--out", out)
    # a scheme that does not say which codes mean Looking
    _write_codes(uncoded, "cy", _scheme(("here", None), ("there", None)), lambda i: i % 2)
    assert "no group that says which codes mean Looking" in fails("adapt", str(uncoded), "--out", out)
    # an object the scene does not place: learnt as Not Looking, with a warning that says so
    _write_codes(uncoded, "cy", _scheme(("robot", True), ("door_object", False)), lambda i: int(i % 60 < 20))
    r = gazewoz("hye", "adapt", str(uncoded), "--out", out)
    assert r.returncode == 0, r.stderr
    assert "object codes whose object the scene does not place" in r.stderr
    card = json.loads(Path(out).with_suffix(".json").read_text())
    assert card["adapted"]["frames"]["object"] == 0 and card["adapted"]["frames"]["object_not_placed"] > 0


def test_a_theta_corrected_model_keeps_the_real_bags_and_the_biwi_head_as_the_shipped_one_reads_them(
    coded: Path, shared_data: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import pipelines.read.adapt as adapt_module
    from pipelines.messages import CameraIntrinsics, DepthFrame
    from pipelines.read.labels import coded_session
    from pipelines.read.model import load
    from pipelines.read.perception import read
    from pipelines.read.pipeline import Models
    from pipelines.session import Session
    from pipelines.session.ros_import import import_recording
    from pipelines.sim.layout import session_layout

    from .test_read import BAGS
    from .test_real_data import read_biwi_depth

    base, fine, _card = load()
    data = coded_session(coded, Models(fusion=base, fine=fine), None, lambda s: session_layout(s)[0])
    monkeypatch.setattr(adapt_module, "MIN_YAW_LABELS", 30)  # 14 s gives too few θ labels for the default
    adapted, record = adapt_module.adapt(base, data, yaw=True)
    assert record["yaw_adapted"] is True and adapted.yaw is not None

    def theta_deg(frames: list, fusion: object) -> np.ndarray:
        out = [r.participant.yaw_rad for r in read(frames, Models(fusion=fusion, fine=fine))]  # type: ignore[arg-type]
        return np.degrees([y for y in out if y is not None])

    for name in BAGS:
        with Session.open(import_recording(shared_data / "ros1-person-2m" / name, tmp_path / f"{name}.mcap").out) as s:
            frames = list(s.depth_with_pose())
        before, after = theta_deg(frames, base), theta_deg(frames, adapted)
        assert len(before) == len(after) > 0 and np.all(np.isfinite(after))
        assert abs(after.mean() - before.mean()) < 10, (name, before.mean(), after.mean())
        if abs(before.mean()) > 5:
            assert np.sign(after.mean()) == np.sign(before.mean()), name
    depth = read_biwi_depth(shared_data / "biwi-frame" / "frame_00100_depth.bin")
    frame = DepthFrame(0, depth, CameraIntrinsics(640, 480, 575.816, 575.816, 320.0, 240.0))
    before, after = theta_deg([(frame, None)], base), theta_deg([(frame, None)], adapted)
    assert before[0] < -5 and after[0] < -5 and abs(after[0] - before[0]) < 10  # the head is turned θ = -16.6°
