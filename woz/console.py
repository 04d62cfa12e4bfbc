"""The WoZ console in the browser: a thin viser GUI over the live loop (``woz.live``).

What the wizard sees: the protocol's stage with its timer, the trial controls (``woz.trials``:
Start, Pause, Resume, Back, Restart stage, Next participant), the script of the stages ahead, only
the cues valid in that stage (laid out by the cue library's grid, with their hotkeys: ``woz.cue_grid``)
and a line of the wizard's own for the robot to say, STOP always (key 0 or Esc), Next stage
(PageDown), arming a cue to fire when the participant is Looking (or enters the interaction zone)
and cancelling it (Insert / Delete), every cue's latency, the recording's state and any error, the
choices, event markers and free notes with their keys and the whole log (``woz.audit``), the robot,
the people tracked, the camera image, and the live 3D scene (``viewer.scene``).

Access: on 127.0.0.1 (the default) every browser is a wizard. On any other address an access
token is required: a browser without it is sent nothing of the session (no controls, no scene,
no images), only a box to enter the token; the token may also come with the URL (see
``viewer.scene.console_url``). An optional observer token gives a read-only view. One wizard at a
time is in control (shown to the others, who may take control); the others' controls are
disabled. Callbacks (run by viser on a thread pool) are serialised by one lock, and every
command goes through the live loop's queue, in order.

This module admits browsers, keeps who is in control, wraps every callback and updates every view;
each browser's widgets are built by ``woz.console_panels``. It gets the server and its client
handles from ``viewer.scene`` and never imports viser itself.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pipelines.study.cues import GateConfig
from viewer.access import Access, Role, TokenGate
from viewer.callbacks import InOrder
from viewer.frame import SceneFrame
from viewer.scene import LiveScene

from .audit import log_html
from .console_panels import PanelBuilder
from .console_text import (
    diagnostics_markdown,
    people_markdown,
    recording_markdown,
    robot_markdown,
    script_markdown,
    stage_markdown,
    timing_markdown,
)
from .cue_grid import update_cue_grid
from .health import health_markdown
from .live import LiveLoop, LiveStatus
from .reading_view import CHART_HZ, update_reading_panel
from .trials import update_trial_controls

log = logging.getLogger("gazewoz.console")
VIEW_SLACK = 0.1
"""The live view may send this much faster than ``view_hz``, so that a camera at that rate passes whole."""
HEAD_MOVING_S = 0.1
"""The robot's head is moving while its pose changed this recently."""
CLOUD_HOLD_S = 0.5
"""While the head moves, frames go out without their point cloud, for at most this long in a row: a
browser rendering in software spends most of its time on each new cloud, and a moving head is drawn
sooner without (docs/console.md, Performance)."""
ROBOT_VIEW_HZ = 60.0
"""At most this many updates of the robot alone a second: a moving head is drawn as soon as it moves,
between the camera's frames (the robot's joint states come at up to 100 Hz; a browser draws at most 60)."""


@dataclass
class _Admitted:
    client: Any
    role: Role
    scene: LiveScene
    widgets: dict[str, Any]
    cue_buttons: dict[str, Any]
    control: list[Any]
    """Widgets that act: disabled while this browser is not in control."""
    last_text: dict[str, str]
    name: str = ""
    """A short name for the record ("W1", "O1": wizards and observers in the order they came)."""
    last_frame: int = -1
    last_allowed: tuple[str, ...] | None = None
    in_control: bool | None = None
    last_refusal: int = 0
    last_alert: int | None = None
    """The newest enter/leave alert already shown (None: none looked at yet; older ones are not shown)."""
    next_chart: float = 0.0

    @property
    def origin(self) -> str:
        """Who this is, in the session's records: short name, role and browser."""
        return f"{self.role} {self.name} (browser #{self.client.client_id})"


class Pacer:
    """A token bucket: at most ``rate_hz`` events a second on average, ``burst`` of them in a row."""

    def __init__(self, rate_hz: float, burst: float = 2.0) -> None:
        self.period_s = 1.0 / rate_hz
        self.burst = burst
        self._tokens = burst
        self._t: float | None = None

    def wait_s(self, now: float) -> float:
        """0 when an event may happen at ``now`` (it takes a token), else how long until one may."""
        if self._t is not None:
            self._tokens = min(self.burst, self._tokens + (now - self._t) / self.period_s)
        self._t = now
        if self._tokens < 1.0:
            return (1.0 - self._tokens) * self.period_s
        self._tokens -= 1.0
        return 0.0


class Console:
    """The console's GUI for every browser that connects to ``server`` (see the module docstring)."""

    def __init__(self, server: Any, loop: LiveLoop, access: Access, view_hz: float = 15.0) -> None:
        self.server = server
        self.loop = loop
        self.access = access
        self.view_hz = view_hz
        self._lock = threading.RLock()
        self._in_order = InOrder(self._lock, "console-actions")  # clicks and keys applied as they came
        self._panels = PanelBuilder(loop, self._act, self._cb, self._on_take)
        self._admitted: dict[int, _Admitted] = {}
        self._names = {"wizard": 0, "observer": 0}
        self.controller: int | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._update_loop, name="console-view", daemon=True)
        self._gate = TokenGate(server, access, self._admit, self._lock, "gazewoz console", self._on_leave)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self._in_order.stop()

    @property
    def clients(self) -> dict[int, Role]:
        with self._lock:
            return {cid: a.role for cid, a in self._admitted.items()}

    # -- connection and access ----------------------------------------------------------------

    def _on_leave(self, client: Any) -> None:  # under self._lock (the gate's)
        gone = self._admitted.pop(client.client_id, None)
        if gone is None:
            return
        what = f"left: {gone.origin}"
        if self.controller == client.client_id:
            self.controller = next((c for c, a in self._admitted.items() if a.role == "wizard"), None)
            heir = self._admitted.get(self.controller) if self.controller is not None else None
            what += f"; control passes to {heir.origin}" if heir else "; nobody in control"
        self._audit(what)

    def take_control(self, client_id: int) -> bool:
        """Make this wizard the one in control (False for an observer or an unknown browser)."""
        with self._lock:
            a = self._admitted.get(client_id)
            if a is None or a.role != "wizard":
                return False
            before = self._admitted.get(self.controller) if self.controller is not None else None
            if before is not a:
                self.controller = client_id
                self._audit(f"control: {a.origin} took control" + (f" from {before.origin}" if before else ""))
            return True

    def _audit(self, what: str) -> None:
        """Into the session: who came, went or took control, and who is at the console now."""
        present = "; ".join(
            a.origin + (" (in control)" if cid == self.controller else "") for cid, a in self._admitted.items()
        )
        try:
            self.loop.audit(what, present)
        except RuntimeError:  # the console is stopping
            pass

    # -- building one browser's console --------------------------------------------------------

    def _admit(self, client: Any, role: Role) -> None:
        """Build one admitted browser's console (its widgets: ``woz.console_panels``) and record it."""
        gui = client.gui
        gui.configure_theme(control_width="large", show_share_button=False, show_logo=False)
        scene = LiveScene(client.scene, self.loop.layout)
        try:
            client.camera.position = (-1.9, -1.4, 3.3)  # behind and above the robot, the room ahead
            client.camera.look_at = (1.8, 0.0, 0.5)
        except Exception:  # a browser that left already
            pass
        p = self._panels.build(gui, role)
        self._names[role] += 1
        name = f"{role[0].upper()}{self._names[role]}"
        a = _Admitted(client, role, scene, p.widgets, p.cue_buttons, p.control, {}, name)
        self._admitted[client.client_id] = a
        if role == "wizard" and self.controller is None:
            self.controller = client.client_id
        self._audit(f"admitted: {a.origin}" + (", in control" if self.controller == client.client_id else ""))

    # -- callbacks ------------------------------------------------------------------------------

    def _cb(self, fn: Callable[[Any], None]) -> Callable[[Any], Any]:
        """Any callback: one at a time, in the order they came (``viewer.callbacks``)."""
        return self._in_order.wrap(fn)

    def _act(self, fn: Callable[..., None], any_wizard: bool = False) -> Callable[[Any], Any]:
        """A control action, ``fn(event, t_press_ns, origin)``: stamped on arrival (the key press),
        done only for the wizard in control (``any_wizard``: for every wizard, as STOP is); a
        refusal is said to that wizard, logged and recorded."""

        def run(event: Any, t: int) -> None:  # under self._lock
            cid = event.client_id if event.client is not None else self.controller
            a = self._admitted.get(cid) if cid is not None else None
            if a is None or a.role != "wizard":
                return  # a browser that was never let in, or an observer: it has no controls
            if self.controller != cid and not any_wizard:
                holder = self._admitted.get(self.controller) if self.controller is not None else None
                why = f"not in control ({holder.name} is): take control first" if holder else "not in control"
                event.client.add_notification("Not in control", why, color="yellow", auto_close_seconds=4.0)
                try:
                    self.loop.refuse(str(getattr(event.target, "label", "an action")).strip(), why, a.origin)
                except RuntimeError:  # the console is stopping
                    pass
                return
            try:
                fn(event, t, a.origin)
            except RuntimeError as e:  # the console is stopping
                event.client.add_notification("Not done", str(e), color="red", auto_close_seconds=3.0)

        return self._in_order.wrap(run, stamp=self.loop.clock)

    def _on_take(self, event: Any) -> None:
        self.take_control(event.client_id)

    # -- the update loop --------------------------------------------------------------------------

    def _update_loop(self) -> None:
        # Driven by the sensor: each new frame goes out when it arrives, so a 15 Hz camera gives a 15 Hz
        # view (a 15 Hz timer polling a 15 Hz camera beats with it and drops frames: 12.5-13.1 Hz sent).
        # A token bucket holds the frames to about view_hz and lets two through in a row (the camera's
        # jitter). Only frames take tokens, and the bucket refills VIEW_SLACK faster than view_hz:
        # - a refresh of the texts and the robot, made when no frame came within a period (a late frame,
        #   a replay at its end, a camera that stopped), must not leave a late frame a token short, or
        #   the next one overtakes it;
        # - at exactly the camera's rate, every late frame would leave the bucket a little emptier for
        #   good, until each frame waited for its token (measured: ~25 ms more latency per frame).
        # The robot's head is drawn as soon as it moves (its pose alone: a transform), not with the
        # next camera frame: a key press is seen in the view one browser render after the head moves.
        pacer = Pacer(self.view_hz * (1.0 + VIEW_SLACK))
        shown: int | None = None
        robot_seq = -1
        robot_at = 0.0  # when the robot alone was last sent
        moved_at = cloud_at = 0.0  # when the robot's state last changed; when a cloud last went out
        next_text = 0.0
        sent: list[float] = []  # when frames went out, the last 2 s
        while not self._stop.is_set():
            self.loop.wait_update(shown, robot_seq, pacer.period_s)
            seq = self.loop.robot_seq
            if seq != robot_seq:
                moved_at = time.monotonic()
            frame = self.loop.scene_frame()
            cloud = False
            if frame is not None and frame.frame != shown:
                wait = pacer.wait_s(time.monotonic())
                if wait > 0:
                    self._stop.wait(wait)
                    continue  # then the newest frame goes
                shown = frame.frame
                sent.append(time.monotonic())
                moving = sent[-1] - moved_at < HEAD_MOVING_S
                cloud = not moving or sent[-1] - cloud_at >= CLOUD_HOLD_S
                cloud_at = sent[-1] if cloud else cloud_at
            elif seq != robot_seq:  # the robot moved between frames
                hold = robot_at + 1.0 / ROBOT_VIEW_HZ - time.monotonic()
                if hold > 0:
                    self.loop.wait_frame(shown, hold)  # (a new frame goes at once, with the robot)
                    continue
            robot_seq, robot_at = seq, time.monotonic()
            now = time.monotonic()
            sent = [t for t in sent if now - t < 2.0]
            hz = (len(sent) - 1) / max(1e-9, sent[-1] - sent[0]) if sent else 0.0
            text_due = now >= next_text
            if text_due:
                next_text = now + 0.2
            self._push(frame, self.loop.status(), hz, text_due, cloud)

    def _push(
        self, frame: SceneFrame | None, status: LiveStatus, hz: float, text_due: bool, cloud: bool = True
    ) -> None:
        """One update of every browser's view."""
        with self._lock:
            clients = list(self._admitted.values())
            controller = self.controller
        for a in clients:
            if a.client.client_id not in self._admitted:  # left since the snapshot
                continue
            try:
                self._update_client(a, frame, status, hz, text_due, controller, cloud)
            except Exception as e:  # a browser gone mid-update is dropped on disconnect; others are bugs
                if a.client.client_id in self._admitted:
                    log.warning("console: updating browser #%s failed: %r", a.client.client_id, e)

    def _set(self, a: _Admitted, key: str, text: str) -> None:
        if a.last_text.get(key) != text:
            a.widgets[key].content = text
            a.last_text[key] = text

    def _update_client(
        self,
        a: _Admitted,
        frame: SceneFrame | None,
        s: LiveStatus,
        hz: float,
        text_due: bool,
        controller: int | None,
        cloud: bool = True,
    ) -> None:
        new_frame = frame is not None and frame.frame != a.last_frame
        with a.client.atomic():
            if new_frame:
                assert frame is not None
                a.scene.update(frame, cloud)
                if frame.image is not None:
                    a.widgets["image"].image = frame.image
                a.last_frame = frame.frame
                self._set(a, "diag", diagnostics_markdown(s, hz, frame))
            elif frame is not None:  # no new frame (a replay at its end, a camera that stopped)
                a.scene.update_robot(frame)  # the robot still moves
        if not text_due:
            return
        self._set(a, "recording", recording_markdown(s))
        self._set(a, "stage", stage_markdown(s))
        self._set(a, "script", script_markdown(self.loop.cfg.protocol, self.loop.cfg.cues, s))
        self._set(a, "timing", timing_markdown(s))
        self._set(a, "robot", robot_markdown(s))
        self._set(a, "people", people_markdown(s))
        self._set(a, "log", log_html(s))
        self._set(a, "health", health_markdown(s.topic_hz, s.dropped, s.link, bool(s.recording_path)))
        self._show_reading(a, s)
        gate = f"**armed:** {s.armed}" if s.armed else "_no cue armed_"
        self._set(a, "gate", f"{gate}  \n**timed out:** {s.gate_timeout}" if s.gate_timeout else gate)
        in_control = controller == a.client.client_id
        fresh = [r for r in s.refusals if r[0] > a.last_refusal]
        if fresh:
            a.last_refusal = fresh[0][0]
            for _seq, origin, text in reversed(fresh):
                if origin == a.origin:
                    a.client.add_notification("Refused", text, color="yellow", auto_close_seconds=4.0)
        if a.role == "observer":
            self._set(a, "role", f"**Observer** (read only) · {self._who(controller)}")
        else:
            role = "**You are in control**" if in_control else f"**Not in control** · {self._who(controller)}"
            self._set(a, "role", role)
            if in_control != a.in_control:
                for widget in a.control:
                    widget.disabled = not in_control
                a.widgets["take"].visible = not in_control
                a.in_control = in_control
                a.last_allowed = None  # re-apply the commands' disabled state
            if "run_buttons" in a.widgets:
                update_trial_controls(a.widgets, s)
            asking = bool(s.gate_timeout)
            if "timeout" in a.widgets and a.widgets["timeout"].visible != asking:
                a.widgets["timeout"].visible = asking
                for b in a.widgets["timeout_buttons"]:
                    b.visible = asking
            if asking:
                self._set(a, "timeout", f"<span style='color:#b60'>**Timed out:** {s.gate_timeout}.</span> What now?")
            if s.allowed != a.last_allowed:
                update_cue_grid(a.widgets, a.cue_buttons, s.allowed)
                a.last_allowed = s.allowed

    def _show_reading(self, a: _Admitted, s: LiveStatus) -> None:
        """The reading panel (its chart at ``CHART_HZ``), and each enter/leave alert once."""
        now = time.monotonic()
        if now >= a.next_chart:
            a.next_chart = now + 1.0 / CHART_HZ
            threshold = float(a.widgets["g_p"].value) if "g_p" in a.widgets else GateConfig().p_threshold
            update_reading_panel(a.widgets, s.reading, s.t_ns, threshold)
        newest = s.alerts[0].seq if s.alerts else 0
        if a.last_alert is not None:
            for alert in reversed([x for x in s.alerts if x.seq > a.last_alert]):
                colour = "green" if alert.kind == "entered" else "orange"
                a.client.add_notification("Participant", alert.text, color=colour, auto_close_seconds=5.0)
        a.last_alert = newest

    def _who(self, controller: int | None) -> str:
        return "nobody in control" if controller is None else f"in control: browser #{controller}"
