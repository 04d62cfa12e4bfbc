"""The console's audit and live annotation: the full log, the protocol's event markers and the
choices, each with its key.

- The log: every line the live loop said (notes, markers, cues that went wrong, refusals, stages),
  newest first, in a box of its own that scrolls; each line is also in the session file
  (``woz.live.config.LOG_TOPIC``).
- Event markers (``Protocol.markers``): Shift + digit, or a click, stamps the marker at the moment
  the key press reached the console (``LiveLoop.mark``), on ``MARKER_TOPIC``.
- Choices: each value of each of the protocol's choices has Shift + a letter (``choice_keys``).
"""

from __future__ import annotations

import html
import time
from collections.abc import Callable
from typing import Any

from pipelines.study.protocol import Protocol

from .live import LiveLoop, LiveStatus

Act = Callable[..., Callable[[Any], Any]]
"""The console's wrapper of a control action ``fn(event, t_press_ns, origin)`` (see ``Console._act``)."""

CHOICE_KEYS = "QWERYUIOPZXCVBNMDFGHJKL"
"""The choices' keys, pressed with Shift, in the protocol's order (Shift+T takes control; Shift +
digit stamps a marker; the cues' keys are unshifted)."""
LOG_SHOWN = 2000
"""Log lines the page shows (the session has them all)."""
_COLOURS = {"error": "#c00", "warn": "#b60"}


def choice_keys(protocol: Protocol) -> dict[tuple[str, str], str]:
    """(choice, value) -> its key (pressed with Shift); values past the last key have none."""
    pairs = [(name, v) for name, values in protocol.choices for v in values]
    return dict(zip(pairs, CHOICE_KEYS, strict=False))


def add_choices(gui: Any, act: Act, loop: LiveLoop) -> None:
    """The protocol's choices: a button group each (its values with their keys), and the keys."""
    keys = choice_keys(loop.cfg.protocol)
    for name, values in loop.cfg.protocol.choices:
        shown = {(f"{v}  [⇧{keys[name, v]}]" if (name, v) in keys else v): v for v in values}
        bg = gui.add_button_group(name, options=list(shown))
        # (viser cannot disable a button group: a click from a browser not in control is refused)
        bg.on_click(act(lambda e, t, o, n=name, by=shown: loop.record_choice(n, by[str(e.target.value)], o)))
    for (name, value), key in keys.items():
        cmd = gui.add_command(f"{name} = {value}", hotkey=key, modifier="shift", description="record the choice")
        cmd.on_trigger(act(lambda e, t, o, n=name, v=value: loop.record_choice(n, v, o)))


def add_markers(gui: Any, act: Act, loop: LiveLoop) -> None:
    """The protocol's event markers: Shift + digit, or a click, stamps one at that moment."""
    markers = loop.cfg.protocol.markers
    shown = {f"{m.label}  [⇧{m.key}]": m.key for m in markers}
    group = gui.add_button_group("Marker", options=list(shown))
    group.on_click(act(lambda e, t, o: loop.mark(shown[str(e.target.value)], t, o)))
    for m in markers:
        cmd = gui.add_command(f"Marker: {m.label}", hotkey=m.key, modifier="shift", description="stamp an event marker")
        cmd.on_trigger(act(lambda e, t, o, k=m.key: loop.mark(k, t, o)))


def add_log(gui: Any, widgets: dict[str, Any]) -> None:
    widgets["log"] = gui.add_html(log_html(LiveStatus()))


def log_html(s: LiveStatus, n: int = LOG_SHOWN) -> str:
    """The whole log (the newest ``n`` lines), newest first, in a box that scrolls."""
    lines = []
    for t, level, text in s.log[:n]:
        clock = time.strftime("%H:%M:%S", time.localtime(t / 1e9)) + f".{t // 1_000_000 % 1000:03d}"
        c = _COLOURS.get(level)
        body = html.escape(text)
        lines.append(f"<div>{clock} <span style='color:{c}'>{body}</span></div>" if c else f"<div>{clock} {body}</div>")
    if len(s.log) > n:
        lines.append(f"<div><i>… {len(s.log) - n} earlier lines: see the session file</i></div>")
    sim = (
        "<div><i>simulated participant:</i> " + html.escape("; ".join(s.sim_events[:4])) + "</div>"
        if s.sim_events
        else ""
    )
    body = "".join(lines) or "<i>quiet</i>"
    box = "max-height:18em;overflow-y:auto;font-size:0.8em;line-height:1.35;padding:2px 4px"
    return f"{sim}<div class='gazewoz-log' style='{box}'>{body}</div>"
