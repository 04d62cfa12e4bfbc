"""Codes interchange: tidy CSV and ELAN round trips, the BORIS events table, malformed files."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pympi
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipelines.annotation.codes import SOURCES, CoderCodes, Track, load_scheme, runs
from pipelines.session import SessionError
from pipelines.session.atomic import atomic_write
from pipelines.session.interchange import (
    BORIS_COLUMNS,
    CSV_COLUMNS,
    InterchangeError,
    boris_events,
    read_csv,
    read_csv_rows,
    read_eaf,
    write_boris,
    write_csv,
    write_eaf,
)

SCHEME = load_scheme("thesis")
T0 = 1_765_000_000_123_456_789


def _times(n: int, seed: int = 0) -> np.ndarray:
    """~30 fps frame times with jitter, as a recording has them."""
    rng = np.random.default_rng(seed)
    return T0 + np.cumsum(rng.integers(30_000_000, 37_000_000, n)) - 30_000_000


@st.composite
def sessions(draw, max_coders: int = 3, max_frames: int = 60):
    """(coders, t_ns): coders of the thesis scheme with run-like random codes and sources."""
    n = draw(st.integers(1, max_frames))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    names = draw(
        st.lists(
            st.sampled_from(["alice", "bob", "carol", "d.e", "ünal"]), min_size=1, max_size=max_coders, unique=True
        )
    )
    coders = []
    for name in names:
        tracks = {}
        for g in SCHEME.frame_groups:
            # Runs: hold a value with some probability, else draw a new code / source (or uncoded).
            code = np.empty(n, np.int16)
            source = np.empty(n, np.int8)
            c, s = -1, 0
            for i in range(n):
                if i == 0 or rng.random() < 0.3:
                    c = int(rng.integers(-1, len(g.codes)))
                    s = int(rng.integers(0, len(SOURCES)))
                code[i], source[i] = c, (s if c >= 0 else 0)
            tracks[g.name] = Track(code, source)
        coders.append(CoderCodes(name, SCHEME, n, tracks))
    return coders, _times(n, seed)


def _equal(a: CoderCodes, b: CoderCodes) -> bool:
    return (
        a.coder == b.coder
        and a.n_frames == b.n_frames
        and all(
            np.array_equal(a.tracks[g].code, b.tracks[g].code)
            and np.array_equal(a.tracks[g].source, b.tracks[g].source)
            for g in a.tracks
        )
    )


def _coded(c: CoderCodes) -> bool:
    return any(t.coded.any() for t in c.tracks.values())


# --------------------------------------------------------------------------------------------
# Tidy CSV


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(sessions())
def test_csv_round_trip_is_exact(tmp_path: Path, data) -> None:
    coders, t = data
    path = tmp_path / "codes.csv"
    write_csv(path, coders, t)
    back = read_csv(path, SCHEME, t)
    assert sorted(back) == sorted(c.coder for c in coders if _coded(c))  # a coder with no codes has no rows
    for c in coders:
        if _coded(c):
            assert _equal(back[c.coder], c)
    rows, _, _ = read_csv_rows(path)
    assert len(rows) == sum(int(tr.coded.sum()) for c in coders for tr in c.tracks.values())


def test_csv_has_exactly_the_tidy_columns(tmp_path: Path) -> None:
    t = _times(3)
    code = np.array([1, 1, -1], np.int16)
    c = CoderCodes("alice", SCHEME, 3, {g.name: Track.empty(3) for g in SCHEME.frame_groups})
    c = CoderCodes("alice", SCHEME, 3, {**c.tracks, "gaze": Track(code, np.array([0, 2, 0], np.int8))})
    path = tmp_path / "c.csv"
    write_csv(path, c, t)
    assert path.read_text().splitlines() == [
        "t_ns,frame,coder,group,code,source",
        f"{t[0]},0,alice,gaze,robot,manual",
        f"{t[1]},1,alice,gaze,robot,prefill_changed",
    ]
    assert CSV_COLUMNS == ("t_ns", "frame", "coder", "group", "code", "source")


def _good_csv(tmp_path: Path) -> tuple[Path, np.ndarray, list[str]]:
    t = _times(4)
    lines = ["t_ns,frame,coder,group,code,source"] + [f"{t[i]},{i},alice,gaze,robot,manual" for i in range(4)]
    return tmp_path / "in.csv", t, lines


@pytest.mark.parametrize(
    ("edit", "line", "message"),
    [
        (lambda ls, t: ["t_ns,frame,coder,group,code", *ls[1:]], 1, "columns must be exactly"),
        (lambda ls, t: [ls[0].replace("source", "src"), *ls[1:]], 1, "columns must be exactly"),
        (lambda ls, t: [*ls[:2], ls[2] + ",extra", *ls[3:]], 3, "6 fields expected, got 7"),
        (lambda ls, t: [*ls[:3], ls[3].replace(str(t[2]), "12.5"), *ls[4:]], 4, "t_ns '12.5' is not an integer"),
        (lambda ls, t: [*ls[:2], ls[2].replace(",1,", ",one,"), *ls[3:]], 3, "frame 'one' is not an integer"),
        (lambda ls, t: [*ls[:2], ls[2].replace("gaze", "gaz"), *ls[3:]], 3, "no code group 'gaz'"),
        (lambda ls, t: [*ls[:2], ls[2].replace("robot", "robbot"), *ls[3:]], 3, "'robbot' is not a code"),
        (lambda ls, t: [*ls[:2], ls[2].replace("manual", "guess"), *ls[3:]], 3, "source 'guess'"),
        (lambda ls, t: [*ls[:2], ls[2].replace("gaze,robot", "gender,male"), *ls[3:]], 3, "once per session"),
        (lambda ls, t: [*ls, f"{t[0]},9,alice,gaze,robot,manual"], 6, "frame 9 outside the session's 4 frames"),
        (lambda ls, t: [*ls[:4], ls[4].replace(str(t[3]), str(t[3] + 1))], 5, "is not frame 3's time"),
        (lambda ls, t: [*ls, ls[1]], 6, "codes frame 0 of 'gaze' twice"),
        (lambda ls, t: [*ls[:2], ls[2].replace("alice", ""), *ls[3:]], 3, "empty coder name"),
        (lambda ls, t: [*ls[:2], 'x,"unterminated', *ls[3:]], 3, "not CSV"),
    ],
)
def test_malformed_csv_is_refused_naming_file_and_line(tmp_path: Path, edit, line: int, message: str) -> None:
    path, t, lines = _good_csv(tmp_path)
    path.write_text("\n".join(edit(lines, t)) + "\n")
    with pytest.raises(ValueError) as e:
        read_csv(path, SCHEME, t)
    text = str(e.value)
    assert text.startswith(f"{path}: line {line}: ") and message in text, text
    assert "\n" not in text
    assert isinstance(e.value, SessionError)  # the CLI's one-line, exit-2 path


def test_csv_file_problems(tmp_path: Path) -> None:
    path, t, lines = _good_csv(tmp_path)
    with pytest.raises(InterchangeError, match="no such file"):
        read_csv(path, SCHEME, t)
    path.write_text("")
    with pytest.raises(InterchangeError, match="empty file"):
        read_csv(path, SCHEME, t)
    path.write_bytes(b"t_ns,frame\n\xff\xfe\n")
    with pytest.raises(InterchangeError, match="not UTF-8"):
        read_csv(path, SCHEME, t)
    # A spreadsheet's byte-order mark and a trailing blank line are fine.
    path.write_text("\ufeff" + "\n".join(lines) + "\n\n", encoding="utf-8")
    assert read_csv(path, SCHEME, t)["alice"].tracks["gaze"].code.tolist() == [1, 1, 1, 1]


def test_atomic_write_keeps_the_old_file_when_writing_fails(tmp_path: Path) -> None:
    path = tmp_path / "out.csv"
    path.write_text("old\n")

    def broken(f) -> None:
        f.write(b"half a fi")
        raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError):
        atomic_write(path, broken)
    assert path.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["out.csv"]  # no temp file left behind
    atomic_write(path, lambda f: f.write(b"new\n"))
    assert path.read_text() == "new\n"
    assert [p.name for p in tmp_path.iterdir()] == ["out.csv"]
    with pytest.raises(SessionError, match="cannot write"):
        atomic_write(tmp_path / "no" / "such" / "dir.csv", lambda f: None)


def test_writes_check_the_frame_times(tmp_path: Path) -> None:
    c = CoderCodes.empty("alice", SCHEME, 3)
    with pytest.raises(ValueError, match="2 frame times for codes of 3 frames"):
        write_csv(tmp_path / "a.csv", c, _times(2))
    with pytest.raises(ValueError, match="must increase"):
        write_csv(tmp_path / "a.csv", c, np.array([3, 2, 1]))
    with pytest.raises(ValueError, match="under 1 ms apart"):
        write_eaf(tmp_path / "a.eaf", c, np.array([0, 400_000, 50_000_000]) + T0)
    assert not list(tmp_path.iterdir())


# --------------------------------------------------------------------------------------------
# ELAN


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(sessions())
def test_eaf_round_trip_is_exact(tmp_path: Path, data) -> None:
    coders, t = data
    path = tmp_path / "codes.eaf"
    write_eaf(path, coders, t)
    back = read_eaf(path, SCHEME, t)
    assert sorted(back) == sorted(c.coder for c in coders)  # every coder has its tiers, even if empty
    for c in coders:
        assert _equal(back[c.coder], c)


def test_eaf_tiers_annotations_and_header(tmp_path: Path) -> None:
    n = 10
    t = _times(n)
    gaze = np.array([1, 1, 1, 0, 0, -1, -1, 3, 3, 3], np.int16)
    src = np.array([0, 0, 1, 1, 1, 0, 0, 2, 2, 2], np.int8)
    c = CoderCodes.empty("alice", SCHEME, n)
    c = CoderCodes("alice", SCHEME, n, {**c.tracks, "gaze": Track(gaze, src)})
    path = tmp_path / "s.eaf"
    write_eaf(path, c, t, media="session.mp4")
    eaf = pympi.Elan.Eaf(str(path))
    assert set(eaf.get_tier_names()) == {f"alice/{g}{s}" for g in ("gaze", "point", "pickup") for s in ("", "/source")}
    assert eaf.get_parameters_for_tier("alice/gaze")["ANNOTATOR"] == "alice"
    assert eaf.get_parameters_for_tier("alice/gaze/source")["PARENT_REF"] == "alice/gaze"
    ms = ((t - t[0] + 500_000) // 1_000_000).tolist()
    step = round(float(np.median(np.diff(t))) / 1e6)
    # Runs split on code or source: robot/manual 0-1, robot/prefill_confirmed 2, left_object 3-4, other 7-9.
    assert sorted(eaf.get_annotation_data_for_tier("alice/gaze")) == [
        (ms[0], ms[2], "robot"),
        (ms[2], ms[3], "robot"),
        (ms[3], ms[5], "left_object"),
        (ms[7], ms[9] + step, "other"),
    ]
    assert sorted(v for _, _, v, _ in eaf.get_ref_annotation_data_for_tier("alice/gaze/source")) == sorted(
        ["manual", "prefill_confirmed", "prefill_confirmed", "prefill_changed"]
    )
    props = dict(eaf.get_properties())
    assert props["gazewoz_t0_ns"] == str(t[0]) and props["gazewoz_n_frames"] == str(n)
    assert int(props["lastUsedAnnotation"]) >= 8  # ELAN numbers new annotations after it
    assert set(eaf.get_controlled_vocabulary_names()) == {"gaze", "point", "pickup", "source"}
    assert eaf.get_linked_files()[0]["MEDIA_URL"] == "session.mp4"


def test_eaf_for_another_session_is_refused(tmp_path: Path) -> None:
    t = _times(5)
    path = tmp_path / "s.eaf"
    write_eaf(path, CoderCodes.empty("alice", SCHEME, 5), t)
    with pytest.raises(InterchangeError, match="first frame is at"):
        read_eaf(path, SCHEME, t + 1_000_000_000)
    with pytest.raises(InterchangeError, match="session of 5 frames, not 6"):
        read_eaf(path, SCHEME, _times(6))


def _elan_made(path: Path, tiers: dict[str, list[tuple[int, int, str]]]) -> None:
    """A file as ELAN would write it by hand: no gazewoz header, no source tiers."""
    eaf = pympi.Elan.Eaf()
    for tier, anns in tiers.items():
        eaf.add_tier(tier)
        for a, b, v in anns:
            eaf.add_annotation(tier, a, b, v)
    pympi.Elan.to_eaf(str(path), eaf)


def test_eaf_made_in_elan_reads_as_manual_codes(tmp_path: Path) -> None:
    t = T0 + np.arange(6) * 40_000_000  # frames at 0, 40, ... 200 ms
    path = tmp_path / "elan.eaf"
    _elan_made(path, {"bob/gaze": [(0, 80, "robot"), (100, 170, "other")], "transcript": [(0, 50, "hello")]})
    back = read_eaf(path, SCHEME, t)
    assert list(back) == ["bob"]
    # [0, 80) holds frames at 0 and 40 ms; [100, 170) holds 120 and 160 ms.
    assert back["bob"].tracks["gaze"].code.tolist() == [1, 1, -1, 3, 3, -1]
    assert back["bob"].tracks["gaze"].source.tolist() == [0] * 6
    assert not back["bob"].tracks["point"].coded.any()


@pytest.mark.parametrize(
    ("tiers", "message"),
    [
        ({"bob/gaze": [(0, 80, "robbot")]}, "tier 'bob/gaze': annotation 0-80 ms: 'robbot' is not a code"),
        ({"bob/gaze": [(0, 80, "robot"), (60, 120, "other")]}, "annotation 60-120 ms: overlaps"),
        ({"bob/gaze": [(5, 30, "robot")]}, "annotation 5-30 ms: covers no frame"),
        ({"bob/gaze": [(1000, 1200, "robot")]}, "covers no frame"),
        ({"bob/gender": [(0, 80, "male")]}, "tier 'bob/gender': no frame group 'gender'"),
    ],
)
def test_bad_eaf_is_refused_naming_file_and_tier(tmp_path: Path, tiers, message: str) -> None:
    t = T0 + np.arange(6) * 40_000_000
    path = tmp_path / "bad.eaf"
    _elan_made(path, tiers)
    with pytest.raises(ValueError) as e:
        read_eaf(path, SCHEME, t)
    assert str(e.value).startswith(f"{path}: ") and message in str(e.value), str(e.value)


def test_not_an_eaf_file(tmp_path: Path) -> None:
    path = tmp_path / "x.eaf"
    path.write_text("<not really xml")
    with pytest.raises(InterchangeError, match=r"not an ELAN \.eaf file"):
        read_eaf(path, SCHEME, _times(3))
    with pytest.raises(InterchangeError, match="no such file"):
        read_eaf(tmp_path / "missing.eaf", SCHEME, _times(3))


# --------------------------------------------------------------------------------------------
# BORIS


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(sessions())
def test_boris_start_stop_pairs_match_the_runs(tmp_path: Path, data) -> None:
    coders, t = data
    path = tmp_path / "events.csv"
    write_boris(path, coders, t, observation_id="s01", media_file="s01.mp4")
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        assert tuple(reader.fieldnames or ()) == BORIS_COLUMNS
        rows = list(reader)
    step = int(np.median(np.diff(t))) if len(t) > 1 else 0
    for c in coders:
        obs = [r for r in rows if r["Observation id"] == f"s01/{c.coder}"]
        times = [float(r["Time"]) for r in obs]
        assert times == sorted(times)
        expected = []
        for g in SCHEME.frame_groups:
            for first, last, code, source in runs(c.tracks[g.name]):
                stop = t[last + 1] if last + 1 < len(t) else t[-1] + step
                expected.append(
                    (
                        g.name,
                        g.codes[code].name,
                        round((t[first] - t[0]) / 1e9, 3),
                        round((stop - t[0]) / 1e9, 3),
                        SOURCES[source],
                    )
                )
        # Pair each behaviour's START with the next STOP of the same behaviour, in file order.
        got, open_ = [], {}
        for r in obs:
            key = (r["Behavioral category"], r["Behavior"])
            if r["Status"] == "START":
                assert key not in open_, f"{key} started twice"
                open_[key] = (float(r["Time"]), r["Comment"])
            else:
                assert r["Status"] == "STOP" and key in open_
                start, comment = open_.pop(key)
                got.append((*key, start, float(r["Time"]), comment))
        assert not open_
        assert sorted(got) == sorted(expected)
        assert all(r["Media file"] == "s01.mp4" and r["FPS"] for r in obs)


def test_boris_stop_comes_before_the_next_start(tmp_path: Path) -> None:
    n = 4
    t = T0 + np.arange(n) * 40_000_000
    c = CoderCodes.empty("alice", SCHEME, n)
    c = CoderCodes(
        "alice", SCHEME, n, {**c.tracks, "gaze": Track(np.array([1, 1, 0, 0], np.int16), np.zeros(n, np.int8))}
    )
    rows = boris_events(c, t, observation_id="s")
    assert [(r["Behavior"], r["Status"], r["Time"]) for r in rows] == [
        ("robot", "START", "0.000"),
        ("robot", "STOP", "0.080"),
        ("left_object", "START", "0.080"),
        ("left_object", "STOP", "0.160"),
    ]
    assert rows[0]["Total length"] == "0.160" and rows[0]["FPS"] == "25.000"
    assert rows[0]["Observation id"] == "s/alice" and rows[0]["Behavioral category"] == "gaze"
    assert rows[0]["Comment"] == "manual" and rows[1]["Comment"] == ""
