"""The coding workstation in the browser: a thin viser GUI over ``coding.workstation``.

What the coder sees: the frame (colour image) docked left, as large as the window allows, with zoom
(``coding.picture``); on the right, what the recording says about it (time, frame
index, stage, condition, robot look direction, the choices so far, the last cue — the last three
and the condition not for a blind coder); the codes of the frame with their source, the prefill's
proposal; a frame slider, navigation, play at several speeds, one button and one hotkey per code;
the per-session codes; and the thesis ch.6 window mode (one Looking / Not Looking decision per JA cue,
the frames of the 1.5 s before it as pages of the picture's "JA window" tab). With ``scene=True``
(``--scene``), also the shared 3D scene of ``viewer.scene`` between the two, the picture then taking
half of the room (without it the page leaves the 3D canvas
out, which keeps stepping quick in a browser without a GPU): the frame's depth as points, the robot's
head as recorded, and with a prefill each person the pipeline saw with their head-yaw arrow,
uncertainty wedge and Looking — drawn once the cursor has rested 0.4 s, so stepping stays quick.

Keys: the scheme's hotkeys code the frame; → / ← next / previous frame; Shift+→ / Shift+← ±10
frames; ↓ / ↑ next / previous stage; PageDown / PageUp next / previous cue; Enter next
disagreement with another coder; Shift+Enter next frame to review (prefill); Space play / pause;
U adapt the prefill to this coder's codes so far (``coding.adapting``; Shift+U where the scheme
uses U), which refits in the background and proposes again for the frames not yet coded;
Ctrl+Z / Ctrl+Shift+Z (or Ctrl+Y) undo / redo the coder's own edits (``coding.history``), M marks
a frame (Shift+M where the scheme uses M) and Delete / Backspace uncodes the frames from the mark
to the cursor, or the cursor's frame without a mark, in every frame group; a code's hotkey while a
frame is marked codes that range; Alt+← / Alt+→ move the edge of the run of one code at the cursor.
Under the frame, the timeline of code tracks with its seek slider (``coding.timeline_view``); the
controls on the right are built by ``coding.page_panels``.
With ``--adjudicate`` the page walks the coders' disagreement episodes (``coding.adjudicating``).

Access is ``viewer.access``'s: on another address than 127.0.0.1 a browser without the token is
sent nothing (participants' images are personal data). A blind coder's browser is never sent the
condition, the stage names, cues, the robot's look direction, the choices, other coders' codes or
the JA windows (cue times): the server leaves them out, the page does not hide them.

Every action that fails (a damaged part of the file, a sidecar that cannot be written) shows as one
line at the top of the page and is logged once; the page goes on.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipelines.session.errors import SessionError
from pipelines.session.timeline import CueMark
from viewer.access import Access, Role, TokenGate
from viewer.callbacks import InOrder
from viewer.scene import LiveScene

from .adjudicating import AdjudicatingWorkstation, add_adjudicate_tab, adjudicate_texts
from .history import Edit
from .page_panels import (
    add_editing,
    add_frame_codes,
    add_navigation,
    add_playing,
    add_session_codes,
    add_windows,
    cue_label,
)
from .page_text import (
    codes_markdown,
    edit_markdown,
    info_markdown,
    problem_line,
    status_markdown,
)
from .picture import PICTURE_CSS, WINDOW_HEIGHT, ZOOMS, SheetLayout, picture_width, show, window_size, zoomed
from .timeline_view import Painter, TimelineView, add_timeline, timeline_css
from .workstation import Workstation

log = logging.getLogger("gazewoz.coding")
IMAGE_WIDTH = 640  # sent at most this wide (a 640x480 frame goes as it is)
SCENE_SETTLE_S = 0.4  # the 3D view follows once the cursor rests this long: stepping stays quick
SCENE_STRIDE = 8  # every 8th depth pixel: ~4,800 points
NO_CANVAS = "<style>canvas { display: none !important; }</style>"
"""Without --scene the page hides viser's (empty) 3D canvas. The viser client applies incoming
messages only between two renders of that canvas, so in a software-rendered browser every frame
step waited for a full-window WebGL render; a hidden canvas renders nothing (bench_coding.py)."""


@dataclass
class _Client:
    client: Any
    widgets: dict[str, Any] = field(default_factory=dict)
    last: dict[str, Any] = field(default_factory=dict)
    window_cue: CueMark | None = None
    scene: LiveScene | None = None
    sheet: SheetLayout = field(default_factory=lambda: SheetLayout(3, 2, 320))
    sheet_page: int = 0
    timeline: TimelineView | None = None


class CodingApp:
    """The GUI for every admitted browser of ``server``; all of them show the one cursor."""

    def __init__(
        self, server: Any, ws: Workstation, access: Access, replay_note: str = "", scene: bool = False
    ) -> None:
        self.server, self.ws, self.access, self.replay_note = server, ws, access, replay_note
        self.scene = scene
        self._lock = ws.lock
        self._in_order = InOrder(self._lock, "coding-actions")  # key presses applied as they came
        self._clients: dict[int, _Client] = {}
        self.playing = False
        self.speed = 1.0
        self.zoom, self.zoom_centre = 1.0, (0.5, 0.5)
        self._stop = threading.Event()
        self._player = threading.Thread(target=self._play_loop, name="coding-play", daemon=True)
        self._scene_wanted = threading.Event()  # the 3D view is drawn after the image, newest cursor only
        self._scene_thread = threading.Thread(target=self._scene_loop, name="coding-scene", daemon=True)
        from pipelines.sim.layout import session_layout

        self.layout = session_layout(ws.session)[0]
        self.shown: dict[int, tuple[int, float]] = {}
        """client id -> (frame, monotonic time) of the last image sent (the benchmark reads it)."""
        self.action_problem: str | None = None
        """Why the last action failed (None: it did not); shown at the top of the page."""
        self.frame_problem: str | None = None
        """What of the frame at the cursor could not be read (None: all of it could)."""
        self._frame_shape: tuple[int, ...] = (480, 640, 3)
        self._logged: tuple[int, str] | None = None
        self.adapt_line = ""
        """What the last adapt did ("adapting…" while it runs)."""
        self._adapt_thread: threading.Thread | None = None
        self.edit_line = ws.history_warning or ""
        """What the last undo, redo or clear did (or why the stored history was set aside)."""
        self._painter = Painter(self._lock, self._paint_timelines)  # the timeline strips, after the frame
        ws.listeners.append(self._changed)
        self._gate = TokenGate(server, access, self._admit, self._lock, "gazewoz coding", self._leave)

    def start(self) -> None:
        self._player.start()
        self._painter.start()
        if self.scene:
            self._scene_thread.start()
        if self.ws.adapter is not None and not self.ws.blind:  # the first adapt then takes seconds too
            threading.Thread(target=self._warm, name="coding-adapt-warm", daemon=True).start()

    def stop(self) -> None:
        self._stop.set()
        self._scene_wanted.set()
        self._painter.stop()
        for t in (self._player, self._scene_thread):
            if t.is_alive():
                t.join(timeout=2.0)
        self._in_order.stop()

    # -- building one browser's page -------------------------------------------------------------

    def _admit(self, client: Any, _role: Role) -> None:
        gui, ws = client.gui, self.ws
        gui.configure_theme(control_width="large", show_share_button=False, show_logo=False)
        c = _Client(client)
        if not self.scene:
            gui.add_html(NO_CANVAS)
        else:
            c.scene = LiveScene(client.scene, self.layout)
            try:
                client.camera.position = (-1.9, -1.4, 3.3)  # behind and above the robot, the room ahead
                client.camera.look_at = (1.8, 0.0, 0.5)
            except Exception:  # a browser that left already
                pass
        self._add_picture(c)
        w = c.widgets
        blind = " · **blind**" if ws.blind else ""
        w["title"] = gui.add_markdown(f"### {ws.path.name}\ncoder **{ws.coder}**{blind} · `{ws.sidecar.name}`")
        w["status"] = gui.add_markdown("")  # one line: why the last action failed, or what of this frame is unreadable
        tabs = gui.add_tab_group()
        if isinstance(ws, AdjudicatingWorkstation):  # what the page is open for: the first tab
            with tabs.add_tab("Adjudicate"):
                add_adjudicate_tab(gui, ws, self._cb, w)
        with tabs.add_tab("Frames"):
            add_frame_codes(self, c)
            add_editing(self, c)
            add_navigation(self, c)
            add_playing(self, c)
        with tabs.add_tab("Session"):
            add_session_codes(self, c)
        if ws.timeline.ja_cues and not ws.blind:  # the windows are the cues' times: a blind coder is not given them
            with tabs.add_tab("JA windows"):
                add_windows(self, c)
        self._clients[client.client_id] = c
        self._refresh(c, force=True)
        self._scene_wanted.set()

    def _add_picture(self, c: _Client) -> None:
        """The picture panel, docked left: the frame with its zoom, and the JA window's sheet."""
        gui, ws, w = c.client.gui, self.ws, c.widgets
        width, height = window_size(c.client)
        room = picture_width(width) // (2 if self.scene else 1)  # --scene: the 3D view has the other half
        gui.add_html(PICTURE_CSS)
        panel = gui.add_panel()
        with panel.add_tab("Frame"):
            w["image"] = gui.add_image(self._frame_image(), format="jpeg", jpeg_quality=85)
            c.timeline = add_timeline(gui, ws, room, self._cb, self._edited)  # the codes as tracks, under the frame
            gui.add_html(timeline_css(c.timeline.reserve_px(ws)))
            zoom = gui.add_dropdown("Zoom", options=[f"{z:g}×" for z in ZOOMS], initial_value=f"{self.zoom:g}×")
            zoom.on_update(self._cb(lambda e: self.set_zoom(float(e.target.value.rstrip("×")))))
            across = gui.add_slider("Zoom on ←→", min=0, max=100, step=5, initial_value=50)
            down = gui.add_slider("Zoom on ↑↓", min=0, max=100, step=5, initial_value=50)
            across.on_update(self._cb(lambda e: self.set_zoom(centre=(e.target.value / 100, self.zoom_centre[1]))))
            down.on_update(self._cb(lambda e: self.set_zoom(centre=(self.zoom_centre[0], e.target.value / 100))))
        if ws.timeline.ja_cues and not ws.blind:  # the windows are the cues' times: a blind coder is not given them
            shape = self._frame_shape
            c.sheet = SheetLayout.fit(room, height or WINDOW_HEIGHT, shape[0] / shape[1])
            c.window_cue = ws.timeline.ja_cues[0]
            with panel.add_tab("JA window"):
                pages = gui.add_button_group("Frames", options=["◀ earlier", "later ▶"])
                pages.on_click(self._cb(lambda e, c=c: self._turn_sheet(c, -1 if "earlier" in e.target.value else 1)))
                w["sheet_page"] = gui.add_markdown("")
                w["sheet"] = gui.add_image(self._sheet(c), label="", format="jpeg", jpeg_quality=85)  # timeline_css
        panel.dock_left()
        panel.set_width(room)
        gui.main_panel.dock_right()

    def _leave(self, client: Any) -> None:
        self._clients.pop(client.client_id, None)

    def _cb(self, f: Any, skip: Any = None) -> Any:
        def run(e: Any) -> None:  # in arrival order, under the lock (viewer.callbacks)
            if e.client is None or e.client.client_id not in self._clients:
                return  # a browser not let in acts on nothing
            if skip is not None and skip(e):
                return
            self._act(lambda: f(e))

        return self._in_order.wrap(run)

    def _act(self, f: Any) -> None:
        """Run one action (under the lock); if it fails, say why in every page, log it once, go on."""
        before, self.action_problem = self.action_problem, None
        try:
            f()
        except Exception as e:
            self.action_problem = problem_line(e, self.ws.path)
            # a damaged file or a full disk is the coder's news, not a bug: no traceback for those
            log.error("%s", self.action_problem, exc_info=not isinstance(e, SessionError | OSError))
        if self.action_problem is not None or before is not None:
            self._refresh_all()  # the line appears, or goes

    def _refresh_all(self) -> None:
        for c in list(self._clients.values()):
            try:
                self._refresh(c)
            except SessionError as e:
                log.error("%s", problem_line(e, self.ws.path))
                return
            except Exception:  # a browser that just left
                continue

    def _slider_echo(self, e: Any) -> bool:
        return int(e.target.value) - 1 == self.ws.cursor

    # -- actions ---------------------------------------------------------------------------------

    def _nav(self, what: str, n: int) -> None:
        if what == "step":
            self.ws.step(n)
        else:
            self.ws.jump(what, n)  # type: ignore[arg-type]

    def _jump_named(self, name: str) -> None:
        what, direction = {
            "next cue": ("cue", 1),
            "previous cue": ("cue", -1),
            "next disagreement": ("disagreement", 1),
            "previous disagreement": ("disagreement", -1),
            "next to review": ("review", 1),
        }[name]
        self.ws.reload_others()
        self.ws.jump(what, direction)  # type: ignore[arg-type]

    def undo(self, redo: bool = False) -> None:
        """Undo (or redo) the coder's last edit; the edit line says which."""
        if isinstance(self.ws, AdjudicatingWorkstation):
            return self.ws.undo_decision(redo)  # a decision, said in the Adjudicate tab
        edit = self.ws.redo() if redo else self.ws.undo()
        word = "redo" if redo else "undo"
        self.edit_line = f"{'↷ redone' if redo else '↶ undone'}: {edit.line()}" if edit else f"nothing to {word}"
        self._refresh_all()

    def code(self, group: str, code: str) -> None:
        """Code the cursor's frame, or the marked range (the edit line then says which frames)."""
        ranged = self.ws.mark is not None and self.ws.scheme.group(group).scope == "frame"
        edit = self.ws.label(group, code)
        if ranged:
            self.edit_line = edit.line() if edit is not None else f"the frames were coded {group} {code} already"
            self._refresh_all()

    def move_boundary(self, direction: int) -> None:
        """Move the edge of the run of one code at the cursor a frame left (-1) or right (1)."""
        self._edited(self.ws.move_boundary(direction))

    def _edited(self, edit: Edit | None) -> None:
        """Say what an edit did in every page (its line; none: it changed nothing)."""
        self.edit_line = "" if edit is None else edit.line()
        self._refresh_all()

    def clear(self) -> None:
        """Uncode the marked range (or the cursor's frame) in every frame group."""
        edit = self.ws.clear()
        self.edit_line = edit.line() if edit is not None else "nothing to clear: the frames are uncoded"
        self._refresh_all()

    def start_adapt(self) -> None:
        """Refit the prefill to the codes so far, off the callback thread (``Workstation.adapt``);
        each page shows "adapting…" and a notification until it is done, then the result line."""
        if self._adapt_thread is not None and self._adapt_thread.is_alive():
            raise ValueError("already adapting: wait for it to finish")
        self.adapt_line = "_adapting to your codes…_"
        notes = []
        for c in list(self._clients.values()):
            try:
                title, body = "Adapting to your codes…", "refitting the prefill"
                notes.append(c.client.add_notification(title, body, loading=True, with_close_button=False))
            except Exception:  # a browser that just left
                continue
        self._adapt_thread = threading.Thread(target=self._adapt, args=(notes,), name="coding-adapt", daemon=True)
        self._adapt_thread.start()
        self._refresh_all()

    def _adapt(self, notes: list[Any]) -> None:
        problem = None
        try:
            line = self.ws.adapt().line()
        except Exception as e:  # too few codes of a class, no usable model: said on the page
            problem, line = problem_line(e, self.ws.path), "not adapted"
            log.error("adapt: %s", problem, exc_info=not isinstance(e, ValueError))
        else:
            log.info("%s", line)
        with self._lock:
            self.adapt_line = line
            if problem is not None:
                self.action_problem = problem
            self._refresh_all()
            for n in notes:  # each page's notification says how it went, then closes
                try:
                    n.title, n.body = ("Not adapted", problem) if problem else ("Adapted", line)
                    n.color = "red" if problem else "green"
                    n.loading, n.with_close_button, n.auto_close_seconds = False, True, 6.0
                except Exception:  # a browser that left
                    continue

    def _warm(self) -> None:
        try:
            assert self.ws.adapter is not None
            self.ws.adapter.warm()
        except Exception as e:  # no usable model: the first adapt says so on the page
            log.debug("adapt warm-up: %s", e)

    def toggle_play(self) -> None:
        self.playing = not self.playing
        for c in self._clients.values():
            c.widgets["play"].label = "Pause ⏸ [Space]" if self.playing else "Play ▶ [Space]"

    def _play_loop(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            if not self.playing:
                time.sleep(0.05)
                next_t = time.monotonic()
                continue
            fps = self.ws.timeline.n_frames / max(1e-3, (self.ws.timeline.t_ns[-1] - self.ws.timeline.t_ns[0]) / 1e9)
            next_t += 1.0 / (fps * self.speed)
            with self._lock:
                if self.ws.cursor >= self.ws.timeline.n_frames - 1:
                    self.toggle_play()
                else:
                    self._act(lambda: self.ws.step(1))
                    if self.action_problem is not None:
                        self.toggle_play()  # a step that failed (a sidecar that cannot be saved): stop there
            time.sleep(max(0.0, next_t - time.monotonic()))

    def _pick_window(self, c: _Client, cue: CueMark) -> None:
        c.window_cue, c.sheet_page = cue, 0
        c.widgets["sheet"].image = self._sheet(c)
        self._refresh(c)

    def _window_texts(self, c: _Client, cue: CueMark) -> dict[str, str]:
        """The decision on the cue's window, and which of its frames the sheet's page shows."""
        ws = self.ws
        d = next((x for x in ws.windows if x.cue_t_ns == cue.t_ns), None)
        first, last = ws.timeline.window(cue)
        decided = "**undecided**" if d is None else f"**{'Looking' if d.looking else 'Not Looking'}**"
        lo = first + c.sheet_page * c.sheet.per_page
        hi = min(last, lo + c.sheet.per_page - 1)
        pages = ws.window_pages(cue, c.sheet.per_page)
        which = cue_label(self.ws, ws.timeline.ja_cues.index(cue), cue)
        page = f"page {c.sheet_page + 1} / {pages}"
        return {
            "window": f"frames {first + 1}–{last + 1} (1.5 s before the cue): {decided}",
            "sheet_page": f"{which}: frames {lo + 1}–{hi + 1} of {first + 1}–{last + 1} · {page}",
        }

    def _turn_sheet(self, c: _Client, n: int) -> None:
        """The sheet's next (n = 1) or previous (-1) page of the window's frames."""
        if c.window_cue is None:
            return
        pages = self.ws.window_pages(c.window_cue, c.sheet.per_page)
        page = min(max(0, c.sheet_page + n), pages - 1)
        if page != c.sheet_page:
            c.sheet_page = page
            c.widgets["sheet"].image = self._sheet(c)
        self._refresh(c)

    def _sheet(self, c: _Client) -> np.ndarray:
        cue, lay = c.window_cue, c.sheet
        assert cue is not None
        try:
            return self.ws.window_sheet(cue, c.sheet_page, lay.columns, lay.rows, lay.tile_width)
        except SessionError as e:  # a window in a damaged part of the file: said at the top, not a broken page
            self.action_problem = f"the window before the cue at frame {cue.frame + 1}: {problem_line(e, self.ws.path)}"
            log.error("%s", self.action_problem)
            return self._placeholder()

    # -- what is shown ---------------------------------------------------------------------------

    def _image(self) -> np.ndarray:
        img = self.ws.image()
        if img.shape[1] > IMAGE_WIDTH:
            step = int(np.ceil(img.shape[1] / IMAGE_WIDTH))
            img = np.ascontiguousarray(img[::step, ::step])
        return zoomed(img, self.zoom, self.zoom_centre)

    def set_zoom(self, zoom: float | None = None, centre: tuple[float, float] | None = None) -> None:
        """Zoom the picture (1 = the whole frame) on ``centre`` (fractions of its width and height)."""
        self.zoom = self.zoom if zoom is None else zoom
        self.zoom_centre = self.zoom_centre if centre is None else centre
        img = self._frame_picture()
        for c in list(self._clients.values()):
            show(c.widgets["image"], img)

    def _frame_picture(self) -> np.ndarray | bytes:
        """The cursor's frame as sent: the recorded JPEG itself where it is shown whole (no decoding
        and re-encoding: a third of a step's time on the server), else ``_frame_image``."""
        if self.zoom == 1.0:
            try:
                recorded = self.ws.jpeg()
            except SessionError:
                recorded = None  # _frame_image says what is wrong
            if recorded is not None and recorded[1][1] <= IMAGE_WIDTH:
                self.frame_problem, self._frame_shape = None, recorded[1]
                return recorded[0]
        return self._frame_image()

    def _frame_image(self) -> np.ndarray:
        """The cursor's frame; a grey frame where it cannot be read (``frame_problem`` says why)."""
        try:
            img = self._image()
        except SessionError as e:
            self.frame_problem = f"frame {self.ws.cursor + 1} cannot be shown: {problem_line(e, self.ws.path)}"
            log.error("%s", self.frame_problem)
            return self._placeholder()
        self.frame_problem = None
        self._frame_shape = img.shape
        return img

    def _placeholder(self) -> np.ndarray:
        return np.full(self._frame_shape, 96, np.uint8)  # grey, the size of the frames shown

    def _scene_loop(self) -> None:
        drawn = -1
        while not self._stop.is_set():
            self._scene_wanted.wait()
            self._scene_wanted.clear()
            while not self._stop.is_set() and self._scene_wanted.wait(SCENE_SETTLE_S):
                self._scene_wanted.clear()  # still moving: wait until the cursor rests
            if self._stop.is_set():
                return
            frame = self.ws.cursor
            if frame == drawn and not self._new_clients():
                continue
            try:
                with self._lock:
                    view = self.ws.scene_frame(frame, stride=SCENE_STRIDE)
                    clients = list(self._clients.values())
                if view is not None:
                    for c in clients:
                        if c.scene is not None:
                            c.scene.update(view)
                            c.last["scene"] = frame
                drawn = frame
            except Exception as e:  # a browser that left, a frame without depth: the page goes on
                log.debug("3D view: %s", e)

    def _new_clients(self) -> bool:
        return any(c.last.get("scene") != self.ws.cursor for c in self._clients.values())

    def _changed(self, what: str) -> None:  # a Workstation listener: runs under the lock
        if what == "cursor":
            self._scene_wanted.set()
        img = self._frame_picture() if what == "cursor" else None
        for c in list(self._clients.values()):
            try:
                if img is not None and c.last.get("frame") != self.ws.cursor:
                    show(c.widgets["image"], img)
                    c.client.flush()  # the frame goes ahead of the text, in its own update
                    c.last["frame"] = self.ws.cursor
                    self.shown[c.client.client_id] = (self.ws.cursor, time.monotonic())
                self._refresh(c)
            except SessionError:
                raise  # not a browser's doing: the action fails, and _act says why
            except Exception:  # a browser that just left
                continue

    def _refresh(self, c: _Client, force: bool = False) -> None:
        ws, w = self.ws, c.widgets
        i = ws.info()
        if force:
            show(w["image"], self._frame_picture())
            c.last["frame"] = ws.cursor
        texts = {"info": info_markdown(i), "codes": codes_markdown(i)}
        if i.problem is not None and self.frame_problem is None and self._logged != (i.frame, i.problem):
            self._logged = (i.frame, i.problem)  # once (not per browser; the image's failure said it already)
            log.error("frame %d: %s", i.frame + 1, i.problem)
        texts["status"] = status_markdown(self.action_problem or self.frame_problem or i.problem)
        texts["adapt"] = self.adapt_line
        texts["edit"] = edit_markdown(ws, self.edit_line)
        snap_counts = {g: int((t.code >= 0).sum()) for g, t in ws.tracks.items()}
        texts["summary"] = "coded frames: " + ", ".join(f"{g} {n}" for g, n in snap_counts.items())
        if isinstance(ws, AdjudicatingWorkstation):
            texts.update(adjudicate_texts(ws))
        if "window" in w and c.window_cue is not None:
            texts.update(self._window_texts(c, c.window_cue))
        for k, v in texts.items():
            if k in w and c.last.get(k) != v:
                w[k].content = v
                c.last[k] = v
        if int(w["slider"].value) != ws.cursor + 1:
            w["slider"].value = ws.cursor + 1
        for g in ws.scheme.session_groups:  # after an undo or redo of a session code
            dd, v = w.get(f"session:{g.name}"), ws.session_codes.get(g.name, "–")
            if dd is not None and dd.value != v:
                dd.value = v
        if c.timeline is not None and force:
            c.timeline.redraw(ws)
        self._painter.want()  # the strips follow once the cursor rests: stepping sends the frame and text alone

    def _paint_timelines(self) -> None:
        for c in list(self._clients.values()):
            try:
                if c.timeline is not None:
                    c.timeline.redraw(self.ws)  # sent only where it changed
            except Exception as e:  # a browser that just left
                log.debug("timeline: %s", e)
