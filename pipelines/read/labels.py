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
are known (box-choice, training identities; ``python benchmarks/bench_adapt.py --head-share``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from pipelines.angles import wrap_rad
from pipelines.annotation.codes import CoderCodes, Scheme
from pipelines.read.perception import Landmarks, read
from pipelines.read.s5_fusion import FEATURES_25, features

if TYPE_CHECKING:
    from pipelines.read.pipeline import Models
    from pipelines.session import Session
    from pipelines.session.metadata import SceneLayout

HEAD_SHARE = 0.6
"""θ of a head whose eyes are on an object, as a share of the head-to-object direction."""
HEAD_SHARE_SPREAD_DEG = 6.0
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


def object_direction_rad(head_m: tuple[float, float, float], obj_m: tuple[float, float, float]) -> float:
    """θ of a head facing ``obj_m`` squarely (sensor frame; 0 = facing the sensor, + = to its left),
    as ``s6_look.gaze_target`` measures facing."""
    to_sensor = np.arctan2(-head_m[1], -head_m[0])
    return float(wrap_rad(np.arctan2(obj_m[1] - head_m[1], obj_m[0] - head_m[0]) - to_sensor))


def coded_samples(
    frames: Iterable[tuple[object, object]],
    t_ns: NDArray[np.int64],
    code: NDArray[np.int16],
    scheme: Scheme,
    models: Models,
    targets: object = None,
) -> CodedDataset:
    """The participant's features and labels for the coded frames of one session. ``frames`` are the
    timeline camera's (depth, pose) in order, ``t_ns`` the timeline's frame times, ``code`` its
    looking-group code per frame; ``targets`` gives a frame's landmarks from its camera pose
    (``pipelines.read.perception.landmarks``; None: objects not placed)."""
    kinds, names = code_kinds(scheme)
    rows: list[tuple] = []
    n_no_estimate = n_unplaced = 0
    for r in read(frames, models, None):  # type: ignore[arg-type]
        f = int(np.searchsorted(t_ns, r.t_ns))
        if f >= len(t_ns) or t_ns[f] != r.t_ns or code[f] < 0:
            continue
        e = r.participant
        if e is None or e.yaw_rad is None or e.head_m is None or e.hss is None or e.fpye_rad is None:
            n_no_estimate += 1
            continue
        kind = int(kinds[code[f]])
        obj = np.nan
        if kind == OBJECT:
            where: Landmarks = targets(r.T_base_optical) if callable(targets) else {}
            if names[code[f]] in where:
                obj = object_direction_rad(e.head_m, where[names[code[f]]])
            else:
                kind, n_unplaced = OTHER, n_unplaced + 1
        g = features(e.fine_rad, e.fpye_rad, e.x_m, e.y_m, np.array(e.hss))
        rows.append((g, e.yaw_rad, e.yaw_std_rad, e.p_looking, kind, obj, r.t_ns))
    n_coded = int(np.sum(code >= 0))
    if not rows:
        empty = np.zeros((0, len(FEATURES_25)))
        z = np.zeros(0)
        return CodedDataset(
            empty, z, z, z, z.astype(np.int8), z, z.astype(np.int64), z.astype(np.int64), (), (), n_coded, 0,
            n_no_estimate, n_unplaced,
        )  # fmt: skip
    cols = list(zip(*rows, strict=True))
    return CodedDataset(
        np.stack(cols[0]),
        np.array(cols[1], float),
        np.array(cols[2], float),
        np.array(cols[3], float),
        np.array(cols[4], np.int8),
        np.array(cols[5], float),
        np.zeros(len(rows), np.int64),
        np.array(cols[6], np.int64),
        (),
        (),
        n_coded,
        0,
        n_no_estimate,
        n_unplaced,
    )


def coded_session(
    path: Path, models: Models, coder: str | None = None, layout_of: Callable[[Session], SceneLayout] | None = None
) -> CodedDataset:
    """``coded_samples`` of one session from its code sidecars (``coder``'s, or the consensus of
    all); ``layout_of`` gives its scene (where its objects are; None: not known). ValueError (the
    message starts with the path): no codes, codes of another scheme version, no such coder."""
    from pipelines.read.perception import landmarks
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
        data = coded_samples(frames, tl.t_ns, code, coders[0].scheme, models, targets)
    return dataclasses.replace(data, sessions=(str(path),), coders=(who,), n_dropped=dropped)
