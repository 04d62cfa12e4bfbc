"""One coder coding one session: the cursor, the codes, saving, prefill and review — no UI here.

``coding.app`` (the browser) and ``viewer.rerun_log.CodingReplay`` (Rerun) are views of a
``Workstation``; every action goes through its methods, under one lock (viser runs callbacks on a
thread pool), and each change of a code is saved to the coder's sidecar before the method returns.

Codes are states that hold until changed: a forward move (Next, +10, play) carries each group's
code at the frame being left onto the frames stepped over that have no code yet; jumps (to a
stage, a cue, a disagreement, a review frame) carry nothing. A prefill changes one thing only:
each frame shows the pipeline's proposal, and a forward move from a frame the coder left uncoded
confirms that frame's proposal, there only (the frames stepped over were not seen). A code at the
frame left carries on exactly as without a prefill; a code typed where a proposal is shown is stored
as ``prefill_changed`` (or ``prefill_confirmed`` when it is the proposal).

A blind coder is given nothing derived from the condition, the outcomes, the estimator or other
coders: ``info`` leaves out the condition, the stage names (the protocol's stages depend on the
condition), the cues, the robot's gaze, the choices, the prefill's proposal and other coders'
disagreements, and a blind workstation takes no prefill.

Every change of the coder's own codes (a label, a forward step's carrying or confirming, a clear, a
window decision, a session code) is an ``coding.history.Edit``: ``undo`` / ``redo`` put back exactly
the codes and sources it changed and move the cursor to its first frame, and the history is saved
after the codes, in a sidecar of its own, so undo survives a restart. ``clear`` uncodes the frame at
the cursor, or the frames from the mark (``toggle_mark``) to the cursor, in every frame group; a code
typed while a frame is marked codes that range (``code_range``), ``move_boundary`` moves the edge of
a run of one code at the cursor by a frame and ``drag_edges`` to where its handle is dragged: each is
one edit (``coding.range_edits``).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from pipelines.annotation.codes import SOURCES, UNCODED, CoderCodes, Prefill, Scheme, Track, WindowDecision
from pipelines.session import Session
from pipelines.session.errors import SessionError
from pipelines.session.sidecar import check_coder, find_sidecars, load_codes, save_codes, sidecar_path
from pipelines.session.timeline import CueMark, Timeline, next_mark, open_timeline, robot_look
from viewer.frame import PersonView

from .adapting import Acceptance, Adapter, AdaptResult
from .frames import FrameReader
from .history import Edit, State, diff, history_path, load_history, save_history
from .range_edits import RangeEdits

if TYPE_CHECKING:
    from pipelines.read.adapt import AdaptedFusion

MANUAL, CONFIRMED, CHANGED = (SOURCES.index(s) for s in SOURCES)
SPEEDS = (0.25, 0.5, 1.0, 2.0, 4.0)
BLIND_PREFILL = (
    "--blind and --prefill cannot be used together: the prefill's proposals come from the estimator, "
    "which a blind coder must not see"
)


@dataclass(frozen=True)
class FrameInfo:
    """What is shown alongside a frame (None: hidden from a blind coder, or not in the recording)."""

    frame: int
    n_frames: int
    t_ns: int
    t_s: float
    stage: str
    """The stage's name ("#3", its number, for a blind coder)."""
    condition: str | None
    robot_pan_tilt_deg: tuple[float, float] | None
    cue: str | None
    """The last cue started at or before this frame (and within 3 s)."""
    choices: str
    """The choices recorded so far ("" for a blind coder)."""
    codes: dict[str, tuple[str, str] | None]
    """group -> (code, source) at this frame."""
    proposal: tuple[str, str, float] | None
    """The prefill's group, code and probability."""
    others_disagree: tuple[str, ...]
    """Other coders whose code of a frame group differs here."""
    problem: str | None = None
    """What of this frame could not be read (a damaged part of the file), in one line."""
    acceptance: Acceptance | None = None
    """How many of the proposals this coder decided they confirmed (None: no prefill)."""
    others_coded: tuple[tuple[str, str], ...] = ()
    """Per coder of ``others_disagree``, what they coded here where it differs ("left_object", or
    "gaze left_object, point none" where several groups differ)."""


class Workstation(FrameReader, RangeEdits):
    def __init__(
        self,
        session_path: Path,
        coder: str,
        scheme: Scheme,
        *,
        blind: bool = False,
        camera: str | None = None,
        prefill: Prefill | None = None,
    ) -> None:
        if blind and prefill is not None:
            raise ValueError(BLIND_PREFILL)
        self.path = Path(session_path)
        self.coder = check_coder(coder)
        self.session = Session.open(self.path)
        try:
            self.timeline: Timeline = open_timeline(self.session, camera)
        except SessionError:
            self.session.close()
            raise
        self.blind = blind
        self._prefill = prefill
        self.people: dict[int, tuple[PersonView, ...]] = {}
        """Who the pipeline saw in each depth frame (by t_ns; with a prefill), for the 3D view."""
        self.sidecar = sidecar_path(self.path, coder)
        self.lock = threading.RLock()
        self.listeners: list[Callable[[str], None]] = []
        """Called (under the lock) after every change with what changed: "cursor" or "codes"."""
        n = self.timeline.n_frames
        if self.sidecar.exists():
            codes = load_codes(self.sidecar, self.timeline.ref)
            if codes.scheme.to_dict() != scheme.to_dict():
                raise SessionError(
                    f"{self.sidecar}: coded with scheme '{codes.scheme.name}', which differs from "
                    f"'{scheme.name}'; code with --scheme of that file or another coder name"
                )
            self.codes = codes
        else:
            self.codes = CoderCodes.empty(coder, scheme, n)
        self.scheme = scheme
        # the working copy: writable arrays (the frozen CoderCodes are rebuilt for every save)
        self.tracks = {g: Track(t.code.copy(), t.source.copy()) for g, t in self.codes.tracks.items()}
        self.session_codes = dict(self.codes.session_codes)
        self.windows: list[WindowDecision] = list(self.codes.windows)
        self.history_file = history_path(self.sidecar)
        self.history, self.history_warning = load_history(
            self.history_file, self.timeline.ref, coder, scheme, self._state().digest(scheme)
        )
        """This coder's edits (undo / redo); the warning line where a stored history was set aside."""
        self.mark: int | None = None
        """One end of the range ``clear`` uncodes (the cursor is the other); None: the cursor's frame only."""
        self.cursor = 0
        self.others: list[CoderCodes] = []
        self.reload_others()
        self._skipped: set[int] = set()
        """Frames left uncoded by "next to review": offered again only after all the others."""
        self.saves = 0
        self.adapter: Adapter | None = None
        """Refits the prefill to this coder's codes (``adapt``); set with the prefill's rows."""
        self.adapts = 0
        self.adapted: AdaptedFusion | None = None
        """The model of the last adapt (an ``AdaptedFusion``), and what it was fitted on."""
        self.adapt_record: dict[str, object] = {}
        self._decided_at = np.full(n, -1, np.int32)
        """Per frame: the number of adapts before the coder last confirmed or changed its proposal."""
        self._adapting = False

    @property
    def prefill(self) -> Prefill | None:
        return self._prefill

    @prefill.setter
    def prefill(self, value: Prefill | None) -> None:
        if self.blind and value is not None:
            raise ValueError(BLIND_PREFILL)
        self._prefill = value

    def close(self) -> None:
        self.session.close()

    # -- state ---------------------------------------------------------------------------------

    def snapshot(self) -> CoderCodes:
        with self.lock:
            tracks = {g: Track(t.code.copy(), t.source.copy()) for g, t in self.tracks.items()}
            return CoderCodes(
                self.coder, self.scheme, self.timeline.n_frames, tracks, dict(self.session_codes), tuple(self.windows)
            )

    def save(self) -> None:
        """The codes, then the history that ends on them (``coding.history``)."""
        save_codes(self.sidecar, self.snapshot(), self.timeline.ref)
        digest = self._state().digest(self.scheme)
        save_history(self.history_file, self.history, self.timeline.ref, self.coder, digest)
        self.saves += 1

    def _state(self) -> State:
        """The working copy itself (not a copy: ``State.copy`` before an edit)."""
        return State(self.tracks, self.session_codes, self.windows)

    def _record(self, before: State, what: str, steps: tuple[int, int] | None = None) -> Edit | None:
        """The edit since ``before`` into the history (None: nothing changed); ``steps``: a forward step's."""
        edit = diff(before, self._state(), what, self.cursor)
        if edit is not None:
            edit = replace(edit, steps=steps)
            self.history.record(edit)
        return edit

    def reload_others(self) -> None:
        """Other coders' sidecars (for "next disagreement"); a blind coder is not shown them."""
        out = []
        for coder, p in find_sidecars(self.path).items():
            if coder == self.coder:
                continue
            try:
                out.append(load_codes(p, self.timeline.ref))
            except SessionError:
                continue  # another scheme or a damaged file: not comparable, and not ours to fix
        self.others = [o for o in out if o.scheme.to_dict() == self.scheme.to_dict()]

    def _notify(self, what: str) -> None:
        for f in self.listeners:
            f(what)

    # -- moving ----------------------------------------------------------------------------------

    def goto(self, frame: int) -> int:
        with self.lock:
            self.cursor = int(np.clip(frame, 0, self.timeline.n_frames - 1))
            self._notify("cursor")
            return self.cursor

    def step(self, n: int) -> int:
        """Move by ``n`` frames; forward moves carry codes (or confirm the proposal) as described above."""
        with self.lock:
            a = self.cursor
            b = int(np.clip(a + n, 0, self.timeline.n_frames - 1))
            changed, before, did = False, self._state().copy(), set()
            if b > a:
                pf = self.prefill
                for g, t in self.tracks.items():
                    if t.code[a] == UNCODED:
                        if pf is not None and g == pf.group and pf.code[a] != UNCODED:
                            # frame a was shown with its proposal and left without a code: the coder
                            # accepts it, at a only (the frames stepped over were not seen)
                            t.code[a], t.source[a] = pf.code[a], CONFIRMED
                            self._decided_at[a] = self.adapts
                            changed = True
                            did.add("confirmed the proposal")
                        continue
                    # the coder's code holds onto the uncoded frames stepped over, prefill or not
                    empty = t.code[a + 1 : b + 1] == UNCODED
                    if empty.any():
                        t.code[a + 1 : b + 1][empty] = t.code[a]
                        t.source[a + 1 : b + 1][empty] = MANUAL
                        changed = True
                        did.add("carried the codes on")
            if changed:
                self._record(before, " and ".join(sorted(did, reverse=True)), (a, b))
                self.save()
                self._notify("codes")
            self.cursor = b
            self._notify("cursor")
            return b

    def jump(self, to: Literal["stage", "cue", "disagreement", "review"], direction: int = 1) -> int | None:
        """The next (or previous) stage start, cue, disagreement with another coder, or frame to review."""
        with self.lock:
            f = self.cursor
            if to == "stage":
                target = self.timeline.next_stage(f, direction)
            elif to == "cue":
                if self.blind:
                    return None
                target = self.timeline.next_cue(f, direction)
            elif to == "disagreement":
                target = next_mark(np.flatnonzero(self.disagreement_mask()), f, direction)
            else:
                target = self._next_review(direction)
            if target is not None:
                self.goto(target)
            return target

    def disagreement_mask(self) -> np.ndarray:
        """Frames where this coder's code of some frame group differs from another coder's."""
        mask = np.zeros(self.timeline.n_frames, bool)
        if self.blind:
            return mask
        for o in self.others:
            for g, t in self.tracks.items():
                u = o.tracks[g].code
                mask |= (t.code != UNCODED) & (u != UNCODED) & (t.code != u)
        return mask

    review_how: Literal["confidence", "transitions"] = "confidence"

    def _next_review(self, direction: int) -> int | None:
        if self.prefill is None:
            return None
        order = self.prefill.review_order(self.review_how)
        if self.review_how == "transitions":
            return next_mark(np.sort(order), self.cursor, direction)
        # lowest confidence first: the first frame in that order not coded yet, other than the one
        # shown; a frame left uncoded this way waits until the others were offered (no ping-pong)
        g = self.tracks[self.prefill.group]
        if g.code[self.cursor] == UNCODED:
            self._skipped.add(self.cursor)
        todo = order[(g.code[order] == UNCODED) & (order != self.cursor)]
        fresh = [int(f) for f in todo if int(f) not in self._skipped]
        if not fresh:
            self._skipped.clear()  # every frame was offered: round again
            self._skipped.add(self.cursor)
            fresh = [int(f) for f in todo]
        return fresh[0] if fresh else None

    # -- coding ----------------------------------------------------------------------------------

    def label(self, group: str, code: str) -> Edit | None:
        """Code the frame at the cursor (the state holds from here until changed); while a frame is
        marked, the frames from the mark to the cursor instead (``code_range``)."""
        with self.lock:
            g = self.scheme.group(group)
            k = g.index(code)
            if g.scope == "frame" and self.mark is not None:
                return self.code_range(group, code)
            before = self._state().copy()
            if g.scope == "session":
                self.session_codes[group] = code
            else:
                t = self.tracks[group]
                source = MANUAL
                if self.prefill is not None and self.prefill.group == group:
                    proposal = int(self.prefill.code[self.cursor])
                    if proposal != UNCODED:
                        source = CONFIRMED if proposal == k else CHANGED
                        self._decided_at[self.cursor] = self.adapts
                t.code[self.cursor], t.source[self.cursor] = k, source
            edit = self._record(before, f"{'set' if g.scope == 'session' else 'coded'} {group} {code}")
            self.save()
            self._notify("codes")
            return edit

    def hotkey(self, key: str) -> bool:
        hit = self.scheme.by_hotkey(key)
        if hit is None:
            return False
        self.label(hit[0].name, hit[1].name)
        return True

    def decide_window(self, cue: CueMark, looking: bool) -> WindowDecision:
        """Thesis ch.6 window mode: one Looking / Not Looking decision for the frames before a JA cue."""
        with self.lock:
            first, last = self.timeline.window(cue)
            d = WindowDecision(cue.t_ns, cue.cue if not self.blind else "", looking, first, last)
            before = self._state().copy()
            self.windows = [w for w in self.windows if w.cue_t_ns != cue.t_ns] + [d]
            self.windows.sort(key=lambda w: w.cue_t_ns)
            self._record(before, f"decided the window before the cue at frame {cue.frame + 1}")
            self.save()
            self._notify("codes")
            return d

    # -- adapting the prefill to this coder ----------------------------------------------------------

    def adapt(self) -> AdaptResult:
        """Refit the prefill's model to this coder's codes so far in the looking group (however
        they were made), from the base model, and propose again for the frames not yet coded; coded
        frames keep their codes and the proposals they were coded against. The fitting runs outside
        the lock (coding goes on meanwhile). ValueError: no prefill, or too few frames of a class."""
        with self.lock:
            if self.blind or self.prefill is None or self.adapter is None:
                raise ValueError("adapting needs the prefill's estimates: open the session with --prefill")
            if self._adapting:
                raise ValueError("already adapting: wait for it to finish")
            self._adapting = True
            group = self.prefill.group
            code = self.tracks[group].code.copy()
        try:
            t0 = time.perf_counter()
            adapted, record, fresh = self.adapter.fit(self.scheme, self.timeline.t_ns, code)
            with self.lock:
                old = self.prefill
                assert old is not None
                todo = self.tracks[group].code == UNCODED  # as now: frames coded meanwhile are kept too
                new = Prefill(
                    group,
                    np.where(todo, fresh.code, old.code).astype(old.code.dtype),
                    np.where(todo, fresh.confidence, old.confidence).astype(old.confidence.dtype),
                    np.where(todo, fresh.yaw_deg, old.yaw_deg).astype(old.yaw_deg.dtype),
                )
                frames = record["frames"]
                assert isinstance(frames, dict)
                result = AdaptResult(
                    frames["robot"] + frames["object"] + frames["other"],
                    frames["robot"],
                    frames["object"] + frames["other"],
                    int(np.sum(todo & (new.code != UNCODED))),
                    int(np.sum(todo & (new.code != old.code))),
                    time.perf_counter() - t0,
                    bool(record["yaw_adapted"]),
                )
                self._prefill, self.adapted, self.adapt_record = new, adapted, record
                self.adapts += 1
                self._notify("prefill")
                return result
        finally:
            with self.lock:
                self._adapting = False

    def acceptance(self) -> Acceptance | None:
        """Of the frames coded where a proposal was shown, how many confirmed it and how many changed
        it, overall and since the last adapt (None: no prefill, or a blind coder)."""
        with self.lock:
            if self.prefill is None or self.blind:
                return None
            t = self.tracks[self.prefill.group]
            coded = t.code != UNCODED
            yes, no = coded & (t.source == CONFIRMED), coded & (t.source == CHANGED)
            since = self._decided_at == self.adapts if self.adapts else np.zeros_like(coded)
            n = (int(yes.sum()), int(no.sum()), int((yes & since).sum()), int((no & since).sum()))
            return Acceptance(*n, adapts=self.adapts)

    # -- what is shown -----------------------------------------------------------------------------

    def info(self, frame: int | None = None) -> FrameInfo:
        with self.lock:
            f = self.cursor if frame is None else frame
            tl = self.timeline
            t_ns = int(tl.t_ns[f])
            codes: dict[str, tuple[str, str] | None] = {}
            for g in self.scheme.groups:
                if g.scope == "session":
                    v = self.session_codes.get(g.name)
                    codes[g.name] = None if v is None else (v, "manual")
                else:
                    t = self.tracks[g.name]
                    codes[g.name] = None if t.code[f] == UNCODED else (g.codes[t.code[f]].name, SOURCES[t.source[f]])
            proposal = None
            if self.prefill is not None and self.prefill.code[f] != UNCODED and not self.blind:
                g = self.scheme.group(self.prefill.group)
                proposal = (g.name, g.codes[self.prefill.code[f]].name, float(self.prefill.confidence[f]))
            cue = None
            if not self.blind:
                recent = [c for c in tl.cues if c.t_ns <= t_ns and t_ns - c.t_ns <= 3_000_000_000]
                cue = recent[-1].cue if recent else None
            coded = () if self.blind else self._others_coded(f)
            disagree = tuple(c for c, _ in coded)
            look, problem = None, None
            if not self.blind:
                try:
                    rad = robot_look(self.session, t_ns)
                    look = None if rad is None else (math.degrees(rad[0]), math.degrees(rad[1]))  # as shown
                except SessionError as e:  # a damaged part of the file: shown, and the frame still is
                    problem = str(e).replace(str(self.path), self.path.name)
            return FrameInfo(
                f,
                tl.n_frames,
                t_ns,
                (t_ns - int(tl.t_ns[0])) / 1e9,
                self.stage_name(f),
                None if self.blind else tl.condition,
                look,
                cue,
                "" if self.blind else tl.choices_at(f),
                codes,
                proposal,
                disagree,
                problem,
                self.acceptance(),
                coded,
            )

    def _others_coded(self, f: int) -> tuple[tuple[str, str], ...]:
        """Each other coder whose code of a frame group differs from this coder's at frame ``f``, with
        what they coded there."""
        out = []
        for o in self.others:
            differ = [
                (g, self.scheme.group(g).codes[int(o.tracks[g].code[f])].name)
                for g, t in self.tracks.items()
                if o.tracks[g].code[f] != UNCODED and t.code[f] != UNCODED and o.tracks[g].code[f] != t.code[f]
            ]
            if differ:
                what = differ[0][1] if len(differ) == 1 else ", ".join(f"{g} {c}" for g, c in differ)
                out.append((o.coder, what))
        return tuple(out)

    def stage_name(self, frame: int) -> str:
        """The stage at a frame: its name, or for a blind coder its number ("#3"): the protocol's
        stages depend on the condition, so their names would tell it."""
        k = int(self.timeline.stage_of_frame[frame])
        if k < 0:
            return ""
        return f"#{k + 1}" if self.blind else self.timeline.stages[k]
