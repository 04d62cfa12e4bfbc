"""Files the other tools open: the session's colour as an MP4 on the codes' clock, linked from the
ELAN file; a BORIS project (.boris) with its ethogram, observations and media; both read back."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pympi
import pytest

from gazewoz import main
from pipelines.annotation.codes import SOURCES, CoderCodes, Track, load_scheme
from pipelines.messages import ColorFrame, DepthFrame
from pipelines.session import Session, SessionMetadata, SessionWriter
from pipelines.session.boris import BorisMedia, boris_project, read_boris_project, write_boris_project
from pipelines.session.interchange import InterchangeError
from pipelines.session.sidecar import find_sidecars, load_codes
from pipelines.session.timeline import open_timeline
from pipelines.session.video import frame_plan, write_colour_video

from .synthetic import SMALL, T0_NS, color_image, depth_image

SCHEME = load_scheme("thesis")


def _random_codes(coder: str, n: int, seed: int) -> CoderCodes:
    """Runs of random codes and sources, with uncoded stretches and equal codes of other sources side by side."""
    rng = np.random.default_rng(seed)
    tracks = {}
    for g in SCHEME.frame_groups:
        lengths = rng.integers(1, 12, n)
        code = np.repeat(rng.integers(-1, len(g.codes), n), lengths)[:n].astype(np.int16)
        source = np.repeat(rng.integers(0, len(SOURCES), n), lengths)[:n].astype(np.int8)
        source[code < 0] = 0
        tracks[g.name] = Track(code, source)
    return CoderCodes(coder, SCHEME, n, tracks)


def _times(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return T0_NS + 123_456_789 + np.cumsum(rng.integers(30_000_000, 37_000_000, n))


def _same(a: CoderCodes, b: CoderCodes) -> None:
    for g in SCHEME.frame_groups:
        assert np.array_equal(a.tracks[g.name].code, b.tracks[g.name].code), (a.coder, g.name)
        assert np.array_equal(a.tracks[g.name].source, b.tracks[g.name].source), (a.coder, g.name)


# --------------------------------------------------------------------------------------------
# BORIS project


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("with_media", [False, True])
def test_boris_project_round_trip(tmp_path: Path, seed: int, with_media: bool) -> None:
    t = _times(300, seed)
    coders = [_random_codes("ann", 300, seed), _random_codes("bob", 300, seed + 10)]
    media = BorisMedia("p01.colour.mp4", 10.05, 29.851) if with_media else None
    path = tmp_path / "p01.boris"
    write_boris_project(path, coders, t, observation_id="p01", session_id="abc", media=media)
    back = read_boris_project(path, SCHEME, t, "abc")
    assert set(back) == {"ann", "bob"}
    for c in coders:
        _same(back[c.coder], c)


def test_boris_project_is_what_boris_reads(tmp_path: Path) -> None:
    """The keys and shapes BORIS's open_project_json / check_project_integrity rely on."""
    t = _times(120)
    c = _random_codes("ann", 120, 3)
    pj = json.loads(json.dumps(boris_project(c, t, observation_id="p01", session_id="abc")))
    assert pj["project_format_version"] == "7.0"
    ethogram = pj["behaviors_conf"]
    assert [b["code"] for b in ethogram.values()] == [x.name for g in SCHEME.frame_groups for x in g.codes]
    assert {b["type"] for b in ethogram.values()} == {"State event"}
    assert {b["category"] for b in ethogram.values()} == set(pj["behavioral_categories"]) == {"gaze", "point", "pickup"}
    robot = next(b for b in ethogram.values() if b["code"] == "robot")
    assert robot["key"] == "s" and set(robot["excluded"].split(",")) == {"left_object", "right_object", "other"}
    labels = {v["label"] for v in pj["independent_variables"].values()}
    (obs_id, obs) = next(iter(pj["observations"].items()))
    assert obs_id == "p01/ann" and obs["type"] == "LIVE" and obs["time offset"] == 0.0
    assert set(obs["independent_variables"]) <= labels and obs["independent_variables"]["coder"] == "ann"
    events = obs["events"]
    assert events == sorted(events)  # BORIS keeps them sorted; pairing then reads START, STOP, ...
    assert all(len(e) == 5 and isinstance(e[0], float) for e in events)
    for b in {e[2] for e in events}:  # every state event paired
        assert sum(e[2] == b for e in events) % 2 == 0
    n_runs = sum(len([r for r in _runs(c, g.name)]) for g in SCHEME.frame_groups)
    assert len(events) == 2 * n_runs

    with_media = boris_project(c, t, observation_id="p01", media=BorisMedia("p01.colour.mp4", 4.0, 30.0))
    obs = with_media["observations"]["p01/ann"]
    assert obs["type"] == "MEDIA" and obs["file"]["1"] == ["p01.colour.mp4"] and len(obs["file"]) == 8
    assert obs["media_info"]["length"] == {"p01.colour.mp4": 4.0} and obs["media_info"]["fps"]["p01.colour.mp4"] == 30
    assert all(len(e) == 6 and e[5] == max(0, int(np.ceil(e[0] * 30 - 0.5))) for e in obs["events"])


def _runs(c: CoderCodes, group: str) -> list[tuple[int, int, int, int]]:
    from pipelines.annotation.codes import runs

    return runs(c.tracks[group])


def test_boris_codes_shared_by_two_groups(tmp_path: Path) -> None:
    scheme_file = tmp_path / "two.toml"
    scheme_file.write_text(
        'name = "two"\n'
        '[[groups]]\nname = "a"\nlabel = "A"\n'
        '[[groups.codes]]\nname = "yes"\nlabel = "Yes"\nhotkey = "y"\n'
        '[[groups.codes]]\nname = "no"\nlabel = "No"\nhotkey = "n"\n'
        '[[groups]]\nname = "b"\nlabel = "B"\n'
        '[[groups.codes]]\nname = "yes"\nlabel = "Yes"\nhotkey = "u"\n'
        '[[groups.codes]]\nname = "maybe"\nlabel = "Maybe"\nhotkey = "m"\n'
    )
    scheme = load_scheme(scheme_file)
    n = 40
    tracks = {"a": Track(np.repeat([0, 1], 20).astype(np.int16), np.zeros(n, np.int8))}
    tracks["b"] = Track(np.repeat([0, 1, -1, 0], 10).astype(np.int16), np.zeros(n, np.int8))
    c = CoderCodes("ann", scheme, n, tracks)
    t = _times(n)
    path = tmp_path / "two.boris"
    write_boris_project(path, c, t, observation_id="s")
    codes = {b["code"] for b in json.loads(path.read_text())["behaviors_conf"].values()}
    assert codes == {"a.yes", "no", "b.yes", "maybe"}
    # a behaviour a coder added in BORIS and has not coded is let be
    pj = json.loads(path.read_text())
    pj["behaviors_conf"]["9"] = {"type": "Point event", "key": "z", "code": "sneeze", "category": "", "modifiers": {}}
    path.write_text(json.dumps(pj))
    back = read_boris_project(path, scheme, t)["ann"]
    for g in ("a", "b"):
        assert np.array_equal(back.tracks[g].code, tracks[g].code)


def test_boris_project_refuses_what_it_cannot_read(tmp_path: Path) -> None:
    t = _times(90)
    path = tmp_path / "s.boris"
    write_boris_project(path, _random_codes("ann", 90, 4), t, observation_id="s", session_id="abc")
    good = json.loads(path.read_text())
    obs = good["observations"]["s/ann"]

    def broken(change) -> Path:  # type: ignore[no-untyped-def]
        pj = json.loads(json.dumps(good))
        change(pj, pj["observations"]["s/ann"])
        p = tmp_path / f"broken{len(list(tmp_path.glob('broken*')))}.boris"
        p.write_text(json.dumps(pj))
        return p

    cases = [
        (path, t, "xyz", "made for another session"),
        (path, t[:-1], "abc", "session of 90 frames, not 89"),
        (broken(lambda pj, o: o["events"].pop()), t, None, "never stopped"),
        (broken(lambda pj, o: o["events"].append([0.5, "", "wave", "", ""])), t, None, "'wave' is not a code"),
        (broken(lambda pj, o: _behaviour(pj, o["events"][0][2]).update(type="Point event")), t, None, "point event"),
        (
            broken(lambda pj, o: o["events"].extend([[0.0, "", "robot", "", ""], [2.9, "", "robot", "", ""]])),
            t,
            None,
            "overlaps",
        ),
        (broken(lambda pj, o: pj.pop("project_format_version")), t, None, "not a BORIS project"),
    ]
    assert obs["events"]
    bad = tmp_path / "bad.boris"
    bad.write_text("{not json")
    cases.append((bad, t, None, "not JSON"))
    cases.append((tmp_path / "none.boris", t, None, "no such file"))
    for p, times, sid, message in cases:
        with pytest.raises(InterchangeError) as e:
            read_boris_project(p, SCHEME, times, sid)
        assert message in str(e.value) and str(p) in str(e.value) and "\n" not in str(e.value), (message, e.value)


# --------------------------------------------------------------------------------------------
# The video


def _behaviour(pj: dict, code: str) -> dict:  # type: ignore[type-arg]
    return next(b for b in pj["behaviors_conf"].values() if b["code"] == code)


def _session_with_a_gap(path: Path, n: int, dropped: int) -> np.ndarray:
    """Colour and depth at 30 Hz with one colour frame dropped; frame i's red channel is 10·i."""
    meta = SessionMetadata(participant_id="P01", protocol="ch6-box-choice", condition="JA", start_time_ns=T0_NS)
    times = [T0_NS + round(i * 1e9 / 30) for i in range(n)]
    with SessionWriter(path, meta) as w:
        for i, t in enumerate(times):
            w.write(DepthFrame(t, depth_image(i, SMALL), SMALL), block=True)
            if i != dropped:
                w.write(ColorFrame(t, color_image(i, SMALL), SMALL), block=True)
    return np.array([t for i, t in enumerate(times) if i != dropped], np.int64)


def _read_video(path: Path) -> tuple[list[np.ndarray], float]:
    cap = cv2.VideoCapture(str(path))
    fps = cap.get(cv2.CAP_PROP_FPS)
    frames = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        frames.append(img)
    cap.release()
    return frames, fps


def test_video_keeps_the_codes_clock_across_a_dropped_frame(tmp_path: Path) -> None:
    session = tmp_path / "gap.mcap"
    expected_t = _session_with_a_gap(session, 60, dropped=20)
    out = tmp_path / "gap.colour.mp4"
    with Session.open(session) as s:
        tl = open_timeline(s)
        assert np.array_equal(tl.t_ns, expected_t)  # the timeline is the colour frames
        info = write_colour_video(s, tl.ref.frame_topic, tl.t_ns, out, progress=False)
    assert (info.fps, info.n_frames, info.repeated, info.skipped) == (30.0, 60, 1, 0)
    frames, fps = _read_video(out)
    assert len(frames) == 60 and fps == pytest.approx(30.0) and frames[0].shape == (48, 64, 3)
    # recorded frame i has red 10·i (mod 256): the video steps by 10 a frame but for the gap, where
    # video frame 20 shows recorded frame 19 again (the lossy codecs shift the level by a few units)
    step = np.diff([float(f[..., 2].mean()) for f in frames])
    assert list(np.flatnonzero(np.abs(step) < 5)) == [19]
    assert all(abs(d - 10) < 4 or abs(d + 246) < 4 for k, d in enumerate(step) if k not in (19, 20)), step
    assert abs(step[20] - 20) < 4  # and frame 21 follows: nothing after the gap is late
    assert list(frame_plan(tl.t_ns, 30.0)[18:23]) == [18, 19, 19, 20, 21]  # indexes into the recorded frames


def test_frame_plan_follows_jitter_without_drift() -> None:
    rng = np.random.default_rng(5)
    t = T0_NS + np.round(np.arange(3000) * 1e9 / 30 + rng.uniform(-8e6, 8e6, 3000)).astype(np.int64)
    plan = frame_plan(t, 30.0)
    assert len(plan) == 3000 and np.array_equal(plan, np.arange(3000))  # jitter under half a frame moves nothing


# --------------------------------------------------------------------------------------------
# The CLI on a simulated session


@pytest.fixture(scope="module")
def coded_sim(tmp_path_factory: pytest.TempPathFactory) -> Path:
    s = tmp_path_factory.mktemp("sim") / "X.mcap"
    assert main(["sim", "record", "box-choice", "--seconds", "4", "--seed", "1", "--out", str(s)]) == 0
    assert main(["sim", "code", str(s), "--coder", "ann"]) == 0
    assert main(["sim", "code", str(s), "--coder", "bob", "--seed", "2"]) == 0
    return s


def _sidecars(session: Path) -> dict[str, CoderCodes]:
    return {c: load_codes(p) for c, p in find_sidecars(session).items()}


def test_eaf_with_video_elan_plays(coded_sim: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "X.eaf"
    assert main(["code", "export", str(coded_sim), "--format", "eaf", "--video", "--out", str(out)]) == 0
    assert "video: 120 frames at 30 fps" in capsys.readouterr().out
    video = tmp_path / "X.colour.mp4"
    frames, fps = _read_video(video)
    assert len(frames) == 120 and fps == pytest.approx(30.0) and frames[0].shape == (480, 640, 3)
    eaf = pympi.Elan.Eaf(str(out))
    (link,) = eaf.get_linked_files()
    assert link["MIME_TYPE"] == "video/mp4" and link["RELATIVE_MEDIA_URL"] == "./X.colour.mp4"
    assert link["MEDIA_URL"] == video.resolve().as_uri() and not link.get("TIME_ORIGIN")
    # pympi reads the codes back: each tier's annotations are the coder's runs, by name
    with Session.open(coded_sim) as s:
        t = open_timeline(s).t_ns
    ms = (t - t[0] + 500_000) // 1_000_000
    for coder, codes in _sidecars(coded_sim).items():
        for g in SCHEME.frame_groups:
            names = np.full(len(t), None, object)
            for start, end, value in eaf.get_annotation_data_for_tier(f"{coder}/{g.name}"):
                names[(ms >= start) & (ms < end)] = value
            assert list(names) == list(codes.names(g.name)), (coder, g.name)


def test_boris_with_video_round_trips(coded_sim: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    before = _sidecars(coded_sim)
    assert set(before) == {"ann", "bob"} and any(int(c.tracks["gaze"].coded.sum()) for c in before.values())
    out = tmp_path / "X.boris"
    assert main(["code", "export", str(coded_sim), "--format", "boris", "--video", "--out", str(out)]) == 0
    pj = json.loads(out.read_text())
    assert set(pj["observations"]) == {"X/ann", "X/bob"}
    obs = pj["observations"]["X/ann"]
    assert obs["type"] == "MEDIA" and obs["file"]["1"] == ["X.colour.mp4"] and (tmp_path / "X.colour.mp4").is_file()
    assert obs["media_info"]["length"]["X.colour.mp4"] == 4.0
    with Session.open(coded_sim) as s:
        tl = open_timeline(s)
    back = read_boris_project(out, SCHEME, tl.t_ns, tl.ref.session_id)
    for c in before:
        _same(back[c], before[c])
    # and through the CLI into the sidecars
    for p in find_sidecars(coded_sim).values():
        p.unlink()
    try:
        assert main(["code", "import-boris", str(coded_sim), str(out)]) == 0
        after = _sidecars(coded_sim)
        for c in before:
            _same(after[c], before[c])
    finally:
        for c, codes in before.items():  # leave the module's session as it was
            from pipelines.session.sidecar import save_codes, sidecar_path

            save_codes(sidecar_path(coded_sim, c), codes, tl.ref)
    # the events table stays for --out NAME.csv
    table = tmp_path / "X.csv"
    assert main(["code", "export", str(coded_sim), "--format", "boris", "--out", str(table)]) == 0
    assert table.read_text().startswith("Observation id,")


def test_video_needs_colour_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    session = tmp_path / "depth.mcap"
    meta = SessionMetadata(participant_id="P01", protocol="ch6-box-choice", condition="JA", start_time_ns=T0_NS)
    with SessionWriter(session, meta) as w:
        for i in range(10):
            w.write(DepthFrame(T0_NS + i * 33_333_333, depth_image(i, SMALL), SMALL), block=True)
    from coding.workstation import Workstation

    ws = Workstation(session, "ann", SCHEME)
    ws.hotkey("s")
    ws.close()
    capsys.readouterr()
    before = sorted(p.name for p in tmp_path.iterdir())
    for fmt in ("eaf", "boris"):
        assert main(["code", "export", str(session), "--format", fmt, "--video", "--out", str(tmp_path / "d.x")]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "no colour stream" in err, err
    assert main(["code", "export", str(session), "--format", "csv", "--video", "--out", str(tmp_path / "d.csv")]) == 2
    assert "--video is for" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written
