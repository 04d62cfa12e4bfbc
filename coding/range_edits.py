"""A coder's edits of many frames at once, and undo / redo (no UI here): a marked range coded or
cleared, a run's edge moved by a frame (Alt+← / Alt+→) or dragged (``coding.edges``). Each is one
``coding.history.Edit``, saved before the method returns.

``RangeEdits`` is a base of ``coding.workstation.Workstation``, which sets the attributes it reads
and has the methods it calls (under ``TYPE_CHECKING`` below).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from pipelines.annotation.codes import SOURCES, UNCODED, Scheme, Track, WindowDecision
from pipelines.session.timeline import Timeline

from .edges import run_at, with_edges
from .history import Edit, History, State

MANUAL = SOURCES.index("manual")

DRAG_S = 1.5
"""Calls of ``drag_edges`` on one run less than this apart are one drag, and one edit."""


@dataclass
class _Drag:
    """A run's edges being dragged: the codes before, the run then, and the drag's edit so far."""

    group: str
    base: State
    run: tuple[int, int]
    t: float
    edit: Edit | None = None
    edits: int = 0
    """The history's position after the drag's last call."""


class RangeEdits:
    """Coding, clearing and reshaping runs of frames; undo and redo of every edit."""

    lock: threading.RLock
    scheme: Scheme
    timeline: Timeline
    tracks: dict[str, Track]
    windows: list[WindowDecision]
    history: History
    cursor: int
    mark: int | None
    """One end of the range ``clear`` uncodes (the cursor is the other); None: the cursor's frame only."""
    _drag: _Drag | None = None

    if TYPE_CHECKING:  # the workstation's

        def _state(self) -> State: ...
        def _record(self, before: State, what: str, steps: tuple[int, int] | None = None) -> Edit | None: ...
        def save(self) -> None: ...
        def _notify(self, what: str) -> None: ...
        def goto(self, frame: int) -> int: ...

    def code_range(self, group: str, code: str, first: int | None = None, last: int | None = None) -> Edit | None:
        """Code frames ``first``..``last`` (default: ``selection()``) of a frame group, as one edit; the
        mark goes. Stored as ``manual``, like codes carried on: no frame's proposal was decided on its own.
        None: they had that code already."""
        with self.lock:
            g = self.scheme.group(group)
            if g.scope != "frame":
                raise ValueError(f"{group} is coded once per session, not per frame")
            return self._set_range([self.tracks[group]], g.index(code), f"coded {group} {code}", first, last)

    def move_boundary(self, direction: int) -> Edit | None:
        """Move the edge of the run of one code at the cursor one frame (``direction`` -1: left, 1:
        right), as one edit, in every frame group whose coded run has that edge at the cursor: on the
        run's last frame → extends it (its first frame ← too), on its first frame → shrinks it, the
        frame taking its neighbour's code (or none). The cursor moves with the edge, so pressing
        again goes on. ValueError: no run of a code has an edge at the cursor."""
        with self.lock:
            if direction not in (-1, 1):
                raise ValueError(f"direction {direction}: -1 (left) or 1 (right)")
            f, n = self.cursor, self.timeline.n_frames
            before, moved = self._state().copy(), []
            for name, t in self.tracks.items():
                k = int(t.code[f])
                if k == UNCODED:
                    continue
                ahead = f + direction  # the frame past the edge on the side moved to
                behind = f - direction
                if 0 <= ahead < n and int(t.code[ahead]) != k:  # the run ends here: it grows by one
                    t.code[ahead], t.source[ahead] = k, MANUAL
                elif 0 <= behind < n and int(t.code[behind]) != k:  # the run starts here: it gives one up
                    t.code[f], t.source[f] = t.code[behind], MANUAL
                else:
                    continue
                moved.append(name)
            if not moved:
                raise ValueError(f"no run of a code starts or ends at frame {f + 1}: nothing to move")
            side = "right" if direction > 0 else "left"
            edit = self._record(before, f"moved the {' and '.join(moved)} boundary {side}")
            if edit is not None:
                self.save()
                self._notify("codes")
            self.goto(f + direction)
            return edit

    def run_at(self, group: str, frame: int | None = None) -> tuple[int, int]:
        """The first and last frame of the run of one code (or of uncoded frames) at ``frame``
        (default: the cursor) in a frame group."""
        with self.lock:
            return run_at(self.tracks[group].code, self.cursor if frame is None else frame)

    def drag_edges(self, group: str, first: int, last: int) -> Edit | None:
        """Move the edges of the run at the cursor in a frame group so that it spans ``first``..``last``
        (``coding.edges.with_edges``); the cursor stays in it. Calls less than ``DRAG_S`` apart on
        the same run, with no other edit between them, are one drag: each reshapes the run from
        where the drag began, and the drag is one edit (one undo puts back the codes from before it).
        None: nothing changed."""
        with self.lock:
            if self.scheme.group(group).scope != "frame":
                raise ValueError(f"{group} is coded once per session, not per frame")
            d, now = self._drag, time.monotonic()
            going_on = (
                d is not None
                and d.group == group
                and now - d.t < DRAG_S
                and (self.history.take_last(d.edit) if d.edit is not None else d.edits == self.history.position)
            )
            if not going_on or d is None:
                d = _Drag(group, self._state().copy(), run_at(self.tracks[group].code, self.cursor), now)
            moved = with_edges(d.base.tracks[group], d.run, first, last, MANUAL)
            t = self.tracks[group]
            t.code[:], t.source[:] = moved.code, moved.source
            d.edit = self._record(d.base, f"moved the {group} edges")
            d.t, d.edits, self._drag = now, self.history.position, d
            self.save()
            self._notify("codes")
            lo, hi = sorted((first, last))
            if not lo <= self.cursor <= hi:
                self.goto(int(np.clip(self.cursor, lo, hi)))
            return d.edit

    # -- undo, redo, clear ---------------------------------------------------------------------------

    def undo(self) -> Edit | None:
        """Undo this coder's last edit (codes and sources as they were); the cursor goes to its first
        frame. None: nothing to undo."""
        return self._replay(undo=True)

    def redo(self) -> Edit | None:
        """Redo the last edit undone (None: none); a new edit after undos drops the ones undone."""
        return self._replay(undo=False)

    def _replay(self, undo: bool) -> Edit | None:
        with self.lock:
            edit = self.history.undo() if undo else self.history.redo()
            if edit is None:
                return None
            state = self._state()
            edit.apply(state, undo)
            self.windows = state.windows  # replaced, not changed in place
            self.save()
            self._notify("codes")
            self.goto(edit.frame)
            return edit

    def toggle_mark(self) -> int | None:
        """Mark the cursor's frame as one end of the range to clear, or drop the mark (returned)."""
        with self.lock:
            self.mark = None if self.mark is not None else self.cursor
            self._notify("mark")
            return self.mark

    def selection(self) -> tuple[int, int]:
        """The frames ``clear`` uncodes (and a code typed codes): from the mark to the cursor (either
        way), or the cursor's frame."""
        m = self.cursor if self.mark is None else self.mark
        return min(m, self.cursor), max(m, self.cursor)

    def clear(self, first: int | None = None, last: int | None = None) -> Edit | None:
        """Uncode frames ``first``..``last`` (default: ``selection()``) in every frame group; the mark
        goes. None: they were uncoded already."""
        with self.lock:
            return self._set_range(list(self.tracks.values()), UNCODED, "cleared", first, last)

    def _set_range(self, tracks: list[Track], k: int, what: str, first: int | None, last: int | None) -> Edit | None:
        """Set frames ``first``..``last`` (default: ``selection()``) of ``tracks`` to code ``k`` as one
        edit, stored as ``manual``; the mark goes. None: nothing changed."""
        if first is None:
            first, last = self.selection()
        last = first if last is None else last
        first, last = (int(np.clip(f, 0, self.timeline.n_frames - 1)) for f in sorted((first, last)))
        before = self._state().copy()
        for t in tracks:
            t.code[first : last + 1], t.source[first : last + 1] = k, MANUAL
        edit = self._record(before, what)
        self.mark = None
        if edit is not None:
            self.save()
            self._notify("codes")
        self._notify("mark")
        return edit
