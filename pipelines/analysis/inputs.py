"""A session as the analysis sees it: its participants, each with per-frame gaze, stages, choices,
JA cues and (corridor) positions, from one of three sources.

- ``codes``: the coders' sidecars; the consensus (majority vote per frame, ``consensus_codes``)
  when several coded, that coder's codes when one did. The gaze location is the scheme's looking
  group (the thesis' ``gaze``: left_object / robot / right_object / other).
- ``truth``: the simulator's ground truth (``/gazewoz/sim/truth``: where the eyes are directed);
  for validation against what the simulator planted.
- ``estimates``: per-frame codes from the Read pipeline, computed by the caller (the CLI runs
  ``coding.prefill``) and passed in as ``frame_codes``.

**Participants.** A session holds one participant per trial. Trials start at ``trial`` events;
without them, at every re-entry into the session's first stage (ch.4 sessions go IS … AC, IS …);
without stages the whole session is one trial. With ``truth``, the trial's participant is the
person (role ``participant``) seen most in it; with no trials, every participant-role person is
one participant over the frames they were in. Names: the session's participant id (else the file
name), with ``#k`` for the k-th participant when there are several.

Stages restart in each trial (frames before its first stage have none). Choices are ``choice``
events, ``name=value`` (``choice1=box2``) or a bare value (ch.4's drink, named ``choice``); the
protocol's boxes map to the scene's objects (box1 = right_object, the !JA box; box2 =
left_object, the JA box; thesis §6.2.3).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import pairwise
from pathlib import Path
from typing import Literal

import numpy as np

from pipelines.annotation.agreement import consensus_codes
from pipelines.annotation.codes import CoderCodes
from pipelines.messages import PersonTruth, ProtocolEvent
from pipelines.session.errors import SessionError
from pipelines.session.reader import Session
from pipelines.session.sidecar import find_sidecars, load_codes
from pipelines.session.timeline import WINDOW_S, CueMark, Timeline, open_timeline

Source = Literal["codes", "truth", "estimates"]
GAZE_SOURCES: tuple[Source, ...] = ("codes", "truth", "estimates")  # where the analysis takes gaze per frame from
BOXES = {"box1": "right_object", "box2": "left_object"}
CUE_OBJECT = {"ja_left": "left_object", "ja_right": "right_object"}
NOTE_RE = re.compile(r"^person(\d+) (entry|pass|final)_y_m=([-+0-9.eE]+)$")


@dataclass(frozen=True)
class Unit:
    """One participant (one trial) of a session."""

    participant: str
    session: str
    condition: str
    t_ns: np.ndarray
    code: np.ndarray
    """Gaze location per frame (object array; None: not coded / not in view)."""
    stage: np.ndarray
    choices: tuple[tuple[str, str], ...]
    ja_cues: tuple[CueMark, ...]
    window_decisions: dict[int, bool] = field(default_factory=dict)
    """Coders' Looking decisions of the window before a JA cue, by the cue's t_ns."""
    person_id: int | None = None

    @property
    def t_s(self) -> np.ndarray:
        return (self.t_ns - self.t_ns[0]) / 1e9 if len(self.t_ns) else np.zeros(0)

    def choice(self, name: str) -> str | None:
        vals = [v for n, v in self.choices if n == name]
        return vals[-1] if vals else None

    @property
    def final_choice(self) -> str | None:
        """The chosen object (CH): the last choice recorded in the trial."""
        return self.choices[-1][1] if self.choices else None

    @property
    def ja_object(self) -> str | None:
        for c in self.ja_cues:
            if c.cue in CUE_OBJECT:
                return CUE_OBJECT[c.cue]
        return None

    def looking_at_cue(
        self, cue: CueMark, window_s: float = WINDOW_S, looking_codes: Sequence[str] = ("robot",)
    ) -> bool:
        """L / !L at a JA cue: the coders' window decision if they made one, else Looking in any
        frame of the ``window_s`` before the cue (thesis §6.2.7); ``window_s`` = 0: the last frame
        before the cue. Frames with no code count as !L; no frame at all is an error."""
        if cue.t_ns in self.window_decisions:
            return self.window_decisions[cue.t_ns]
        before = self.t_ns < cue.t_ns
        win = before & (self.t_ns >= cue.t_ns - round(window_s * 1e9))
        if not win.any():
            if not before.any():
                raise ValueError(f"{self.participant}: no frame before the JA cue at {cue.t_ns}")
            win = np.zeros_like(before)
            win[np.flatnonzero(before)[-1]] = True
        return any(c in looking_codes for c in self.code[win])


@dataclass(frozen=True)
class Corridor:
    """Thesis ch.7: one passer-by's lateral positions (m) at the Entry, Pass and Final points."""

    participant: str
    condition: str
    person_id: int
    y_m: dict[str, float]


@dataclass(frozen=True)
class StudySession:
    path: Path
    timeline: Timeline
    units: tuple[Unit, ...]
    corridor: tuple[Corridor, ...]
    coders: tuple[CoderCodes, ...] = ()
    """The coders' codes: those the gaze came from (``codes``), or with ``estimates`` the sidecars
    there are, to compare the estimator with (none with ``truth``)."""
    gaze: np.ndarray | None = None
    """The whole session's gaze per frame with ``codes`` and ``estimates`` (object array, None: none)."""


def _events(s: Session, tl: Timeline) -> list[tuple[int, ProtocolEvent]]:
    if "/gazewoz/protocol" not in s.topics:
        return []
    out = []
    for m in s.messages(["/gazewoz/protocol"]):
        if isinstance(m, ProtocolEvent):
            out.append((min(int(np.searchsorted(tl.t_ns, m.t_ns, side="left")), tl.n_frames - 1), m))
    return out


def parse_choice(e: ProtocolEvent) -> tuple[str, str]:
    name, _, value = e.value.partition("=")
    if not value:
        name, value = "choice", e.value
    return name, BOXES.get(value, value)


def trial_spans(events: Sequence[tuple[int, ProtocolEvent]], n_frames: int) -> list[tuple[int, int]]:
    """[first, end) frame spans of the trials (see the module's docstring)."""
    starts = [f for f, e in events if e.kind == "trial"]
    if not starts:
        stages = [(f, e.value) for f, e in events if e.kind == "stage"]
        starts = [f for f, v in stages if v == stages[0][1]] if stages else []
    starts = sorted(set(starts))
    if not starts:
        return [(0, n_frames)]
    bounds = [*starts, n_frames]
    return [(a, b) for a, b in pairwise(bounds) if b > a]


def coders_codes(path: Path, tl: Timeline) -> tuple[CoderCodes, list[CoderCodes]]:
    """The consensus of a session's coders (or the one coder's codes), and the coders."""
    found = find_sidecars(path)
    if not found:
        raise SessionError(f"{path}: nobody has coded it (no {path.stem}.codes.*.json); use --source estimates")
    coders = [load_codes(p, tl.ref) for p in found.values()]
    try:
        return (coders[0] if len(coders) == 1 else consensus_codes(coders)), coders
    except ValueError as e:
        raise SessionError(f"{path}: {e}") from None


def _window_votes(coders: Sequence[CoderCodes]) -> dict[int, bool]:
    """Majority of the coders' window decisions per cue (a tie decides nothing)."""
    votes: dict[int, list[bool]] = {}
    for c in coders:
        for w in c.windows:
            votes.setdefault(w.cue_t_ns, []).append(w.looking)
    out = {}
    for t, v in votes.items():
        yes = sum(v)
        if yes * 2 != len(v):
            out[t] = yes * 2 > len(v)
    return out


def _truth(s: Session, tl: Timeline) -> tuple[dict[int, np.ndarray], dict[int, str], dict[int, np.ndarray]]:
    """Per person: gaze target per frame (None where absent), role, lateral y_m per frame (NaN)."""
    if "/gazewoz/sim/truth" not in s.topics:
        raise SessionError(f"{s.path}: no simulator ground truth (/gazewoz/sim/truth): not a simulated session")
    codes: dict[int, np.ndarray] = {}
    roles: dict[int, str] = {}
    ys: dict[int, np.ndarray] = {}
    n = tl.n_frames
    for m in s.messages(["/gazewoz/sim/truth"]):
        if not isinstance(m, PersonTruth) or m.camera != tl.camera:
            continue
        f = int(np.searchsorted(tl.t_ns, m.t_ns, side="left"))
        if f >= n or tl.t_ns[f] != m.t_ns:
            continue
        if m.person_id not in codes:
            codes[m.person_id] = np.full(n, None, dtype=object)
            ys[m.person_id] = np.full(n, np.nan)
        codes[m.person_id][f] = m.gaze_target
        ys[m.person_id][f] = m.y_m
        roles[m.person_id] = m.role
    return codes, roles, ys


def load_study_session(
    path: Path,
    source: Source,
    *,
    frame_codes: np.ndarray | None = None,
    camera: str | None = None,
) -> StudySession:
    """The participants of one session (see the module's docstring)."""
    if source not in GAZE_SOURCES:
        raise ValueError(f"source must be one of {', '.join(GAZE_SOURCES)}, not {source!r}")
    with Session.open(path) as s:
        tl = open_timeline(s, camera)
        events = _events(s, tl)
        decisions: dict[int, bool] = {}
        per_person: dict[int, np.ndarray] = {}
        roles: dict[int, str] = {}
        whole: np.ndarray | None = None
        coders: list[CoderCodes] = []
        if source == "codes":
            codes, coders = coders_codes(path, tl)
            g = codes.scheme.looking_group
            if g is None:
                raise SessionError(f"{path}: the coding scheme '{codes.scheme.name}' has no gaze (looking) group")
            whole = codes.names(g.name)
            decisions = _window_votes(coders)
        elif source == "estimates":
            if frame_codes is None or len(frame_codes) != tl.n_frames:
                raise ValueError(f"{path}: estimates need one code per frame ({tl.n_frames})")
            whole = np.asarray(frame_codes, dtype=object)
            coders = _coders_if_any(path, tl)
        else:
            per_person, roles, _ys = _truth(s, tl)
        md = s.metadata
    base = md.participant_id or path.stem
    spans = trial_spans(events, tl.n_frames)
    has_trials = len(spans) > 1 or any(e.kind in ("trial", "stage") for _, e in events)
    participants = sorted(
        (p for p in per_person if roles.get(p) == "participant"),
        key=lambda p: int(np.flatnonzero([c is not None for c in per_person[p]])[0]),
    )
    pieces: list[tuple[int, int, np.ndarray, int | None]] = []
    if whole is not None:
        pieces = [(a, b, whole[a:b], None) for a, b in spans]
    elif has_trials:
        for a, b in spans:
            seen = {p: sum(c is not None for c in per_person[p][a:b]) for p in participants}
            best = max(seen, key=lambda p: seen[p], default=None)
            if best is not None and seen[best] > 0:
                pieces.append((a, b, per_person[best][a:b], best))
    else:
        for p in participants:
            present = np.flatnonzero([c is not None for c in per_person[p]])
            a, b = int(present[0]), int(present[-1]) + 1
            pieces.append((a, b, per_person[p][a:b], p))
    conditions = [(f, e.value) for f, e in events if e.kind == "condition"]
    units = []
    for k, (a, b, code, pid) in enumerate(pieces, 1):
        stage = np.full(b - a, "", dtype=object)
        for f, e in events:
            if e.kind == "stage" and a <= f < b:
                stage[f - a :] = e.value
        choices = tuple(parse_choice(e) for f, e in events if e.kind == "choice" and a <= f < b)
        cues = tuple(c for c in tl.ja_cues if a <= c.frame < b)
        cond = next((v for f, v in reversed(conditions) if f < b), tl.condition)
        name = base if len(pieces) == 1 else f"{base}#{k}"
        units.append(Unit(name, path.name, cond, tl.t_ns[a:b].copy(), code, stage, choices, cues, dict(decisions), pid))
    corridor = _corridor(events, base, tl)
    return StudySession(path, tl, tuple(units), corridor, tuple(coders), whole)


def _coders_if_any(path: Path, tl: Timeline) -> list[CoderCodes]:
    """The session's coders, to compare estimates with; none where there are none or they do not load."""
    try:
        return coders_codes(path, tl)[1] if find_sidecars(path) else []
    except SessionError:
        return []


def _corridor(events: Sequence[tuple[int, ProtocolEvent]], base: str, tl: Timeline) -> tuple[Corridor, ...]:
    """Entry / Pass / Final lateral positions from the notes the tracker (or the simulator) wrote:
    ``person<id> entry_y_m=<y>``, whatever the gaze source. (The simulator notes the planned
    positions of the points; its ground-truth body lags them on the diagonal, so the truth at the
    note's instant would be another measure.)"""
    got: dict[int, dict[str, float]] = {}
    for _f, e in events:
        m = NOTE_RE.match(e.value) if e.kind == "note" else None
        if m is None:
            continue
        pid, point = int(m.group(1)), m.group(2)
        got.setdefault(pid, {})[point] = float(m.group(3))
    complete = [p for p in sorted(got) if set(got[p]) == {"entry", "pass", "final"}]
    return tuple(Corridor(f"{base}#p{p}", tl.condition, p, got[p]) for p in complete)
