"""The coder's own edits, to undo and redo, kept in a sidecar of their own so undo survives a restart.

An ``Edit`` is what one action changed: per frame group, the frames it changed with their previous
and new (code, source); the session codes and JA-window decisions it changed, old and new. It is
found by comparing the coder's state before and after the action (``State.copy`` / ``diff``), so
every kind of edit (a label, a forward step's carrying or confirming, a clear, a window decision, a
session code) is recorded the same way, and undoing puts back exactly what was there, sources too.
Forward steps that go on from where the last one stopped, doing the same (carrying, or confirming),
join it: holding a code through a run of frames is one edit to undo.

``p01.codes.ana.json`` has its history in ``p01.codes.ana.history.json``::

    {"format": "gazewoz.codes-history", "version": 1, "session": {...as in the codes...},
     "coder": "ana", "codes": "<sha256 of the codes the history ends on>", "position": 12,
     "edits": [{"what": "coded gaze robot", "frame": 4,
                "frames": {"gaze": [[first, last, old_code, old_source, new_code, new_source], ...]},
                "session": {"gender": [null, "female"]}, "windows": [[null, {...decision...}]]}, ...]}

``edits[:position]`` are applied (undo goes back from ``position``), the rest can be redone. Written
atomically after the codes, at most ``LIMIT`` edits. A history whose ``codes`` digest is not that
of the codes file (the codes were changed by another program or another version, or a crash came
between the two writes) is renamed ``….history.aside.json`` with one warning: undo starts afresh.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from dataclasses import asdict, dataclass, field, replace
from functools import cached_property
from pathlib import Path

import numpy as np

from pipelines.annotation.codes import SOURCES, UNCODED, Scheme, Track, WindowDecision
from pipelines.session.atomic import atomic_write
from pipelines.session.sidecar import SessionRef

FORMAT = "gazewoz.codes-history"
VERSION = 1
LIMIT = 500
"""Edits kept (the oldest go first)."""
log = logging.getLogger("gazewoz.coding")


@dataclass
class State:
    """What a coder's edits change (the workstation's working copy, or a copy of it)."""

    tracks: dict[str, Track]
    session_codes: dict[str, str]
    windows: list[WindowDecision]

    def copy(self) -> State:
        tracks = {g: Track(t.code.copy(), t.source.copy()) for g, t in self.tracks.items()}
        return State(tracks, dict(self.session_codes), list(self.windows))

    def digest(self, scheme: Scheme) -> str:
        """A fingerprint of the codes as a sidecar stores them (an uncoded frame has no source)."""
        h = hashlib.sha256(json.dumps(scheme.to_dict(), sort_keys=True).encode())
        for g in sorted(self.tracks):
            t = self.tracks[g]
            code = t.code.astype(np.int16)
            h.update(g.encode() + code.tobytes() + np.where(code == UNCODED, 0, t.source).astype(np.int8).tobytes())
        h.update(json.dumps(sorted(self.session_codes.items())).encode())
        h.update(json.dumps(sorted((asdict(w) for w in self.windows), key=lambda w: w["cue_t_ns"])).encode())
        return h.hexdigest()


@dataclass(frozen=True)
class FrameChange:
    """One group's changed frames with their old and new code and source."""

    frames: np.ndarray
    old_code: np.ndarray
    old_source: np.ndarray
    new_code: np.ndarray
    new_source: np.ndarray

    def arrays(self) -> tuple[np.ndarray, ...]:
        return self.frames, self.old_code, self.old_source, self.new_code, self.new_source

    def runs(self) -> list[list[int]]:
        """``[first, last, old_code, old_source, new_code, new_source]`` per run of consecutive frames alike."""
        v = np.stack([self.old_code, self.old_source, self.new_code, self.new_source]).astype(np.int64)
        cut = np.flatnonzero((np.diff(self.frames) != 1) | np.any(np.diff(v, axis=1) != 0, axis=0)) + 1
        starts, ends = np.concatenate([[0], cut]), np.concatenate([cut - 1, [len(self.frames) - 1]])
        return [
            [int(self.frames[a]), int(self.frames[b]), *(int(x) for x in v[:, a])]
            for a, b in zip(starts, ends, strict=True)
        ]

    @classmethod
    def from_runs(cls, rows: list[list[int]]) -> FrameChange:
        frames = [np.arange(r[0], r[1] + 1) for r in rows]
        rep = [len(f) for f in frames]
        col = [np.repeat([r[k] for r in rows], rep) for k in range(2, 6)]
        return cls(np.concatenate(frames), *(c.astype(np.int16 if k % 2 == 0 else np.int8) for k, c in enumerate(col)))


@dataclass(frozen=True)
class Edit:
    what: str
    """What the coder did ("coded gaze robot", "cleared", ...)."""
    frame: int
    """Where undo and redo put the cursor: the first frame changed (else the cursor at the time)."""
    frames: dict[str, FrameChange] = field(default_factory=dict)
    session: dict[str, tuple[str | None, str | None]] = field(default_factory=dict)
    windows: tuple[tuple[WindowDecision | None, WindowDecision | None], ...] = ()
    steps: tuple[int, int] | None = None
    """A forward step's frames (from, to): the next step from ``to`` that does the same joins it, so
    holding a code through a run of frames (→ pressed again and again, or play) is one edit."""

    def joins(self, before: Edit) -> bool:
        return (
            self.steps is not None
            and before.steps is not None
            and before.steps[1] == self.steps[0]
            and before.what == self.what
        )

    def join(self, after: Edit) -> Edit:
        """This step's edit and the next's, as one."""
        assert self.steps is not None and after.steps is not None
        frames = dict(self.frames)
        for g, c in after.frames.items():
            b = frames.get(g)
            frames[g] = (
                c if b is None else FrameChange(*(np.concatenate(x) for x in zip(b.arrays(), c.arrays(), strict=True)))
            )
        return replace(self, frame=min(self.frame, after.frame), frames=frames, steps=(self.steps[0], after.steps[1]))

    def where(self) -> str:
        """The frames it changed, in words ("frame 5", "frames 6–10"), or "" for none."""
        if not self.frames:
            return ""
        first = min(int(c.frames[0]) for c in self.frames.values()) + 1
        last = max(int(c.frames[-1]) for c in self.frames.values()) + 1
        return f"frame {first}" if first == last else f"frames {first}–{last}"

    def line(self) -> str:
        where = self.where()
        return f"{self.what}, {where}" if where else self.what

    def apply(self, state: State, undo: bool) -> None:
        """Put the old values back (``undo``) or the new ones again."""
        for g, c in self.frames.items():
            t = state.tracks[g]
            t.code[c.frames] = c.old_code if undo else c.new_code
            t.source[c.frames] = c.old_source if undo else c.new_source
        for g, (old, new) in self.session.items():
            v = old if undo else new
            if v is None:
                state.session_codes.pop(g, None)
            else:
                state.session_codes[g] = v
        for old, new in self.windows:
            gone, put = (new, old) if undo else (old, new)
            cue = (gone or put).cue_t_ns  # type: ignore[union-attr]
            state.windows = [w for w in state.windows if w.cue_t_ns != cue] + ([put] if put else [])
            state.windows.sort(key=lambda w: w.cue_t_ns)

    def to_dict(self) -> dict[str, object]:
        return {
            "what": self.what,
            "frame": self.frame,
            "frames": {g: c.runs() for g, c in self.frames.items()},
            "session": {g: list(v) for g, v in self.session.items()},
            "windows": [[None if w is None else asdict(w) for w in pair] for pair in self.windows],
            "steps": None if self.steps is None else list(self.steps),
        }

    @cached_property
    def encoded(self) -> str:
        """Its JSON, made once: the history is written after every edit, up to ``LIMIT`` of them."""
        return json.dumps(self.to_dict(), separators=(",", ":"))


def diff(before: State, after: State, what: str, cursor: int) -> Edit | None:
    """The edit that turned ``before`` into ``after`` (None: nothing changed)."""
    frames = {}
    for g, t in after.tracks.items():
        b = before.tracks[g]
        idx = np.flatnonzero((b.code != t.code) | (b.source != t.source))
        if len(idx):
            frames[g] = FrameChange(idx, b.code[idx], b.source[idx], t.code[idx], t.source[idx])
    groups = sorted(set(before.session_codes) | set(after.session_codes))
    session = {g: (before.session_codes.get(g), after.session_codes.get(g)) for g in groups}
    session = {g: v for g, v in session.items() if v[0] != v[1]}
    old_w, new_w = ({w.cue_t_ns: w for w in s.windows} for s in (before, after))
    cues = sorted(set(old_w) | set(new_w))
    windows = tuple((old_w.get(q), new_w.get(q)) for q in cues if old_w.get(q) != new_w.get(q))
    if not (frames or session or windows):
        return None
    first = min((int(c.frames[0]) for c in frames.values()), default=cursor)
    return Edit(what, first, frames, session, windows)


class History:
    """The edits in order; ``edits[:position]`` are applied."""

    def __init__(self, edits: list[Edit] | None = None, position: int | None = None) -> None:
        self.edits = edits or []
        self.position = len(self.edits) if position is None else position

    def record(self, edit: Edit) -> None:
        """A new edit: the ones undone before it can no longer be redone (a step's may join the last)."""
        del self.edits[self.position :]
        if self.edits and edit.joins(self.edits[-1]):
            self.edits[-1] = self.edits[-1].join(edit)
        else:
            self.edits.append(edit)
        del self.edits[: max(0, len(self.edits) - LIMIT)]
        self.position = len(self.edits)

    def take_last(self, edit: Edit) -> bool:
        """Take ``edit`` back out if it is the last edit and applied (to record it again, grown: a
        dragged edge's edit while the drag goes on). False: it is not, and nothing changed."""
        if not self.edits or self.edits[-1] is not edit or self.position != len(self.edits):
            return False
        self.edits.pop()
        self.position -= 1
        return True

    def undo(self) -> Edit | None:
        if self.position == 0:
            return None
        self.position -= 1
        return self.edits[self.position]

    def redo(self) -> Edit | None:
        if self.position == len(self.edits):
            return None
        self.position += 1
        return self.edits[self.position - 1]


def history_path(sidecar: Path) -> Path:
    """``p01.codes.ana.json`` -> ``p01.codes.ana.history.json`` (not a coder's sidecar: coder names have no dot)."""
    return sidecar.with_name(sidecar.name.removesuffix(".json") + ".history.json")


def save_history(path: Path, history: History, ref: SessionRef, coder: str, digest: str) -> None:
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "session": ref.to_dict(),
        "coder": coder,
        "codes": digest,
        "position": history.position,
        "saved_ns": time.time_ns(),
    }
    text = (
        json.dumps(doc, separators=(",", ":"))[:-1] + ',"edits":[' + ",".join(e.encoded for e in history.edits) + "]}\n"
    )
    atomic_write(path, lambda f: f.write(text.encode("utf-8")))


def load_history(path: Path, ref: SessionRef, coder: str, scheme: Scheme, digest: str) -> tuple[History, str | None]:
    """The history of codes whose digest is ``digest``, and None; or, where it does not fit them (or
    cannot be read), an empty history and the warning line, the file renamed aside."""
    if not path.exists():
        return History(), None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        if doc.get("format") != FORMAT or doc.get("version") != VERSION:
            why = f"not a version-{VERSION} codes history"
        elif doc.get("coder") != coder or doc.get("session", {}).get("session_id") != ref.session_id:
            why = "made for another coder or session"
        elif doc.get("codes") != digest:
            why = "the codes were changed since (by another program or version)"
        else:
            history = History([_edit(e, ref.n_frames, scheme) for e in doc["edits"]], int(doc["position"]))
            if not 0 <= history.position <= len(history.edits):
                raise ValueError(f"position {history.position} of {len(history.edits)} edits")
            return history, None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, AttributeError, KeyError, TypeError, ValueError) as e:
        why = f"damaged ({type(e).__name__}: {e})"
    aside = path.with_name(path.name.removesuffix(".json") + ".aside.json")
    try:
        path.replace(aside)
        kept = f"set aside as {aside.name}"
    except OSError as e:
        kept = f"not used (cannot rename it: {e.strerror})"
    line = f"{path.name}: {why}; {kept}, undo starts from the codes as they are"
    log.warning("%s", line)
    return History(), line


def _edit(d: dict, n_frames: int, scheme: Scheme) -> Edit:
    """One stored edit, checked against the session's frames and the scheme (ValueError where it does not fit)."""
    frames = {}
    for g, rows in d["frames"].items():
        if scheme.group(g).scope != "frame":
            raise ValueError(f"group {g} is not coded per frame")
        k = len(scheme.group(g).codes)
        for a, b, oc, os_, nc, ns in rows:
            if not (0 <= a <= b < n_frames) or not all(-1 <= c < k for c in (oc, nc)):
                raise ValueError(f"group {g}: run {a}..{b} codes {oc}/{nc} do not fit")
            if not all(0 <= s < len(SOURCES) for s in (os_, ns)):
                raise ValueError(f"group {g}: source {os_}/{ns}")
        frames[g] = FrameChange.from_runs(rows)
    session = {}
    for g, (old, new) in d["session"].items():
        for v in (old, new):
            if v is not None:
                scheme.group(g).index(v)
        session[g] = (old, new)
    windows = tuple(tuple(None if w is None else WindowDecision(**w) for w in pair) for pair in d["windows"])
    if any(len(pair) != 2 or pair == (None, None) for pair in windows):
        raise ValueError("a window change without its decisions")
    steps = d.get("steps")
    steps = None if steps is None else (int(steps[0]), int(steps[1]))
    return Edit(str(d["what"]), int(d["frame"]), frames, session, windows, steps)  # type: ignore[arg-type]
