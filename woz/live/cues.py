"""The live loop's cue manager: every cue from the key press to its end.

A cue is commanded (``CueCommand``: by the wizard, the protocol's script or a gate's fallback),
refused when its stage does not allow it, held behind the gate (``woz.live.gate``) or planned on
what is seen now and sent to the robot; the robot's news then move it on (``CueEvent``: queued ->
sent -> acknowledged -> started -> completed, or suppressed / failed). Each cue's latencies from
the key press are kept for the console's timing table (``CueTiming``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

from pipelines.messages import CueCommand, CueEvent, ProtocolEvent
from pipelines.robot_model import aim
from pipelines.session.metadata import SceneLayout
from pipelines.study.cues import FREE_LINE, Cue, CueError, CueLibrary, GateConfig, GateDecision, free_line
from pipelines.study.cues import plan_cue as _plan_cue
from pipelines.study.protocol_run import ProtocolRun, allowed_cues
from viewer.frame import PersonView

from ..robot import Robot, RobotEvent, RobotUnavailableError
from .config import SAFE_KINDS, TIMINGS_SHOWN
from .gate import Gate, TimedOut, decision_words, gate_words
from .journal import Journal

Point = tuple[float, float, float]
ROBOT_PHASES = {
    "acknowledged": "acknowledged",
    "started": "started",
    "completed": "completed",
    "refused": "suppressed",
    "failed": "failed",
}
"""A robot's news of a cue -> the cue's phase."""


@dataclass(frozen=True)
class CueTiming:
    """One cue as the console shows it: its latencies from the key press (ms) and its outcome."""

    cue_id: str
    cue: str
    source: str
    gated: str
    t_press_ns: int
    queued_ms: float | None = None
    sent_ms: float | None = None
    ack_ms: float | None = None
    start_ms: float | None = None
    end_ms: float | None = None
    outcome: str = "running"


@dataclass
class OpenCue:
    """A cue commanded and not yet over."""

    cue: Cue
    source: str
    gated: str
    t_press: int
    stage: str | None
    """The stage it was commanded in (None: before the protocol started)."""
    timing: CueTiming
    origin: str = ""
    """Who asked for it (said in its first event's detail)."""
    told: bool = False


class CueManager:
    """The open cues, the gate, and the timing table. ``run`` gives the protocol's state now (None
    before Start); ``completed(t, cue)`` is told of every cue the robot completed, for the protocol
    to decide whether it ends the stage; ``participant(now)`` is where to look at the participant."""

    def __init__(
        self,
        journal: Journal,
        robot: Robot,
        library: CueLibrary,
        layout: SceneLayout,
        run: Callable[[], ProtocolRun | None],
        completed: Callable[[int, OpenCue], None],
        participant: Callable[[int], Point | None],
    ) -> None:
        self.journal = journal
        self.robot = robot
        self.library = library
        self.layout = layout
        self._run = run
        self._completed = completed
        self._participant = participant
        self.gate = Gate(journal, robot)
        self.open: dict[str, OpenCue] = {}
        self.timings: list[CueTiming] = []
        """The newest ``TIMINGS_SHOWN`` cues, newest first."""

    # -- commanded --------------------------------------------------------------------------------

    def trigger(
        self,
        cue_id: str,
        name: str,
        source: str,
        gated: bool,
        gate: GateConfig | None,
        t_press: int,
        origin: str = "",
    ) -> None:
        """Command cue ``name`` (recorded), then refuse it, arm it (``gated``) or send it."""
        if name not in self.library:
            self.journal.refuse(t_press, f"cue {name}", f"not in cue library '{self.library.name}'", origin)
            return
        self._command(cue_id, self.library.get(name), source, gated, gate, t_press, origin)

    def say(self, cue_id: str, text: str, t_press: int, origin: str = "") -> None:
        """The wizard's own line (``free_line``): said in any stage once the protocol has started,
        through the same path as a library cue; the words are recorded with the cue's id."""
        text = " ".join(text.split())
        if not text:
            self.journal.refuse(t_press, "say", "nothing typed", origin)
            return
        self.journal.record(ProtocolEvent(t_press, "note", f"say: {text}", f"cue={cue_id}; {origin}".rstrip("; ")))
        self._command(cue_id, free_line(text), "operator", False, None, t_press, origin)

    def _command(
        self, cue_id: str, cue: Cue, source: str, gated: bool, gate: GateConfig | None, t_press: int, origin: str
    ) -> None:
        name = cue.name
        cfg = gate or cue.gate
        gate_kind = ("when_looking" if cfg.condition == "looking" else "in_zone") if gated else "none"
        side = dict(cue.params).get("side", "")
        target = f"{side}_object" if side else ("participant" if cue.kind == "mutual_gaze" else "")
        self.journal.record(CueCommand(t_press, cue_id, name, source, gate_kind, target))  # type: ignore[arg-type]
        run = self._run()
        stage = run.stage_id if run is not None else None
        timing = CueTiming(cue_id, name, source, gate_kind, t_press)
        oc = OpenCue(cue, source, gate_kind, t_press, stage, timing, origin)
        self.open[cue_id] = oc
        refused = self._refusal(cue, source, gated, run)
        if refused:
            self._cue_event(self.journal.clock(), oc, "suppressed", refused)  # (its record)
            self.journal.refuse(self.journal.clock(), cue.label, refused, origin, record=False)
            return
        if gated:
            if self.gate.armed is not None:
                self.disarm(self.journal.clock(), f"replaced by {name}")
            t = self.journal.clock()
            self._cue_event(t, oc, "queued", f"gate: {gate_words(cfg)}")
            self.gate.arm(t, cue_id, cue, cfg, source)
            return
        self._perform(oc)

    @staticmethod
    def _refusal(cue: Cue, source: str, gated: bool, run: ProtocolRun | None) -> str:
        """Why the cue may not be made now ("" when it may)."""
        refused = ""
        if source == "operator" and cue.kind not in SAFE_KINDS:
            if run is None:
                refused = "the protocol has not started"
            elif cue.name != FREE_LINE and cue.name not in allowed_cues(run):  # a typed line: any stage
                refused = f"not allowed in stage {run.stage_id or 'end'}"
        if gated and run is not None and run.paused:
            refused = "the protocol is paused (a gated cue would fire by itself)"
        return refused

    def stop(self, cue_id: str, t_press: int, origin: str = "") -> None:
        """Stop: cancel everything and return the head to rest (always allowed)."""
        if self.gate.armed is not None:
            self.disarm(self.journal.clock(), "stopped")
        stop_cue = next((c for c in self.library.cues if c.kind == "stop"), None)
        name = stop_cue.name if stop_cue else "stop"
        self.journal.record(CueCommand(t_press, cue_id, name, "operator"))
        cue = stop_cue or Cue("stop", "STOP", "0", "stop")
        run = self._run()
        stage = run.stage_id if run is not None else None
        timing = CueTiming(cue_id, name, "operator", "none", t_press)
        oc = OpenCue(cue, "operator", "none", t_press, stage, timing, origin)
        self.open[cue_id] = oc
        self._perform(oc)

    def disarm(self, t: int, why: str) -> None:
        """Cancel the armed cue, if any (it is suppressed, saying ``why``)."""
        a = self.gate.disarm(t)
        if a is None:
            return
        oc = self.open.get(a.cue_id)
        if oc is not None:
            self._cue_event(t, oc, "suppressed", why)

    def end_all(self, t: int, why: str) -> None:
        """The session ends: the armed cue and every open one are suppressed, a timed-out one forgotten."""
        if self.gate.armed is not None:
            self.disarm(t, why)
        for c in list(self.open.values()):
            self._cue_event(t, c, "suppressed", why)
        self.gate.timed_out = None

    # -- sent ---------------------------------------------------------------------------------------

    def _perform(self, oc: OpenCue, decision: GateDecision | None = None) -> None:
        """Plan the cue on what is seen now and send it to the robot."""
        t = self.journal.clock()
        health = self.robot.health()
        if not health.connected:
            self._cue_event(t, oc, "failed", f"robot disconnected: {health.detail}")
            return
        participant = self._participant(self.journal.clock())
        who = None if participant is None else aim(self.robot.head_position_m, participant)
        objects = {k.split("_")[0]: aim(self.robot.head_position_m, v) for k, v in self.layout.objects.items()}
        try:
            plan = _plan_cue(oc.cue, who, objects, self.robot.rest_pan_tilt_rad)
        except CueError as e:
            self._cue_event(t, oc, "failed", str(e).split(": ", 1)[-1])
            return
        try:
            if oc.cue.kind == "stop":
                self.robot.stop(oc.timing.cue_id)
            else:
                self.robot.perform(oc.timing.cue_id, plan)
        except RobotUnavailableError as e:
            self._cue_event(self.journal.clock(), oc, "failed", str(e))
            return
        detail = "" if decision is None else decision_words(decision)
        looking = None if decision is None else decision.looking
        self._cue_event(self.journal.clock(), oc, "sent", detail, looking)

    def _cue_event(self, t: int, oc: OpenCue, phase: str, detail: str = "", looking: bool | None = None) -> None:
        """One phase of a cue: recorded, in its timing, and (when it ends badly) in the log."""
        cue_id = oc.timing.cue_id
        said = detail
        if oc.origin and not oc.told:  # the cue's first event says who asked for it
            said, oc.told = (f"{detail}; {oc.origin}" if detail else oc.origin), True
        self.journal.record(CueEvent(t, cue_id, oc.cue.name, phase, max(0, t - oc.t_press), looking, said))  # type: ignore[arg-type]
        oc.timing = _timed(oc.timing, phase, max(0, t - oc.t_press) / 1e6, detail)
        # newest first; a deque(maxlen) built from a full list would drop the newest, not the oldest
        self.timings = [oc.timing, *(x for x in self.timings if x.cue_id != cue_id)][:TIMINGS_SHOWN]
        if phase in ("completed", "suppressed", "failed"):
            self.open.pop(cue_id, None)
            if phase != "completed":
                self.journal.note(t, "warn", f"{oc.cue.label}: {phase}" + (f" ({detail})" if detail else ""))

    # -- the robot's news and the gate's samples (control thread) ---------------------------------

    def poll_robot(self) -> None:
        """The robot's joint states (recorded) and its news of the cues."""
        events, states = self.robot.poll()
        for s in states:
            self.journal.record(s, sensor=True)
        for ev in events:
            self._on_robot_event(ev)

    def _on_robot_event(self, ev: RobotEvent) -> None:
        oc = self.open.get(ev.cue_id)
        if oc is None:
            return
        self._cue_event(ev.t_ns, oc, ROBOT_PHASES[ev.kind], ev.detail)
        if ev.kind == "completed":
            self._completed(ev.t_ns, oc)

    def on_perception(self, t: int, q: PersonView | None) -> None:
        """The participant as perceived at ``t`` (None: nobody), for the armed cue's gate."""
        if self.gate.armed is not None:
            self._gate_sample(t, q)

    def tick(self, now: int) -> None:
        """No perception for a while (sensor stalled): the gate still times out."""
        if self.gate.stalled(now):
            self._gate_sample(now, None)

    def _gate_sample(self, t: int, q: PersonView | None) -> None:
        out = self.gate.sample(t, q)
        if out is None:
            return
        a, d = out
        oc = self.open.get(a.cue_id)
        if oc is None:
            return
        issue = d.cue_to_issue(a.cue.name)
        if issue == a.cue.name:
            self._perform(oc, d)
            return
        why = f"gate timed out after {d.waited_s:.1f} s"
        if q is not None and q.head_status:
            why += f" (Looking unknown: {q.head_status})"
        self._cue_event(t, oc, "suppressed", f"{why}; fallback {issue}" if issue else why, d.looking)
        if issue:
            self.trigger(self.journal.new_id(), issue, "gate", False, None, t)
        # the cue was not made: the wizard decides what now (a stage waiting for it would wait forever)
        self.gate.timed_out = TimedOut(a.cue_id, a.cue, a.cfg, d.waited_s)
        self.journal.note(t, "warn", f"{a.cue.label}: gate timed out: retry, fire now or skip?")


def _timed(tm: CueTiming, phase: str, ms: float, detail: str) -> CueTiming:
    """The cue's timing with ``phase`` reached ``ms`` after the key press."""
    if phase == "queued":
        return dataclasses.replace(tm, queued_ms=ms)
    if phase == "sent":
        return dataclasses.replace(tm, sent_ms=ms)
    if phase == "acknowledged":
        return dataclasses.replace(tm, ack_ms=ms)
    if phase == "started":
        return dataclasses.replace(tm, start_ms=ms)
    if phase == "completed":
        return dataclasses.replace(tm, end_ms=ms, outcome="completed")
    return dataclasses.replace(tm, outcome=f"{phase}: {detail}" if detail else phase)
