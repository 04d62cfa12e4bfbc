"""The workstation's "adapt": the prefill refitted to the coder's codes so far, proposing again for
the frames not yet coded (coding.adapting, Workstation.adapt), and the acceptance rate of proposals."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from coding.adapting import Acceptance, Adapter
from coding.page_text import codes_markdown
from coding.workstation import CHANGED, CONFIRMED, Workstation
from pipelines.annotation.codes import UNCODED, Prefill, load_scheme
from pipelines.read.adapt import MIN_PER_CLASS, AdaptedFusion, adapt
from pipelines.read.labels import label_rows
from pipelines.read.model import load_models
from pipelines.read.perception import ParticipantRows
from pipelines.read.prefill import proposals
from pipelines.read.s6_look import LookConfig, p_looking
from pipelines.session import Session
from pipelines.session.sidecar import sidecar_path
from pipelines.session.timeline import open_timeline

from .coding_helpers import coding_session

SCHEME = load_scheme()
GAZE = SCHEME.group("gaze")
ROBOT, OTHER = GAZE.index("robot"), GAZE.index("other")


@pytest.fixture(scope="module")
def base() -> Any:
    fusion, _fine, status = load_models()
    assert fusion is not None, status
    return fusion


def synthetic_rows(base: Any, t_ns: np.ndarray, yaw_deg: np.ndarray, seed: int = 0) -> ParticipantRows:
    """The participant's rows at ``t_ns``, their head turned ``yaw_deg`` (features as the fusion's:
    θ_fine, FPYE, FPYE' near θ, a position 1-3 m ahead, a small head-to-shoulder signature), with
    ``base``'s answer as the prefill would have read it."""
    rng = np.random.default_rng(seed)
    n = len(t_ns)
    yaw = np.radians(yaw_deg)
    X = np.zeros((n, 25))
    X[:, 0] = np.where(rng.random(n) < 0.5, yaw + rng.normal(0, 0.03, n), np.nan)
    X[:, 1], X[:, 2] = yaw + rng.normal(0, 0.05, n), -yaw + rng.normal(0, 0.05, n)
    X[:, 3], X[:, 4] = rng.uniform(1, 3, n), rng.uniform(-0.5, 0.5, n)
    X[:, 5:] = rng.normal(0, 0.01, (n, 20))
    mu, sd = base.predict(X, return_std=True)
    p = np.array([p_looking(m, s, LookConfig()) for m, s in zip(mu, sd, strict=True)])
    return ParticipantRows(np.asarray(t_ns, np.int64), X, mu, sd, p, ("",) * n, (), np.zeros((n, 0)))


@pytest.fixture
def coded(tmp_path: Path, base: Any) -> Iterator[Workstation]:
    """A 90-frame session with a prefill from synthetic rows (heads ahead in frames 0-29, turned
    25-40° in 30-59, anything in 60-89) and its adapter."""
    session = coding_session(tmp_path / "p03.mcap")
    with Session.open(session) as s:
        t = open_timeline(s).t_ns
    rng = np.random.default_rng(1)
    yaw = np.concatenate([rng.uniform(-5, 5, 30), rng.uniform(25, 40, 30), rng.uniform(-40, 40, 30)])
    rows = synthetic_rows(base, t, yaw)
    ws = Workstation(session, "pat", SCHEME, prefill=proposals(rows, SCHEME, t, base))
    ws.adapter = Adapter(rows, base=base)
    yield ws
    ws.close()


def _code(ws: Workstation, frames: range, code: int) -> None:
    for f in frames:
        ws.goto(f)
        ws.label("gaze", GAZE.codes[code].name)


def test_the_acceptance_rate_overall_and_since_the_last_adapt(coded: Workstation) -> None:
    ws = coded
    assert ws.acceptance() == Acceptance(0, 0) and ws.info().acceptance == Acceptance(0, 0)
    assert "proposals: none decided yet" in codes_markdown(ws.info())
    shown = ws.prefill.code.copy()  # type: ignore[union-attr]
    ws.step(1)  # leaving frame 0 uncoded confirms its proposal
    _code(ws, range(1, 30), ROBOT)
    _code(ws, range(30, 60), OTHER)
    ws.goto(60)
    ws.label("gaze", "robot")
    ws.step(5)  # carried onto 61-65: manual, not a decision about a proposal
    coded_ = np.arange(66)
    yes = int(np.sum(shown[coded_] == ws.tracks["gaze"].code[coded_]))
    assert yes == 1 + int(np.sum(shown[1:30] == ROBOT)) + int(np.sum(shown[30:60] == OTHER)) + (shown[60] == ROBOT)
    a = ws.acceptance()
    assert a == Acceptance(yes, 61 - yes) and a.rate == pytest.approx(yes / 61)
    assert f"proposals: {100 * yes / 61:.0f} % accepted ({yes} confirmed, {61 - yes} changed)" in codes_markdown(
        ws.info()
    )
    ws.adapt()
    a = ws.acceptance()
    assert (a.confirmed, a.changed, a.confirmed_since, a.changed_since, a.adapts) == (yes, 61 - yes, 0, 0, 1)
    assert "since the last adapt: none decided yet" in codes_markdown(ws.info())
    new = ws.prefill.code  # type: ignore[union-attr]
    ws.goto(70)
    ws.label("gaze", GAZE.codes[new[70]].name)  # the new proposal, confirmed
    ws.goto(71)
    ws.label("gaze", GAZE.codes[(new[71] + 1) % len(GAZE.codes)].name)  # changed
    ws.goto(5)
    ws.label("gaze", "left_object")  # a frame decided before the adapt, decided again now: changed
    assert ws.tracks["gaze"].source[5] == CHANGED and ws.tracks["gaze"].source[70] == CONFIRMED
    a = ws.acceptance()
    was_yes = shown[5] == ROBOT  # frame 5 had been confirmed (robot proposed) or changed before
    assert (a.confirmed_since, a.changed_since) == (1, 2)
    assert (a.confirmed, a.changed) == (yes + 1 - was_yes, 61 - yes + 2 - (1 - was_yes))
    assert a.rate_since == pytest.approx(1 / 3)
    assert "since the last adapt: 33 % accepted (1 confirmed, 2 changed)" in codes_markdown(ws.info())


def test_adapt_refuses_too_few_frames_of_a_class_and_without_a_prefill(coded: Workstation, tmp_path: Path) -> None:
    ws = coded
    before = ws.prefill
    _code(ws, range(0, 30), ROBOT)
    _code(ws, range(30, 30 + MIN_PER_CLASS - 1), OTHER)
    with pytest.raises(ValueError, match=f"cannot adapt yet: 30 frames coded Looking and {MIN_PER_CLASS - 1} Not"):
        ws.adapt()
    assert ws.prefill is before and ws.adapts == 0 and ws.acceptance().adapts == 0  # type: ignore[union-attr]
    _code(ws, range(49, 50), OTHER)
    assert ws.adapt().not_looking == MIN_PER_CLASS  # one more: enough
    other = coding_session(tmp_path / "p04.mcap")
    for w in (Workstation(other, "ann", SCHEME), Workstation(other, "cy", SCHEME, blind=True)):
        with pytest.raises(ValueError, match="adapting needs the prefill's estimates"):
            w.adapt()
        assert w.acceptance() is None and w.info().acceptance is None
        w.close()


def test_the_base_models_answer_is_computed_once(
    coded: Workstation, base: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    ws = coded
    _code(ws, range(0, 30), ROBOT)
    _code(ws, range(30, 60), OTHER)
    first = ws.adapt()
    calls: list[int] = []
    real = type(base).predict
    monkeypatch.setattr(type(base), "predict", lambda self, X, **kw: calls.append(len(X)) or real(self, X, **kw))
    _code(ws, range(60, 62), ROBOT)
    second = ws.adapt()
    assert calls == [] and second.frames == first.frames + 2  # proposing again reused the rows' answer
    assert isinstance(ws.adapted, AdaptedFusion) and ws.adapted.base is base  # from the base, not the last adapt


def test_adapt_reproposes_only_the_uncoded_frames_from_the_adapted_model(box: tuple[Path, Any], tmp_path: Path) -> None:
    """On a simulated session with the page's own prefill (its rows kept), a coder codes from the
    truth; adapting keeps every code and proposes for the rest what the adapted model says."""
    from coding.prefill import compute_prefill

    session = shutil.copy(box[0], tmp_path / "box.mcap")
    truth = box[1]
    ws = Workstation(session, "ann", SCHEME)
    kept: list[tuple[ParticipantRows, Any]] = []
    ws.prefill, ws.people = compute_prefill(ws.session, ws.timeline, SCHEME, None, lambda *a: kept.append(a))
    ((rows, fusion),) = kept
    ws.adapter = Adapter(rows, base=fusion)  # the fusion that read the rows: the model is not loaded again
    t = ws.timeline.t_ns
    shown = ws.prefill.code.copy()
    for f in range(80, 200):  # the truth, frame by frame: confirming the proposals it agrees with
        ws.goto(f)
        if shown[f] == truth[f]:
            ws.step(1)
        else:
            ws.label("gaze", GAZE.codes[truth[f]].name)
    ws.goto(200)
    ws.label("gaze", GAZE.codes[truth[200]].name)
    ws.step(12)  # carried onto 201-212
    before = ws.snapshot()
    stored = sidecar_path(session, "ann").read_bytes()
    old = ws.prefill
    res = ws.adapt()
    after = ws.snapshot()
    for g in before.tracks:  # coded frames keep their codes; nothing is written
        np.testing.assert_array_equal(after.tracks[g].code, before.tracks[g].code)
        np.testing.assert_array_equal(after.tracks[g].source, before.tracks[g].source)
    assert sidecar_path(session, "ann").read_bytes() == stored
    code = before.tracks["gaze"].code
    coded_ = code != UNCODED
    new = ws.prefill
    assert isinstance(new, Prefill) and new is not old and int(coded_.sum()) == 133
    for a, b in ((new.code, old.code), (new.confidence, old.confidence)):
        np.testing.assert_array_equal(a[coded_], b[coded_])  # the proposals they were coded against
    # the uncoded frames: what the adapted model proposes, computed here from the base model afresh
    data = label_rows(rows, t, code, SCHEME)
    adapted, record = adapt(ws.adapter.base, data)
    expect = proposals(rows, SCHEME, t, adapted)
    todo = ~coded_
    np.testing.assert_array_equal(new.code[todo], expect.code[todo])
    np.testing.assert_allclose(new.confidence[todo], expect.confidence[todo], rtol=1e-6)
    has = todo & (old.code != UNCODED)
    assert np.abs(new.confidence[has] - old.confidence[has]).max() > 0.01  # not the base model's proposals
    assert res.frames == len(data) > 2 * MIN_PER_CLASS and res.looking == int(data.looking.sum())
    assert res.looking >= MIN_PER_CLASS and res.not_looking == len(data) - res.looking >= MIN_PER_CLASS
    assert res.reproposed == int(np.sum(todo & (expect.code != UNCODED))) > 0
    assert res.changed == int(np.sum(todo & (expect.code != old.code)))
    assert ws.adapt_record == record and 0 < res.seconds < 60
    line = res.line()
    assert line.startswith(f"adapted on {res.frames} frames (L {res.looking} / !L {res.not_looking}); re-proposed")
    assert f"{res.reproposed} uncoded frames, {res.changed} changed; " in line and line.endswith(" s")
    # the acceptance rate counts what was confirmed and changed, not the frames carried onto
    src = after.tracks["gaze"].source
    assert ws.acceptance() == Acceptance(int(np.sum(src == CONFIRMED)), int(np.sum(src == CHANGED)), adapts=1)
    assert int(np.sum(src == CONFIRMED)) + int(np.sum(src == CHANGED)) == 121  # 80-200, each shown a proposal
    ws.close()


@pytest.fixture(scope="module")
def box(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, np.ndarray]:
    """A simulated box-choice session and the looking group's code per frame from its truth
    (robot where the participant looks at the robot, other where not; -1 where nobody is there)."""
    from gazewoz import main

    path = tmp_path_factory.mktemp("box") / "box.mcap"
    assert main(["sim", "record", "box-choice", "--seconds", "8", "--seed", "3", "--out", str(path)]) == 0
    with Session.open(path) as s:
        tl = open_timeline(s)
        truth = np.full(tl.n_frames, UNCODED)
        for m in s.messages(["/gazewoz/sim/truth"]):
            if m.role == "participant" and m.camera == tl.camera:
                f = int(np.searchsorted(tl.t_ns, m.t_ns))
                if f < tl.n_frames and tl.t_ns[f] == m.t_ns:
                    truth[f] = ROBOT if m.looking else OTHER
    assert (truth[80:213] != UNCODED).all()
    return path, truth
