"""The live loop's protocol runner: one participant's session, the protocol's stages through it, and
the wizard's commands that move it (Start, Pause, Resume, Next stage, Restart stage, Back, Next
participant, choices, the decision on a gated cue that timed out).

The protocol's rules are the core's (``pipelines.study.protocol``: a pure state machine); this part
holds its ``ProtocolRun``, feeds it the clock, the participant's presence and the cues' ends, records
what it says (``ProtocolEvent``), opens and closes the participant's session file (``Recorder``),
and has the cue manager make the cues a stage begins with. A command the protocol does not allow
now is refused, and the wizard who gave it told why.
"""

from __future__ import annotations

import dataclasses

from pipelines.messages import ProtocolEvent
from pipelines.session import SessionError
from pipelines.study.protocol_run import (
    ProtocolRun,
    advance,
    back,
    ending_cues,
    entry_cues,
    on_event,
    pause,
    record_choice,
    restart_stage,
    resume,
    start,
    tick,
)

from ..perception import Perceived, Presence
from ..sources import Source
from .config import LiveConfig, participant_id
from .cues import CueManager, OpenCue
from .journal import Journal
from .recorder import Recorder


class ProtocolRunner:
    """The participant now (``cfg``), their protocol's run (None until Start, and between two
    participants), and who is at the console (``present``, recorded as each session begins)."""

    def __init__(self, cfg: LiveConfig, journal: Journal, recorder: Recorder, cues: CueManager, source: Source) -> None:
        self.cfg = cfg
        self.journal = journal
        self.recorder = recorder
        self.cues = cues
        self.source = source
        self.run: ProtocolRun | None = None
        self.present = ""
        self.gate_entry = cfg.gate_entry_cues
        """Hold the protocol's joint-attention entry cues behind the gate (the wizard may change it)."""
        self._presence = Presence()

    # -- one participant's session ----------------------------------------------------------------

    def begin(self, t0: int, origin: str) -> None:
        """One participant's session: its file opens, and the protocol runs from its first stage."""
        cfg = self.cfg
        self.recorder.begin(t0, cfg)
        run, events = start(cfg.protocol, cfg.condition, t0, trial=cfg.participant)
        events = [
            dataclasses.replace(e, detail=f"{e.detail}; {cfg.assignment}")
            if e.kind == "condition" and cfg.assignment
            else e
            for e in events
        ]
        self.run = run
        self.journal.record(ProtocolEvent(t0, "note", "protocol started", origin))
        if self.present:
            self.journal.record(ProtocolEvent(t0, "note", "present", self.present))
        self._after(events)
        who = f"{cfg.participant}, " if cfg.participant else ""
        self.journal.note(t0, "info", f"{cfg.protocol.name} started: {who}condition {cfg.condition}")

    def end_session(self, t: int, why: str) -> None:
        """Finish the participant's session: what is under way is cancelled, and the file closed
        (SessionError if closing it fails: it is in the status too)."""
        self.cues.end_all(t, "session ended")
        self.journal.record(ProtocolEvent(t, "note", "session ended", why))
        self.run = None
        self.recorder.close()

    # -- what moves the protocol (control thread) ---------------------------------------------------

    def tick(self, now: int) -> None:
        if self.run is not None:
            self.run, events = tick(self.run, now)
            self._after(events)

    def on_perception(self, p: Perceived) -> None:
        """The participant's presence (entered, in the zone, left) as protocol events."""
        q = p.participant
        for event in self._presence.update(p.t_ns, bool(p.people), q is not None and q.zone is not None):
            self.on_event(p.t_ns, event)

    def cue_completed(self, t: int, oc: OpenCue) -> None:
        """A cue the robot completed: it ends the stage if the stage waits for it."""
        if self.run is None:
            return
        # Only the stage's own cue, issued in the stage now running, may end it: a late "done" of an
        # earlier stage's cue must not skip the stage that followed, nor a Neutral or a Stop stand in
        # for a JA cue that was never made.
        own = oc.cue.name in ending_cues(self.run)
        if own and oc.stage == self.run.stage_id and oc.stage is not None:
            self.on_event(t, "said" if oc.cue.kind == "say" else "cue_done")

    def on_event(self, t: int, event: str) -> None:
        if self.run is None:  # no protocol to tell
            return
        self.run, events = on_event(self.run, t, event)
        self._after(events)

    def _after(self, events: list[ProtocolEvent]) -> None:
        """Record what the protocol said, and do what a new stage begins with."""
        for e in events:
            self.journal.record(e)
        assert self.run is not None
        for e in events:
            if e.kind == "stage":
                if e.value == self.cfg.protocol.record_from and not self.recorder.recording_sensors:
                    self.recorder.recording_sensors = True
                    self.journal.note(e.t_ns, "info", f"recording sensors from stage {e.value}")
                title = self.run.stage.title if self.run.stage and self.run.stage_id == e.value else e.value
                self.journal.note(e.t_ns, "info", f"stage {title} ({e.detail})")
            elif e.kind == "choice":
                self.journal.note(e.t_ns, "info", f"choice {e.value}")
        if any(e.kind == "stage" for e in events):
            timed_out = self.cues.gate.timed_out
            if timed_out is not None:  # the stage it was about is over: nothing left to decide
                self.journal.note(
                    self.journal.clock(), "info", f"{timed_out.cue.label}: timed out; its stage has ended"
                )
                self.cues.gate.timed_out = None
            for name in entry_cues(self.run):
                cue = self.cfg.cues.get(name)
                gated = self.gate_entry and cue.kind == "joint_attention"
                self.cues.trigger(self.journal.new_id(), name, "script", gated, None, self.journal.clock())

    def waits_for(self, cue: str) -> bool:
        """Whether the stage now running waits for ``cue`` to be done (said, or completed)."""
        if self.run is None:
            return False
        s = self.run.stage
        return (
            s is not None and s.advance == "event" and s.event in ("cue_done", "said") and cue in ending_cues(self.run)
        )

    # -- the wizard's commands (control thread) -----------------------------------------------------

    def start(self, t: int, origin: str) -> None:
        if self.run is not None:
            why = "it has ended: Next participant starts a new session" if self.run.finished else "it is running"
            self.journal.refuse(t, "start", why, origin)
            return
        try:
            self.begin(t, origin)
        except SessionError as e:
            self.recorder.fail(str(e))
            self.journal.note(t, "error", f"start: {e}")

    def pause(self, t: int, origin: str) -> None:
        run = self.run
        if run is None or run.finished or run.paused:
            why = "it has not started" if run is None else "it has ended" if run.finished else "it is paused already"
            self.journal.refuse(t, "pause", why, origin)
            return
        self.run, events = pause(run, t)
        if self.cues.gate.armed is not None:  # an armed cue would fire by itself
            self.cues.disarm(t, "protocol paused")
        self._after(_by(events, origin))
        self.journal.note(t, "info", "protocol paused: no timer runs, no cue of its own")

    def resume(self, t: int, origin: str) -> None:
        if self.run is None or not self.run.paused:
            self.journal.refuse(t, "resume", "the protocol is not paused", origin)
            return
        self.run, events = resume(self.run, t)
        self._after(_by(events, origin))
        self.journal.note(t, "info", "protocol resumed")

    def advance(self, origin: str = "") -> None:
        t = self.journal.clock()
        run = self.run
        why = (
            "the protocol has not started"
            if run is None
            else "the protocol has already ended"
            if run.finished
            else "the protocol is paused (resume it first)"
            if run.paused
            else ""
        )
        if why:
            self.journal.refuse(t, "next stage", why, origin)
            return
        assert run is not None
        self.run, events = advance(run, t)
        self._after(_by(events, origin))

    def restart(self, t: int, origin: str) -> None:
        """Enter the stage running (or paused) again from its start: its timer full, its entry cues again."""
        self._reenter(t, origin, "restart stage")

    def back(self, t: int, origin: str) -> None:
        """Go back to the stage before (after the end: the last one), from its start."""
        self._reenter(t, origin, "back")

    def _reenter(self, t: int, origin: str, what: str) -> None:
        run = self.run
        why = "the protocol has not started" if run is None else self._under_way()
        if why:
            self.journal.refuse(t, what, why, origin)
            return
        assert run is not None
        try:
            self.run, events = (restart_stage if what == "restart stage" else back)(run, t)
        except ValueError as e:  # the first stage (nothing before it), or the end (nothing to restart)
            self.journal.refuse(t, what, str(e), origin)
            return
        if self.cues.gate.armed is not None:  # it belonged to the stage left; it would fire by itself
            self.cues.disarm(t, what)
        self._after(_by(events, origin))

    def _under_way(self) -> str:
        """Why the stage may not be entered again now: a cue still on the robot ("" when none). Its
        end would come into the stage entered, and the robot would refuse that stage's own cues."""
        armed = self.cues.gate.armed
        busy = [oc for cid, oc in self.cues.open.items() if armed is None or cid != armed.cue_id]
        if not busy:
            return ""
        return f"{busy[0].cue.label} is under way: wait for it to end" + (
            "" if busy[0].cue.kind == "stop" else ", or STOP"
        )

    def next_participant(self, t: int, origin: str) -> None:
        run = self.run
        if run is not None and not (run.finished or run.paused):
            why = "the protocol is running (pause it to end this session early)"
            self.journal.refuse(t, "next participant", why, origin)
            return
        if run is not None:
            try:
                self.end_session(t, "next participant" + (f"; {origin}" if origin else ""))
            except SessionError as e:
                self.journal.note(t, "error", f"recording: {e}")
        n = self.cfg.participant_no + 1
        condition, assignment = (
            self.cfg.assign(n) if self.cfg.assign is not None else (self.cfg.condition, self.cfg.assignment)
        )
        self.cfg = dataclasses.replace(
            self.cfg, participant=participant_id(n), participant_no=n, condition=condition, assignment=assignment
        )
        self.journal.note(
            t, "info", f"next participant {participant_id(n)}, condition {condition}: press Start when ready"
        )

    def choice(self, name: str, value: str, t: int, origin: str = "") -> None:
        if self.run is None:
            self.journal.refuse(t, f"choice {name}={value}", "no session (the protocol has not started)", origin)
            return
        try:
            self.run, events = record_choice(self.run, t, name, value)
        except ValueError as e:
            self.journal.refuse(t, f"choice {name}={value}", str(e), origin)
            return
        self._after(_by(events, origin))

    def resolve_timeout(self, choice: str, t: int, origin: str = "") -> None:
        """The wizard's decision on the gated cue that timed out: retry, fire or skip."""
        pending = self.cues.gate.timed_out
        if pending is None or self.run is None:
            self.journal.refuse(t, f"timed-out cue: {choice}", "no timed-out cue waits for a decision", origin)
            return
        self.cues.gate.timed_out = None
        name = pending.cue.name
        stage = self.run.stage_id or "end"
        by = f"; {origin}" if origin else ""
        self.journal.record(
            ProtocolEvent(t, "note", f"gate timeout: {choice}", f"cue={name} {pending.cue_id}; stage={stage}{by}")
        )
        self.journal.note(t, "info", f"{pending.cue.label} (timed out): {choice}")
        if choice == "retry":
            self.cues.trigger(self.journal.new_id(), name, "operator", True, pending.cfg, t, origin)
        elif choice == "fire":
            self.cues.trigger(self.journal.new_id(), name, "operator", False, None, t, origin)
        elif self.waits_for(name) and not self.run.paused:  # skip: the stage it held goes on without it
            self.run, events = advance(self.run, t, f"skip ({name} timed out)")
            self._after(_by(events, origin))

    def set_gate_entry(self, on: bool, origin: str = "") -> None:
        self.gate_entry = on
        self.journal.record(ProtocolEvent(self.journal.clock(), "note", f"gate_entry_cues={on}", origin or "wizard"))

    def audit(self, t: int, what: str, present: str) -> None:
        """Who is at the console now (recorded with what happened)."""
        self.present = present
        self.journal.record(ProtocolEvent(t, "note", what, f"present: {present}" if present else "present: nobody"))
        self.journal.note(t, "info", what)


def _by(events: list[ProtocolEvent], origin: str) -> list[ProtocolEvent]:
    """The events a wizard's command caused, with who gave it in their detail."""
    return (
        [dataclasses.replace(e, detail=f"{e.detail}; {origin}" if e.detail else origin) for e in events]
        if origin
        else events
    )
