"""The console's cue grid and the wizard's own line for the robot to say.

The grid is laid out as the cue library says (``CueLibrary.grid``: rows of cue names, then every
other cue ``columns`` to a row; no grid: one cue a row, in the library's order). A row of one cue
is a button (disabled while this browser is not in control); a row of several is a button group,
one button per cue (viser cannot disable a group: a click from a browser not in control is refused
aloud, as a key is). Each cue keeps its own key (``add_command``), and each button shows it. Only
the cues the stage allows are shown.

"Say this" is a text box in a form: Enter (or the Say button) sends the typed line to the robot as
a cue of its own (``LiveLoop.say``), refused, recorded and timed like every other cue.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pipelines.study.cues import Cue, CueLibrary

from .live import SAFE_KINDS, LiveLoop

Act = Callable[..., Callable[[Any], Any]]
"""The console's wrapper of a control action ``fn(event, t_press_ns, origin)`` (see ``Console._act``)."""


def cue_text(cue: Cue) -> str:
    """A cue's button text: its label and its key."""
    return f"{cue.label}  [{cue.hotkey.upper()}]"


def add_cue_grid(
    gui: Any,
    widgets: dict[str, Any],
    control: list[Any],
    buttons: dict[str, Any],
    act: Act,
    cue_action: Callable[[str], Callable[[Any, int, str], None]],
    library: CueLibrary,
) -> None:
    """The library's cues (not STOP and the neutral pose: they are in every stage, with the safety
    controls), laid out by its grid: one-cue rows into ``buttons`` (name -> button), groups into
    ``widgets["cue_rows"]``; each cue's key is a command."""
    names = tuple(c.name for c in library.cues if c.kind not in SAFE_KINDS)
    rows: list[tuple[Any, tuple[Cue, ...]]] = []
    for row in library.grid.layout(names):
        cues = tuple(library.get(n) for n in row)
        if len(cues) == 1:
            (cue,) = cues
            b = gui.add_button(cue_text(cue), hint=cue.description or cue.kind, visible=False)
            b.on_click(act(cue_action(cue.name)))
            buttons[cue.name] = b
            control.append(b)
            continue
        group = gui.add_button_group("", options=[cue_text(c) for c in cues], visible=False)
        by_text = {cue_text(c): c.name for c in cues}
        group.on_click(act(lambda e, t, o, by=by_text: _group_click(e, t, o, by, cue_action)))
        rows.append((group, cues))
    for cue in library.cues:
        if cue.kind in SAFE_KINDS:
            continue
        # never disabled: a key the stage does not allow is refused, and the wizard told so
        cmd = gui.add_command(cue.label, hotkey=cue.hotkey.upper(), description=cue.kind)
        cmd.on_trigger(act(cue_action(cue.name)))
    widgets["cue_rows"] = rows


def _group_click(
    event: Any, t: int, origin: str, by_text: dict[str, str], cue_action: Callable[[str], Callable[..., None]]
) -> None:
    name = by_text.get(str(event.target.value))
    if name is not None:
        cue_action(name)(event, t, origin)


def update_cue_grid(widgets: dict[str, Any], buttons: dict[str, Any], allowed: tuple[str, ...]) -> None:
    """Show only the cues the stage allows (a group with only its allowed cues); say when there are none."""
    for name, b in buttons.items():
        b.visible = name in allowed
    shown = any(n in allowed for n in buttons)
    for group, cues in widgets["cue_rows"]:
        options = tuple(cue_text(c) for c in cues if c.name in allowed)
        if options:
            group.options = options
        group.visible = bool(options)
        shown = shown or bool(options)
    widgets["cues_none"].visible = not shown


def add_say(gui: Any, control: list[Any], act: Act, loop: LiveLoop) -> None:
    """The wizard's own line: type it, then Enter (or Tab to Say, and Enter) sends it to the robot."""
    with gui.add_form("Say this", expand_by_default=True) as form:
        text = gui.add_text("Line", initial_value="", hint="What the robot says; Enter sends it")
        say = gui.add_button("Say  [Enter]", color="blue")

    def send(_e: Any, t: int, origin: str) -> None:
        line = str(text.value).strip()
        loop.say(line, t, origin)  # (an empty line is refused aloud)
        if line:
            text.value = ""

    say.on_click(act(send))
    form.on_submit(act(send))  # Enter in the box (from the browser: who pressed it is known)
    control += [text, say]
