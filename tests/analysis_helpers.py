"""Simulated sessions for the analysis tests, rendered at a tiny resolution.

The analysis reads the protocol, the cues and the ground truth, never the pixels, so the
scenario runs unchanged (same behaviour, events and truth as ``gazewoz sim record``) with its
cameras at 64×48 showing a flat wall instead of a ray-cast 640×480 scene: a minute of
simulation takes a few seconds instead of a minute.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from pipelines.messages import CameraIntrinsics, Transform
from pipelines.session import SessionMetadata, SessionWriter
from pipelines.sim.run import T0_NS, SimConfig, Simulation
from pipelines.sim.world import Frame

TINY = CameraIntrinsics(width=64, height=48, fx=57.6, fy=57.6, cx=32.0, cy=24.0)


def fast_record(
    out: Path,
    scenario: str,
    seconds: float,
    seed: int = 0,
    condition: str | None = None,
    people: int | None = None,
    participant_id: str = "",
) -> Simulation:
    """``sim.run.record`` with tiny cameras; returns the finished simulation (its agents' plans)."""
    cfg = SimConfig(scenario, seconds, seed, condition=condition, people=people)
    sim = Simulation(cfg)
    scn = sim.scenario
    scn.rigs = [dataclasses.replace(r, intrinsics=TINY) for r in scn.rigs]
    wall = Frame(
        np.full((TINY.height, TINY.width), 3000, np.uint16),
        np.full((TINY.height, TINY.width, 3), 128, np.uint8),
        np.full((TINY.height, TINY.width), -1, np.int16),
    )

    def render(*_a: Any, **_k: Any) -> Frame:
        return wall

    sim.world.render = render  # type: ignore[method-assign]
    meta = SessionMetadata(
        participant_id=participant_id,
        protocol=scenario,
        condition=scn.condition,
        seed=seed,
        source=f"sim:{scenario}",
        start_time_ns=T0_NS,
    )
    with SessionWriter(out, meta, atomic=True) as w:
        for m in sim.static_messages():
            w.write(m, topic="/tf_static", block=True)
        for step in sim.frames():
            for m in step.messages:
                w.write(m, topic="/tf" if isinstance(m, Transform) else None, block=True)
    return sim
