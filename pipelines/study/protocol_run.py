"""A pure state machine that runs one protocol: stages, timers, events, choices, pause, and the
wizard's trial controls (restart a stage, back one stage).

Every step takes the run and a time and returns the new run and the ``ProtocolEvent``s to
record; nothing here has a clock or a thread, so the console and the simulator drive it alike.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from pipelines.messages import ProtocolEvent
from pipelines.study.protocol import END, EVENTS, Protocol, Stage


@dataclass(frozen=True)
class ProtocolRun:
    """Where one run of a protocol stands. ``stage_id`` is None once the protocol has ended."""

    protocol: Protocol
    condition: str
    stage_id: str | None
    stage_started_ns: int
    started_ns: int
    choices: tuple[tuple[str, str], ...] = ()
    """Every choice recorded, in order (a name may be recorded again: the latest counts)."""
    trial: str = ""
    paused_since_ns: int | None = None
    """Paused since then (None: running); see ``pause``."""
    history: tuple[str, ...] = ()
    """The stages left on the way here, oldest first: ``back`` returns to the last one."""

    @property
    def finished(self) -> bool:
        return self.stage_id is None

    @property
    def paused(self) -> bool:
        return self.paused_since_ns is not None

    @property
    def stage(self) -> Stage | None:
        return None if self.stage_id is None else self.protocol.stage(self.stage_id)

    def choice(self, name: str) -> str | None:
        return dict(self.choices).get(name)


def start(protocol: Protocol, condition: str, t_ns: int, trial: str = "") -> tuple[ProtocolRun, list[ProtocolEvent]]:
    """Begin a run in ``condition``: records the trial (if named), the condition and the first stage."""
    if condition not in protocol.conditions:
        raise ValueError(f"protocol '{protocol.name}': no condition '{condition}' ({', '.join(protocol.conditions)})")
    t_ns = int(t_ns)
    first = protocol.stages[0].id
    run = ProtocolRun(protocol, condition, first, t_ns, t_ns, (), trial)
    events = [ProtocolEvent(t_ns, "trial", trial)] if trial else []
    events += [
        ProtocolEvent(t_ns, "condition", condition, f"protocol={protocol.name}"),
        ProtocolEvent(t_ns, "stage", first, "start"),
    ]
    return run, events


def _leave(run: ProtocolRun, t_ns: int, how: str) -> tuple[ProtocolRun, list[ProtocolEvent]]:
    assert run.stage_id is not None
    nxt = run.protocol.next_stage(run.stage_id, run.condition, dict(run.choices))
    detail = f"from {run.stage_id} by {how}"
    new = replace(
        run, stage_id=None if nxt == END else nxt, stage_started_ns=t_ns, history=(*run.history, run.stage_id)
    )
    return new, [ProtocolEvent(t_ns, "stage", nxt, detail)]


def advance(run: ProtocolRun, t_ns: int, how: str = "operator") -> tuple[ProtocolRun, list[ProtocolEvent]]:
    """The operator moves on (allowed in any stage: the operator is in charge); ``how`` goes into
    the stage event's detail (``from <stage> by <how>``).

    Timers due by ``t_ns`` run out first; if they end the protocol, there is nothing left to leave.
    A paused run is not moved on (ValueError): resume it first."""
    if run.finished:
        raise ValueError(f"protocol '{run.protocol.name}' has already ended")
    if run.paused:
        raise ValueError(f"protocol '{run.protocol.name}' is paused: resume it first")
    run, events = tick(run, t_ns)
    if run.finished:
        return run, events
    run, ev = _leave(run, int(t_ns), how)
    return run, events + ev


def tick(run: ProtocolRun, t_ns: int) -> tuple[ProtocolRun, list[ProtocolEvent]]:
    """Advance past every timer stage whose time is up by ``t_ns`` (each at its own deadline);
    nothing while paused (the timer is held)."""
    events: list[ProtocolEvent] = []
    if run.paused:
        return run, events
    while (s := run.stage) is not None and s.advance == "timer":
        due = run.stage_started_ns + round(s.duration_s * 1e9)  # type: ignore[operator]
        if due > t_ns:
            break
        run, ev = _leave(run, due, "timer")
        events += ev
    return run, events


def on_event(run: ProtocolRun, t_ns: int, event: str) -> tuple[ProtocolRun, list[ProtocolEvent]]:
    """Something the console saw (see EVENTS): noted, and it ends a stage waiting for it."""
    t_ns = int(t_ns)
    known = {*EVENTS, *run.protocol.events}
    if event not in known:
        raise ValueError(f"unknown event '{event}' (known: {', '.join(sorted(known))})")
    run, events = tick(run, t_ns)
    paused = "; paused" if run.paused else ""
    events.append(ProtocolEvent(t_ns, "note", f"event={event}", f"stage={run.stage_id or END}{paused}"))
    s = run.stage
    if s is not None and not run.paused and s.advance == "event" and s.event == event:
        run, ev = _leave(run, t_ns, f"event {event}")
        events += ev
    return run, events


def record_choice(run: ProtocolRun, t_ns: int, name: str, value: str) -> tuple[ProtocolRun, list[ProtocolEvent]]:
    """The operator records a choice (also after the end: choices may come from a later survey)."""
    t_ns = int(t_ns)
    choices = dict(run.protocol.choices)
    if name not in choices:
        raise ValueError(f"protocol '{run.protocol.name}' declares no choice '{name}'")
    if value not in choices[name]:
        raise ValueError(f"choice '{name}': {value!r} is not one of {', '.join(choices[name])}")
    run, events = tick(run, t_ns)
    run = replace(run, choices=(*run.choices, (name, value)))
    paused = "; paused" if run.paused else ""
    events.append(ProtocolEvent(t_ns, "choice", f"{name}={value}", f"stage={run.stage_id or END}{paused}"))
    s = run.stage
    if s is not None and not run.paused and s.advance == "choice" and s.choice == name:
        run, ev = _leave(run, t_ns, f"choice {name}")
        events += ev
    return run, events


def pause(run: ProtocolRun, t_ns: int) -> tuple[ProtocolRun, list[ProtocolEvent]]:
    """Hold the run at ``t_ns`` (timers due by then run out first): while paused it stays in its
    stage. Its timer is held, an event is noted but ends no stage, a choice is recorded but ends
    no stage, and ``advance`` is refused. ValueError if it has ended or is paused already."""
    if run.finished:
        raise ValueError(f"protocol '{run.protocol.name}' has already ended")
    if run.paused:
        raise ValueError(f"protocol '{run.protocol.name}' is already paused")
    t_ns = int(t_ns)
    run, events = tick(run, t_ns)
    if run.finished:
        return run, events
    run = replace(run, paused_since_ns=t_ns)
    return run, [*events, ProtocolEvent(t_ns, "note", "paused", f"stage={run.stage_id}")]


def resume(run: ProtocolRun, t_ns: int) -> tuple[ProtocolRun, list[ProtocolEvent]]:
    """Go on after ``pause``: the stage's timer has what it had left when paused."""
    if run.paused_since_ns is None:
        raise ValueError(f"protocol '{run.protocol.name}' is not paused")
    t_ns = int(t_ns)
    held = max(0, t_ns - run.paused_since_ns)
    run = replace(run, paused_since_ns=None, stage_started_ns=run.stage_started_ns + held)
    return run, [ProtocolEvent(t_ns, "note", "resumed", f"stage={run.stage_id or END}; paused {held / 1e9:.1f} s")]


def restart_stage(run: ProtocolRun, t_ns: int) -> tuple[ProtocolRun, list[ProtocolEvent]]:
    """Enter the current stage again from its start: its timer is full and its entry cues are due
    again (a stage event ``from <stage> by restart``). Timers due by ``t_ns`` run out first, so the
    stage restarted is the one running at ``t_ns``. A paused run is resumed by it (re-entering a
    stage runs it; the pause is noted as over). ValueError once the protocol has ended."""
    if run.finished:
        raise ValueError(f"protocol '{run.protocol.name}' has ended: nothing to restart (back returns to a stage)")
    run, events = tick(run, int(t_ns))
    if run.finished:
        return run, events
    assert run.stage_id is not None
    run, ev = _enter(run, int(t_ns), run.stage_id, run.history, "restart")
    return run, events + ev


def back(run: ProtocolRun, t_ns: int) -> tuple[ProtocolRun, list[ProtocolEvent]]:
    """Go back to the stage this one was entered from (after the end: the last stage), from its
    start, as ``restart_stage`` enters it. Choices made since stay recorded (a new one overrides).
    ValueError in the first stage (nothing before it)."""
    run, events = tick(run, int(t_ns))  # (on a refusal the caller keeps the run it had: nothing changed)
    if not run.history:
        raise ValueError(f"protocol '{run.protocol.name}': no stage before {run.stage_id or END}")
    run, ev = _enter(run, int(t_ns), run.history[-1], run.history[:-1], "back")
    return run, events + ev


def _enter(
    run: ProtocolRun, t_ns: int, stage_id: str, history: tuple[str, ...], how: str
) -> tuple[ProtocolRun, list[ProtocolEvent]]:
    """The wizard puts the run at the start of ``stage_id`` (running, not paused)."""
    events: list[ProtocolEvent] = []
    if run.paused_since_ns is not None:
        held = max(0, t_ns - run.paused_since_ns)
        detail = f"stage={run.stage_id or END}; paused {held / 1e9:.1f} s; by {how}"
        events.append(ProtocolEvent(t_ns, "note", "resumed", detail))
    new = replace(run, stage_id=stage_id, stage_started_ns=t_ns, paused_since_ns=None, history=history)
    events.append(ProtocolEvent(t_ns, "stage", stage_id, f"from {run.stage_id or END} by {how}"))
    return new, events


def stage_elapsed_s(run: ProtocolRun, t_ns: int) -> float:
    """Seconds the current stage has run by ``t_ns``; time paused does not count."""
    now = int(t_ns) if run.paused_since_ns is None else run.paused_since_ns
    return (now - run.stage_started_ns) / 1e9


def stages_ahead(
    protocol: Protocol, condition: str, choices: dict[str, str], stage_id: str | None, n: int = 8
) -> tuple[str, ...]:
    """The stages a run would go through from ``stage_id`` (itself first) for this condition and
    these choices, at most ``n`` and each once (a stage whose branch waits on a choice not made yet
    is followed by its default). Empty when ``stage_id`` is None (ended)."""
    out: list[str] = []
    sid = stage_id
    while sid is not None and sid != END and sid not in out and len(out) < n:
        out.append(sid)
        sid = protocol.next_stage(sid, condition, choices)
    return tuple(out)


def allowed_cues(run: ProtocolRun) -> tuple[str, ...]:
    """The cues valid now: the protocol's ``always_cues`` and the stage's for this condition."""
    s = run.stage
    stage_cues = () if s is None else s.cues_for(run.condition)
    return tuple(dict.fromkeys((*run.protocol.always_cues, *stage_cues)))


def entry_cues(run: ProtocolRun) -> tuple[str, ...]:
    """The cues the console issues on entering the current stage (its ``on_enter`` for this condition)."""
    s = run.stage
    return () if s is None else s.on_enter_for(run.condition)


def ending_cues(run: ProtocolRun) -> tuple[str, ...]:
    """The cues whose completion may end the current stage (when it waits for ``cue_done`` or
    ``said``): the stage's entry cues, else its own cues; never the protocol's ``always_cues``, so
    a Stop or another stage's cue cannot stand in for the one the stage is about."""
    s = run.stage
    if s is None:
        return ()
    return s.on_enter_for(run.condition) or s.cues_for(run.condition)


def remaining_s(run: ProtocolRun, t_ns: int) -> float | None:
    """Seconds left on the stage's timer (0 when due; None when the stage has no duration or the run ended)."""
    s = run.stage
    if s is None or s.duration_s is None:
        return None
    return max(0.0, s.duration_s - stage_elapsed_s(run, t_ns))  # a paused timer is held
