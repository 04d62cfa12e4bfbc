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

from pipelines.annotation.codes import CoderCodes, Prefill, Scheme, Track, prefill_codes
from pipelines.read.model import load_models
from pipelines.read.perception import Reading, landmarks, read
from pipelines.read.pipeline import Models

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
) -> Prefill:
    """The proposals for the timeline's frames. ``layout`` is the session's scene (its objects give
    the gaze targets; none known: no targets); ``on_frame`` sees each depth frame's ``Reading`` (the
    coding page keeps its people for the 3D view). Without a usable model: ``ValueError``."""
    fusion, fine, status = load_models(model)
    if fusion is None:
        raise ValueError(f"the Read pipeline needs the head-yaw model: {status}")
    targets = (lambda T: landmarks(layout, T)) if layout.objects else None
    t, p, target, yaw = [], [], [], []
    n = len(s.depth(tl.camera))
    frames = tqdm(s.depth_with_pose(tl.camera), total=n, unit="frame", desc="prefill", disable=None)
    for r in read(frames, Models(fusion=fusion, fine=fine), targets):
        if on_frame is not None:
            on_frame(r)
        e = r.participant
        if e is None:
            continue
        t.append(r.t_ns)
        # unknown (NaN) rather than left out: a neighbouring frame's estimate must not stand in for it
        p.append(np.nan if e.p_looking is None else e.p_looking)
        target.append(e.target)
        yaw.append(np.degrees(e.yaw_rad) if e.yaw_rad is not None else np.nan)
    return prefill_codes(scheme, tl.t_ns, np.array(t, np.int64), np.array(p, float), target, np.array(yaw, float))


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
