"""Simulated coders: a simulated session coded from its ground truth the way a careful human would.

A coder codes the participant's gaze target frame by frame (the scheme's looking group): the
truth's ``gaze_target`` (where the eyes are directed, ``/gazewoz/sim/truth``) mapped to the
scheme's codes. Real coders are not frame-exact at the change of a look: every boundary between
two looks moves by its own uniform integer in [-jitter, +jitter] frames, and a share ``flip`` of
the frames near a boundary (within ``NEAR_FRAMES`` of it) get the code of the look on the other
side. Two coders with different seeds have independent noise, so their agreement is that of two
careful people, not of one copied twice.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipelines.annotation.codes import UNCODED, CodeGroup, CoderCodes, Scheme, Track, load_scheme
from pipelines.messages import PersonTruth
from pipelines.session import Session
from pipelines.session.errors import SessionError
from pipelines.session.sidecar import check_coder, save_codes, sidecar_path
from pipelines.session.timeline import Timeline, open_timeline

TRUTH_TOPIC = "/gazewoz/sim/truth"
NEAR_FRAMES = 5
"""Frames either side of a boundary that a coder may code as the look on the other side."""


def target_codes(group: CodeGroup) -> dict[str, int]:
    """Index into ``group``'s codes per simulated gaze target: ``robot`` to the Looking code, object
    targets to the codes of that name where the scheme has them, anything else to ``other``."""
    names = group.names
    looking = [i for i, c in enumerate(group.codes) if c.looking]
    not_looking = [i for i, c in enumerate(group.codes) if c.looking is False]
    robot = names.index("robot") if "robot" in names else (looking[0] if looking else None)
    other = names.index("other") if "other" in names else (not_looking[0] if not_looking else None)
    if robot is None or other is None:
        raise ValueError(f"code group '{group.name}' needs a Looking code and a Not Looking code")
    out = {"robot": robot, "other": other}
    for obj in ("left_object", "right_object"):
        out[obj] = names.index(obj) if obj in names else other
    return out


def truth_codes(session: Session, timeline: Timeline, scheme: Scheme) -> np.ndarray:
    """The participant's true gaze target per timeline frame, as indices into the scheme's looking
    group (int16; -1 where no participant is in view at that frame).

    The participant is the truth's ``role == "participant"`` seen by the timeline's camera; where
    several are in view at once, the one nearest the camera."""
    group = scheme.looking_group
    if group is None:
        raise ValueError(f"scheme '{scheme.name}' has no group that says which codes mean Looking")
    lut = target_codes(group)
    if TRUTH_TOPIC not in session.topics:
        raise SessionError(f"{session.path}: no simulator ground truth ({TRUTH_TOPIC}): not a simulated session")
    codes = np.full(timeline.n_frames, UNCODED, np.int16)
    nearest = np.full(timeline.n_frames, np.inf)
    for m in session.messages([TRUTH_TOPIC]):
        if not (isinstance(m, PersonTruth) and m.role == "participant" and m.camera == timeline.camera and m.in_view):
            continue
        f = int(np.searchsorted(timeline.t_ns, m.t_ns))
        if f < timeline.n_frames and timeline.t_ns[f] == m.t_ns:  # truth is written per frame, at its time
            d = float(np.hypot(m.x_m, m.y_m))
            if d < nearest[f]:
                nearest[f], codes[f] = d, lut.get(m.gaze_target, lut["other"])
    return codes


def _boundaries(codes: np.ndarray) -> np.ndarray:
    """Frames b where a coded run starts right after a coded run of another code."""
    b = np.flatnonzero(codes[1:] != codes[:-1]) + 1
    return b[(codes[b - 1] != UNCODED) & (codes[b] != UNCODED)]


def _run_bounds(codes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, the first and one-past-last frame of the run it belongs to."""
    n = len(codes)
    change = np.flatnonzero(codes[1:] != codes[:-1]) + 1
    starts, ends = np.concatenate([[0], change]), np.concatenate([change, [n]])
    run = np.repeat(np.arange(len(starts)), ends - starts)
    return starts[run], ends[run]


def simulated_coder(
    codes: np.ndarray, rng: np.random.Generator, flip: float = 0.03, jitter_frames: int = 2
) -> np.ndarray:
    """``codes`` as a careful human would code them: boundaries jittered, a few frames near them flipped.

    Each boundary between two coded runs moves by an independent uniform integer in
    [-jitter_frames, +jitter_frames], never by more than keeps every run at least one frame long;
    then each frame within ``NEAR_FRAMES`` of a (moved) boundary takes, with probability ``flip``,
    the code of the run on the other side of the nearest boundary. Uncoded frames (-1) stay uncoded,
    and no code appears that was not in ``codes``."""
    codes = np.asarray(codes, np.int16)
    out = codes.copy()
    if len(codes) < 2:
        return out
    start, end = _run_bounds(codes)
    for b in _boundaries(codes):
        # at most half of either neighbouring run (less one frame), so moved boundaries never cross
        lo = -min(jitter_frames, (b - start[b - 1] - 1) // 2)
        hi = min(jitter_frames, (end[b] - b - 1) // 2)
        d = int(rng.integers(lo, hi + 1))
        if d > 0:
            out[b : b + d] = codes[b - 1]
        elif d < 0:
            out[b + d : b] = codes[b]
    moved = _boundaries(out)
    if flip <= 0 or len(moved) == 0:
        return out
    # each frame's nearest boundary in its own run: the one its run starts at or the one it ends at
    frames = np.arange(len(out))
    start, end = _run_bounds(out)
    k = np.searchsorted(moved, frames, side="right")
    prev, nxt = moved[np.maximum(k - 1, 0)], moved[np.minimum(k, len(moved) - 1)]
    d_prev = np.where((k > 0) & (start == prev), frames - prev + 1, len(out))
    d_next = np.where((k < len(moved)) & (end == nxt), nxt - frames, len(out))
    other = np.where(d_prev <= d_next, out[prev - 1], out[nxt])
    near = np.minimum(d_prev, d_next) <= NEAR_FRAMES
    chosen = near & (out != UNCODED) & (rng.random(len(out)) < flip)
    return np.where(chosen, other, out).astype(np.int16)


def code_from_truth(
    session_path: Path,
    coder: str,
    scheme_name: str = "thesis",
    flip: float = 0.03,
    jitter: int = 2,
    seed: int = 0,
) -> CoderCodes:
    """Code a simulated session from its truth as ``coder`` (``simulated_coder`` noise, seeded) and
    save it as that coder's sidecar: the looking group coded, the scheme's other groups left uncoded."""
    check_coder(coder)
    scheme = load_scheme(scheme_name)
    group = scheme.looking_group
    if group is None:
        raise ValueError(f"scheme '{scheme.name}' has no group that says which codes mean Looking")
    with Session.open(session_path) as s:
        tl = open_timeline(s)
        truth = truth_codes(s, tl, scheme)
    code = simulated_coder(truth, np.random.default_rng(seed), flip, jitter)
    empty = CoderCodes.empty(coder, scheme, tl.n_frames)
    track = Track(code, np.zeros(tl.n_frames, np.int8))  # source 0: typed by the coder
    codes = CoderCodes(coder, scheme, tl.n_frames, {**empty.tracks, group.name: track})
    save_codes(sidecar_path(session_path, coder), codes, tl.ref)
    return codes
