"""Study protocols as TOML files, a pure state machine that runs one, and condition assignment.

Protocol format (``pipelines/study/protocols/*.toml`` are the built-in ones; ``docs/protocols.md`` has a
complete example). Unknown keys anywhere are refused::

    name = "ch6-box-choice"          # required: lower-case, digits, - and _
    description = "..."              # optional, one line
    conditions = ["JA", "Control"]   # required: the between-subjects conditions (or the within-
                                     #   subjects ones, with scheme = "latin_square")
    cue_library = "default"          # optional: built-in name, or a file relative to this one
    always_cues = ["stop"]           # optional: cues allowed in every stage
    events = ["door_opened"]         # optional: event names beyond EVENTS that stages wait for
    record_from = "observe"          # optional: the stage at which the console starts recording
                                     #   (default: the first)

    [counterbalance]                 # optional
    scheme = "block"                 # "block" (default): every block holds each condition equally
                                     #   often; "latin_square": every participant runs every
                                     #   condition, in orders from a balanced Latin square
    block_size = 4                   # default: the number of conditions (rows of the square)

    [choices]                        # optional: what the operator records, and its values
    choice1 = ["box1", "box2"]

    [[stages]]                       # in order; the first one starts
    id = "IW"                        # required, unique ("end" is reserved: the protocol's end)
    title = "Initial Wait"           # optional (default: the id)
    description = "..."              # optional: a note for the operator
    advance = "timer"                # required: "timer" (after duration_s), "manual" (operator),
                                     #   "event" (the console reports `event`), "choice" (the
                                     #   operator records `choice`)
    duration_s = 2.0                 # required for "timer"; otherwise only shown as a countdown
    event = "entered"                # required for "event"
    choice = "choice1"               # required for "choice"
    cues = ["mutual_gaze"]           # optional: cues the operator may issue here
    on_enter = ["ch6_choice1"]       # optional: cues the console issues on entering (allowed too)
    utterances = ["..."]             # optional: free lines the robot may say here (beyond say cues)
    next = "AC"                      # optional: the stage after (default: the next in the file;
                                     #   "end" ends the protocol)
    [stages.by_condition.JAL]        # optional: extra `cues` / `on_enter` in one condition
    on_enter = ["ja_left"]
    [[stages.branches]]              # optional: tried in order when the stage is left; the first
    condition = ["C"]                #   that matches wins, else `next`. A rule matches when the
    choice = { entry = "NC" }        #   run's condition is one of `condition` (if given) and each
    goto = "AC"                      #   named choice was recorded with one of the values (if given)

Every stage must be reachable, every target must exist, conditions, choices and events must be
declared, and every cue must be in the cue library.

The state machine: ``start``, then ``tick`` (timers), ``advance`` (operator), ``on_event``,
``record_choice``, and ``pause`` / ``resume`` (the run holds its stage and its timer); each returns
the new (frozen) ``ProtocolRun`` and the ``ProtocolEvent`` messages to record. Stage changes are
stamped with the moment they happened: a timer's stage ends exactly at its deadline, whatever the
tick rate, and every call first catches up on the timers due by its time, so the stage an event or
a choice lands in is the one that was running then, and the events come out in time order.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from pipelines._toml import IDENT_RE, NAME_RE, SLUG_RE, Table, builtin_files, read_toml, resolve
from pipelines.messages import ProtocolEvent
from pipelines.study.cues import CueLibrary, load_cues

ADVANCE = ("timer", "manual", "event", "choice")
SCHEMES = ("block", "latin_square")
END = "end"
EVENTS = ("entered", "in_zone", "left", "said", "cue_done")
"""Events the console reports: someone entered (the room, the foyer, the public zone), someone
entered the interaction zone, they left, the robot finished speaking, a cue completed."""

Advance = Literal["timer", "manual", "event", "choice"]


# --------------------------------------------------------------------------------------------
# The protocol


@dataclass(frozen=True)
class Branch:
    """Go to ``goto`` if the condition is one of ``conditions`` and every ``choices`` entry matches."""

    goto: str
    conditions: tuple[str, ...] = ()
    choices: tuple[tuple[str, tuple[str, ...]], ...] = ()

    def matches(self, condition: str, choices: Mapping[str, str]) -> bool:
        if self.conditions and condition not in self.conditions:
            return False
        return all(choices.get(name) in values for name, values in self.choices)


@dataclass(frozen=True)
class Stage:
    """One step of a protocol (see the module docstring for the fields' meaning)."""

    id: str
    advance: Advance
    title: str = ""
    duration_s: float | None = None
    event: str = ""
    choice: str = ""
    cues: tuple[str, ...] = ()
    on_enter: tuple[str, ...] = ()
    utterances: tuple[str, ...] = ()
    next: str | None = None
    branches: tuple[Branch, ...] = ()
    by_condition: tuple[tuple[str, tuple[str, ...], tuple[str, ...]], ...] = ()
    """(condition, extra cues, extra on_enter cues)."""
    description: str = ""

    def __post_init__(self) -> None:
        where = f"stage '{self.id}'"
        if not NAME_RE.match(self.id) or self.id == END:
            raise ValueError(f"{where}: not a valid stage id ('{END}' is reserved)")
        if self.advance not in ADVANCE:
            raise ValueError(f"{where}: advance must be one of {', '.join(ADVANCE)}, got {self.advance!r}")
        if self.duration_s is not None and not (self.duration_s > 0 and math.isfinite(self.duration_s)):
            raise ValueError(f"{where}: duration_s must be > 0, got {self.duration_s:g}")
        if self.advance == "timer" and self.duration_s is None:
            raise ValueError(f"{where}: advance = 'timer' needs duration_s")
        for field, needed in (("event", "event"), ("choice", "choice")):
            value = getattr(self, field)
            if (self.advance == needed) != bool(value):
                raise ValueError(
                    f"{where}: advance = '{needed}' needs '{field}'"
                    if value == ""
                    else f"{where}: '{field}' is only for advance = '{needed}'"
                )
        if not self.title:
            object.__setattr__(self, "title", self.id)

    def cues_for(self, condition: str) -> tuple[str, ...]:
        """Cues allowed in this stage under ``condition`` (its own, its on_enter ones, the condition's)."""
        extra = [c for cond, cues, enter in self.by_condition if cond == condition for c in (*cues, *enter)]
        return tuple(dict.fromkeys((*self.cues, *self.on_enter, *extra)))

    def on_enter_for(self, condition: str) -> tuple[str, ...]:
        extra = [c for cond, _cues, enter in self.by_condition if cond == condition for c in enter]
        return tuple(dict.fromkeys((*self.on_enter, *extra)))

    def all_cues(self) -> tuple[str, ...]:
        extra = [c for _cond, cues, enter in self.by_condition for c in (*cues, *enter)]
        return tuple(dict.fromkeys((*self.cues, *self.on_enter, *extra)))


@dataclass(frozen=True)
class Counterbalance:
    """How conditions are assigned (see ``assign_conditions``); ``block_size`` None: the smallest."""

    scheme: Literal["block", "latin_square"] = "block"
    block_size: int | None = None


@dataclass(frozen=True)
class Protocol:
    """A study protocol: conditions, how they are assigned, and the stages a run goes through."""

    name: str
    conditions: tuple[str, ...]
    stages: tuple[Stage, ...]
    description: str = ""
    counterbalance: Counterbalance = Counterbalance()
    choices: tuple[tuple[str, tuple[str, ...]], ...] = ()
    always_cues: tuple[str, ...] = ()
    events: tuple[str, ...] = ()
    cue_library: str = "default"
    record_from: str = ""
    source: str = ""

    def __post_init__(self) -> None:
        for name in ("conditions", "stages", "choices", "always_cues", "events"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        if not self.conditions:
            raise ValueError("no conditions")
        for c in self.conditions:
            if not NAME_RE.match(c):
                raise ValueError(f"condition {c!r} is not a valid name (letters, digits, _ . + -)")
        if len(set(self.conditions)) != len(self.conditions):
            raise ValueError("conditions repeat")
        if not self.stages:
            raise ValueError("no stages")
        ids = [s.id for s in self.stages]
        dup = next((i for i in ids if ids.count(i) > 1), None)
        if dup is not None:
            raise ValueError(f"stage id '{dup}' is used twice")
        choices = dict(self.choices)
        extra = set(self.events) & set(EVENTS)
        if extra:
            raise ValueError(f"events: '{sorted(extra)[0]}' is built in (built in: {', '.join(EVENTS)})")
        events = {*EVENTS, *self.events}
        if self.record_from and self.record_from not in ids:
            raise ValueError(f"record_from: no stage '{self.record_from}'")
        for s in self.stages:
            where = f"stage '{s.id}'"
            targets = [(s.next, "next")] + [(b.goto, f"branches[{k}]") for k, b in enumerate(s.branches)]
            for target, what in targets:
                if target is not None and target != END and target not in ids:
                    raise ValueError(f"{where}: {what} goes to unknown stage '{target}'")
            if s.advance == "event" and s.event not in events:
                raise ValueError(f"{where}: unknown event '{s.event}' (known: {', '.join(sorted(events))})")
            if s.advance == "choice" and s.choice not in choices:
                raise ValueError(f"{where}: choice '{s.choice}' is not declared in [choices]")
            conds = [c for b in s.branches for c in b.conditions] + [c for c, _cues, _enter in s.by_condition]
            for c in conds:
                if c not in self.conditions:
                    raise ValueError(f"{where}: unknown condition '{c}' (conditions: {', '.join(self.conditions)})")
            for b in s.branches:
                for name, values in b.choices:
                    if name not in choices:
                        raise ValueError(f"{where}: branch on undeclared choice '{name}'")
                    bad = [v for v in values if v not in choices[name]]
                    if bad:
                        raise ValueError(f"{where}: choice '{name}' has no value '{bad[0]}'")
        unreached = [i for i in ids if i not in self._reachable()]
        if unreached:
            raise ValueError(f"stage '{unreached[0]}' can never be reached")

    def _reachable(self) -> set[str]:
        seen, todo = set(), [self.stages[0].id]
        while todo:
            sid = todo.pop()
            if sid in seen or sid == END:
                continue
            seen.add(sid)
            s = self.stage(sid)
            todo += [self.following(sid), *(b.goto for b in s.branches)]
        return seen

    def stage(self, stage_id: str) -> Stage:
        for s in self.stages:
            if s.id == stage_id:
                return s
        raise KeyError(f"protocol '{self.name}' has no stage '{stage_id}'")

    def following(self, stage_id: str) -> str:
        """Where a stage goes when no branch matches: its ``next``, else the next stage in order."""
        s = self.stage(stage_id)
        if s.next is not None:
            return s.next
        i = [t.id for t in self.stages].index(stage_id)
        return self.stages[i + 1].id if i + 1 < len(self.stages) else END

    def next_stage(self, stage_id: str, condition: str, choices: Mapping[str, str]) -> str:
        """The stage after ``stage_id`` for this condition and these choices (``"end"`` at the end)."""
        for b in self.stage(stage_id).branches:
            if b.matches(condition, choices):
                return b.goto
        return self.following(stage_id)

    def choice_values(self, name: str) -> tuple[str, ...]:
        return dict(self.choices)[name]

    def all_cues(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys((*self.always_cues, *(c for s in self.stages for c in s.all_cues()))))


def check_cues(protocol: Protocol, library: CueLibrary) -> None:
    """Every cue the protocol names must be in the library (ValueError naming stage and cue)."""
    missing = [c for c in protocol.always_cues if c not in library]
    if missing:
        raise ValueError(f"always_cues: cue '{missing[0]}' is not in cue library '{library.name}'")
    for s in protocol.stages:
        missing = [c for c in s.all_cues() if c not in library]
        if missing:
            raise ValueError(f"stage '{s.id}': cue '{missing[0]}' is not in cue library '{library.name}'")


# --------------------------------------------------------------------------------------------
# Reading


def _branch(t: Table) -> Branch:
    goto = t.text("goto", pattern=NAME_RE)
    conditions = t.strings("condition", pattern=NAME_RE)
    choices_t = t.table("choice")
    choices: list[tuple[str, tuple[str, ...]]] = []
    if choices_t is not None:
        for name in list(choices_t.data):
            if not IDENT_RE.match(name):
                choices_t.fail(f"{name!r} is not a valid choice name")
            choices.append((name, choices_t.strings(name, required=True, pattern=NAME_RE)))
        choices_t.done()
    t.done()
    if not conditions and not choices:
        t.fail("a branch needs 'condition' and/or 'choice' (use 'next' for an unconditional one)")
    return Branch(goto, conditions, tuple(choices))


def _stage(t: Table, source: str) -> Stage:
    sid = t.text("id", pattern=NAME_RE)
    t.where = f"{source}: stage '{sid}'"
    advance = t.text("advance")
    by_cond: list[tuple[str, tuple[str, ...], tuple[str, ...]]] = []
    by_t = t.table("by_condition")
    if by_t is not None:
        for cond in list(by_t.data):
            ct = by_t.table(cond)
            assert ct is not None
            by_cond.append((cond, ct.strings("cues", pattern=IDENT_RE), ct.strings("on_enter", pattern=IDENT_RE)))
            ct.done()
        by_t.done()
    fields: dict[str, Any] = {
        "title": t.text("title", ""),
        "description": t.text("description", ""),
        "duration_s": t.number("duration_s"),
        "event": t.text("event", "", pattern=IDENT_RE),
        "choice": t.text("choice", "", pattern=IDENT_RE),
        "cues": t.strings("cues", pattern=IDENT_RE),
        "on_enter": t.strings("on_enter", pattern=IDENT_RE),
        "utterances": t.strings("utterances"),
        "next": t.text("next", "", pattern=NAME_RE) or None,
        "branches": tuple(_branch(b) for b in t.tables("branches")),
    }
    t.done()
    if any(not u.strip() for u in fields["utterances"]):
        t.fail("an utterance is empty")
    return Stage(sid, advance, by_condition=tuple(by_cond), **fields)  # type: ignore[arg-type]


def parse_protocol(data: Mapping[str, Any], source: str, cues: CueLibrary | None = None) -> Protocol:
    """A protocol from parsed TOML, checked against ``cues`` (default: the library it names).

    ValueError, in one line naming ``source`` and the place of the problem."""
    top = Table(data, source)
    name = top.text("name", pattern=SLUG_RE)
    description = top.text("description", "")
    conditions = top.strings("conditions", required=True)
    cb = Counterbalance()
    cb_t = top.table("counterbalance")
    if cb_t is not None:
        scheme = cb_t.text("scheme", "block")
        if scheme not in SCHEMES:
            cb_t.fail(f"scheme must be one of {', '.join(SCHEMES)}, got {scheme!r}")
        block = cb_t.integer("block_size")
        if block is not None and block < 1:
            cb_t.fail("block_size must be >= 1")
        cb_t.done()
        cb = Counterbalance(scheme, block)  # type: ignore[arg-type]
    choices: list[tuple[str, tuple[str, ...]]] = []
    ch_t = top.table("choices")
    if ch_t is not None:
        for cname in list(ch_t.data):
            if not IDENT_RE.match(cname):
                ch_t.fail(f"{cname!r} is not a valid choice name (a lower-case identifier)")
            values = ch_t.strings(cname, required=True, pattern=NAME_RE)
            if not values or len(set(values)) != len(values):
                ch_t.fail(f"'{cname}' needs distinct values")
            choices.append((cname, values))
        ch_t.done()
    library = top.text("cue_library", "default")
    always = top.strings("always_cues", pattern=IDENT_RE)
    events = top.strings("events", pattern=IDENT_RE)
    record_from = top.text("record_from", "")
    stages = []
    for st in top.tables("stages", required=True):
        try:
            stages.append(_stage(st, source))
        except ValueError as e:
            msg = str(e)
            raise ValueError(msg if msg.startswith(f"{source}: ") else f"{source}: {msg}") from None
    top.done()
    try:
        protocol = Protocol(
            name,
            conditions,
            tuple(stages),
            description,
            cb,
            tuple(choices),
            always,
            events,
            library,
            record_from,
            source,
        )
        check_cues(protocol, protocol_cues(protocol) if cues is None else cues)
    except ValueError as e:
        msg = str(e)
        raise ValueError(msg if msg.startswith(f"{source}: ") else f"{source}: {msg}") from None
    return protocol


def protocol_cues(protocol: Protocol) -> CueLibrary:
    """The cue library a protocol names: a built-in by name, or a file relative to the protocol's."""
    lib = protocol.cue_library
    if lib.endswith(".toml") or "/" in lib:
        p = Path(lib)
        return load_cues(p if p.is_absolute() or not protocol.source else Path(protocol.source).parent / p)
    return load_cues(lib)


def builtin_protocols() -> dict[str, Path]:
    """Built-in protocols (``pipelines/study/protocols/*.toml``) by name."""
    return builtin_files("study/protocols")


def load_protocol(name_or_path: str | Path, cues: CueLibrary | None = None) -> Protocol:
    """A built-in protocol by name (``"ch4-gaze"``) or a protocol file, validated (ValueError if bad)."""
    path = resolve(name_or_path, builtin_protocols(), "protocol")
    return parse_protocol(read_toml(path), str(path), cues)


# --------------------------------------------------------------------------------------------
# Running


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
    new = replace(run, stage_id=None if nxt == END else nxt, stage_started_ns=t_ns)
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
    now = int(t_ns) if run.paused_since_ns is None else run.paused_since_ns  # a paused timer is held
    return max(0.0, s.duration_s - (now - run.stage_started_ns) / 1e9)


# --------------------------------------------------------------------------------------------
# Assignment


@dataclass(frozen=True)
class Assignment:
    """Participant ``participant`` (from 1) in block ``block`` (from 1) runs ``order``.

    Between subjects ``order`` holds one condition; within subjects, every condition in its order."""

    participant: int
    block: int
    order: tuple[str, ...]

    @property
    def condition(self) -> str:
        return self.order[0]


def balanced_latin_square(n: int) -> list[list[int]]:
    """Williams' balanced Latin square: each condition once per position per row set, and each
    ordered pair of conditions adjacent equally often. n rows for even n, 2n for odd n."""
    if n < 1:
        raise ValueError("balanced_latin_square: n must be >= 1")
    first, lo, hi = [0], 1, n - 1
    while len(first) < n:  # 0, 1, n-1, 2, n-2, ...
        first.append(lo)
        lo += 1
        if len(first) < n:
            first.append(hi)
            hi -= 1
    rows = [[(c + r) % n for c in first] for r in range(n)]
    return rows if n % 2 == 0 else rows + [row[::-1] for row in rows]


def assign_conditions(
    conditions: Sequence[str],
    n_participants: int,
    seed: int,
    block_size: int | None = None,
    latin_square: bool = False,
) -> list[Assignment]:
    """Seeded block randomisation: the same arguments give the same table.

    Between subjects (default): every block of ``block_size`` participants (default: one per
    condition; must be a multiple of the number of conditions) holds each condition equally often,
    shuffled. With ``latin_square``: every participant runs every condition, the orders being the
    rows of a balanced Latin square (``block_size`` a multiple of its row count), shuffled within
    each block. A last, incomplete block is the start of a full shuffled one.
    """
    conds = list(conditions)
    if not conds or len(set(conds)) != len(conds):
        raise ValueError("assign_conditions: conditions must be distinct and at least one")
    if n_participants < 0:
        raise ValueError("assign_conditions: n_participants must be >= 0")
    if seed < 0:
        raise ValueError("assign_conditions: seed must be >= 0")
    units: list[tuple[str, ...]] = (
        [tuple(conds[i] for i in row) for row in balanced_latin_square(len(conds))]
        if latin_square
        else [(c,) for c in conds]
    )
    size = len(units) if block_size is None else block_size
    if size < 1 or size % len(units):
        what = "rows of the Latin square" if latin_square else "conditions"
        raise ValueError(f"block size {size} is not a multiple of the {len(units)} {what}")
    rng = np.random.default_rng(seed)
    out: list[Assignment] = []
    block = 0
    while len(out) < n_participants:
        block += 1
        pool = units * (size // len(units))
        for i in rng.permutation(len(pool)):
            if len(out) == n_participants:
                break
            out.append(Assignment(len(out) + 1, block, pool[int(i)]))
    return out


def assign(protocol: Protocol, n_participants: int, seed: int, block_size: int | None = None) -> list[Assignment]:
    """``assign_conditions`` with the protocol's conditions and counterbalancing scheme."""
    return assign_conditions(
        protocol.conditions,
        n_participants,
        seed,
        block_size if block_size is not None else protocol.counterbalance.block_size,
        protocol.counterbalance.scheme == "latin_square",
    )
