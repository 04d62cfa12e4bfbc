"""Prefilled codes from the Read pipeline: the session's depth run through ``pipelines.read.pipeline``.

The participant in each depth frame is the person nearest the robot. Their P(Looking) gives the
looking group's proposal; their gaze target (when the session's scene is known, as for the
synthetic world's recordings) says which Not Looking code. A participant whose head the camera
does not see whole (cut by the image's edge, too few points) gets no proposal for that frame: it
stays uncoded, not Not Looking. Everyone seen is kept for the page's 3D view (head-yaw arrow,
uncertainty wedge, Looking).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
from tqdm import tqdm

from pipelines.annotation.codes import Prefill, Scheme, prefill_codes
from pipelines.read.pipeline import Models, State, step
from pipelines.session import Session
from pipelines.session.timeline import Timeline
from viewer.frame import PersonView


def compute_prefill(
    s: Session, tl: Timeline, scheme: Scheme, model: Path | None = None
) -> tuple[Prefill, dict[int, tuple[PersonView, ...]]]:
    """The proposals, and the people the pipeline saw in each depth frame (by its ``t_ns``, in
    the robot's base frame, for the page's 3D view)."""
    from viewer.frame import session_layout
    from woz.perception import landmarks, load_models, perceive

    fusion, fine, status = load_models(model)
    if fusion is None:
        raise ValueError(f"--prefill needs the head-yaw model: {status}")
    layout, _condition = session_layout(s)
    models = Models(fusion=fusion, fine=fine)
    state = State()
    t, p, target, yaw = [], [], [], []
    views: dict[int, tuple[PersonView, ...]] = {}
    n = len(s.depth(tl.camera))
    frames = tqdm(s.depth_with_pose(tl.camera), total=n, unit="frame", desc="prefill", disable=None)
    for depth, pose in frames:
        T = pose.T_parent_child if pose is not None else None
        m = dataclasses.replace(models, landmarks_m=landmarks(layout, T) if layout.objects else {})
        state, estimates = step(m, state, depth, T)
        views[depth.t_ns] = perceive(estimates, T, depth.t_ns, state.frame).people
        if not estimates:
            continue
        e = min(estimates, key=lambda e: np.hypot(e.x_m, e.y_m))
        t.append(depth.t_ns)
        # unknown (NaN) rather than left out: a neighbouring frame's estimate must not stand in for it
        p.append(np.nan if e.p_looking is None else e.p_looking)
        target.append(e.target)
        yaw.append(np.degrees(e.yaw_rad) if e.yaw_rad is not None else np.nan)
    pf = prefill_codes(scheme, tl.t_ns, np.array(t, np.int64), np.array(p, float), target, np.array(yaw, float))
    return pf, views
