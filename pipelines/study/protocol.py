"""Study protocols as TOML files: the stages, their cues and how each ends.

Running one is ``pipelines.study.protocol_run``; assigning conditions ``pipelines.study.assignment``.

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

    [[markers]]                      # optional: the wizard's event markers, stamped at the key
    label = "smiles"                 #   press; key: a digit pressed with Shift, unique (default: the
    key = "1"                        #   next free digit). None given: "marker 1" .. "marker 9".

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
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pipelines._toml import IDENT_RE, NAME_RE, SLUG_RE, Table, builtin_files, read_toml, resolve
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


MARKER_KEYS = "1234567890"
"""The keys of event markers (pressed with Shift: the cues' own keys are unshifted)."""


@dataclass(frozen=True)
class Marker:
    """An event marker the wizard stamps with a key press (Shift + ``key``)."""

    label: str
    key: str

    def __post_init__(self) -> None:
        if not self.label.strip() or len(self.label) > 40:
            raise ValueError(f"marker label {self.label!r} must be 1-40 characters")
        if len(self.key) != 1 or self.key not in MARKER_KEYS:
            raise ValueError(f"marker '{self.label}': key {self.key!r} must be one digit, 0-9 (pressed with Shift)")


DEFAULT_MARKERS = tuple(Marker(f"marker {k}", k) for k in MARKER_KEYS[:9])
"""The markers of a protocol that names none."""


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
    markers: tuple[Marker, ...] = DEFAULT_MARKERS

    def __post_init__(self) -> None:
        for name in ("conditions", "stages", "choices", "always_cues", "events", "markers"):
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
        for what, values in (("label", [m.label for m in self.markers]), ("key", [m.key for m in self.markers])):
            dup = next((v for v in values if values.count(v) > 1), None)
            if dup is not None:
                raise ValueError(f"markers: {what} '{dup}' is used twice")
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


def _markers(tables: list[Table]) -> tuple[Marker, ...]:
    """The protocol's markers: each a label and (or the next free digit) a key."""
    if not tables:
        return DEFAULT_MARKERS
    if len(tables) > len(MARKER_KEYS):
        tables[0].fail(f"at most {len(MARKER_KEYS)} markers (one a digit key)")
    given = [(t, t.text("label"), t.text("key", "")) for t in tables]
    free = [k for k in MARKER_KEYS if k not in {key for _t, _l, key in given}]
    out = []
    for t, label, key in given:
        t.done()
        try:
            out.append(Marker(label, key or free.pop(0)))
        except ValueError as e:
            t.fail(str(e))
    return tuple(out)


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
    markers = _markers(top.tables("markers"))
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
            markers,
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
