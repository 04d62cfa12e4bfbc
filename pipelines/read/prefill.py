"""Prefilled codes from the Read pipeline: the session's depth run through ``pipelines.read.perception``.

The proposals of a depth frame come from its participant (the person nearest the robot, the
rule of ``pipelines.read.perception``). Their P(Looking) gives the looking group's proposal;
their gaze target (when the session's scene is known, as for the synthetic world's recordings)
says which Not Looking code. A participant whose head the camera does not see whole (cut by the
image's edge, too few points) gets no proposal for that frame: it stays uncoded, not Not Looking.

``estimator_coder`` gives the same proposals as one more coder (``ESTIMATOR``), so that agreement
measures the estimator against the coders the way it measures coders against each other.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from tqdm import tqdm

from pipelines.angles import wrap_rad
from pipelines.annotation.codes import CoderCodes, Prefill, Scheme, Track, prefill_codes
from pipelines.read.adapt import AdaptedFusion
from pipelines.read.model import load_models
from pipelines.read.perception import ParticipantRows, Reading, landmarks, participant_rows
from pipelines.read.pipeline import Models
from pipelines.read.s5_fusion import HyeFusion
from pipelines.read.s6_look import LookConfig, nearest_target, p_looking

if TYPE_CHECKING:
    from pipelines.session import Session
    from pipelines.session.metadata import SceneLayout
    from pipelines.session.timeline import Timeline

ESTIMATOR = "estimator"
"""The coder name the Read pipeline's codes go by in agreement."""


def compute_prefill(
    s: Session,
    tl: Timeline,
    scheme: Scheme,
    layout: SceneLayout,
    model: Path | None = None,
    on_frame: Callable[[Reading], None] | None = None,
    keep_rows: Callable[[ParticipantRows, HyeFusion | AdaptedFusion], None] | None = None,
) -> Prefill:
    """The proposals for the timeline's frames. ``layout`` is the session's scene (its objects give
    the gaze targets; none known: no targets); ``on_frame`` sees each depth frame's ``Reading`` (the
    coding page keeps its people for the 3D view), ``keep_rows`` the participant's rows and the model's
    fusion that read them (the coding page adapts it on them). Without a usable model: ``ValueError``."""
    fusion, fine, status = load_models(model)
    if fusion is None:
        raise ValueError(f"the Read pipeline needs the head-yaw model: {status}")
    targets = (lambda T: landmarks(layout, T)) if layout.objects else None
    n = len(s.depth(tl.camera))
    frames = tqdm(s.depth_with_pose(tl.camera), total=n, unit="frame", desc="prefill", disable=None)
    rows = participant_rows(frames, Models(fusion=fusion, fine=fine), targets, on_frame)
    if keep_rows is not None:
        keep_rows(rows, fusion)
    return proposals(rows, scheme, tl.t_ns)


def answers(
    rows: ParticipantRows,
    fusion: HyeFusion | AdaptedFusion | None = None,
    look: LookConfig | None = None,
    base: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """(P(Looking), θ, gaze target) of each row: as read (``fusion`` None), or as ``fusion`` (an
    adapted one, say) answers the same features; NaN and "" where the head was not seen whole.
    ``base``: an adapted fusion's base answer (θ̂, σ̂) for the known rows, when already computed."""
    if fusion is None:
        return rows.p_looking, rows.yaw_rad, list(rows.target)
    look = look or LookConfig()
    known = rows.known
    p, yaw = np.full(len(rows), np.nan), np.full(len(rows), np.nan)
    if known.any():
        if isinstance(fusion, AdaptedFusion):
            yaw[known], _std, p[known] = fusion.estimate(rows.X[known], base)
        else:
            yaw[known], std = fusion.predict(rows.X[known], return_std=True)
            p[known] = [p_looking(y, sd, look) for y, sd in zip(yaw[known], std, strict=True)]
    target = [""] * len(rows)
    if rows.landmark_names:
        off = wrap_rad(rows.landmark_yaw_rad - yaw[:, None])
        for i in np.flatnonzero(known):
            target[i] = nearest_target(rows.landmark_names, off[i], look)
    return p, yaw, target


def proposals(
    rows: ParticipantRows,
    scheme: Scheme,
    frame_t_ns: np.ndarray,
    fusion: HyeFusion | AdaptedFusion | None = None,
    base: tuple[np.ndarray, np.ndarray] | None = None,
) -> Prefill:
    """The prefill of the frames at ``frame_t_ns`` from the participant's rows, as read or as
    ``fusion`` answers them (``answers``, ``base`` as there)."""
    p, yaw, target = answers(rows, fusion, base=base)
    # unknown (NaN) rather than left out: a neighbouring frame's estimate must not stand in for it
    return prefill_codes(scheme, frame_t_ns, rows.t_ns, p, target, np.degrees(yaw))


def estimator_coder(
    s: Session, tl: Timeline, scheme: Scheme, layout: SceneLayout, model: Path | None = None, name: str = ESTIMATOR
) -> CoderCodes:
    """The Read pipeline as a coder of the timeline's frames: the looking group coded with its
    proposals (Looking, or which Not Looking code), uncoded where it has no estimate; the scheme's
    other frame groups uncoded. Without a usable model: ``ValueError``."""
    pre = compute_prefill(s, tl, scheme, layout, model)
    codes = CoderCodes.empty(name, scheme, tl.n_frames)
    track = Track(pre.code.astype(np.int16), np.zeros(tl.n_frames, np.int8))
    return CoderCodes(name, scheme, tl.n_frames, {**codes.tracks, pre.group: track})


def looking_against_codes(
    path: Path, model: Path | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """Per frame of a coded session: the estimator's P(Looking) (NaN: no estimate) and its decision
    (the prefill's), the coders' Looking (their consensus when several coded it, ties not coded:
    1, 0, -1), and who coded it. No coder's sidecar, or no usable model: ``ValueError``."""
    from pipelines.annotation.agreement import consensus_codes
    from pipelines.session import Session
    from pipelines.session.metadata import SceneLayout
    from pipelines.session.sidecar import find_sidecars, load_codes
    from pipelines.session.timeline import open_timeline

    found = find_sidecars(path)
    if not found:
        raise ValueError(f"{path}: nobody has coded it yet (no {path.stem}.codes.*.json)")
    with Session.open(path) as s:
        tl = open_timeline(s)
        coders = [load_codes(p, tl.ref) for p in found.values()]
        ref = consensus_codes(coders) if len(coders) > 1 else coders[0]
        scheme = coders[0].scheme
        # Looking or not is all that is compared: where else the participant looks is not needed
        pre = compute_prefill(s, tl, scheme, SceneLayout(), model)
    looking = np.array([c.looking is True for c in scheme.group(pre.group).codes])
    has = pre.code >= 0
    is_looking = np.zeros(len(pre.code), bool)
    is_looking[has] = looking[pre.code[has]]
    p_looking = np.where(has, np.where(is_looking, pre.confidence, 1.0 - pre.confidence), np.nan)
    return p_looking.astype(float), is_looking, ref.looking(), list(found)
