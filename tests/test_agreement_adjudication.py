"""Disagreement episodes, decisions on them and the consensus they make (pipelines.annotation.adjudication)."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.annotation.adjudication import (
    CHOSEN,
    Consensus,
    Decision,
    Episode,
    adjudicate,
    decisions_from_dict,
    disagreement_episodes,
    episode_at,
    episodes_csv,
    is_current,
    read_choices,
    take,
)
from pipelines.annotation.agreement import disagreement
from pipelines.annotation.codes import CoderCodes, Track, WindowDecision, load_scheme

SCHEME = load_scheme("thesis")
GAZE = SCHEME.group("gaze").names  # left_object, robot, right_object, other


def _coder(name: str, gaze: list[int], point: list[int] | None = None, **kw: object) -> CoderCodes:
    n = len(gaze)
    tracks = {g.name: Track.empty(n) for g in SCHEME.frame_groups}
    tracks["gaze"] = Track(np.asarray(gaze, np.int16), np.zeros(n, np.int8))
    if point is not None:
        tracks["point"] = Track(np.asarray(point, np.int16), np.zeros(n, np.int8))
    return CoderCodes(name, SCHEME, n, tracks, **kw)  # type: ignore[arg-type]


def _t(n: int) -> np.ndarray:
    return 1_000_000_000 + np.arange(n, dtype=np.int64) * 33_000_000


ANN = [1, 1, 1, 0, 0, 0, 1, 1, -1, 2]
BOB = [1, 1, 0, 0, 0, 2, 2, 1, 3, 2]  # differs at 2, 5, 6; frame 8: ann did not code it


def test_episodes_are_runs_of_one_pair_of_codes() -> None:
    coders = [_coder("ann", ANN), _coder("bob", BOB)]
    t = _t(10)
    eps = disagreement_episodes(coders, t)
    assert [(e.group, e.first_frame, e.last_frame) for e in eps] == [("gaze", 2, 2), ("gaze", 5, 5), ("gaze", 6, 6)]
    assert eps[1].codes == (("ann", "left_object"), ("bob", "right_object"))
    assert eps[2].codes == (("ann", "robot"), ("bob", "right_object"))  # another pair of codes: another episode
    assert (eps[0].first_t_ns, eps[0].last_t_ns) == (int(t[2]), int(t[2])) and eps[0].n_frames == 1
    assert eps[0].coders == ("ann", "bob")
    assert disagreement_episodes(coders, t, group="point") == ()
    # with a tolerance of 1 frame, 2 (bob's boundary one frame early) goes; ann never coded
    # right_object, so 5 and 6 are not a boundary's place and stay
    assert [e.first_frame for e in disagreement_episodes(coders, t, tolerance=1)] == [5, 6]


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.integers(-1, 3), st.integers(-1, 3), st.integers(-1, 3)), min_size=1, max_size=40))
def test_episodes_cover_exactly_the_differing_frames(frames: list[tuple[int, int, int]]) -> None:
    x = np.array(frames).T
    coders = [_coder(name, list(row)) for name, row in zip(("a", "b", "c"), x, strict=True)]
    eps = disagreement_episodes(coders, _t(len(frames)), group="gaze")
    covered = np.zeros(len(frames), bool)
    for e, nxt in zip(eps, (*eps[1:], None), strict=False):
        span = x[:, e.first_frame : e.last_frame + 1]
        assert (span == span[:, :1]).all()  # one code per coder in an episode
        assert not covered[e.first_frame : e.last_frame + 1].any()
        covered[e.first_frame : e.last_frame + 1] = True
        assert episode_at(coders, _t(len(frames)), "gaze", e.first_frame, e.last_frame) == e
        if nxt is not None and nxt.first_frame == e.last_frame + 1:
            assert nxt.codes != e.codes  # maximal: a run is never split while the codes stay
    assert covered.tolist() == disagreement(list(x)).tolist()


def test_consensus_copies_agreement_and_applies_decisions() -> None:
    w = WindowDecision(5, "ja_left", True, 0, 4)
    ann = _coder("ann", ANN, session_codes={"gender": "female"}, windows=(w,))
    bob = _coder("bob", BOB, session_codes={"gender": "male"}, windows=(w, WindowDecision(9, "ja_left", False, 5, 8)))
    coders, t = [ann, bob], _t(10)
    eps = disagreement_episodes(coders, t)
    none = adjudicate(coders, t)
    assert none.codes.coder == "consensus" and none.coders == ("ann", "bob")
    assert none.codes.tracks["gaze"].code.tolist() == [1, 1, -1, 0, 0, -1, -1, 1, 3, 2]  # 8: bob alone coded it
    assert none.open == eps and none.decisions == ()
    assert none.codes.session_codes == {} and none.codes.windows == (w, WindowDecision(9, "ja_left", False, 5, 8))
    ds = (Decision(eps[0], "eve", coder="bob"), Decision(eps[2], "eve", code="other"))
    done = adjudicate(coders, t, ds)
    assert done.codes.tracks["gaze"].code.tolist() == [1, 1, 0, 0, 0, -1, 3, 1, 3, 2]
    assert done.open == (eps[1],)
    doc = done.to_dict()
    assert doc["open_episodes"] == 1 and doc["open_frames"] == 1
    first = doc["decisions"][0]
    assert first["decided_by"] == "eve" and first["from_coders"] == ["ann", "bob"]
    assert first["coder"] == "bob" and first["code"] == "left_object"
    assert first["codes"] == {"ann": "robot", "bob": "left_object"}
    assert doc["decisions"][1]["coder"] is None and doc["decisions"][1]["code"] == "other"
    assert decisions_from_dict(doc) == ds


def test_take_one_coder_for_every_open_episode() -> None:
    cy = [1, 1, 1, 0, 0, 0, 1, 1, -1, 2]
    coders, t = [_coder("ann", ANN), _coder("bob", BOB), _coder("cy", cy)], _t(10)
    eps = disagreement_episodes(coders, t)
    took = take(eps, "bob", "eve", decided_ns=7)
    result = adjudicate(coders, t, took)
    assert result.open == () and all(d.decided_ns == 7 and d.coder == "bob" for d in took)
    assert result.codes.tracks["gaze"].code.tolist() == BOB
    with pytest.raises(ValueError, match="no coder 'zed'"):
        take(eps, "zed", "eve")


def test_stale_and_bad_decisions_are_refused() -> None:
    coders, t = [_coder("ann", ANN), _coder("bob", BOB)], _t(10)
    ep = disagreement_episodes(coders, t)[0]
    recoded = [_coder("ann", [1, 1, 0, 0, 0, 0, 1, 1, -1, 2]), coders[1]]  # ann now agrees at frame 2
    d = Decision(ep, "eve", coder="ann")
    assert is_current(d, coders, t) and not is_current(d, recoded, t)
    with pytest.raises(ValueError, match="not that episode now"):
        adjudicate(recoded, t, [d])
    with pytest.raises(ValueError, match="not a code of group 'gaze'"):
        adjudicate(coders, t, [Decision(ep, "eve", code="sideways")])
    with pytest.raises(ValueError, match="not both or neither"):
        Decision(ep, "eve")
    with pytest.raises(ValueError, match="who decided"):
        Decision(ep, "", coder="ann")
    solo = Episode("gaze", 8, 8, 0, 0, (("ann", None), ("bob", "other")))
    with pytest.raises(ValueError, match="'ann' did not code"):
        Decision(solo, "eve", coder="ann")
    with pytest.raises(ValueError, match="not one disagreement episode"):
        episode_at(coders, t, "gaze", 1, 2)  # frame 1: they agree
    with pytest.raises(ValueError, match="outside"):
        episode_at(coders, t, "gaze", 9, 10)


def test_the_episodes_table_round_trips_with_choices() -> None:
    coders, t = [_coder("ann", ANN), _coder("bob", BOB)], _t(10)
    eps = disagreement_episodes(coders, t)
    text = episodes_csv(eps, ["ann", "bob"], session="p03.mcap")
    rows = list(csv.DictReader(io.StringIO(text)))
    assert list(rows[0]) == [
        "session",
        "group",
        "first_frame",
        "last_frame",
        "first_t_ns",
        "last_t_ns",
        "n_frames",
        "code.ann",
        "code.bob",
        CHOSEN,
    ]
    assert [r["code.bob"] for r in rows] == ["left_object", "right_object", "right_object"]
    rows[0][CHOSEN], rows[2][CHOSEN] = "ann", "other"  # row 2 left open
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)
    got = read_choices(buf.getvalue(), coders, t, "eve", session="p03.mcap")
    assert got == (Decision(eps[0], "eve", coder="ann"), Decision(eps[2], "eve", code="other"))
    assert read_choices(buf.getvalue(), coders, t, "eve", session="other.mcap") == ()
    rows[0][CHOSEN] = "zed"
    w = csv.DictWriter(buf := io.StringIO(), fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)
    with pytest.raises(ValueError, match="row 2: 'zed' is neither a coder"):
        read_choices(buf.getvalue(), coders, t, "eve")
    with pytest.raises(ValueError, match="no column 'chosen'"):
        read_choices("group,first_frame,last_frame,first_t_ns\n", coders, t, "eve")


def test_a_coder_named_like_a_code_must_mean_the_same() -> None:
    coders, t = [_coder("robot", ANN), _coder("bob", BOB)], _t(10)
    eps = disagreement_episodes(coders, t)
    text = episodes_csv(eps, ["robot", "bob"]).splitlines()
    first = text[1].rsplit(",", 1)[0] + ",robot"  # episode 0: coder robot coded robot: the same either way
    assert read_choices("\n".join([text[0], first]), coders, t, "eve")[0].chosen == "robot"
    second = text[2].rsplit(",", 1)[0] + ",robot"  # episode 1: coder robot coded left_object
    with pytest.raises(ValueError, match="both a coder and a code"):
        read_choices("\n".join([text[0], second]), coders, t, "eve")


def test_consensus_is_a_frozen_value() -> None:
    result = adjudicate([_coder("ann", ANN), _coder("bob", BOB)], _t(10))
    assert isinstance(result, Consensus)
    with pytest.raises(AttributeError):
        result.open = ()  # type: ignore[misc]
