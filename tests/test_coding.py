"""The coding workstation without a browser: scheme files, code tracks, the timeline a session
gives, the workstation's coding rules, sidecars (and a kill test), prefill, and the Rerun tracks."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coding.page_text import codes_markdown, info_markdown
from coding.workstation import Workstation
from pipelines.annotation.codes import (
    SOURCES,
    UNCODED,
    CoderCodes,
    Prefill,
    from_rows,
    from_runs,
    load_scheme,
    parse_scheme,
    prefill_codes,
    runs,
    tidy_rows,
)
from pipelines.session import Session, SessionError
from pipelines.session.sidecar import find_sidecars, load_codes, sidecar_path
from pipelines.session.timeline import open_timeline

from .coding_helpers import JA_FRAME, N_FRAMES, coding_session, damage_chunk
from .conftest import ROOT

SCHEME = load_scheme()


@pytest.fixture
def session(tmp_path: Path) -> Path:
    return coding_session(tmp_path / "p03.mcap")


# -- scheme --------------------------------------------------------------------------------------


def test_the_thesis_scheme() -> None:
    assert [g.name for g in SCHEME.groups] == ["gaze", "point", "pickup", "gender"]
    gaze = SCHEME.group("gaze")
    assert gaze.names == ("left_object", "robot", "right_object", "other")
    assert [c.looking for c in gaze.codes] == [False, True, False, False]  # robot => Looking
    assert SCHEME.looking_group is gaze and SCHEME.session_groups == (SCHEME.group("gender"),)
    assert SCHEME.by_hotkey("S") == (gaze, gaze.codes[1])
    assert parse_scheme(SCHEME.to_dict(), "x").to_dict() == SCHEME.to_dict()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: d["groups"][1]["codes"][0].update(hotkey="a"), "hotkey 'a' is used twice"),
        (lambda d: d["groups"][0]["codes"][0].update(colour="red"), "code 'left_object': unknown key 'colour'"),
        (lambda d: d["groups"][0]["codes"][0].pop("hotkey"), "frame codes need a hotkey"),
        (lambda d: d["groups"][0]["codes"][0].update(hotkey="F1"), "must be one key"),
        (lambda d: d["groups"][0].update(scope="trial"), "scope must be 'frame' or 'session'"),
        (lambda d: d["groups"][1]["codes"][0].update(looking=True), "only one group may say"),
        (lambda d: d["groups"][0]["codes"][1].update(name="left_object"), "code names repeat"),
        (lambda d: d["groups"][0]["codes"][0].update(name="Left Object"), "not a valid name"),
    ],
)
def test_bad_schemes_are_refused_with_the_place(change, message: str) -> None:
    d = json.loads(json.dumps(SCHEME.to_dict()))
    change(d)
    with pytest.raises(ValueError, match=message) as e:
        parse_scheme(d, "my.toml")
    assert str(e.value).startswith("my.toml")


# -- tracks and tidy rows ------------------------------------------------------------------------

codes_per_frame = st.lists(st.integers(-1, 3), min_size=1, max_size=60)


@settings(max_examples=60, deadline=None)
@given(gaze=codes_per_frame, sources=st.data())
def test_runs_and_tidy_rows_round_trip(gaze: list[int], sources: st.DataObject) -> None:
    n = len(gaze)
    src = sources.draw(st.lists(st.integers(0, 2), min_size=n, max_size=n))
    code = np.array(gaze, np.int16)
    source = np.where(code == UNCODED, 0, np.array(src, np.int8)).astype(np.int8)
    c = CoderCodes.empty("ann", SCHEME, n)
    c.tracks["gaze"].code[:] = code
    c.tracks["gaze"].source[:] = source
    back = from_runs(n, runs(c.tracks["gaze"]))
    assert np.array_equal(back.code, code) and np.array_equal(back.source, source)
    t_ns = 1_000 + 33 * np.arange(n, dtype=np.int64)
    rows = tidy_rows(c, t_ns)
    assert len(rows) == int((code != UNCODED).sum())
    (again,) = from_rows(rows, SCHEME, t_ns).values() if rows else (c,)
    assert np.array_equal(again.tracks["gaze"].code, code)
    assert np.array_equal(again.tracks["gaze"].source, source)


def test_tidy_rows_of_another_session_are_refused() -> None:
    c = CoderCodes.empty("ann", SCHEME, 5)
    c.tracks["gaze"].code[2] = 1
    rows = tidy_rows(c, np.arange(5, dtype=np.int64) * 10)
    with pytest.raises(ValueError, match="row 1: t_ns 20 is not frame 2's time"):
        from_rows(rows, SCHEME, np.arange(5, dtype=np.int64) * 11)
    with pytest.raises(ValueError, match="codes frame 2 of 'gaze' twice"):
        from_rows(rows * 2, SCHEME, np.arange(5, dtype=np.int64) * 10)


# -- the timeline a session gives -----------------------------------------------------------------


def test_timeline_from_the_recording(session: Path) -> None:
    with Session.open(session) as s:
        tl = open_timeline(s)
    assert tl.n_frames == N_FRAMES and tl.ref.frame_topic.startswith("/camera/color/")
    assert [tl.stage(f) for f in (0, 29, 30, 60, 89)] == ["stage1", "stage1", "choice1", "ja", "ja"]
    assert tl.condition == "JA" and tl.choices_at(49) == "" and tl.choices_at(50) == "choice1=left_object"
    (cue,) = tl.ja_cues
    assert cue.frame == JA_FRAME and cue.cue == "ja_left"
    assert tl.window(cue) == (JA_FRAME - 45, JA_FRAME - 1)  # the 1.5 s before, at 30 Hz
    assert tl.next_stage(0) == 30 and tl.next_stage(30) == 60 and tl.next_stage(60) is None
    assert tl.next_stage(45, -1) == 30 and tl.next_cue(0) == JA_FRAME


# -- coding rules ---------------------------------------------------------------------------------


def test_a_code_holds_until_changed_and_is_saved_at_once(session: Path) -> None:
    ws = Workstation(session, "ann", SCHEME)
    ws.hotkey("s")  # robot at frame 0
    assert load_codes(ws.sidecar).names("gaze")[0] == "robot"  # saved before label() returned
    ws.step(1)
    ws.step(1)
    ws.hotkey("a")  # left object from frame 2
    ws.step(10)
    names = ws.snapshot().names("gaze")
    assert list(names[:13]) == ["robot"] * 2 + ["left_object"] * 11 and names[13] is None
    ws.step(-5)
    ws.hotkey("d")  # changing frame 7 changes frame 7 only: later frames keep their own codes
    ws.step(1)
    names = ws.snapshot().names("gaze")
    assert names[7] == "right_object" and names[8] == "left_object"
    ws.jump("stage")  # jumps carry nothing
    assert ws.cursor == 30 and ws.snapshot().names("gaze")[14] is None
    ws.label("gender", "female")
    assert ws.snapshot().session_codes == {"gender": "female"}
    looking = ws.snapshot().looking()
    assert list(looking[:3]) == [1, 1, 0] and looking[20] == -1
    ws.close()
    back = Workstation(session, "ann", SCHEME)  # a second sitting picks up where the first left
    assert list(back.snapshot().names("gaze")) == list(names) and back.session_codes == {"gender": "female"}
    assert find_sidecars(session) == {"ann": sidecar_path(session, "ann")}
    back.close()


def test_another_coder_disagreement_and_blind(session: Path) -> None:
    a = Workstation(session, "ann", SCHEME)
    a.hotkey("s")
    a.step(20)
    a.close()
    b = Workstation(session, "bob", SCHEME)
    b.hotkey("s")
    b.step(10)
    b.hotkey("f")
    b.step(5)
    b.reload_others()
    assert b.jump("disagreement") is None  # at frame 15 already: the disagreement is 10..15
    b.goto(0)
    assert b.jump("disagreement") == 10
    assert b.info().others_disagree == ("ann",)
    assert b.info().condition == "JA" and b.info().robot_pan_tilt_deg is not None
    assert b.jump("cue") == JA_FRAME and b.info().cue == "ja_left"
    b.close()
    blind = Workstation(session, "cy", SCHEME, blind=True)
    blind.goto(JA_FRAME)
    i = blind.info()
    assert i.condition is None and i.cue is None and i.robot_pan_tilt_deg is None and i.others_disagree == ()
    assert blind.jump("cue") is None and not blind.disagreement_mask().any()
    (cue,) = blind.timeline.ja_cues
    d = blind.decide_window(cue, looking=False)
    assert d.cue == "" and (d.first_frame, d.last_frame) == (JA_FRAME - 45, JA_FRAME - 1)  # not even the cue's name
    assert load_codes(blind.sidecar).windows == (d,)
    blind.close()


def test_prefill_confirmed_and_changed(session: Path) -> None:
    t = open_timeline(Session.open(session)).t_ns
    est_t = t[::2]  # estimates for every other frame, within the tolerance of the rest
    p = np.where(np.arange(len(est_t)) < 20, 0.9, 0.2)
    pf = prefill_codes(SCHEME, t, est_t, p, ["robot"] * 20 + ["right_object"] * (len(est_t) - 20), np.zeros(len(est_t)))
    gaze = SCHEME.group("gaze")
    assert gaze.codes[pf.code[0]].name == "robot" and gaze.codes[pf.code[60]].name == "right_object"
    assert pf.confidence[0] == pytest.approx(0.9) and pf.confidence[60] == pytest.approx(0.8)
    ws = Workstation(session, "pat", SCHEME, prefill=pf)
    ws.step(1)  # leaving frame 0 confirms its proposal
    ws.hotkey("s")  # typing the proposal: confirmed
    ws.step(1)
    ws.hotkey("f")  # typing another code: changed
    ws.step(3)  # the coder's own code carries onto frames 3-5, as without a prefill
    c = ws.snapshot()
    assert [c.names("gaze")[i] for i in range(7)] == ["robot", "robot"] + ["other"] * 4 + [None]
    assert list(c.tracks["gaze"].source[:6]) == [1, 1, 2, 0, 0, 0]  # confirmed, confirmed, changed, manual...
    ws.review_how = "transitions"
    ws.goto(0)
    assert ws.jump("review") == 40  # where the proposal turns from robot to right_object
    ws.review_how = "confidence"
    ws.goto(0)
    assert ws.jump("review") == 40  # lowest confidence first (0.8 < 0.9)...
    ws.hotkey("d")
    assert ws.jump("review") == 41  # ...of the frames not yet coded
    ws.close()


def _proposals(session: Path, p_looking: np.ndarray | float, target: str = "other") -> Prefill:
    """A prefill with an estimate at every frame: P(Looking) ``p_looking``, gaze target ``target``."""
    with Session.open(session) as s:
        t = open_timeline(s).t_ns
    p = np.broadcast_to(np.asarray(p_looking, float), t.shape)
    return prefill_codes(SCHEME, t, t, p, [target] * len(t), np.zeros(len(t)))


def test_with_a_prefill_next_carries_the_coders_code_as_without(tmp_path: Path) -> None:
    session = coding_session(tmp_path / "p03.mcap", n_frames=240)
    ws = Workstation(session, "pat", SCHEME, prefill=_proposals(session, 0.2))  # proposes other, p = 0.8
    ws.goto(200)
    ws.hotkey("a")  # left_object at frame 200, where the proposal is other
    for f in (201, 202, 203):  # → three times: the coder's code holds, as without a prefill
        ws.step(1)
        i, stored = ws.info(), load_codes(ws.sidecar)
        assert i.frame == f and i.codes["gaze"] == ("left_object", "manual")
        assert stored.names("gaze")[f] == "left_object" and SOURCES[stored.tracks["gaze"].source[f]] == "manual"
        md = codes_markdown(i)  # the page: the stored code, and the proposal it differs from
        assert "gaze: **left_object**" in md and "prefill: other (p = 0.80)" in md and "confirms" not in md
    c = load_codes(ws.sidecar)
    assert [c.names("gaze")[f] for f in range(200, 205)] == ["left_object"] * 4 + [None]
    assert [SOURCES[k] for k in c.tracks["gaze"].source[200:204]] == ["prefill_changed"] + ["manual"] * 3
    ws.goto(100)  # an uncoded frame shown with its proposal, and what → will do with it
    assert codes_markdown(ws.info()).startswith("gaze: –") and "→ confirms it" in codes_markdown(ws.info())
    ws.step(10)  # confirms frame 100 only: the frames stepped over were not seen
    c = load_codes(ws.sidecar)
    assert c.names("gaze")[100] == "other" and SOURCES[c.tracks["gaze"].source[100]] == "prefill_confirmed"
    assert all(c.names("gaze")[f] is None for f in range(101, 111))
    for f in range(95, 215):  # what the page says of each frame is what the sidecar holds
        code = c.tracks["gaze"].code[f]
        want = None if code == UNCODED else (c.names("gaze")[f], SOURCES[c.tracks["gaze"].source[f]])
        assert ws.info(f).codes["gaze"] == want, f
    ws.close()


def test_next_to_review_moves_on_from_an_uncoded_frame(session: Path) -> None:
    n = N_FRAMES
    ws = Workstation(session, "pat", SCHEME, prefill=_proposals(session, np.linspace(0.95, 0.55, n)))
    assert ws.jump("review") == n - 1  # the lowest confidence: the last frame
    assert ws.jump("review") == n - 2  # left uncoded: Shift+Enter moves on...
    assert ws.jump("review") == n - 3  # ...and does not go back to the frame passed over
    ws.hotkey("s")
    ws.goto(0)
    ws.hotkey("s")
    ws.step(n - 5)  # codes frames 0 .. n-5 (a code holds)
    assert ws.jump("review") == n - 4  # the one frame never offered
    assert ws.jump("review") == n - 1  # then the frames passed over, lowest confidence first
    assert ws.jump("review") == n - 2
    ws.close()


def test_blind_is_given_nothing_derived_from_the_answer(session: Path, capsys: pytest.CaptureFixture[str]) -> None:
    seeing = Workstation(session, "ann", SCHEME)
    assert seeing.info(60).choices == "choice1=left_object"  # the recording has a choice, a condition, a cue...
    assert "choices: choice1=left_object" in info_markdown(seeing.info(60))
    seeing.close()
    ws = Workstation(session, "cy", SCHEME, blind=True)
    texts = []
    for f in range(N_FRAMES):
        i = ws.info(f)
        assert i.choices == "" and i.condition is None and i.cue is None and i.robot_pan_tilt_deg is None
        assert i.proposal is None and i.others_disagree == ()
        texts.append(info_markdown(i) + "\n" + codes_markdown(i))
    text = "\n".join(texts)
    for secret in ("choice", "left_object", "JA", "ja", "condition", "robot looks", "cue"):
        assert secret not in text, secret
    assert "stage **#1**" in texts[0] and "stage **#3**" in texts[JA_FRAME]  # stages by number, not name
    with pytest.raises(ValueError, match="--blind and --prefill cannot be used together"):
        ws.prefill = _proposals(session, 0.2)  # the estimator's proposals are not for a blind coder
    ws.close()
    with pytest.raises(ValueError, match="--blind and --prefill"):
        Workstation(session, "cy", SCHEME, blind=True, prefill=_proposals(session, 0.2))
    from gazewoz import main

    assert main(["code", str(session), "--coder", "cy", "--blind", "--prefill", "--rerun", "none"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--blind and --prefill cannot be used together" in err[0]
    assert not sidecar_path(session, "cy").exists()


def test_a_damaged_chunk_is_said_and_the_rest_still_codes(session: Path) -> None:
    first, last = damage_chunk(session, 1)
    ws = Workstation(session, "ann", SCHEME)
    ws.goto(first + 2)
    with pytest.raises(SessionError, match="damaged chunk"):
        ws.image()
    assert ws.info().problem is not None and "damaged chunk" in ws.info().problem
    ws.goto(last + 1)
    assert ws.image().shape[2] == 3 and ws.info().problem is None and ws.info().robot_pan_tilt_deg is not None
    ws.close()


def test_a_sidecar_of_another_session_is_refused(session: Path, tmp_path: Path) -> None:
    ws = Workstation(session, "ann", SCHEME)
    ws.hotkey("s")
    ws.close()
    other = coding_session(tmp_path / "other.mcap", n_frames=60)
    sidecar_path(session, "ann").rename(sidecar_path(other, "ann"))
    with pytest.raises(SessionError, match="made for another session"):
        Workstation(other, "ann", SCHEME)
    sidecar_path(other, "ann").write_text('{"format": "gazewoz.codes", "version": 1, "session": {}}')
    with pytest.raises(SessionError, match="damaged codes file"):
        Workstation(other, "ann", SCHEME)


CODER_LOOP = """
import sys
from pathlib import Path
from coding.workstation import Workstation
from pipelines.annotation.codes import load_scheme
ws = Workstation(Path(sys.argv[1]), "kim", load_scheme())
keys = "sadf"
for i in range(10_000):
    ws.hotkey(keys[i % 4])
    ws.goto((i + 1) % ws.timeline.n_frames)
    print(i + 1, flush=True)
"""


def test_a_kill_loses_at_most_the_label_being_entered(session: Path) -> None:
    p = subprocess.Popen([sys.executable, "-c", CODER_LOOP, str(session)], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    assert p.stdout is not None
    done = 0
    t_end = time.monotonic() + 60
    while done < 150 and time.monotonic() < t_end:
        done = int(p.stdout.readline())
    p.send_signal(signal.SIGKILL)
    p.wait()
    codes = load_codes(sidecar_path(session, "kim"))  # loads: never a half-written file
    coded = int(codes.tracks["gaze"].coded.sum())
    assert coded >= min(done, N_FRAMES)  # every label reported saved is there
    assert Session.open(session).streams  # and the recording is untouched


# -- Rerun tracks ---------------------------------------------------------------------------------


def test_codes_as_rerun_tracks_match_the_sidecar(session: Path, tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    from viewer.rerun_log import CodingReplay

    bob = Workstation(session, "bob", SCHEME)  # another coder, there before ann starts
    bob.hotkey("s")
    bob.step(30)
    bob.close()
    ws = Workstation(session, "ann", SCHEME)
    rrd = tmp_path / "ann.rrd"
    replay = CodingReplay(ws, "none", rrd)
    replay.start()
    for key, n in (("s", 4), ("a", 3), ("s", 1), ("f", 6)):
        ws.hotkey(key)
        ws.step(n)
    ws.goto(2)
    ws.hotkey("d")
    replay.flush()
    replay.close()
    assert track_from_rrd(rrd, "/codes/ann/gaze", N_FRAMES) == list(ws.snapshot().tracks["gaze"].code)
    looking = track_from_rrd(rrd, "/codes/ann/looking", N_FRAMES)
    assert looking == list(ws.snapshot().looking())
    entities = {ch.entity_path for ch in RrdReader(rrd).stream()}
    assert {"/camera/color", "/world/camera/depth", "/events", "/codes/bob/gaze", "/codes/disagreement"} <= entities
    consensus = track_from_rrd(rrd, "/codes/consensus/gaze", N_FRAMES)  # of ann's (none yet) and bob's codes
    assert consensus == [1] * 31 + [-1] * (N_FRAMES - 31)
    ws.close()


def test_a_blind_coders_rerun_replay_holds_nothing_derived_from_the_answer(session: Path, tmp_path: Path) -> None:
    """What Rerun is sent for a blind coder: no choices, cues, stage names, robot gaze or other coders."""
    from rerun.chunk import RrdReader

    from viewer.rerun_log import CodingReplay

    bob = Workstation(session, "bob", SCHEME)
    bob.hotkey("s")
    bob.step(30)
    bob.close()
    ws = Workstation(session, "cy", SCHEME, blind=True)
    rrd = tmp_path / "cy.rrd"
    replay = CodingReplay(ws, "none", rrd)
    replay.start()
    ws.hotkey("a")
    ws.step(2)
    replay.flush()
    replay.close()
    ws.close()
    texts, entities = [], set()
    for ch in RrdReader(rrd).stream():
        entities.add(ch.entity_path)
        if ch.entity_path == "/events" and not ch.is_static:
            rb = ch.to_record_batch()
            texts += [t for v in rb.column(rb.schema.names.index("TextLog:text")).to_pylist() for t in v]
    assert texts and all(t.startswith("stage #") for t in texts), texts
    words = " ".join(texts)
    assert not any(w in words for w in ("choice", "ja", "left_object", "stage1"))
    assert "/codes/cy/gaze" in entities
    hidden = ("/codes/bob", "/codes/consensus", "/codes/disagreement", "/signals/robot")
    assert not any(e.startswith(hidden) for e in entities)


def track_from_rrd(rrd: Path, entity: str, n_frames: int) -> list[int]:
    """A code track read back from a Rerun recording: the last row logged at each frame wins."""
    from rerun.chunk import RrdReader

    rows = []
    for ch in RrdReader(rrd).stream():
        if ch.entity_path != entity or ch.is_static:
            continue
        rb = ch.to_record_batch()
        names = rb.schema.names
        ids = rb.column(names.index("rerun.controls.RowId")).to_pylist()
        frames = rb.column(names.index("frame")).to_pylist()
        values = rb.column(names.index("Scalars:scalars")).to_pylist()
        rows += [(bytes(i), f, v[0]) for i, f, v in zip(ids, frames, values, strict=True)]
    out = [-1] * n_frames
    for _id, f, v in sorted(rows, key=lambda r: r[0]):  # RowIds (big-endian time, counter) sort in logging order
        out[f] = -1 if v != v else int(v)
    return out


def test_the_3d_view_of_a_frame(session: Path) -> None:
    ws = Workstation(session, "ann", SCHEME)
    view = ws.scene_frame(JA_FRAME + 2)
    assert view is not None and view.frame == JA_FRAME + 2 and len(view.points_m) > 0
    assert view.points_m.shape[1] == 3 and len(view.points_m) > 100
    assert view.head_pan_rad == pytest.approx(0.5)  # the recorded glance, from /joint_states
    ws.close()
    blind = Workstation(session, "cy", SCHEME, blind=True)
    view = blind.scene_frame(JA_FRAME + 2)
    assert view is not None and view.head_pan_rad == 0.0  # not even the robot's head gives the cue away
    blind.close()


def test_ui_callbacks_run_in_the_order_they_arrived_and_survive_a_failure() -> None:
    import asyncio
    import random
    import threading
    import time

    from viewer.callbacks import InOrder

    done: list[int] = []
    order = InOrder(threading.Lock(), "test-callbacks")

    def act(k: int) -> None:
        time.sleep(random.uniform(0, 0.003))  # slow, uneven work: a thread pool would reorder it
        if k == 7:
            raise ValueError("a failing action")
        done.append(k)

    callbacks = [order.wrap(act) for _ in range(40)]

    async def arrive() -> None:  # as viser awaits coroutine callbacks, message by message
        for k, cb in enumerate(callbacks):
            await cb(k)

    asyncio.run(arrive())
    order.drain()
    order.stop()
    assert done == [k for k in range(40) if k != 7]
