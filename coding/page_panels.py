"""The coding page's controls on the right, one function per part (a coder's page, in page order):
what the recording says of the frame with a button and hotkey per code, editing, navigation, playing,
the session codes and the JA-window decisions. They wire the widgets to ``coding.app.CodingApp``'s
actions; the picture panel is ``coding.app``'s, the timeline ``coding.timeline_view``'s.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pipelines.session.timeline import CueMark

from .page_text import MARK_KEY, adapt_hotkey, command_key
from .timeline_view import add_boundary_keys
from .workstation import SPEEDS, Workstation

if TYPE_CHECKING:
    from .app import CodingApp, _Client


def add_frame_codes(app: CodingApp, c: _Client) -> None:
    """What the recording says about the frame, the slider, and a button and hotkey per code."""
    gui, ws, w = c.client.gui, app.ws, c.widgets
    w["info"] = gui.add_markdown("")
    w["slider"] = gui.add_slider("Frame", min=1, max=ws.timeline.n_frames, step=1, initial_value=1)
    w["slider"].on_update(app._cb(lambda e: ws.goto(int(e.target.value) - 1), skip=app._slider_echo))
    w["codes"] = gui.add_markdown("")
    for g in ws.scheme.frame_groups:
        opts = [f"{x.label} [{x.hotkey.upper()}]" for x in g.codes]
        bg = gui.add_button_group(g.label, options=opts)
        pick = lambda e, g=g, opts=opts: app.code(g.name, g.codes[opts.index(e.target.value)].name)  # noqa: E731
        bg.on_click(app._cb(pick))
        for x in g.codes:
            cmd = gui.add_command(f"{g.label}: {x.label}", hotkey=x.hotkey.upper(), description=g.name)
            cmd.on_trigger(app._cb(lambda e, g=g, x=x: app.code(g.name, x.name)))
    if ws.prefill is not None and not ws.blind:
        key, mod = adapt_hotkey(ws)
        w["adapt_button"] = gui.add_button(f"Adapt to my codes [{'Shift+' if mod else ''}{key}]", color="teal")
        w["adapt_button"].on_click(app._cb(lambda e: app.start_adapt()))
        cmd = gui.add_command("Adapt to my codes", hotkey=key, modifier=mod, description="prefill")
        cmd.on_trigger(app._cb(lambda e: app.start_adapt()))
        w["adapt"] = gui.add_markdown("")


def add_editing(app: CodingApp, c: _Client) -> None:
    """Undo, redo, mark a range and clear: buttons and hotkeys (viser's cmd/ctrl: Ctrl, or Cmd on a Mac)."""
    gui, w = c.client.gui, c.widgets
    mark, mod = command_key(app.ws, MARK_KEY)
    acts = {
        "↶ Undo [Ctrl+Z]": lambda: app.undo(),
        "↷ Redo [Ctrl+Shift+Z]": lambda: app.undo(redo=True),
        f"Mark [{'Shift+' if mod else ''}{mark}]": lambda: app.ws.toggle_mark(),
        "Clear [Del]": lambda: app.clear(),
    }
    bg = gui.add_button_group("Edit", options=list(acts))
    bg.on_click(app._cb(lambda e: acts[e.target.value]()))
    for label, key, modifier, act in [
        ("Undo", "Z", "cmd/ctrl", acts["↶ Undo [Ctrl+Z]"]),
        ("Redo", "Z", "cmd/ctrl+shift", acts["↷ Redo [Ctrl+Shift+Z]"]),
        ("Redo", "Y", "cmd/ctrl", acts["↷ Redo [Ctrl+Shift+Z]"]),
        ("Mark a range's first frame (again: unmark)", mark, mod, app.ws.toggle_mark),
        ("Clear the frame's or the marked range's codes", "delete", None, app.clear),
        ("Clear the frame's or the marked range's codes", "backspace", None, app.clear),
    ]:
        cmd = gui.add_command(label, hotkey=key, modifier=modifier, description="edit")
        cmd.on_trigger(app._cb(lambda e, act=act: act()))
    add_boundary_keys(gui, app._cb, app.move_boundary)
    w["edit"] = gui.add_markdown("")


def add_navigation(app: CodingApp, c: _Client) -> None:
    """Step, stage, cue, disagreement and review: buttons and hotkeys."""
    gui, ws = c.client.gui, app.ws
    nav = [("⏮ stage", "stage", -1), ("◀ 10", "step", -10), ("◀", "step", -1), ("▶", "step", 1)]
    nav += [("10 ▶", "step", 10), ("stage ⏭", "stage", 1)]
    bg = gui.add_button_group("Go", options=[n[0] for n in nav])
    bg.on_click(app._cb(lambda e: app._nav(*next(n[1:] for n in nav if n[0] == e.target.value))))
    jumps = ["next disagreement", "previous disagreement"]
    if not ws.blind:
        jumps = ["next cue", "previous cue", *jumps]
    if ws.prefill is not None:
        jumps += ["next to review"]
    jb = gui.add_button_group("Jump", options=jumps)
    jb.on_click(app._cb(lambda e: app._jump_named(e.target.value)))
    for label, key, mod, act in [
        ("Next frame", "arrowright", None, ("step", 1)),
        ("Previous frame", "arrowleft", None, ("step", -1)),
        ("+10 frames", "arrowright", "shift", ("step", 10)),
        ("-10 frames", "arrowleft", "shift", ("step", -10)),
        ("Next stage", "arrowdown", None, ("stage", 1)),
        ("Previous stage", "arrowup", None, ("stage", -1)),
        ("Next disagreement", "enter", None, ("disagreement", 1)),
        *([] if ws.blind else [("Next cue", "pagedown", None, ("cue", 1))]),
        *([] if ws.blind else [("Previous cue", "pageup", None, ("cue", -1))]),
        *([] if ws.prefill is None else [("Next to review", "enter", "shift", ("review", 1))]),
    ]:
        cmd = gui.add_command(label, hotkey=key, modifier=mod, description="navigate")
        cmd.on_trigger(app._cb(lambda e, act=act: app._nav(*act)))


def add_playing(app: CodingApp, c: _Client) -> None:
    """Play / pause (Space) and the speed."""
    gui, w = c.client.gui, c.widgets
    w["play"] = gui.add_button("Play ▶ [Space]")
    w["play"].on_click(app._cb(lambda e: app.toggle_play()))
    gui.add_command("Play / pause", hotkey="space", description="play").on_trigger(app._cb(lambda e: app.toggle_play()))
    sp = gui.add_dropdown("Speed", options=[f"{s:g}×" for s in SPEEDS], initial_value="1×")
    sp.on_update(app._cb(lambda e: setattr(app, "speed", float(e.target.value.rstrip("×")))))


def add_session_codes(app: CodingApp, c: _Client) -> None:
    """One dropdown per session-level code group, the summary and where the Rerun replay is."""
    gui, ws, w = c.client.gui, app.ws, c.widgets
    for g in ws.scheme.session_groups:
        current = ws.session_codes.get(g.name)
        options = ["–", *[x.name for x in g.codes]]
        dd = gui.add_dropdown(g.label, options=options, initial_value=current or "–")
        dd.on_update(app._cb(lambda e, g=g: e.target.value != "–" and ws.label(g.name, e.target.value)))
        w[f"session:{g.name}"] = dd  # follows undo and redo
    w["summary"] = gui.add_markdown("")
    if app.replay_note:
        gui.add_markdown(f"Rerun: {app.replay_note}")


def add_windows(app: CodingApp, c: _Client) -> None:
    """The JA-window decisions, one per cue, Looking or Not Looking (its frames: the picture panel's sheet)."""
    gui, ws, w = c.client.gui, app.ws, c.widgets
    cues = ws.timeline.ja_cues
    labels = [cue_label(ws, k, q) for k, q in enumerate(cues)]
    dd = gui.add_dropdown("JA cue", options=labels, initial_value=labels[0])
    w["window"] = gui.add_markdown("")
    dd.on_update(app._cb(lambda e, c=c: app._pick_window(c, cues[labels.index(e.target.value)])))
    yes = gui.add_button("Looking (L)")
    no = gui.add_button("Not Looking (!L)", color="gray")
    yes.on_click(app._cb(lambda e, c=c: c.window_cue and ws.decide_window(c.window_cue, True)))
    no.on_click(app._cb(lambda e, c=c: c.window_cue and ws.decide_window(c.window_cue, False)))


def cue_label(ws: Workstation, k: int, q: CueMark) -> str:
    t = (q.t_ns - int(ws.timeline.t_ns[0])) / 1e9
    return f"#{k + 1} at {t:.1f} s" + ("" if ws.blind else f" ({q.cue})")
