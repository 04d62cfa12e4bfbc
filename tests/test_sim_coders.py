"""Simulated coders: truth codes per frame, the coder noise model, and gazewoz sim code end to end."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.sim.coders import NEAR_FRAMES, simulated_coder

from .cli import gazewoz
from .synthetic import make_session

# codes as runs: (code, length); -1 is "no participant in view"
RUNS = st.lists(st.tuples(st.integers(-1, 3), st.integers(1, 12)), max_size=25)


def _codes(runs: list[tuple[int, int]]) -> np.ndarray:
    return np.repeat(np.array([c for c, _ in runs], np.int16), [n for _, n in runs]).astype(np.int16)


def _changes(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frames where the code changes, and the sequence of runs' codes."""
    at = np.flatnonzero(np.diff(c) != 0) + 1
    return at, c[np.concatenate([[0], at])] if len(c) else c


@settings(max_examples=200, deadline=None)
@given(RUNS, st.floats(0, 1), st.integers(0, 6), st.integers(0, 2**32 - 1))
def test_uncoded_frames_stay_uncoded_and_no_code_is_invented(runs, flip, jitter, seed) -> None:
    c = _codes(runs)
    out = simulated_coder(c, np.random.default_rng(seed), flip, jitter)
    assert out.dtype == np.int16 and out.shape == c.shape
    assert np.array_equal(out == -1, c == -1)
    assert set(out.tolist()) <= set(c.tolist())


@settings(max_examples=200, deadline=None)
@given(RUNS, st.integers(0, 6), st.integers(0, 2**32 - 1))
def test_without_flips_boundaries_move_by_at_most_the_jitter(runs, jitter, seed) -> None:
    c = _codes(runs)
    out = simulated_coder(c, np.random.default_rng(seed), 0.0, jitter)
    (at, seq), (at_out, seq_out) = _changes(c), _changes(out)
    assert np.array_equal(seq, seq_out)  # the same looks in the same order: none vanishes or appears
    assert len(at) == len(at_out) and (np.abs(at - at_out) <= jitter).all()


@settings(max_examples=100, deadline=None)
@given(RUNS, st.integers(0, 2**32 - 1))
def test_no_flip_and_no_jitter_is_the_truth(runs, seed) -> None:
    c = _codes(runs)
    assert np.array_equal(simulated_coder(c, np.random.default_rng(seed), 0.0, 0), c)


def test_the_noise_has_the_size_it_is_given() -> None:
    rng = np.random.default_rng(0)
    c = _codes([(int(k % 3), int(n)) for k, n in enumerate(rng.integers(20, 60, 2000))])
    at, _ = _changes(c)
    moved, _ = _changes(simulated_coder(c, np.random.default_rng(1), 0.0, 2))
    shift = moved - at
    assert set(np.unique(shift).tolist()) == {-2, -1, 0, 1, 2}
    assert np.mean(np.abs(shift)) == pytest.approx(1.2, abs=0.1)  # uniform on -2..2
    flipped = simulated_coder(c, np.random.default_rng(1), 0.2, 0) != c
    near = np.zeros(len(c), bool)
    for b in at:
        near[b - NEAR_FRAMES : b + NEAR_FRAMES] = True
    assert not flipped[~near].any()  # flips only near a change of look
    assert flipped[near].mean() == pytest.approx(0.2, abs=0.02)


# -- gazewoz sim code --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def drinks(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """6 s of ja-drinks: its participant changes look about once a second (box-choice: every few seconds)."""
    out = tmp_path_factory.mktemp("coders") / "drinks.mcap"
    r = gazewoz("sim", "record", "ja-drinks", "--seconds", "6", "--seed", "1", "--out", str(out))
    assert r.returncode == 0, r.stderr
    return out


def test_sim_code_round_trip(drinks: Path) -> None:
    from sklearn.metrics import cohen_kappa_score

    from pipelines.annotation.codes import load_scheme
    from pipelines.session import Session
    from pipelines.session.sidecar import find_sidecars, load_codes
    from pipelines.session.timeline import open_timeline
    from pipelines.sim.coders import truth_codes

    for coder, seed in (("ann", "1"), ("bob", "2")):
        r = gazewoz("sim", "code", str(drinks), "--coder", coder, "--seed", seed)
        assert r.returncode == 0, r.stderr
        assert f"{coder}: coded 180 of 180 frames" in r.stdout and "differ from the truth" in r.stdout
    scheme = load_scheme()
    with Session.open(drinks) as s:
        tl = open_timeline(s)
        truth = truth_codes(s, tl, scheme)
        targets = {m.gaze_target for m in s.messages(["/gazewoz/sim/truth"]) if m.role == "participant"}
    assert (truth >= 0).all() and len(targets) >= 3  # the participant is in view throughout and looks around
    codes = {c: load_codes(p, tl.ref) for c, p in find_sidecars(drinks).items() if c in ("ann", "bob")}
    assert set(codes) == {"ann", "bob"}
    gaze = {c: k.tracks["gaze"].code for c, k in codes.items()}
    for c, k in codes.items():
        assert all(not t.coded.any() for g, t in k.tracks.items() if g != "gaze")
        assert (gaze[c] >= 0).sum() == (truth >= 0).sum()
        assert 0.005 < np.mean(gaze[c] != truth) < 0.08, c  # a few % off, as a careful person
        assert np.array_equal(k.looking() == 1, gaze[c] == scheme.group("gaze").index("robot"))
    kappa = cohen_kappa_score(gaze["ann"], gaze["bob"])
    assert 0.7 < kappa < 1
    names = codes["ann"].names("gaze")
    assert set(names) <= {"robot", "left_object", "right_object", "other"}


def test_sim_code_refuses_bad_input(drinks: Path, tmp_path: Path) -> None:
    plain = make_session(tmp_path / "plain.mcap")
    no_looking = tmp_path / "nolook.toml"
    no_looking.write_text(
        'name = "nolook"\n[[groups]]\nname = "point"\nlabel = "Pointing"\n'
        '[[groups.codes]]\nname = "left"\nlabel = "Left"\nhotkey = "z"\n'
    )
    assert gazewoz("sim", "code", str(drinks), "--coder", "cy").returncode == 0
    for args, says in (
        ([str(plain), "--coder", "cy"], "no simulator ground truth"),
        ([str(drinks), "--coder", "cy"], "has coded this session already"),
        ([str(drinks), "--coder", "dee", "--scheme", str(no_looking)], "no group that says which codes mean Looking"),
        ([str(drinks), "--coder", "consensus"], "reserved"),
        ([str(drinks), "--coder", "dee", "--flip", "2"], "--flip"),
        ([str(tmp_path / "missing.mcap"), "--coder", "dee"], "missing.mcap"),
    ):
        r = gazewoz("sim", "code", *args)
        assert r.returncode == 2 and says in r.stderr, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert not (tmp_path / "plain.codes.cy.json").exists() and not drinks.with_name("drinks.codes.dee.json").exists()
    r = gazewoz("sim", "code", str(drinks), "--coder", "cy", "--force", "--seed", "5")
    assert r.returncode == 0, r.stderr
