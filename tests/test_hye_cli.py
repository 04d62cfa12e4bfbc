"""gazewoz hye collect / train / estimate, end to end through the command line."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import joblib
import numpy as np
import pytest

from .cli import gazewoz
from .synthetic import make_session

COLUMNS = (
    "t_ns,frame,person,x_m,y_m,yaw_deg,yaw_std_deg,looking,p_looking,target,fine_deg,fpye_deg,fpye_prime_deg,"
    "head_status"
).split(",")


def _collect(out: Path, seed: str, *fine: str) -> None:
    r = gazewoz(
        "hye", "collect", "--simulate", "hye-training", "--seconds", "16", "--seeds", seed, "--population", "train",
        *fine, "--out", str(out),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr


@pytest.fixture(scope="module")
def model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The shipped model's recipe in small: patches -> fine forest -> 25-D features -> fusion."""
    d = tmp_path_factory.mktemp("hye")
    _collect(d / "patches.npz", "1", "--no-fine")
    r = gazewoz("hye", "train-fine", str(d / "patches.npz"), "--out", str(d / "fine.joblib"), "--trees", "4")
    assert r.returncode == 0, r.stderr
    _collect(d / "ds.npz", "2", "--fine", str(d / "fine.joblib"))
    r = gazewoz("hye", "train", str(d / "ds.npz"), "--out", str(d / "m.joblib"), "--max-samples", "200")
    assert r.returncode == 0, r.stderr
    return d / "m.joblib"


def test_model_card_describes_the_model(model: Path) -> None:
    card = json.loads(model.with_suffix(".json").read_text())
    assert card["features"][:5] == ["fine_rad", "fpye_rad", "fpye_prime_rad", "x_m", "y_m"]
    assert len(card["features"]) == 25 and card["fine_features"]
    assert card["training_identities"] and all(0 <= i < 40 for i in card["training_identities"])  # train split
    assert {"numpy", "scikit-learn", "scipy", "python"} <= set(card["versions"])
    assert "RBF" in card["kernel_24d"] and "WhiteKernel" in card["kernel_24d"]
    assert "RBF" in card["kernel_24d_near"] and card["hyperparameters"]["near_yaw_deg"] == 30.0  # the twins
    assert 0 < card["fine_fraction"] < 1 and card["fine_var_deg2"] > 0
    fine_card = json.loads((model.parent / "fine.json").read_text())
    assert fine_card["kind"] == "FineForest" and 0 < fine_card["head_patch_fraction"] < 1


def test_train_defaults_are_the_estimators() -> None:
    # the CLI spells HyeFusion's defaults out (it must not import scikit-learn just to print --help)
    from gazewoz import build_parser
    from pipelines.read.s5_fusion import HyeFusion

    args = build_parser().parse_args(["hye", "train", "ds.npz", "--out", "m.joblib"])
    ours = HyeFusion().get_params()
    assert args.method == ours["method"] and args.max_samples == ours["max_samples"]
    assert args.near_yaw_deg == ours["near_yaw_deg"] and args.gate_deg == ours["gate_deg"]
    assert args.signature_weight == ours["signature_weight"] and args.no_mirror is not ours["mirror"]


def test_train_refuses_a_forest_other_than_the_datasets(model: Path, tmp_path: Path) -> None:
    # a forest on the patches of two datasets collected with different forests (patches don't depend on it)
    other = tmp_path / "other.joblib"
    parts = [model.parent / "patches.npz", model.parent / "ds.npz"]
    r = gazewoz("hye", "train-fine", *map(str, parts), "--out", str(other), "--trees", "2")
    assert r.returncode == 0, r.stderr
    n_patches = sum(len(np.load(p)["patch_Y"]) for p in parts)
    assert json.loads(other.with_suffix(".json").read_text())["training_patches"] == n_patches
    r = gazewoz("hye", "train", str(model.parent / "ds.npz"), "--fine", str(other), "--out", str(tmp_path / "m.joblib"))
    assert r.returncode == 2 and "not the fine forest" in r.stderr and len(r.stderr.splitlines()) == 1


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        r = csv.DictReader(f)
        assert r.fieldnames == COLUMNS
        return list(r)


def test_estimate_a_simulated_session(model: Path, tmp_path: Path) -> None:
    s = tmp_path / "walk.mcap"
    assert gazewoz("sim", "record", "hye-eval-walk", "--seconds", "4", "--seed", "2", "--out", str(s)).returncode == 0
    (tmp_path / "lm.json").write_text(json.dumps({"robot": [0, 0, 0]}))
    r = gazewoz(
        "hye",
        "estimate",
        str(s),
        "--out",
        str(tmp_path / "e.csv"),
        "--model",
        str(model),
        "--camera",
        "sensor2",
        "--landmarks",
        str(tmp_path / "lm.json"),
    )
    assert r.returncode == 0, r.stderr
    rows = _rows(tmp_path / "e.csv")
    assert len(rows) > 30
    decided = [row for row in rows if not row["head_status"]]  # the others: a head the camera cuts
    assert len(decided) > 30
    for row in rows:
        assert row["fine_deg"] == "" or -180 <= float(row["fine_deg"]) <= 180
        assert float(row["fpye_prime_deg"]) == pytest.approx(-float(row["fpye_deg"]), abs=0.02)
        if row["head_status"]:
            assert row["looking"] == row["p_looking"] == row["yaw_deg"] == row["target"] == ""
            continue
        assert row["looking"] in ("0", "1") and 0.0 <= float(row["p_looking"]) <= 1.0
        assert row["target"] in ("robot", "other")
        assert float(row["yaw_std_deg"]) > 0
    assert 0.3 < sum(float(r["y_m"]) for r in rows) / len(rows) < 0.7  # sensor2 sits 0.5 m to the side


# The participant faces the robot throughout (Looking); for the middle six frames the robot's head is
# turned 28° away and their head is cut by the image's left edge.
HEAD_LEAVES = [(2.0, 0.0, 0)] * 6 + [(2.0, -28.0, 0)] * 6 + [(2.0, 0.0, 0)] * 6


def test_estimate_leaves_looking_empty_where_the_head_leaves_the_image(tmp_path: Path) -> None:
    from .synthetic import person_session

    s = person_session(tmp_path / "s.mcap", HEAD_LEAVES)
    r = gazewoz("hye", "estimate", str(s), "--out", str(tmp_path / "e.csv"))
    assert r.returncode == 0, r.stderr
    rows = _rows(tmp_path / "e.csv")
    assert [int(row["frame"]) for row in rows] == list(range(18))  # one person in every frame
    for row in rows[:6] + rows[12:]:
        assert row["head_status"] == "" and row["looking"] == "1" and float(row["p_looking"]) > 0.8
    for row in rows[6:12]:  # unknown, not Not Looking (the estimator said !L, p 0.00, here before)
        assert row["head_status"] == "head cut by the image's left edge"
        assert row["looking"] == row["p_looking"] == row["yaw_deg"] == row["yaw_std_deg"] == ""
        assert row["fpye_deg"] != ""  # the head was found, and its features are still given


def test_prefill_proposes_nothing_where_the_head_leaves_the_image(tmp_path: Path) -> None:
    from coding.prefill import compute_prefill
    from pipelines.annotation.codes import UNCODED, load_scheme
    from pipelines.session import Session
    from pipelines.session.timeline import open_timeline

    from .synthetic import person_session

    scheme = load_scheme()
    robot = scheme.looking_group.names.index("robot")  # type: ignore[union-attr]
    with Session.open(person_session(tmp_path / "s.mcap", HEAD_LEAVES)) as s:
        pf, people = compute_prefill(s, open_timeline(s), scheme)
    assert list(pf.code) == [robot] * 6 + [UNCODED] * 6 + [robot] * 6
    assert np.isnan(pf.confidence[6:12]).all() and (pf.confidence[:6] > 0.8).all()
    cut = [v for views in people.values() for v in views if v.head_status]  # the page's 3D view says why
    assert len(cut) == 6 and all(v.looking is None and v.p_looking is None for v in cut)


def test_estimate_a_real_ros1_bag_with_the_shipped_model(shared_data: Path, tmp_path: Path) -> None:
    bag = shared_data / "ros1-person-2m" / "2019-05-03-12-42-18.bag"
    r = gazewoz("hye", "estimate", str(bag), "--out", str(tmp_path / "e.csv"))
    assert r.returncode == 0, r.stderr
    rows = _rows(tmp_path / "e.csv")
    man = [row for row in rows if abs(float(row["y_m"])) < 0.4]
    assert len(man) == 1 and 1.6 < float(man[0]["x_m"]) < 2.2 and man[0]["yaw_deg"] != ""


def test_bad_inputs_one_line_exit_2(model: Path, tmp_path: Path) -> None:
    joblib.dump({"format": 0, "model": None}, tmp_path / "old.joblib")
    (tmp_path / "junk.mcap").write_bytes(b"not a session")
    cases = [
        (("hye", "estimate", str(tmp_path / "nope.mcap"), "--out", str(tmp_path / "o.csv")), "no such"),
        (("hye", "estimate", str(tmp_path / "junk.mcap"), "--out", str(tmp_path / "o.csv")), "not an MCAP"),
        (
            (
                "hye",
                "estimate",
                str(make_session(tmp_path / "s.mcap", n_frames=2)),
                "--out",
                str(tmp_path / "o.csv"),
                "--model",
                str(tmp_path / "old.joblib"),
            ),
            "another gazewoz version",
        ),
        (("hye", "train", str(tmp_path / "junk.mcap"), "--out", str(tmp_path / "m.joblib")), "not a gazewoz"),
        (("hye", "collect", "--out", str(tmp_path / "d.npz")), "one of the two"),
    ]
    for args, needle in cases:
        r = gazewoz(*args)
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and needle in r.stderr, r.stderr
    assert not (tmp_path / "o.csv").exists() and not list(tmp_path.glob(".*partial"))


def test_evaluate_writes_tables_and_heatmaps(model: Path, tmp_path: Path) -> None:
    import cv2

    ds = model.parent / "ds.npz"
    r = gazewoz(
        "hye",
        "evaluate",
        "--train",
        str(ds),
        "--eval",
        str(ds),
        "--model",
        str(model),
        "--out-dir",
        str(tmp_path / "ev"),
    )
    assert r.returncode == 0, r.stderr
    assert "were in the model's training set" in r.stdout  # evaluating on training people is flagged
    with open(tmp_path / "ev" / "table51.csv", newline="") as f:
        t51 = list(csv.reader(f))
    assert t51[0] == ["features", "cv_rms_deg"] and len(t51) == 5 and all(float(x[1]) >= 0 for x in t51[1:])
    with open(tmp_path / "ev" / "table52.csv") as f:
        rows = list(csv.DictReader(f))
    methods = {"Fine", "FPYE", "FPYE'", "Bayesian fusion", "GP fusion"}
    assert {r["method"] for r in rows} == methods and {r["band"] for r in rows} == {
        "θ=0",
        "-10..0",
        "0..10",
        "-10..10",
    }
    for name in ("fine", "fpye", "fpye_prime", "bayesian_fusion", "gp_fusion"):
        img = cv2.imread(str(tmp_path / "ev" / f"heatmap_{name}.png"))
        assert img is not None and img.shape[0] > 300
    assert "Table 5.2" in (tmp_path / "ev" / "tables.md").read_text()


def test_debug_logs_the_pipeline_to_rerun(model: Path, tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    s = tmp_path / "walk.mcap"
    assert gazewoz("sim", "record", "hye-eval-walk", "--seconds", "3", "--seed", "1", "--out", str(s)).returncode == 0
    r = gazewoz(
        "hye",
        "debug",
        str(s),
        "--camera",
        "sensor1",
        "--model",
        str(model),
        "--out",
        str(tmp_path / "d.rrd"),
        "--max-frames",
        "60",
    )
    assert r.returncode == 0, r.stderr
    paths = {str(ch.entity_path) for ch in RrdReader(tmp_path / "d.rrd").stream()}
    for p in (
        "/camera/depth",
        "/world/scene",
        "/world/person/1",
        "/world/person/1/head",
        "/world/person/1/pca_plane",
        "/world/person/1/pca_normal",
        "/world/person/1/fused",
        "/world/person/1/truth",
        "/signals/person1/theta",
        "/signals/person1/truth",
    ):
        assert p in paths, (p, sorted(paths))


def _truth_coder(session: Path, coder: str, flip: float, seed: int) -> np.ndarray:
    """A coder who codes the participant's simulated Looking (robot / other), a share ``flip`` of frames
    (anywhere) the other way; their Looking per frame (1, 0, -1) is returned."""
    from pipelines.annotation.codes import CoderCodes, Track, load_scheme
    from pipelines.session import Session
    from pipelines.session.sidecar import save_codes, sidecar_path
    from pipelines.session.timeline import open_timeline
    from pipelines.sim.coders import truth_codes

    scheme = load_scheme()
    g = scheme.looking_group
    with Session.open(session) as s:
        tl = open_timeline(s)
        truth = truth_codes(s, tl, scheme)
    looking = np.where(truth < 0, -1, (truth == g.names.index("robot")).astype(int))
    flipped = np.random.default_rng(seed).random(tl.n_frames) < flip
    looking = np.where((looking >= 0) & flipped, 1 - looking, looking)
    code = np.where(looking < 0, -1, np.where(looking == 1, g.names.index("robot"), g.names.index("other")))
    empty = CoderCodes.empty(coder, scheme, tl.n_frames)
    track = Track(code.astype(np.int16), np.zeros(tl.n_frames, np.int8))
    save_codes(
        sidecar_path(session, coder), CoderCodes(coder, scheme, tl.n_frames, {**empty.tracks, g.name: track}), tl.ref
    )
    return looking


def test_evaluate_against_the_coders(tmp_path: Path) -> None:
    from pipelines.annotation.codes import load_scheme
    from pipelines.read.prefill import compute_prefill
    from pipelines.session import Session
    from pipelines.session.timeline import open_timeline
    from pipelines.sim.layout import session_layout

    s = tmp_path / "box.mcap"
    assert gazewoz("sim", "record", "box-choice", "--seconds", "8", "--seed", "3", "--out", str(s)).returncode == 0
    r = gazewoz("hye", "evaluate", "--codes", str(s), "--out-dir", str(tmp_path / "ev"))
    assert r.returncode == 2 and "nobody has coded it yet" in r.stderr and len(r.stderr.splitlines()) == 1
    ann, bob = _truth_coder(s, "ann", 0.0, 1), _truth_coder(s, "bob", 0.08, 2)
    r = gazewoz("hye", "evaluate", "--codes", str(s), "--out-dir", str(tmp_path / "ev"))
    assert r.returncode == 0, r.stderr
    with open(tmp_path / "ev" / "codes_agreement.csv", newline="") as f:
        rows = {row["session"]: row for row in csv.DictReader(f)}
    assert rows["all"]["n_frames"] == rows["box.mcap"]["n_frames"] and rows["box.mcap"]["coders"] == "ann+bob"
    # against an independent count: the prefill's decisions, on frames where the two coders agree
    with Session.open(s) as ss:
        tl = open_timeline(ss)
        pre = compute_prefill(ss, tl, load_scheme(), session_layout(ss)[0])
    consensus = np.where(ann == bob, ann, -1)
    both = (pre.code >= 0) & (consensus >= 0)
    decided = pre.code == load_scheme().looking_group.names.index("robot")
    row = rows["all"]
    assert int(row["n_frames"]) == int(both.sum()) > 50
    assert float(row["percent"]) == pytest.approx(
        100 * np.mean(decided[both] == consensus[both].astype(bool)), abs=1e-3
    )
    assert 0.5 < float(row["auc"]) <= 1 and float(row["best_kappa"]) >= float(row["kappa"]) - 1e-9
    assert (tmp_path / "ev" / "roc.png").stat().st_size > 1000 and "ROC AUC" in r.stdout
