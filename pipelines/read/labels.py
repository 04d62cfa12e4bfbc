"""Codes as labels for the Read pipeline: what a coder's gaze code says about the participant's head.

A coded frame of the scheme's looking group becomes one labelled sample of the participant (the
person nearest the robot, ``pipelines.read.perception``) whose head the camera sees whole:

- a Looking code (``robot``): Looking, and θ within the Looking band: an interval label for θ;
- an object code (``left_object``, ...) whose object the session's scene knows: Not Looking, and
  a weak label for θ: the head-to-object direction times ``HEAD_SHARE``, the share of a gaze shift
  people do with the head (the rest with the eyes, thesis §6.2.7), give or take ``HEAD_SHARE_SPREAD``;
- any other Not Looking code (``other``, or an object the scene does not place): Not Looking, and
  |θ| outside the band (censored).

Uncoded frames carry nothing. Several coders' codes are combined by majority (``consensus``):
frames where they tie (two coders who disagree) are dropped, and counted.

``HEAD_SHARE`` and its spread were measured on the simulator, where both the gaze target and the head
are known (box-choice, 120 s of training identities, 1,188 frames with the eyes on an object: 0.593 and
7.06°; ``python benchmarks/bench_adapt.py --head-share``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from pipelines.annotation.codes import CoderCodes, Scheme
from pipelines.read.perception import ParticipantRows
from pipelines.read.s5_fusion import FEATURES_25

if TYPE_CHECKING:
    from pipelines.read.pipeline import Models
    from pipelines.session import Session
    from pipelines.session.metadata import SceneLayout

HEAD_SHARE = 0.59
"""θ of a head whose eyes are on an object, as a share of the head-to-object direction."""
HEAD_SHARE_SPREAD_DEG = 7.1
"""The standard deviation of θ about ``HEAD_SHARE`` x the object's direction (degrees)."""

ROBOT, OBJECT, OTHER = 0, 1, 2
KINDS = ("robot", "object", "other")


@dataclass(frozen=True, eq=False)
class CodedDataset:
    """The participant's features and its coders' labels, one row per coded frame with an estimate.

    ``yaw_rad`` / ``std_rad`` / ``p_looking`` are the base model's own answer for the frame (what an
    adaptation corrects); ``object_yaw_rad`` is the head-to-object direction of object codes (NaN
    for the others), θ's weak label before ``HEAD_SHARE``; ``group`` indexes ``sessions`` (cross-
    validation is grouped by session: the people in them are not known)."""

    X: NDArray[np.float64]  # (N, 25), columns FEATURES_25
    yaw_rad: NDArray[np.float64]
    std_rad: NDArray[np.float64]
    p_looking: NDArray[np.float64]
    kind: NDArray[np.int8]  # ROBOT, OBJECT, OTHER
    object_yaw_rad: NDArray[np.float64]
    group: NDArray[np.int64]
    t_ns: NDArray[np.int64]
    sessions: tuple[str, ...] = ()
    coders: tuple[str, ...] = ()
    """Per session: who coded it ("ann+bob" for a consensus)."""
    n_coded: int = 0
    """Frames the coders coded (their consensus), with an estimate or not."""
    n_dropped: int = 0
    """Coded frames dropped because the coders disagreed (a tie of their votes)."""
    n_no_estimate: int = 0
    """Coded frames without an estimate of the participant's head (nobody there, head not seen whole)."""
    n_unplaced: int = 0
    """Object codes whose object the scene does not place: kept as Not Looking without a θ label."""
    base_model: str = ""
    """"<sha256> <path>" of the model whose answers ``yaw_rad`` ... are (its features, its θ_fine)."""
    feature_names: tuple[str, ...] = tuple(FEATURES_25)

    def __len__(self) -> int:
        return len(self.kind)

    @property
    def looking(self) -> NDArray[np.bool_]:
        return self.kind == ROBOT

    def counts(self) -> dict[str, int]:
        """Frames per label, and how many coded frames were not used and why."""
        c = {k: int(np.sum(self.kind == i)) for i, k in enumerate(KINDS)}
        return {
            **c,
            "coded": self.n_coded,
            "dropped_disagreement": self.n_dropped,
            "no_estimate": self.n_no_estimate,
            "object_not_placed": self.n_unplaced,
        }

    @classmethod
    def concat(cls, parts: list[CodedDataset]) -> CodedDataset:
        if not parts:
            raise ValueError("no coded sessions")
        if len({p.base_model.partition(" ")[0] for p in parts}) > 1:
            raise ValueError("parts collected with different base models")
        offsets = np.cumsum([0, *(len(p.sessions) for p in parts)])
        arrays = ("X", "yaw_rad", "std_rad", "p_looking", "kind", "object_yaw_rad")
        return cls(
            *(np.concatenate([getattr(p, f) for p in parts]) for f in arrays),
            np.concatenate([p.group + o for p, o in zip(parts, offsets, strict=False)]),
            np.concatenate([p.t_ns for p in parts]),
            tuple(s for p in parts for s in p.sessions),
            tuple(c for p in parts for c in p.coders),
            sum(p.n_coded for p in parts),
            sum(p.n_dropped for p in parts),
            sum(p.n_no_estimate for p in parts),
            sum(p.n_unplaced for p in parts),
            parts[0].base_model,
        )


def frame_labels(coders: list[CoderCodes], coder: str | None = None) -> tuple[NDArray[np.int16], int, str]:
    """The looking group's code per frame (-1 uncoded) from ``coder``'s codes, or the consensus of all
    (``coder`` None); with the frames dropped for disagreement and who coded. ValueError: no such
    coder, or a scheme without a looking group."""
    from pipelines.annotation.agreement import consensus_codes

    if not coders:
        raise ValueError("nobody has coded it yet")
    g = coders[0].scheme.looking_group
    if g is None:
        raise ValueError(f"scheme '{coders[0].scheme.name}' has no group that says which codes mean Looking")
    if coder is not None:
        chosen = [c for c in coders if c.coder == coder]
        if not chosen:
            raise ValueError(f"no codes of coder {coder!r} (coded by {', '.join(c.coder for c in coders)})")
        return chosen[0].tracks[g.name].code.astype(np.int16), 0, coder
    tracks = [c.tracks[g.name].code for c in coders]
    if len(coders) == 1:
        return tracks[0].astype(np.int16), 0, coders[0].coder
    ref = consensus_codes(coders).tracks[g.name].code
    anyone = np.any(np.stack(tracks) >= 0, axis=0)
    return ref.astype(np.int16), int(np.sum(anyone & (ref < 0))), "+".join(c.coder for c in coders)


def code_kinds(scheme: Scheme) -> tuple[NDArray[np.int8], tuple[str, ...]]:
    """Per looking-group code: its label kind (ROBOT, OBJECT, OTHER), and the code names."""
    g = scheme.looking_group
    assert g is not None
    kinds = [ROBOT if c.looking else OBJECT if c.name.endswith("_object") else OTHER for c in g.codes]
    return np.array(kinds, np.int8), g.names


def label_rows(rows: ParticipantRows, t_ns: NDArray[np.int64], code: NDArray[np.int16], scheme: Scheme) -> CodedDataset:
    """The coded frames of one session as labelled samples: ``rows`` are the participant's estimates
    (``perception.participant_rows``), ``t_ns`` the timeline's frame times, ``code`` its looking-group
    code per frame. Object codes take their direction from the rows' landmarks."""
    kinds, names = code_kinds(scheme)
    f = np.searchsorted(t_ns, rows.t_ns)
    on_frame = f < len(t_ns)
    on_frame[on_frame] = t_ns[f[on_frame]] == rows.t_ns[on_frame]
    c = np.where(on_frame, code[np.minimum(f, len(t_ns) - 1)], -1)
    use = (c >= 0) & rows.known
    kind = kinds[c[use]].copy()
    obj = np.full(len(kind), np.nan)
    column = {n: i for i, n in enumerate(rows.landmark_names)}
    lut = np.array([column.get(n, -1) for n in names])
    where = lut[c[use]]
    placed = (kind == OBJECT) & (where >= 0)
    obj[placed] = rows.landmark_yaw_rad[np.flatnonzero(use)[placed], where[placed]]
    placed &= np.isfinite(obj)
    unplaced = (kind == OBJECT) & ~placed
    kind[unplaced] = OTHER
    n_coded = int(np.sum(code >= 0))
    return CodedDataset(
        rows.X[use],
        rows.yaw_rad[use],
        rows.std_rad[use],
        rows.p_looking[use],
        kind.astype(np.int8),
        obj,
        np.zeros(int(use.sum()), np.int64),
        rows.t_ns[use],
        n_coded=n_coded,
        n_no_estimate=n_coded - int(use.sum()),
        n_unplaced=int(unplaced.sum()),
    )


def coded_session(
    path: Path, models: Models, coder: str | None = None, layout_of: Callable[[Session], SceneLayout] | None = None
) -> CodedDataset:
    """``coded_samples`` of one session from its code sidecars (``coder``'s, or the consensus of
    all); ``layout_of`` gives its scene (where its objects are; None: not known). ValueError (the
    message starts with the path): no codes, codes of another scheme version, no such coder."""
    from pipelines.read.perception import landmarks, participant_rows
    from pipelines.session import Session
    from pipelines.session.sidecar import find_sidecars, load_codes
    from pipelines.session.timeline import open_timeline

    found = find_sidecars(path)
    if not found:
        raise ValueError(f"{path}: nobody has coded it yet (no {path.stem}.codes.*.json)")
    with Session.open(path) as s:
        tl = open_timeline(s)
        try:
            coders = [load_codes(p, tl.ref) for p in found.values()]
            code, dropped, who = frame_labels(coders, coder)
        except ValueError as e:
            raise ValueError(f"{path}: {e}") from None
        layout = layout_of(s) if layout_of is not None else None
        targets = (lambda T: landmarks(layout, T)) if layout is not None and layout.objects else None
        frames = tqdm(s.depth_with_pose(tl.camera), total=tl.n_frames, unit="frame", desc=path.name, disable=None)
        data = label_rows(participant_rows(frames, models, targets), tl.t_ns, code, coders[0].scheme)
    return dataclasses.replace(data, sessions=(str(path),), coders=(who,), n_dropped=dropped)
