"""The live loop's cue gate: a cue held back until the participant is Looking (or in the interaction
zone) for long enough, and fired, replaced by its fallback, or left to the wizard when it times out.

The gate's decisions are the core's (``pipelines.study.cues.gate_step``); this part holds the one
armed cue, feeds it each perception, records every decision (``CueGate``), and keeps the cue that
timed out until the wizard decides (``TIMEOUT_CHOICES``). What the cue then does is the cue
manager's (``woz.live.cues``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pipelines.messages import CueGate
from pipelines.study.cues import Cue, GateConfig, GateDecision, GateState, gate_start, gate_step
from viewer.frame import PersonView

from ..robot import Robot
from .journal import Journal


@dataclass
class Armed:
    """The cue the gate holds back."""

    cue_id: str
    cue: Cue
    cfg: GateConfig
    state: GateState
    source: str
    last: GateDecision | None = None


@dataclass(frozen=True)
class TimedOut:
    """A gated cue whose gate timed out, until the wizard decides (or the stage moves on)."""

    cue_id: str
    cue: Cue
    cfg: GateConfig
    waited_s: float


class Gate:
    """At most one armed cue, and at most one that timed out."""

    def __init__(self, journal: Journal, robot: Robot) -> None:
        self.journal = journal
        self.robot = robot
        self.armed: Armed | None = None
        self.timed_out: TimedOut | None = None

    def arm(self, t: int, cue_id: str, cue: Cue, cfg: GateConfig, source: str) -> None:
        self.armed = Armed(cue_id, cue, cfg, gate_start(t), source)
        self.journal.record(
            CueGate(
                t, cue_id, cue.name, "armed", cfg.condition, cfg.p_threshold, cfg.hold_ms, cfg.timeout_s, cfg.fallback
            )
        )

    def stalled(self, now: int) -> bool:
        """An armed cue has had no perception for a while (the sensor stalled): it must still time out."""
        a = self.armed
        if a is None:
            return False
        last = a.state.last_ns if a.state.last_ns is not None else a.state.started_ns
        return now - last > 0.5e9

    def sample(self, t: int, q: PersonView | None) -> tuple[Armed, GateDecision] | None:
        """The participant as perceived at ``t`` (None: nobody): the armed cue and the gate's decision
        when it has one (the cue is then no longer armed, and the decision recorded), else None."""
        a = self.armed
        assert a is not None
        if t < (a.state.last_ns if a.state.last_ns is not None else a.state.started_ns):
            return None  # a frame from before the cue was armed
        # a head the camera does not see whole is unknown: no Looking sample, the gate waits on
        p_look = None if q is None or q.head_status else q.p_looking
        a.state, d = gate_step(a.cfg, a.state, t, p_look, q is not None and q.zone is not None)
        a.last = d
        if d.status == "waiting":
            return None
        self.armed = None
        self._record_decision(t, a, d, q)
        return a, d

    def _record_decision(self, t: int, a: Armed, d: GateDecision, q: PersonView | None) -> None:
        yaw = sigma = None
        if q is not None and q.facing_rad is not None and q.head_m is not None:
            # θ as the estimator reports it: the facing direction relative to the line to the robot
            head = self.robot.head_position_m
            to_robot = math.atan2(head[1] - q.head_m[1], head[0] - q.head_m[0])
            yaw = float(math.remainder(q.facing_rad - to_robot, math.tau))
            sigma = q.sigma_rad
        self.journal.record(
            CueGate(
                t,
                a.cue_id,
                a.cue.name,
                d.status,
                a.cfg.condition,
                a.cfg.p_threshold,
                a.cfg.hold_ms,
                a.cfg.timeout_s,
                a.cfg.fallback,
                d.waited_s,
                d.held_ms,
                q.person_id if q else 0,
                d.p_looking,
                d.looking,
                d.in_zone,
                yaw,
                sigma,
                d.cue_to_issue(a.cue.name) or "",
            )
        )

    def disarm(self, t: int) -> Armed | None:
        """Cancel the armed cue (recorded); returns it (None when none was armed)."""
        a = self.armed
        if a is None:
            return None
        self.armed = None
        d = a.last
        self.journal.record(
            CueGate(
                t,
                a.cue_id,
                a.cue.name,
                "cancelled",
                a.cfg.condition,
                a.cfg.p_threshold,
                a.cfg.hold_ms,
                a.cfg.timeout_s,
                a.cfg.fallback,
                (t - a.state.started_ns) / 1e9,
                d.held_ms if d else 0.0,
                0,
                d.p_looking if d else None,
                d.looking if d else None,
                d.in_zone if d else False,
            )
        )
        return a

    def armed_words(self, t: int, q: PersonView | None) -> str:
        """The armed cue's gate, in words ("" when none); ``q``: the participant as last perceived."""
        a = self.armed
        if a is None:
            return ""
        d = a.last
        held = d.held_ms if d else 0.0
        waited = (t - a.state.started_ns) / 1e9
        seen = "nobody seen" if d is None or d.p_looking is None else f"P(Looking) {d.p_looking:.2f}"
        if d is not None and d.p_looking is None and q is not None and q.head_status:
            seen = f"Looking unknown: {q.head_status}"
        if a.cfg.condition == "in_zone":
            seen = "in the zone" if d and d.in_zone else "not in the zone"
        return (
            f"{a.cue.label}: waiting for {gate_words(a.cfg)} — held {held:.0f}/{a.cfg.hold_ms:.0f} ms, "
            f"{waited:.1f}/{a.cfg.timeout_s:g} s; {seen}"
        )


def gate_words(cfg: GateConfig) -> str:
    cond = f"P(Looking) ≥ {cfg.p_threshold:g}" if cfg.condition == "looking" else "interaction zone"
    return f"{cond} for {cfg.hold_ms:g} ms (timeout {cfg.timeout_s:g} s, then {cfg.fallback})"


def decision_words(d: GateDecision) -> str:
    p = "none" if d.p_looking is None else f"{d.p_looking:.3f}"
    return f"gate={d.status} waited_s={d.waited_s:.3f} held_ms={d.held_ms:.0f} p_looking={p} in_zone={d.in_zone}"
