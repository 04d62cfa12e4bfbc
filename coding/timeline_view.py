"""The coding page's timeline: the codes as tracks under the frame, drawn on the server.

viser has no click events on images, so the strip is a picture (``draw``, pure numpy and OpenCV,
testable without a browser) with a slider under it spanning the same frames: a click or a drag on
the slider seeks. Rows, top to bottom: one per frame group of this coder; with other coders (never
for a blind coder) a row of red ticks where this coder's code differs from another's, then each
other coder's rows; with a prefill the proposal and its P(Looking) as a curve (the dotted line at
0.5). Each code has its colour (the legend under the rows), an uncoded frame is light grey, the
marked range is tinted blue, the cursor is a black line. The strip shows a window of frames around
the cursor (the whole session, 30 s or 5 s: ``SPANS``), which moves only when the cursor nears its
edge, so stepping mostly redraws the cursor line alone; an unchanged strip is not sent again.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from pipelines.annotation.codes import UNCODED

if TYPE_CHECKING:
    from .history import Edit
    from .workstation import Workstation

RGB = tuple[int, int, int]
SPANS: dict[str, float | None] = {"whole session": None, "30 s": 30.0, "5 s": 5.0}
DEFAULT_SPAN = "30 s"
ROW_H = 12
GAP = 2
LEGEND_H = 16
LABEL_PX = 107
"""viser's label column beside a slider (``LabeledInput``, 7.25 em), in CSS px: the strip's labels
take as much, so its frames lie over the slider's track."""
RIGHT_PX = 54
"""Right of the slider's track: its number box (3 rem) and the gap before it."""
PANEL_CHROME_PX = 100
"""What of the picture panel's width its frame and padding take (measured in chromium: 1,200 → 1,097 px,
880 → 784): the strip is drawn as wide as it is shown."""
SETTLE_S = 0.12
EVERY_S = 0.5
EDGE = 0.1
"""The window moves once the cursor is within this share of its edge."""
PALETTE: tuple[RGB, ...] = (
    (31, 119, 180),
    (44, 160, 44),
    (255, 127, 14),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (188, 189, 34),
    (23, 190, 207),
)
UNCODED_RGB: RGB = (228, 228, 228)
BACKGROUND: RGB = (255, 255, 255)
TEXT: RGB = (60, 60, 60)
CURSOR: RGB = (0, 0, 0)
DIFFERS: RGB = (214, 39, 40)
CURVE: RGB = (90, 90, 90)
SELECTION: RGB = (70, 130, 230)
FONT = cv2.FONT_HERSHEY_SIMPLEX


@dataclass(frozen=True)
class Row:
    """One track: per frame a code (its colour: ``colours[code]``, -1 uncoded), a value in 0..1 drawn
    as a curve (NaN: none), or marks (True: a red tick)."""

    label: str
    codes: np.ndarray | None = None
    colours: tuple[RGB, ...] = ()
    curve: np.ndarray | None = None
    marks: np.ndarray | None = None


@dataclass(frozen=True)
class Layout:
    """Where the frames lie in the strip: columns ``left`` .. ``width - right - 1`` hold frames
    ``first`` .. ``last``, frame f at the column its share of the window gives (as a slider places a value)."""

    first: int
    last: int
    width: int
    left: int
    right: int

    @property
    def columns(self) -> int:
        return max(1, self.width - self.left - self.right)

    def column(self, frame: int) -> int:
        span = max(1, self.last - self.first)
        return self.left + round((frame - self.first) / span * (self.columns - 1))

    def frames(self) -> np.ndarray:
        """The frame each column shows."""
        span = self.last - self.first
        return self.first + np.rint(np.arange(self.columns) * (span / max(1, self.columns - 1))).astype(np.int64)


def colours(n: int) -> tuple[RGB, ...]:
    return tuple(PALETTE[k % len(PALETTE)] for k in range(n))


def draw(
    rows: Sequence[Row],
    layout: Layout,
    cursor: int,
    legend: Sequence[tuple[str, Sequence[tuple[str, RGB]]]] = (),
    selection: tuple[int, int] | None = None,
) -> np.ndarray:
    """The strip as an RGB image ``layout.width`` wide: the rows, the legend under them (per group:
    its codes and colours), the ``selection`` (first, last) tinted and the cursor's line."""
    labels, keyed = tuple(r.label for r in rows), tuple((g, tuple(c)) for g, c in legend)  # hashable: cached
    img = _labelled(labels, keyed, layout.width, layout.left).copy()
    x0, x1 = layout.left, layout.left + layout.columns
    frames = layout.frames()
    for k, row in enumerate(rows):
        y = GAP + k * (ROW_H + GAP)
        band = img[y : y + ROW_H, x0:x1]
        if row.codes is not None:
            table = np.array([*row.colours, UNCODED_RGB], np.uint8)  # index -1: uncoded
            band[:] = table[np.asarray(row.codes)[frames]][None]
        if row.curve is not None:
            v = np.asarray(row.curve, np.float64)[frames]
            band[:] = UNCODED_RGB
            band[ROW_H // 2, ::3] = TEXT  # P = 0.5
            top = np.where(np.isfinite(v), np.rint((1 - np.nan_to_num(v)) * (ROW_H - 1)), ROW_H)
            band[np.arange(ROW_H)[:, None] >= top[None, :]] = CURVE
        if row.marks is not None:
            band[:] = BACKGROUND
            hit = np.asarray(row.marks, bool)
            cols = hit[frames]
            inside = np.flatnonzero(hit[layout.first : layout.last + 1]) + layout.first
            cols[[layout.column(int(f)) - x0 for f in inside]] = True  # a marked frame never falls between columns
            band[:, cols] = DIFFERS
    rows_h = len(rows) * (ROW_H + GAP) + GAP
    if selection is not None:
        a, b = max(selection[0], layout.first), min(selection[1], layout.last)
        if a <= b:
            area = img[:rows_h, layout.column(a) : layout.column(b) + 1]
            area[:] = (0.6 * area + 0.4 * np.array(SELECTION)).astype(np.uint8)
    if layout.first <= cursor <= layout.last:
        c = layout.column(cursor)
        img[:rows_h, max(0, c - 1) : c + 1] = CURSOR
    return img


@lru_cache(maxsize=16)
def _labelled(
    labels: tuple[str, ...], legend: tuple[tuple[str, tuple[tuple[str, RGB], ...]], ...], width: int, left: int
) -> np.ndarray:
    """The strip without its tracks: the rows' labels and the legend (text takes most of the drawing
    time, and it changes only with the rows)."""
    rows_h = len(labels) * (ROW_H + GAP) + GAP
    img = np.full((rows_h + (LEGEND_H if legend else 0), width, 3), BACKGROUND, np.uint8)
    for k, label in enumerate(labels):
        cv2.putText(img, label[:18], (3, GAP + k * (ROW_H + GAP) + ROW_H - 2), FONT, 0.33, TEXT, 1, cv2.LINE_AA)
    if legend:
        _legend(img, rows_h, legend, left)
    img.flags.writeable = False
    return img


def _legend(img: np.ndarray, y: int, legend: Sequence[tuple[str, Sequence[tuple[str, RGB]]]], x: int) -> None:
    base = y + LEGEND_H - 4
    for group, codes in legend:
        cv2.putText(img, f"{group}:", (x, base), FONT, 0.33, TEXT, 1, cv2.LINE_AA)
        x += 8 + cv2.getTextSize(f"{group}:", FONT, 0.33, 1)[0][0]
        for name, rgb in codes:
            if x + 60 > img.shape[1]:
                return  # a narrow strip: the rest of the legend is left out, never drawn over
            img[base - 8 : base, x : x + 8] = rgb
            cv2.putText(img, name, (x + 11, base), FONT, 0.33, TEXT, 1, cv2.LINE_AA)
            x += 18 + cv2.getTextSize(name, FONT, 0.33, 1)[0][0]
        x += 10


def window(
    n_frames: int, fps: float, span_s: float | None, cursor: int, shown: tuple[int, int] | None
) -> tuple[int, int]:
    """The frames (first, last) a span shows around the cursor: ``shown`` while the cursor is well
    inside it (so the strip does not slide at every step), else one centred on the cursor."""
    n = n_frames if span_s is None else max(2, min(n_frames, round(span_s * fps)))
    if shown is not None and shown[1] - shown[0] + 1 == n and shown[0] <= cursor <= shown[1]:
        margin = int(EDGE * n)
        clear_left = cursor >= shown[0] + margin or shown[0] == 0
        clear_right = cursor <= shown[1] - margin or shown[1] == n_frames - 1
        if clear_left and clear_right:
            return shown
    first = int(np.clip(cursor - n // 2, 0, n_frames - n))
    return first, first + n - 1


def rows_of(ws: Workstation) -> tuple[list[Row], list[tuple[str, list[tuple[str, RGB]]]]]:
    """The workstation's tracks as rows, and the legend (nothing of other coders or the estimator
    for a blind coder)."""
    groups = ws.scheme.frame_groups
    rows = [Row(f"{ws.coder} {g.name}", ws.tracks[g.name].code, colours(len(g.codes))) for g in groups]
    if ws.others and not ws.blind:
        rows.append(Row("differs", marks=ws.disagreement_mask()))
        for o in ws.others:
            rows += [Row(f"{o.coder} {g.name}", o.tracks[g.name].code, colours(len(g.codes))) for g in groups]
    pf = ws.prefill
    if pf is not None and not ws.blind:
        g = ws.scheme.group(pf.group)
        rows.append(Row("prefill", pf.code, colours(len(g.codes))))
        looking = np.array([x.looking for x in g.codes] + [False])[pf.code]  # index -1: no proposal
        p = np.where(looking, pf.confidence, 1.0 - pf.confidence).astype(np.float64)
        rows.append(Row("P(Looking)", curve=np.where(pf.code == UNCODED, np.nan, p)))
    legend = [(g.name, list(zip(g.names, colours(len(g.codes)), strict=True))) for g in groups]
    return rows, legend


def strip_width(panel_width: int) -> int:
    """The strip's width in pixels: the panel's inside, so the page shows it at its own pixels."""
    return max(240, panel_width - PANEL_CHROME_PX)


@dataclass
class TimelineView:
    """One browser's timeline: the strip, the seek slider under it and the span; ``redraw`` after
    every change (it sends only what changed)."""

    image: Any
    slider: Any
    width: int
    edges: dict[str, Any] = field(default_factory=dict)
    """Per frame group, the edge handles of the run at the cursor (``add_edge_handles``)."""
    edges_at: dict[str, tuple[int, int, int, int]] = field(default_factory=dict)
    """Per group, the handles' positions as sent and the run's edges they stand for (a handle at the
    window's end stands for an edge beyond it): (left, right, first, last)."""
    span: str = DEFAULT_SPAN
    shown: tuple[int, int] | None = None
    last: np.ndarray | None = field(default=None, repr=False)
    sent: int = 0
    """Strips sent (the tests read it)."""

    def reserve_px(self, ws: Workstation) -> int:
        """The height the strip and its slider take in the page (for the frame above to leave it)."""
        rows, legend = rows_of(ws)
        sliders = 1 + len(ws.scheme.frame_groups)  # seek, and each group's edges
        return len(rows) * (ROW_H + GAP) + GAP + (LEGEND_H if legend else 0) + 45 * sliders  # a slider: 45 px

    def layout(self, ws: Workstation) -> Layout:
        tl = ws.timeline
        fps = tl.n_frames / max(1e-3, (int(tl.t_ns[-1]) - int(tl.t_ns[0])) / 1e9)
        self.shown = window(tl.n_frames, fps, SPANS[self.span], ws.cursor, self.shown)
        return Layout(*self.shown, self.width, LABEL_PX, RIGHT_PX)

    def redraw(self, ws: Workstation) -> None:
        lay = self.layout(ws)
        rows, legend = rows_of(ws)
        img = draw(rows, lay, ws.cursor, legend, None if ws.mark is None else ws.selection())
        if self.last is None or not np.array_equal(img, self.last):
            self.image.image = img
            self.last, self.sent = img, self.sent + 1
        s = self.slider
        if (int(s.min), int(s.max)) != (lay.first + 1, lay.last + 1):
            s.min, s.max = lay.first + 1, lay.last + 1
        if int(s.value) != ws.cursor + 1 and lay.first <= ws.cursor <= lay.last:
            s.value = ws.cursor + 1
        for group, h in self.edges.items():
            first, last = ws.run_at(group)
            handles = (max(first, lay.first), min(last, lay.last) + 1)  # boundaries: before first, after last
            if (int(h.min), int(h.max)) != (lay.first, lay.last + 1):
                h.min, h.max = lay.first, lay.last + 1
            if tuple(int(v) for v in h.value) != handles:
                h.value = handles
            self.edges_at[group] = (*handles, first, last)

    def drag(self, ws: Workstation, group: str, value: Sequence[float]) -> Edit | None:
        """A handle of ``group``'s run moved to ``value`` (left, right boundary): move that edge."""
        left, right = (int(v) for v in value)
        sent_left, sent_right, first, last = self.edges_at.get(group, (left, right, *ws.run_at(group)))
        first = left if left != sent_left else first
        last = right - 1 if right != sent_right else last
        edit = ws.drag_edges(group, first, last)
        self.edges_at[group] = (left, right, first, last)
        return edit


class Painter:
    """Redraws the timelines off a key press's path: once the cursor has rested ``SETTLE_S``, or every
    ``EVERY_S`` while it goes on moving (play), so a step sends its frame and text alone and the next
    step is not kept waiting by the strip (bench_coding.py)."""

    def __init__(self, lock: Any, paint: Callable[[], None]) -> None:
        self._lock, self._paint = lock, paint
        self._wanted, self._stop = threading.Event(), threading.Event()
        self._thread = threading.Thread(target=self._loop, name="coding-timeline", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._wanted.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)

    def want(self) -> None:
        self._wanted.set()

    def _loop(self) -> None:
        while not self._stop.is_set():
            self._wanted.wait()
            first = time.monotonic()
            self._wanted.clear()
            while not self._stop.is_set() and time.monotonic() - first < EVERY_S and self._wanted.wait(SETTLE_S):
                self._wanted.clear()  # still changing: wait until it rests (or EVERY_S has gone)
            if self._stop.is_set():
                return
            with self._lock:
                self._paint()


def add_timeline(
    gui: Any, ws: Workstation, panel_width: int, cb: Callable[..., Any], done: Callable[[Edit | None], None]
) -> TimelineView:
    """The strip, its seek slider, the edge handles and the span dropdown, at the place in ``gui``
    they are added; ``cb`` wraps a callback as the page's actions are (in order, under the lock),
    ``done`` is handed each edit the handles make."""
    width = strip_width(panel_width)
    n = ws.timeline.n_frames
    view = TimelineView(gui.add_image(np.full((ROW_H, width, 3), 255, np.uint8), format="png"), None, width)
    view.slider = gui.add_slider("Seek", min=1, max=max(2, n), step=1, initial_value=1)
    echo = lambda e: int(e.target.value) - 1 == ws.cursor  # noqa: E731 - the server's own update coming back
    view.slider.on_update(cb(lambda e: ws.goto(int(e.target.value) - 1), skip=echo))
    add_edge_handles(gui, ws, view, cb, done)
    span = gui.add_dropdown("Timeline", options=list(SPANS), initial_value=DEFAULT_SPAN)

    def pick(e: Any) -> None:
        view.span, view.shown = e.target.value, None
        view.redraw(ws)

    span.on_update(cb(pick))
    return view


def add_edge_handles(
    gui: Any, ws: Workstation, view: TimelineView, cb: Callable[..., Any], done: Callable[[Edit | None], None]
) -> None:
    """Per frame group, a slider with two handles under the strip, at the edges of that group's run
    at the cursor (its frames of one code, or uncoded) within the strip's window: dragging one moves
    that edge (``Workstation.drag_edges``; a drag is one edit, handed to ``done``)."""
    n = ws.timeline.n_frames
    for g in ws.scheme.frame_groups:
        h = gui.add_multi_slider(f"{g.name} edges", min=0, max=n, step=1, initial_value=(0, n), marks=())
        sent = lambda e, g=g.name: tuple(int(v) for v in e.target.value) == view.edges_at.get(g, (-1, -1))[:2]  # noqa: E731
        h.on_update(cb(lambda e, g=g.name: done(view.drag(ws, g, e.target.value)), skip=sent))
        view.edges[g.name] = h


def add_boundary_keys(gui: Any, cb: Callable[..., Any], move: Callable[[int], None]) -> None:
    """Move the edge of the run at the cursor: buttons and Alt+← / Alt+→."""
    acts = {"◀ boundary [Alt+←]": -1, "boundary ▶ [Alt+→]": 1}
    bg = gui.add_button_group("Move edge", options=list(acts))
    bg.on_click(cb(lambda e: move(acts[e.target.value])))
    for label, key, d in [("left", "arrowleft", -1), ("right", "arrowright", 1)]:
        cmd = gui.add_command(f"Move the code's edge at the cursor {label}", hotkey=key, modifier="alt",
                              description="edit")  # fmt: skip
        cmd.on_trigger(cb(lambda e, d=d: move(d)))


def timeline_css(reserve_px: int) -> str:
    """The frame leaves ``reserve_px`` of the window's height to the timeline under it (and the edge
    handles' track ends where the seek slider's does: it has no number box); an image with
    a label (the JA sheet, its label empty: viser's ``<p>`` before it) keeps what ``coding.picture``
    gives it. Plain selectors (more specific than ``PICTURE_CSS``, which comes later in the page): a
    ``:has()`` rule made every step's restyle in the page slower."""
    return (
        f"<style>div > img[style*='max-width: 100%'] {{ max-height: calc(100vh - 75px - {reserve_px}px); }}"
        " p + div > img[style*='max-width: 100%'] { max-height: calc(100vh - 120px); }"
        f" .multi-slider {{ padding-right: {RIGHT_PX}px; }}</style>"  # the edge handles' track under the seek slider's
    )
