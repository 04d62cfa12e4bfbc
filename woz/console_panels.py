"""The widgets of one admitted browser's console, built in the order the wizard reads them.

A wizard gets every control (Take control, STOP and the safe poses, the trial controls, Next stage,
the cue grid and "Say this", arming a gated cue, the lights, choices, markers and notes) beside what
everyone sees (the reading, the stage and the script, cue timing, the robot, the people, the camera,
the log, health); an observer gets only what everyone sees. Each control's callback is wrapped by
the console (``Console._act``: stamped on arrival, done only for the wizard in control) and acts
through the live loop; keeping them, and who is in control, is ``woz.console``'s.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipelines.study.cues import GateConfig
from viewer.access import Role

from .audit import Act, add_choices, add_log, add_markers
from .cue_grid import add_cue_grid, add_say
from .health import add_health_panel
from .live import SAFE_KINDS, TIMEOUT_CHOICES, LiveLoop
from .reading_view import add_reading_panel
from .robot import LIGHTS
from .trials import add_trial_controls

NEXT_STAGE_KEY = "pagedown"  # a presentation clicker's "next"
STOP_KEY = "escape"
ARM_KEY = "insert"  # Insert / Delete beside Home / End / PageUp / PageDown: the run's keys in one block
CANCEL_KEY = "delete"
TAKE_KEY = "T"  # with Shift (Shift + letters: the choices; Shift + digits: the markers)
TIMEOUT_BUTTONS = tuple(
    zip(TIMEOUT_CHOICES, ("Retry (arm again)", "Fire now", "Skip this cue"), ("green", "orange", "gray"), strict=True)
)
"""The choices offered when a gated cue times out: (``LiveLoop.resolve_timeout``'s choice, label, colour)."""


@dataclass
class Panel:
    """One browser's widgets while they are built: by name, those that act, and the cues'."""

    widgets: dict[str, Any] = field(default_factory=dict)
    control: list[Any] = field(default_factory=list)
    """Widgets that act: disabled while this browser is not in control."""
    cue_buttons: dict[str, Any] = field(default_factory=dict)


class PanelBuilder:
    """Builds one browser's widgets; ``act`` and ``cb`` are the console's wrappers (``Console._act``, ``_cb``),
    ``on_take`` what Take control does."""

    def __init__(
        self,
        loop: LiveLoop,
        act: Act,
        cb: Callable[[Callable[[Any], None]], Callable[[Any], Any]],
        on_take: Callable[[Any], None],
    ) -> None:
        self.loop = loop
        self._act = act
        self._cb = cb
        self._on_take = on_take

    def build(self, gui: Any, role: Role) -> Panel:
        """All of one browser's panels, top to bottom: what a wizard may do, what everyone sees."""
        p = Panel()
        w = p.widgets
        w["recording"] = gui.add_markdown("")
        w["role"] = gui.add_markdown("")
        wizard = role == "wizard"
        if wizard:
            self._add_safety(gui, p)
        with gui.add_folder("Reading"):  # the participant now and over the last 30 s (woz.reading_view)
            add_reading_panel(gui, w, GateConfig().p_threshold)
        with gui.add_folder("Protocol"):
            w["stage"] = gui.add_markdown("")
            if wizard:
                self._add_run_controls(gui, p)
        with gui.add_folder("Script"):  # the stage now and those ahead, with their cues and lines
            w["script"] = gui.add_markdown("")
        if wizard:
            self._add_cue_buttons(gui, p)
            self._add_closed_loop(gui, p)
        else:
            w["gate"] = gui.add_markdown("")
        with gui.add_folder("Cue timing"):
            w["timing"] = gui.add_markdown("")
        with gui.add_folder("Robot"):
            w["robot"] = gui.add_markdown("")
            if wizard:
                lights = gui.add_dropdown("Lights", options=list(LIGHTS), initial_value="off")
                lights.on_update(self._act(lambda e, t, o: self.loop.set_lights(str(e.target.value), o)))
                p.control.append(lights)
        with gui.add_folder("People"):
            w["people"] = gui.add_markdown("")
        if wizard:
            self._add_choices_and_notes(gui, p)
        with gui.add_folder("Camera"):
            w["image"] = gui.add_image(np.zeros((240, 320, 3), np.uint8), format="jpeg", jpeg_quality=70)
        with gui.add_folder("Log"):  # all of it, scrolling; also in the session (woz.audit)
            add_log(gui, w)
        with gui.add_folder("Health"):  # topic rates, drops, the robot's link (woz.health)
            add_health_panel(gui, w, p.control if wizard else None, self._act, self.loop)
        w["diag"] = gui.add_markdown("")
        return p

    def _add_safety(self, gui: Any, p: Panel) -> None:
        """Take control, STOP, and the neutral pose: a wizard's controls that every stage has."""
        cues = self.loop.cfg.cues
        p.widgets["take"] = gui.add_button("Take control  [Shift+T]", color="gray", visible=False)
        p.widgets["take"].on_click(self._cb(lambda e: self._on_take(e)))
        gui.add_command("Take control", hotkey=TAKE_KEY, modifier="shift").on_trigger(self._cb(self._on_take))
        # STOP works for every wizard, in control or not: safety before turn-taking
        keys = [*[c.hotkey for c in cues.cues if c.kind == "stop"][:1], STOP_KEY]
        shown = " / ".join(k.upper() if len(k) == 1 else k.capitalize() for k in keys)
        stop = gui.add_button(f"STOP  [{shown}]", color="red", hint="Cancel everything; head back to rest")
        stop.on_click(self._act(lambda e, t, o: self.loop.stop_robot(t, o), any_wizard=True))
        for key in keys:
            cmd = gui.add_command("STOP", hotkey=key.upper() if len(key) == 1 else key, description="stop")
            cmd.on_trigger(self._act(lambda e, t, o: self.loop.stop_robot(t, o), any_wizard=True))
        for cue in cues.cues:  # the neutral pose, like STOP, is there in every stage
            if cue.kind in SAFE_KINDS and cue.kind != "stop":
                b = gui.add_button(f"{cue.label}  [{cue.hotkey.upper()}]", color="gray", hint=cue.description)
                b.on_click(self._act(self._cue_action(cue.name)))
                cmd = gui.add_command(cue.label, hotkey=cue.hotkey.upper(), description=cue.kind)
                cmd.on_trigger(self._act(self._cue_action(cue.name)))
                p.control.append(b)  # (keys stay live: a key from a wizard not in control is refused aloud)

    def _add_run_controls(self, gui: Any, p: Panel) -> None:
        """The trial controls (``woz.trials``), Next stage, and the choices of a timed-out gate."""
        w, control = p.widgets, p.control
        # the protocol runs only when a wizard starts it; Next participant opens a new session
        add_trial_controls(gui, w, control, self._act, self.loop)
        nxt = gui.add_button("Next stage ▶  [PageDown]", color="blue")
        nxt.on_click(self._act(lambda e, t, o: self.loop.advance_stage(o)))
        cmd = gui.add_command("Next stage", hotkey=NEXT_STAGE_KEY, description="advance the protocol")
        cmd.on_trigger(self._act(lambda e, t, o: self.loop.advance_stage(o)))
        control.append(nxt)
        # a gated cue that timed out: the wizard decides (shown only then)
        w["timeout"] = gui.add_markdown("", visible=False)
        w["timeout_buttons"] = []
        for choice, label, colour in TIMEOUT_BUTTONS:
            b = gui.add_button(label, color=colour, visible=False)
            b.on_click(self._act(lambda e, t, o, c=choice: self.loop.resolve_timeout(c, t, o)))
            w["timeout_buttons"].append(b)
            control.append(b)

    def _add_cue_buttons(self, gui: Any, p: Panel) -> None:
        """The cues of the library as its grid lays them out (``woz.cue_grid``), each shown only in the
        stages that allow it, and the wizard's own line for the robot to say."""
        with gui.add_folder("Cues"):
            p.widgets["cues_none"] = gui.add_markdown("_no cues in this stage_")
            lib = self.loop.cfg.cues
            add_cue_grid(gui, p.widgets, p.control, p.cue_buttons, self._act, self._cue_action, lib)
            add_say(gui, p.control, self._act, self.loop)

    def _add_closed_loop(self, gui: Any, p: Panel) -> None:
        """Arm a cue to fire when the participant looks (or is in the zone), and gate the protocol's JA cues."""
        w, cues = p.widgets, self.loop.cfg.cues
        with gui.add_folder("Closed loop", expand_by_default=True):
            names = [c.name for c in cues.cues if c.kind != "stop"]
            first = next((n for n in names if cues.get(n).kind == "joint_attention"), names[0] if names else "")
            g = cues.get(first).gate if first else GateConfig()
            w["g_cue"] = gui.add_dropdown("Cue", options=names or ["-"], initial_value=first or "-")
            w["g_cond"] = gui.add_dropdown("When", options=["looking", "in_zone"], initial_value=g.condition)
            w["g_p"] = gui.add_slider("P(Looking) ≥", min=0.05, max=1.0, step=0.05, initial_value=g.p_threshold)
            # (a library's gate may hold or wait longer than the usual range: the range grows to hold it)
            hold_max, wait_max = max(5000.0, g.hold_ms), max(120.0, g.timeout_s)
            w["g_hold"] = gui.add_number("Hold (ms)", initial_value=g.hold_ms, min=0, max=hold_max, step=50)
            w["g_timeout"] = gui.add_number("Timeout (s)", initial_value=g.timeout_s, min=0.5, max=wait_max, step=0.5)
            fallbacks = ["cancel", "fire", *names]
            w["g_fallback"] = gui.add_dropdown("Then", options=fallbacks, initial_value=g.fallback)
            arm = gui.add_button("Arm  [Insert]", color="green", hint="Fire the cue when the condition holds")
            disarm = gui.add_button("Cancel armed cue  [Delete]", color="gray", hint="Also a stage's own, held back")
            for b, key, act in (
                (arm, ARM_KEY, lambda e, t, o: self._arm(w, t, o)),
                (disarm, CANCEL_KEY, lambda e, t, o: self.loop.cancel_armed(o, t)),
            ):
                b.on_click(self._act(act))
                gui.add_command(str(b.label).split("  [")[0], hotkey=key).on_trigger(self._act(act))
            entry = gui.add_checkbox("Gate the protocol's JA cues", initial_value=self.loop.cfg.gate_entry_cues)
            entry.on_update(self._act(lambda e, t, o: self.loop.set_gate_entry_cues(bool(e.target.value), o)))
            w["g_cue"].on_update(self._cb(lambda e: self._gate_defaults(w, e.target.value)))
            fields = ("g_cue", "g_cond", "g_p", "g_hold", "g_timeout", "g_fallback")
            p.control += [*(w[k] for k in fields), arm, disarm, entry]
            w["gate"] = gui.add_markdown("")

    def _add_choices_and_notes(self, gui: Any, p: Panel) -> None:
        """The protocol's choices and event markers, with their keys (``woz.audit``), and a free note."""
        with gui.add_folder("Choices and notes"):
            add_choices(gui, self._act, self.loop)
            add_markers(gui, self._act, self.loop)
            note = gui.add_text("Note", initial_value="")
            add = gui.add_button("Add note")

            def add_note(_e: Any, _t: int, origin: str) -> None:
                text = str(note.value).strip()
                if text:
                    self.loop.note(text, origin)
                    note.value = ""

            add.on_click(self._act(add_note))
            p.control += [note, add]

    def _gate_defaults(self, w: dict[str, Any], name: str) -> None:
        if name not in self.loop.cfg.cues:
            return
        g = self.loop.cfg.cues.get(name).gate
        w["g_cond"].value, w["g_p"].value, w["g_hold"].value = g.condition, g.p_threshold, g.hold_ms
        w["g_timeout"].value, w["g_fallback"].value = g.timeout_s, g.fallback

    def _arm(self, w: dict[str, Any], t: int, origin: str) -> None:
        name = str(w["g_cue"].value)
        if name not in self.loop.cfg.cues:
            self.loop.refuse("arm", "choose a cue first", origin)
            return
        try:
            cfg = GateConfig(
                str(w["g_cond"].value),  # type: ignore[arg-type]
                float(w["g_p"].value),
                float(w["g_hold"].value),
                float(w["g_timeout"].value),
                str(w["g_fallback"].value),
            )
        except ValueError as e:
            self.loop.refuse(f"arm {name}", str(e), origin)
            return
        self.loop.trigger(name, gated=True, gate=cfg, t_press_ns=t, origin=origin)

    def _cue_action(self, name: str) -> Callable[[Any, int, str], None]:
        def act(_e: Any, t: int, origin: str) -> None:
            self.loop.trigger(name, t_press_ns=t, origin=origin)

        return act
