"""`gazewoz analyze` end to end, and validation: on simulated sessions the analysis recovers what
the simulator planted (its agents' gaze plans, Looking at the cue, choices, lateral shifts)."""

from __future__ import annotations

import csv
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats as sps

from pipelines.analysis.inputs import load_study_session
from pipelines.analysis.measures import GazeRecord, gaze_measures, look_stats
from pipelines.analysis.tables import analyze, gaze_record
from pipelines.annotation.codes import CoderCodes, Track, load_scheme
from pipelines.session import Session
from pipelines.session.sidecar import save_codes, sidecar_path
from pipelines.session.timeline import open_timeline
from pipelines.sim.run import Simulation

from .analysis_helpers import fast_record
from .coding_helpers import coding_session
from .conftest import ROOT

RATE_HZ = 1000.0  # the planted plans are sampled at 1 kHz: continuous time, next to the 30 Hz frames


def _gazewoz(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "gazewoz", *args], cwd=ROOT, capture_output=True, text=True)


def _read(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return list(csv.DictReader(f))


def planted(sim: Simulation, track_id: int, t0: float | None = None, t1: float | None = None) -> GazeRecord:
    """What an agent was planted to look at, sampled at 1 kHz over [t0, t1) (default: its visit),
    with the stages of the scenario's events: the reference the analysis must recover."""
    scn = sim.scenario
    a = next(x for x in scn.agents if x.track_id == track_id)
    t0 = a.enter_s if t0 is None else t0
    t1 = min(a.exit_s, sim.frame / sim.cfg.rate_hz, np.inf if t1 is None else t1)
    t = np.arange(t0, t1, 1 / RATE_HZ)
    code = np.array([scn.targets[a.gaze(x)].category for x in t], dtype=object)
    stages = [(e.t_s, e.value) for e in scn.events if e.kind == "stage"]
    stage = np.array([next((v for s, v in reversed(stages) if s <= x), "") for x in t], dtype=object)
    return GazeRecord(f"agent{track_id}", scn.condition, t - t0, code, stage, None, None)


@pytest.fixture(scope="module")
def sims(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, Simulation]]:
    d = tmp_path_factory.mktemp("analysis")
    specs = {
        "foyer": ("elevator-foyer", 120.0, 3, None, 2),
        "drinks": ("ja-drinks", 52.0, 4, "JAR", None),
        "ja": ("box-choice", 200.0, 5, "JA", None),
        "control": ("box-choice", 120.0, 6, "Control", None),
        "static": ("pi-corridor", 50.0, 7, "Static", 2),
        "dynamic": ("pi-corridor", 50.0, 8, "Dynamic", 2),
        "responsive": ("pi-corridor", 50.0, 9, "Responsive", 2),
    }
    out = {}
    for name, (scenario, seconds, seed, cond, people) in specs.items():
        path = d / f"{name}.mcap"
        out[name] = (path, fast_record(path, scenario, seconds, seed, cond, people, participant_id=name))
    return out


# --------------------------------------------------------------------------------------------
# Validation against what the simulator planted


def test_looks_recover_the_planted_looks(sims: dict[str, tuple[Path, Simulation]]) -> None:
    path, sim = sims["foyer"]
    units = load_study_session(path, "truth").units
    assert len(units) >= 6
    got_n = want_n = 0
    got_len: list[float] = []
    want_len: list[float] = []
    for u in units:
        got = look_stats(u.participant, u.condition, u.code, u.t_s)
        assert u.person_id is not None
        p = planted(sim, u.person_id, t0=u.t_ns[0] / 1e9 - sim.t_ns(0) / 1e9, t1=u.t_ns[-1] / 1e9 - sim.t_ns(0) / 1e9)
        want = look_stats(p.participant, p.condition, p.code, p.t_s)
        assert abs(got.n_looks - want.n_looks) <= 1, u.participant
        assert got.percent_looking == pytest.approx(want.percent_looking, abs=1.5), u.participant
        got_n, want_n = got_n + got.n_looks, want_n + want.n_looks
        got_len += got.look_lengths_s
        want_len += want.look_lengths_s
    assert got_n == pytest.approx(want_n, rel=0.05)
    assert np.mean(got_len) == pytest.approx(np.mean(want_len), rel=0.05)


def test_ch4_measures_recover_the_planted_gaze(sims: dict[str, tuple[Path, Simulation]]) -> None:
    path, sim = sims["drinks"]
    units = load_study_session(path, "truth").units
    assert len(units) == 3 and all(u.ja_object == "right_object" for u in units)
    for u in units:
        assert u.person_id is not None
        rec = gaze_record(u)
        t0 = u.t_ns[0] / 1e9 - sim.t_ns(0) / 1e9
        p = planted(sim, u.person_id, t0=t0, t1=t0 + u.t_s[-1] + 1 / 30)
        p = GazeRecord(p.participant, p.condition, p.t_s, p.code, p.stage, rec.ja_object, rec.chosen)
        got = {(r.stage, r.measure): r.value for r in gaze_measures(rec)}
        want = {(r.stage, r.measure): r.value for r in gaze_measures(p)}
        assert {"pre", "cue-issuing", "post"} <= {s for s, _ in got}
        # an object glanced at for less than a frame (1 kHz plan, 30 Hz frames) may be missed
        shared = [k for k in want if k[1].startswith("%t") and k in got]
        assert len(shared) >= 0.9 * sum(k[1].startswith("%t") for k in want)
        for key in shared:
            assert got[key] == pytest.approx(want[key], abs=4.0), (u.participant, key)


def test_influence_recovers_looking_at_the_cue_and_the_choices(sims: dict[str, tuple[Path, Simulation]]) -> None:
    sessions = [load_study_session(sims[k][0], "truth") for k in ("ja", "control")]
    res = analyze(sessions, window_s=0.0)  # the state at the cue: what the simulator decided on
    rows = {r.participant: r for r in res.influence}
    assert len(rows) == 8
    for key in ("ja", "control"):
        sim = sims[key][1]
        trials = [a for a in sim.scenario.agents if a.role == "participant" and "first" in a.memo]
        for k, a in enumerate(trials, 1):
            r = rows[f"{key}#{k}"]
            assert (r.choice1, r.choice2) == (a.memo["first"], a.memo["second"])
            if key == "ja":
                assert r.group == ("JA-L" if a.memo["looked"] else "JA-!L")
            else:
                assert r.group == "Control"
    assert any(f == "influence" for f, _ in res.tests)


def test_displacement_recovers_the_planted_shift(sims: dict[str, tuple[Path, Simulation]]) -> None:
    from pipelines.sim.scenarios import PiCorridor

    keys = ("static", "dynamic", "responsive")
    sessions = [load_study_session(sims[k][0], "truth") for k in keys]
    res = analyze(sessions)
    by: dict[str, list[float]] = {}
    for d in res.displacement:
        by.setdefault(d.condition, []).append(d.pass_m)
    rng = np.random.default_rng(0)
    for cond, shift in PiCorridor.SHIFT_M.items():
        # the planted shift's mean, with the scenario's clipping (start in the corridor, shift, walls)
        y0 = rng.uniform(-1.1, 0.3, 200_000)
        y_p = np.clip(y0 + np.clip(rng.normal(shift, 0.25, len(y0)), -0.3, 1.4), -1.3, 1.3)
        expect, sd = float((y_p - y0).mean()), float((y_p - y0).std())
        v = np.array(by[cond])
        assert len(v) >= 5
        assert v.mean() == pytest.approx(expect, abs=3 * sd / np.sqrt(len(v)) + 0.05), cond
    tests = {t.effect: t for f, t in res.tests if f == "displacement"}
    assert tests["condition"].p < 0.001 and tests["point"].p < 0.001
    # effects are "b - a" of the sorted conditions: Static minus the others, negative
    assert -tests["Static - Responsive"].mean_difference > -tests["Static - Dynamic"].mean_difference > 0.3


# --------------------------------------------------------------------------------------------
# The command


def _code_session(path: Path, coders: dict[str, int]) -> None:
    """Sidecars for the session's frames from its ground truth; coder → frames flipped to 'other'."""
    scheme = load_scheme("thesis")
    g = scheme.group("gaze")
    with Session.open(path) as s:
        tl = open_timeline(s)
    units = load_study_session(path, "truth").units
    base = np.full(tl.n_frames, -1, np.int16)
    for u in units:
        a = int(np.searchsorted(tl.t_ns, u.t_ns[0]))
        base[a : a + len(u.code)] = [-1 if c is None else g.index(c) for c in u.code]
    for coder, flips in coders.items():
        code = base.copy()
        code[:flips] = g.index("other")
        tracks = {x.name: Track.empty(tl.n_frames) for x in scheme.frame_groups}
        tracks["gaze"] = Track(code, np.zeros(tl.n_frames, np.int8))
        save_codes(sidecar_path(path, coder), CoderCodes(coder, scheme, tl.n_frames, tracks), tl.ref)


def test_analyze_end_to_end(sims: dict[str, tuple[Path, Simulation]], tmp_path: Path) -> None:
    ja, control = sims["ja"][0], sims["control"][0]
    survey = tmp_path / "survey.csv"
    answers = {f"ja#{k}": 3 + k % 4 for k in range(1, 6)} | {f"control#{k}": 1 + k % 3 for k in range(1, 4)}
    survey.write_text("participant,influence\n" + "".join(f"{p},{v}\n" for p, v in answers.items()))
    out = tmp_path / "out"
    r = _gazewoz("analyze", str(ja), str(control), "--source", "truth", "--out", str(out), "--survey", str(survey))
    assert r.returncode == 0, r.stderr
    for name in ("measures.csv", "looks.csv", "influence.csv", "tests.csv", "report.html", "fig5_5_looking.png"):
        assert (out / name).stat().st_size > 0, name
    measures = _read(out / "measures.csv")
    assert list(measures[0]) == ["participant", "condition", "stage", "measure", "value"]
    assert {"%t(OBvs!OB)", "%s(JAvsTotal)", "%t(CHvs!CH)"} <= {m["measure"] for m in measures}
    assert all(0 <= float(m["value"]) <= 100 for m in measures)
    influence = {r["participant"]: r for r in _read(out / "influence.csv")}
    tests = _read(out / "tests.csv")
    t = next(x for x in tests if x["effect"] == "influence: JA vs Control")
    ja_v = [answers[p] for p, r in influence.items() if r["group"] != "Control"]
    c_v = [answers[p] for p, r in influence.items() if r["group"] == "Control"]
    ref = sps.ttest_ind(ja_v, c_v, alternative="greater")
    assert float(t["statistic"]) == pytest.approx(ref.statistic, rel=1e-5)
    assert float(t["p"]) == pytest.approx(ref.pvalue, rel=1e-5)
    assert float(t["df1"]) == len(ja_v) + len(c_v) - 2
    assert any(x["family"] == "influence" and x["test"] == "fisher_exact" for x in tests)
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") >= 3 and "src='fig" not in html


def test_codes_source_uses_the_consensus(sims: dict[str, tuple[Path, Simulation]], tmp_path: Path) -> None:
    path, _ = sims["drinks"]
    truth = tmp_path / "truth"
    assert _gazewoz("analyze", str(path), "--source", "truth", "--out", str(truth)).returncode == 0
    _code_session(path, {"alice": 0})  # one coder: their codes, the truth itself
    one = tmp_path / "one"
    r = _gazewoz("analyze", str(path), "--out", str(one))
    assert r.returncode == 0, r.stderr
    assert (one / "measures.csv").read_text() == (truth / "measures.csv").read_text()
    # three coders, two of them agree with the truth everywhere, one flips the first 200 frames
    _code_session(path, {"alice": 0, "bob": 0, "carol": 200})
    three = tmp_path / "three"
    assert _gazewoz("analyze", str(path), "--out", str(three)).returncode == 0
    assert (three / "measures.csv").read_text() == (truth / "measures.csv").read_text()
    _code_session(path, {"alice": 200, "bob": 200, "carol": 0})  # the majority now says 'other'
    flipped = tmp_path / "flipped"
    assert _gazewoz("analyze", str(path), "--out", str(flipped)).returncode == 0
    assert (flipped / "measures.csv").read_text() != (truth / "measures.csv").read_text()


def test_estimates_source_runs_the_read_pipeline(tmp_path: Path) -> None:
    path = tmp_path / "drinks.mcap"
    assert _gazewoz("sim", "record", "ja-drinks", "--seconds", "2", "--seed", "1", "--out", str(path)).returncode == 0
    out = tmp_path / "out"
    r = _gazewoz("analyze", str(path), "--source", "estimates", "--out", str(out))
    assert r.returncode == 0, r.stderr
    looks = _read(out / "looks.csv")
    assert len(looks) == 1 and 0 <= float(looks[0]["percent_looking"]) <= 100
    assert float(looks[0]["interaction_s"]) > 1.0  # the pipeline saw the participant in most frames
    assert any(m["stage"] == "IS" for m in _read(out / "measures.csv"))


def test_bad_input_is_one_line_and_exit_2(sims: dict[str, tuple[Path, Simulation]], tmp_path: Path) -> None:
    plain = coding_session(tmp_path / "plain.mcap")
    survey = tmp_path / "bad.csv"
    survey.write_text("participant,q1\nja#1,9\n")
    cases = [
        ([str(tmp_path / "missing.mcap")], "no such file"),
        ([str(plain)], "nobody has coded it"),
        ([str(plain), "--source", "truth"], "no simulator ground truth"),
        ([str(sims["ja"][0]), "--source", "truth", "--survey", str(survey)], "not a 7-point Likert answer"),
        ([str(sims["ja"][0]), "--source", "truth", "--min-dwell", "-1"], "must not be negative"),
    ]
    for args, message in cases:
        out = tmp_path / "never"
        r = _gazewoz("analyze", *args, "--out", str(out))
        assert r.returncode == 2, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and message in r.stderr, r.stderr
        assert not out.exists()


# --------------------------------------------------------------------------------------------
# The report an analyst hands on

LONG_FLOAT = re.compile(r"\d\.\d{6,}")  # what an unrounded float looks like in the text


def _report_text(out: Path) -> str:
    return re.sub(r"data:image/png;base64,[^']+", "", (out / "report.html").read_text())


def test_report_heads_with_the_coders_and_their_kappa_and_rounds(
    sims: dict[str, tuple[Path, Simulation]], tmp_path: Path
) -> None:
    path, _ = sims["drinks"]
    _code_session(path, {"alice": 0, "bob": 300})
    out = tmp_path / "out"
    assert _gazewoz("analyze", str(path), "--out", str(out)).returncode == 0
    text = _report_text(out)
    coders = text.index("<h2>Coders</h2>")
    assert coders < text.index("<h2>Looks")
    assert "alice, bob" in text and "majority vote" in text
    kappa = re.search(r"alice × bob</td><td class='n'>1</td><td class='n'>(\d+)</td><td>(0\.\d\d|1\.00)</td>", text)
    assert kappa is not None, text[coders : coders + 800]
    assert 0.5 < float(kappa.group(2)) < 1.0  # bob's first 300 frames differ
    assert not LONG_FLOAT.search(text) and "nan" not in text.lower().replace("nan-", "")
    assert re.search(r"F\(2,\d+\)=\d+\.\d\d, p", text)
    assert "not from coders" not in text


def test_a_test_without_enough_participants_says_so(sims: dict[str, tuple[Path, Simulation]], tmp_path: Path) -> None:
    from dataclasses import replace

    from pipelines.analysis.report_html import write_report

    s = load_study_session(sims["drinks"][0], "truth")
    res = analyze([replace(s, units=s.units[:1])])
    undefined = [t for f, t in res.tests if f == "measures"]
    assert undefined and all(t.why_not == "needs ≥ 2 participants, has 1" for t in undefined)
    write_report(tmp_path, res, [], [], "truth", ["drinks.mcap"])
    text = _report_text(tmp_path)
    assert "<h3>Not tested</h3>" in text and "needs ≥ 2 participants, has 1: measures: %t(OBvs!OB)" in text
    assert "p=nan" not in text and "nan" not in text.lower()


def test_estimates_report_warns_at_the_top_and_compares_with_coders(tmp_path: Path) -> None:
    from pipelines.analysis.coders import coding_summary

    path = tmp_path / "drinks.mcap"
    assert _gazewoz("sim", "record", "ja-drinks", "--seconds", "2", "--seed", "1", "--out", str(path)).returncode == 0
    out = tmp_path / "out"
    assert _gazewoz("analyze", str(path), "--source", "estimates", "--out", str(out)).returncode == 0
    text = _report_text(out)
    warn = text.index("class='warn'")
    assert warn < text.index("<p>") and "the estimator's reads" not in text[:warn]
    assert "not from coders" in text and "not coded gaze" in text and "cannot be compared" in text
    # coded: the estimates are compared with the coder, frame by frame
    _code_session(path, {"alice": 0})
    from pipelines.analysis.report import estimate_codes

    s = load_study_session(path, "estimates", frame_codes=estimate_codes(path, None, None))
    est = coding_summary([s], "estimates").estimator
    assert est is not None and est.n_frames > 30 and 0 <= est.percent <= 100


def test_figures_say_why_they_are_empty_and_labels_do_not_overlap(
    sims: dict[str, tuple[Path, Simulation]], tmp_path: Path
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pipelines.analysis.influence import influence_row
    from pipelines.analysis.report import influence_rates
    from viewer import figures

    sessions = [load_study_session(sims[k][0], "truth") for k in ("drinks", "control")]
    res = analyze(sessions)
    entries = {e.caption: e for e in figures.analysis_figures(tmp_path, res, influence_rates(res))}
    assert len(entries) == len(figures.FIGURES)
    ch7 = entries[figures.FIGURES["fig7_4_displacement.png"]]
    assert ch7.name == "" and "no passer-by" in ch7.note  # not drawn, and the report says why
    for e in entries.values():
        if e.name:
            assert (tmp_path / e.name).stat().st_size > 5000, e.name
    # Fig. 4's stage names (box-choice's and ch.4's) never overlap
    stage_rows = [r for r in res.measures if r.stage not in ("pre", "cue-issuing", "post")]
    fig, _ = figures._stage_measures(plt, stage_rows)
    fig.canvas.draw()
    for ax in fig.axes:
        boxes = [t.get_window_extent() for t in ax.get_xticklabels() if t.get_text()]
        assert not any(a.overlaps(b) for i, a in enumerate(boxes) for b in boxes[i + 1 :])
    plt.close(fig)
    # Control only: Fig. 4's JA panel and Fig. 6.4's Positive bar say why they are empty
    control = [r for r in stage_rows if r.condition == "Control"]
    fig, note = figures._stage_measures(plt, control)
    assert "no JA cue" in note and any("no JA cue" in t.get_text() for t in fig.axes[1].texts)
    plt.close(fig)
    lo = "left_object"
    rates = influence_rates(replace_influence(res, [influence_row("c", "Control", lo, lo, lo, False, None)]))
    fig, note = figures._influence(plt, rates)
    texts = [t.get_text() for t in fig.axes[0].texts]
    assert "Control has no participant with Choice 1 = !JA" in note and "1/1" not in texts
    assert any("none with" in t for t in texts) and "0/1" in texts
    plt.close(fig)


def replace_influence(res: object, rows: list[object]) -> object:
    from dataclasses import replace

    return replace(res, influence=tuple(rows))  # type: ignore[type-var]
