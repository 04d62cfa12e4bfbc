"""The coding page's adjudication mode: walk the coders' disagreement episodes and decide them.

``gazewoz code SESSION --adjudicate --by NAME`` opens the coding page on an ``AdjudicatingWorkstation``.
Its own tracks are the consensus so far (the frames the coders agree on as agreed, decided episodes
as decided, the rest uncoded), its other coders are every coder of the session, and its
disagreement frames (Enter, the timeline's red ticks) are those of the episodes still open. The
episodes are ``pipelines.annotation.adjudication.disagreement_episodes`` of the coders' codes as
read when the page opens, in group then frame order, as ``gazewoz code disagreements`` lists them.

The page's keys act on the episode, never on a coder's codes: the scheme's code hotkeys (and the
code buttons) name the episode's code, 1..9 take coder k's, N / Shift+N go to the next / previous
undecided episode (E, or J, where the scheme codes with N), and Ctrl+Z / Ctrl+Shift+Z undo / redo
this page's decisions (a decision of an earlier run is changed by deciding the episode again). The
episode is the one at the cursor (the one chosen last where the cursor is in none), and moving to an
episode puts the cursor on its first frame. Each decision is saved at once to the consensus sidecar
(``coding.agreement_cmd.save_consensus``: atomic, ``decided_by`` NAME); reopened, the page keeps the
sidecar's decisions that are still about the coders' codes and says how many it dropped.

The adjudicator writes no coder's sidecar: every edit of the workstation's own codes (a clear, a
marked range, a moved boundary, a JA-window or session code) is refused with one line saying what
to do instead, a forward step carries nothing, and ``save`` (a coder's sidecar) raises.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from pipelines.annotation.adjudication import CONSENSUS, Consensus, Decision, Episode, adjudicate, disagreement_episodes
from pipelines.annotation.codes import CoderCodes, Scheme, Track
from pipelines.session.sidecar import find_sidecars, load_codes
from pipelines.session.timeline import CueMark

from .agreement_cmd import consensus_path, current_decisions, dropped_line, save_consensus
from .history import Edit, History
from .workstation import Workstation

EPISODE_KEYS = ("N", "E", "J")
"""Next undecided episode: the first of these the scheme does not code with (Shift+it: previous)."""
PAGE_KEYS = ("M", "U")  # the page's own letters (mark, adapt)
REFUSED = (
    "adjudicating: {what} is not done here; decide the episode (1–9 take a coder's codes, a code's hotkey names one)"
)


def episode_key(scheme: Scheme) -> str:
    """The key that goes to the next undecided episode (with Shift: the previous one)."""
    for key in EPISODE_KEYS:
        if scheme.by_hotkey(key) is None and key not in PAGE_KEYS:
            return key
    raise ValueError(f"scheme '{scheme.name}' codes with {', '.join(EPISODE_KEYS)}: no key left to walk episodes")


def take_modifier(scheme: Scheme, k: int) -> str | None:
    """Coder k's key is the digit k, or Alt+k where the scheme codes with that digit."""
    return "alt" if scheme.by_hotkey(str(k)) is not None else None


class AdjudicatingWorkstation(Workstation):
    """The workstation of an adjudicator ``by``: the cursor and the consensus, no coder's codes of its own."""

    def __init__(self, session_path: Path, by: str, *, camera: str | None = None) -> None:
        path = Path(session_path)
        found = find_sidecars(path)
        if len(found) < 2:
            who = " only" if found else ""
            raise ValueError(
                f"{path}: adjudication needs at least two coders (coded by: {', '.join(found) or 'nobody'}{who})"
            )
        super().__init__(path, by, load_codes(next(iter(found.values()))).scheme, camera=camera)
        try:
            self._setup(by, found)
        except BaseException:
            self.close()
            raise

    def _setup(self, by: str, found: dict[str, Path]) -> None:
        ref = self.timeline.ref
        self.decided_by = by
        self.coders: list[CoderCodes] = [load_codes(p, ref) for p in found.values()]
        self.episodes: tuple[Episode, ...] = disagreement_episodes(self.coders, self.timeline.t_ns)
        self._at = {g.name: np.full(self.timeline.n_frames, -1, np.int32) for g in self.scheme.frame_groups}
        """Per frame group and frame: the episode there (its index; -1: none), so a step looks it up at once."""
        for k, e in enumerate(self.episodes):
            self._at[e.group][e.first_frame : e.last_frame + 1] = k
        self.others = list(self.coders)
        # shown and logged as the consensus; the adjudicator's own sidecar and history are never touched
        self.coder, self.sidecar = CONSENSUS, consensus_path(self.path)
        self.history, self.history_warning = History(), None
        kept, dropped = current_decisions(self.path, ref, self.coders, self.timeline.t_ns)
        self.decisions: list[Decision] = list(kept)
        self.line = dropped_line(dropped) if dropped else f"{len(kept)} earlier decisions kept" if kept else ""
        """What the last action did (or what opening found), shown under the episode."""
        self._undone: list[tuple[tuple[Decision, ...], int]] = []
        self._done: list[tuple[tuple[Decision, ...], int]] = []
        self.index: int | None = None
        """The episode the keys act on (None: none chosen yet)."""
        self._apply(self.decisions, adjudicate(self.coders, self.timeline.t_ns, self.decisions))
        first = next((k for k in range(len(self.episodes)) if not self.is_decided(k)), 0 if self.episodes else None)
        if first is not None:
            self.index = first
            self.goto(self.episodes[first].first_frame)

    # -- the consensus -----------------------------------------------------------------------------

    def _apply(self, decisions: list[Decision], result: Consensus) -> None:
        self.decisions, self.consensus, self.codes = decisions, result, result.codes
        self.tracks = {g: Track(t.code.copy(), t.source.copy()) for g, t in result.codes.tracks.items()}
        self.session_codes = dict(result.codes.session_codes)
        self.windows = list(result.codes.windows)
        n = self.timeline.n_frames
        decided = {g.name: np.zeros(n, bool) for g in self.scheme.frame_groups}
        self._last: dict[int, Decision] = {}  # episode -> the last decision on (a part of) it
        for d in decisions:
            e = d.episode
            decided[e.group][e.first_frame : e.last_frame + 1] = True
            self._last[int(self._at[e.group][e.first_frame])] = d  # a decision lies inside one episode
        self._settled = [bool(decided[e.group][e.first_frame : e.last_frame + 1].all()) for e in self.episodes]
        self._open_frames = sum(e.n_frames for e in result.open)
        self._tally: dict[str, int] = {}
        for k, d in self._last.items():
            if self._settled[k]:
                self._tally[d.decided_by] = self._tally.get(d.decided_by, 0) + 1

    def _commit(self, decisions: list[Decision]) -> None:
        """Save the consensus of ``decisions`` (atomically), then show it; unchanged if saving fails."""
        result = adjudicate(self.coders, self.timeline.t_ns, decisions)
        save_consensus(self.path, result, self.timeline.ref)
        self._apply(decisions, result)

    def is_decided(self, k: int) -> bool:
        """Whether every frame of episode ``k`` is decided."""
        return self._settled[k]

    def decision_on(self, k: int) -> Decision | None:
        """The last decision on (a part of) episode ``k``'s frames."""
        return self._last.get(k)

    def _decide(self, d: Decision) -> Decision:
        with self.lock:
            e = d.episode
            k = int(self._at[e.group][e.first_frame])
            old = self.decision_on(k)
            before = tuple(self.decisions)
            self._commit([x for x in self.decisions if not _inside(x.episode, e)] + [d])  # a re-decide replaces
            self._done.append((before, k))
            self._undone.clear()
            what = f"{d.coder}'s code, {d.chosen}" if d.coder is not None else d.chosen
            again = "" if old is None else f" (re-decided: it was {old.chosen}, by {old.decided_by})"
            self.line = f"episode {k + 1}: {what}, decided by {d.decided_by}{again} → {self.sidecar.name}"
            self._notify("codes")
            return d

    def take(self, k: int) -> Decision:
        """The episode gets coder ``k``'s code (1: the first of ``coders``)."""
        with self.lock:
            e = self._current()
            if not 1 <= k <= len(self.coders):
                raise ValueError(f"no coder {k}: the coders are {self.numbered()}")
            coder = self.coders[k - 1].coder
            if e.code_of(coder) is None:
                raise ValueError(f"{coder} did not code {_frames(e)}: take another coder's codes or name a code")
            return self._decide(Decision(e, self.decided_by, coder=coder, decided_ns=time.time_ns()))

    def label(self, group: str, code: str) -> Edit | None:
        """A code's hotkey or button: the episode of that group at the cursor gets ``code``."""
        with self.lock:
            g = self.scheme.group(group)
            if g.scope == "session":
                raise ValueError(REFUSED.format(what="a session code") + "; the coders' agreed one is kept")
            g.index(code)  # a code of the group, or ValueError naming them
            self._decide(Decision(self._episode_for(group), self.decided_by, code=code, decided_ns=time.time_ns()))
            return None

    def undo_decision(self, redo: bool = False) -> None:
        """Undo (or redo) this page's last decision; the cursor goes to its episode."""
        with self.lock:
            source, target = (self._undone, self._done) if redo else (self._done, self._undone)
            word = "redo" if redo else "undo"
            if not source:
                self.line = f"nothing to {word} (an earlier run's decision: decide the episode again)"
                self._notify("adjudication")
                return
            decisions, k = source[-1]
            now = tuple(self.decisions)
            self._commit(list(decisions))
            source.pop()
            target.append((now, k))
            d = self.decision_on(k)
            state = "undecided" if d is None else f"{d.chosen} (by {d.decided_by})"
            self.line = f"{'↷ redone' if redo else '↶ undone'}: episode {k + 1} is {state}"
            self.index = k
            self._notify("codes")
            self.goto(self.episodes[k].first_frame)

    # -- the episodes --------------------------------------------------------------------------------

    def next_episode(self, direction: int = 1) -> Episode | None:
        """The next (``direction`` -1: previous) undecided episode, round the list; the cursor goes to
        its first frame. None: every episode is decided."""
        with self.lock:
            n = len(self.episodes)
            if self.index is None:
                start = -1 if direction > 0 else n
            else:
                start = self.index
            todo = [j % n for j in range(start + direction, start + direction * (n + 1), direction)] if n else []
            j = next((j for j in todo if not self.is_decided(j)), None)
            if j is None:
                self.line = f"all {n} episodes are decided" if n else "no disagreement episodes to decide"
                self._notify("adjudication")
                return None
            round_ = self.index is not None and (j <= start if direction > 0 else j >= start)
            self.line = "round again: no undecided episode further that way" if round_ else ""
            self.index = j
            self.goto(self.episodes[j].first_frame)
            return self.episodes[j]

    def current(self) -> Episode | None:
        return None if self.index is None else self.episodes[self.index]

    def _current(self) -> Episode:
        e = self.current()
        if e is None:
            raise ValueError("no disagreement episodes to decide: the coders agree on every frame they both coded")
        return e

    def _episode_for(self, group: str) -> Episode:
        """The chosen episode if it is of ``group``, else the episode of ``group`` at the cursor."""
        e = self._current()
        if e.group == group:
            return e
        k = int(self._at[group][self.cursor])
        if k < 0:
            raise ValueError(f"the episode is one of {e.group}; no episode of {group} at frame {self.cursor + 1}")
        self.index = k
        return self.episodes[k]

    def _follow(self, f: int) -> None:
        """The cursor entering another episode chooses it (the keys then act on what is shown)."""
        e = self.current()
        if e is not None and e.first_frame <= f <= e.last_frame:
            return
        here = [int(at[f]) for at in self._at.values() if at[f] >= 0]
        self.index = min(here) if here else self.index  # the first in the list's order (group, then frame)

    def numbered(self) -> str:
        return " · ".join(f"{k} {c.coder}" for k, c in enumerate(self.coders, 1))

    def where_markdown(self) -> str:
        """Where the adjudicator is: the episode, what each coder coded, its decision; then the tally."""
        n, e = len(self.episodes), self.current()
        if e is None:
            lines = ["no disagreement episodes: the coders agree on every frame they both coded"]
        else:
            assert self.index is not None
            d = self.decision_on(self.index)
            if d is None:
                state = "**undecided**"
            else:
                part = "" if self.is_decided(self.index) else " (part of it)"
                state = f"decided{part}: **{d.chosen}** (by {d.decided_by})"
            codes = " · ".join(f"{c}: {code or '–'}" for c, code in e.codes)
            lines = [f"**episode {self.index + 1} / {n}** · {e.group} · {_frames(e)} · {codes} · {state}"]
            inside = e.first_frame <= self.cursor <= e.last_frame
            lines.append(
                f"cursor: frame {self.cursor + 1} / {self.timeline.n_frames}" + ("" if inside else ", outside it")
            )
        tally = ", ".join(f"{who} {k}" for who, k in self._tally.items())
        left = self.consensus.open
        lines.append(
            f"decided {sum(self._tally.values())} / {n}" + (f" (by {tally})" if tally else "")
            + f" · open {len(left)} ({self._open_frames} frames) · adjudicator **{self.decided_by}**"
        )  # fmt: skip
        lines.append(f"coders: {self.numbered()}")
        return "  \n".join(lines)

    # -- what the page does not do here: a coder's own codes -------------------------------------------

    def goto(self, frame: int) -> int:
        with self.lock:
            f = int(np.clip(frame, 0, self.timeline.n_frames - 1))
            self._follow(f)  # before the page is told of the cursor, so it shows that episode
            return super().goto(f)

    def step(self, n: int) -> int:
        """Move by ``n`` frames; nothing is carried (the consensus is decided, not coded)."""
        return self.goto(self.cursor + n)

    def reload_others(self) -> None:
        """The coders stay those read at open: the episodes and decisions are about those codes."""

    def disagreement_mask(self) -> np.ndarray:
        """The frames of the episodes still open (Enter goes to the next; the timeline ticks them)."""
        mask = np.zeros(self.timeline.n_frames, bool)
        for e in self.consensus.open:
            mask[e.first_frame : e.last_frame + 1] = True
        return mask

    def undo(self) -> Edit | None:
        self.undo_decision()
        return None

    def redo(self) -> Edit | None:
        self.undo_decision(redo=True)
        return None

    def code_range(self, group: str, code: str, first: int | None = None, last: int | None = None) -> Edit | None:
        raise ValueError(REFUSED.format(what="coding a range"))

    def clear(self, first: int | None = None, last: int | None = None) -> Edit | None:
        raise ValueError(REFUSED.format(what="clearing codes") + "; Ctrl+Z undoes a decision")

    def move_boundary(self, direction: int) -> Edit | None:
        raise ValueError(REFUSED.format(what="moving a boundary"))

    def toggle_mark(self) -> int | None:
        raise ValueError(REFUSED.format(what="marking a range"))

    def decide_window(self, cue: CueMark, looking: bool) -> Any:
        raise ValueError(REFUSED.format(what="a JA-window decision") + "; the coders' agreed ones are kept")

    def save(self) -> None:
        raise RuntimeError("adjudicating writes the consensus sidecar only, never a coder's")

    def summary_line(self) -> str:
        left = self.consensus.open
        return (
            f"consensus: {self.sidecar} ({len(self.episodes) - len(left)} of {len(self.episodes)} episodes"
            f" decided, {len(left)} open)"
        )


def _inside(d: Episode, e: Episode) -> bool:
    return d.group == e.group and e.first_frame <= d.first_frame and d.last_frame <= e.last_frame


def _frames(e: Episode) -> str:
    """The episode's frames as the page numbers them (from 1)."""
    if e.n_frames == 1:
        return f"frame {e.first_frame + 1}"
    return f"frames {e.first_frame + 1}–{e.last_frame + 1}"


# --------------------------------------------------------------------------------------------
# The page's Adjudicate tab


def add_adjudicate_tab(gui: Any, ws: AdjudicatingWorkstation, cb: Callable[..., Any], widgets: dict[str, Any]) -> None:
    """Where the adjudicator is, the walk and take buttons with their keys (``cb`` wraps a callback as
    the page's actions are: in order, under the lock, its failure said in the page's red line)."""
    key = episode_key(ws.scheme)
    widgets["adjudicate"] = gui.add_markdown("")
    moves = {f"◀ previous [Shift+{key}]": -1, f"next undecided ▶ [{key}]": 1}
    walk = gui.add_button_group("Episode", options=list(moves))
    walk.on_click(cb(lambda e: ws.next_episode(moves[e.target.value])))
    takes = {}
    for k, c in enumerate(ws.coders[:9], 1):
        mod = take_modifier(ws.scheme, k)
        takes[f"{c.coder} [{'Alt+' if mod else ''}{k}]"] = k
        cmd = gui.add_command(f"Take {c.coder}'s codes for the episode", hotkey=str(k), modifier=mod,
                              description="adjudicate")  # fmt: skip
        cmd.on_trigger(cb(lambda e, k=k: ws.take(k)))
    take = gui.add_button_group("Take", options=list(takes))
    take.on_click(cb(lambda e: ws.take(takes[e.target.value])))
    gui.add_markdown("or a code's hotkey (or button, tab Frames) names the episode's code · Ctrl+Z undoes a decision")
    widgets["adjudicate_line"] = gui.add_markdown("")
    for label, mod, d in [("Next undecided episode", None, 1), ("Previous undecided episode", "shift", -1)]:
        cmd = gui.add_command(label, hotkey=key, modifier=mod, description="adjudicate")
        cmd.on_trigger(cb(lambda e, d=d: ws.next_episode(d)))


def adjudicate_texts(ws: AdjudicatingWorkstation) -> dict[str, str]:
    """The tab's texts, by widget (the page sends the ones that changed)."""
    return {"adjudicate": ws.where_markdown(), "adjudicate_line": ws.line}
