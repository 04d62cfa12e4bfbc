"""The console's trial controls: Start, Pause, Resume, Back one stage, Restart the stage, Next
participant (a new session file, the next condition of the assignment), their keys, and which of
them a wizard sees in each state of the run. The script view's text is ``console_text.script_markdown``.

Every action goes through the live loop (``woz.live.LiveLoop``), which refuses what the protocol
does not allow now and records what it does on the session's protocol topic, with who did it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from .live import LiveLoop, LiveStatus

GO_KEY = "home"  # start the protocol, or resume it
PAUSE_KEY = "end"
BACK_KEY = "pageup"  # a presentation clicker's "previous", as PageDown is its "next"

Act = Callable[[Callable[[Any, int, str], None]], Callable[[Any], Any]]
"""The console's wrapper of a control action ``fn(event, t_press_ns, origin)``: done only for the
wizard in control, a refusal said to the others."""


def add_trial_controls(gui: Any, widgets: dict[str, Any], control: list[Any], act: Act, loop: LiveLoop) -> None:
    """The trial buttons and their keys, into ``widgets["run_buttons"]`` (each shown only when it
    can act: ``update_trial_controls``); the buttons join ``control`` (disabled out of control)."""
    buttons = {
        "start": gui.add_button("Start ▶  [Home]", color="green", visible=False),
        "pause": gui.add_button("Pause ⏸  [End]", color="orange", visible=False),
        "resume": gui.add_button("Resume ▶  [Home]", color="green", visible=False),
        "back": gui.add_button("◀ Back one stage  [PageUp]", color="gray", visible=False),
        "restart": gui.add_button("↻ Restart stage", color="gray", visible=False, hint="From its start, timer full"),
        "next": gui.add_button("Next participant", color="gray", visible=False, hint="A new session file"),
    }
    buttons["start"].on_click(act(lambda e, t, o: loop.start_protocol(o)))
    buttons["pause"].on_click(act(lambda e, t, o: loop.pause_protocol(o)))
    buttons["resume"].on_click(act(lambda e, t, o: loop.resume_protocol(o)))
    buttons["back"].on_click(act(lambda e, t, o: loop.back_stage(o)))
    buttons["restart"].on_click(act(lambda e, t, o: loop.restart_stage(o)))
    buttons["next"].on_click(act(lambda e, t, o: loop.next_participant(o)))
    keys = (
        ("Start / resume", GO_KEY, "start or resume the protocol", lambda e, t, o: _go(loop, o)),
        ("Pause", PAUSE_KEY, "pause the protocol", lambda e, t, o: loop.pause_protocol(o)),
        ("Back one stage", BACK_KEY, "back to the stage before, from its start", lambda e, t, o: loop.back_stage(o)),
    )
    for label, key, description, fn in keys:
        gui.add_command(label, hotkey=key, description=description).on_trigger(act(fn))
    widgets["run_buttons"] = buttons
    control += buttons.values()


def shown_buttons(s: LiveStatus) -> dict[str, bool]:
    """Which trial buttons a wizard sees now: only those that can act in this state of the run."""
    running = s.started and not s.finished
    return {
        "start": not s.started,
        "pause": running and not s.paused,
        "resume": s.paused,
        "back": s.started and bool(s.history),
        "restart": running,
        "next": s.paused or s.finished,
    }


def update_trial_controls(widgets: dict[str, Any], s: LiveStatus) -> None:
    shown = shown_buttons(s)
    for key, b in widgets["run_buttons"].items():
        if b.visible != shown[key]:
            b.visible = shown[key]


def _go(loop: LiveLoop, origin: str) -> None:
    if loop.status().paused:
        loop.resume_protocol(origin)
    else:
        loop.start_protocol(origin)  # (refused, and said so, when it runs already)
