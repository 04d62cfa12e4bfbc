"""The scene of a recording (objects, robot or arrows device, in the base frame) and its condition.

A session records its scene (``SessionMetadata.landmarks``); a simulated session recorded before
sessions held it has its scenario rebuilt from the recorded configuration (same scenario, seed and
people: same places). Other recordings' objects are not known.
"""

from __future__ import annotations

from typing import Any

from pipelines.session.metadata import SceneLayout


def session_layout(session: Any) -> tuple[SceneLayout, str | None]:
    """The scene (objects, robot) and condition of a recording: its ``landmarks`` where the session
    holds them; an empty layout for other recordings (their objects are not known)."""
    cfg = (session.config or {}).get("sim")
    sim = cfg if isinstance(cfg, dict) and "scenario" in cfg else None
    if session.metadata.landmarks is not None:
        return session.metadata.landmarks, None if sim is None else sim.get("condition")
    if sim is None:
        return SceneLayout(), None
    return _rebuilt_sim_layout(sim)


def _rebuilt_sim_layout(cfg: dict[str, Any]) -> tuple[SceneLayout, str | None]:
    """Fallback for simulated sessions recorded before sessions held their landmarks: rebuild the
    scenario from the recorded configuration (same scenario, seed and people: same places)."""
    from pipelines.sim.people import population
    from pipelines.sim.scenarios import SCENARIOS

    try:
        cls = SCENARIOS[cfg["scenario"]]
        scn = cls(population(cfg.get("population", "test")), int(cfg.get("seed", 0)), 1.0, cfg.get("people"))
    except (KeyError, ValueError, TypeError):
        return SceneLayout(), None
    return scn.layout(), cfg.get("condition")
