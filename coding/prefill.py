"""The prefill as the coding page shows it: ``pipelines.read.prefill``'s proposals, and the
people the pipeline saw in each depth frame for the page's 3D view (head-yaw arrow, uncertainty
wedge, Looking; the participant marked).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from pipelines.annotation.codes import Prefill, Scheme
from pipelines.read.perception import ParticipantRows, Reading
from pipelines.read.prefill import compute_prefill as proposals
from pipelines.session import Session
from pipelines.session.timeline import Timeline
from pipelines.sim.layout import session_layout
from viewer.frame import PersonView, person_views


def compute_prefill(
    s: Session,
    tl: Timeline,
    scheme: Scheme,
    model: Path | None = None,
    keep_rows: Callable[[ParticipantRows, Any], None] | None = None,
) -> tuple[Prefill, dict[int, tuple[PersonView, ...]]]:
    """The proposals, and the people the pipeline saw in each depth frame (by its ``t_ns``, in
    the robot's base frame, for the page's 3D view); ``keep_rows`` is given the participant's rows
    and the fusion that read them (what "adapt" refits on, ``coding.adapting``)."""
    views: dict[int, tuple[PersonView, ...]] = {}

    def keep(r: Reading) -> None:
        who = None if r.participant is None else r.participant.person
        views[r.t_ns] = person_views(r.estimates, r.T_base_optical, who)

    layout, _condition = session_layout(s)
    return proposals(s, tl, scheme, layout, model, keep, keep_rows), views
