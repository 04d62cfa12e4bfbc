"""``LiveLoop``: the live loop's parts wired together, its three threads, and the wizard's commands.

Every command is put on one queue and applied by the control thread, in order (see ``woz.live``).
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

from pipelines.messages import ProtocolEvent
from pipelines.study.cues import GateConfig
from viewer.frame import SceneFrame

from ..health import reconnect
from ..perception import Perception, ReadPipeline
from ..reading_view import Reading
from ..robot import Robot, RobotUnavailableError
from ..sources import Source
from .config import MARKER_TOPIC, TIMEOUT_CHOICES, Clock, LiveConfig
from .cues import CueManager
from .journal import Journal
from .protocol_runner import ProtocolRunner
from .recorder import Recorder
from .sensing import Sensing
from .status import LiveStatus, make_status


class LiveLoop:
    """One live run: start it, drive it through the wizard methods, read ``status()`` and
    ``scene_frame()``, and ``stop()`` it (which finishes the session file)."""

    def __init__(
        self,
        cfg: LiveConfig,
        source: Source,
        robot: Robot,
        perception: Perception | None = None,
        clock: Clock = time.time_ns,
    ) -> None:
        self.source = source
        self.robot = robot
        self.clock = clock
        self.layout = source.layout
        self.perception = perception or ReadPipeline(self.layout, cfg.model)
        self._stop = threading.Event()
        self._commands: queue.Queue[tuple[Callable[..., None], tuple[Any, ...]]] = queue.Queue()
        self._threads: list[threading.Thread] = []
        # the parts, in the order of the data flow (each reports to the journal and the recorder)
        self.recorder = Recorder(source, robot, self._recording_failed, sensors=not cfg.protocol.record_from)
        self.journal = Journal(clock, self.recorder)
        self.sensing = Sensing(
            source, self.perception, robot, self.journal, self._stop, cfg.pipeline_hz, cfg.cloud_stride
        )
        self.cues = CueManager(
            self.journal,
            robot,
            cfg.cues,
            self.layout,
            run=lambda: self.protocol.run,
            completed=lambda t, oc: self.protocol.cue_completed(t, oc),
            participant=self.sensing.participant_head,
        )
        self.protocol = ProtocolRunner(cfg, self.journal, self.recorder, self.cues, source)
        robot.on_state(self.sensing.robot_moved)  # the live view shows the head as soon as it moves
        self.reading = Reading()
        """The participant's reading over the last 30 s and the enter/leave alerts."""
        self._status = LiveStatus()
        self._started = False

    @property
    def cfg(self) -> LiveConfig:
        """The participant's configuration now ("next participant" counts on)."""
        return self.protocol.cfg

    # -- life cycle -----------------------------------------------------------------------------

    def start(self) -> None:
        """Start the threads, and with ``cfg.autostart`` the protocol and its session file (else
        they wait for ``start_protocol``)."""
        if self._started:
            raise RuntimeError("LiveLoop.start: already started")
        self._started = True
        self.robot.poll()  # what the robot reported before the session began is not part of it
        t0 = self.clock()
        if self.cfg.autostart:
            self.protocol.begin(t0, "autostart")
        else:
            self.journal.note(t0, "info", f"{self.cfg.protocol.name}: waiting for a wizard to press Start")
        for name, target in (
            ("control", self._control_loop),
            ("pipeline", self.sensing.perception_loop),
            ("sensor", self.sensing.sensor_loop),
        ):
            self._threads.append(threading.Thread(target=self._guard(target), name=f"live-{name}", daemon=True))
        for t in self._threads:
            t.start()

    def stop(self) -> Any:
        """Stop the threads, the robot and the source, and finish the session file; returns the
        writer's stats (None when not recording). Safe to call more than once."""
        if not self._stop.is_set():
            self._stop.set()
            self.sensing.wake()
            for t in self._threads:
                t.join(timeout=10.0)
            try:
                if self.protocol.run is not None:
                    self.protocol.end_session(self.clock(), "console stopped")
            finally:
                self.source.close()
                self.robot.close()
        return self.stats

    @property
    def running(self) -> bool:
        return self._started and not self._stop.is_set()

    @property
    def session_path(self) -> Path | None:
        """The session file now (or last) recorded."""
        return self.recorder.path

    @property
    def stats(self) -> Any:
        """The last session file's writer stats (None when nothing was recorded)."""
        return self.recorder.stats

    @property
    def sessions(self) -> list[tuple[Path, Any, int]]:
        """Every session file finished: (path, the writer's stats, cues commanded)."""
        return self.recorder.sessions

    def _recording_failed(self, error: str) -> None:
        self.journal.note(self.clock(), "error", f"recording: {error}")

    def _guard(self, fn: Callable[[], None]) -> Callable[[], None]:
        def run() -> None:
            try:
                fn()
            except Exception as e:  # never die silently: the UI shows it
                where = threading.current_thread().name
                self.journal.note(self.clock(), "error", f"{where} stopped: {type(e).__name__}: {e}")
                raise

        return run

    # -- the wizard's commands (any thread) -----------------------------------------------------

    def trigger(
        self,
        cue: str,
        *,
        source: Literal["operator", "script", "gate"] = "operator",
        gated: bool = False,
        gate: GateConfig | None = None,
        t_press_ns: int | None = None,
        origin: str = "",
    ) -> str:
        """Ask for a cue (by name); gated: hold it back until its gate opens. Returns its cue id.

        ``origin``, here and in every command: who gave it (the console's name for the wizard's
        browser), recorded with what it caused, and the address of a refusal (``status().refusals``)."""
        t = self.clock() if t_press_ns is None else t_press_ns
        cue_id = self.journal.new_id()
        self._submit(self.cues.trigger, cue_id, cue, source, gated, gate, t, origin)
        return cue_id

    def stop_robot(self, t_press_ns: int | None = None, origin: str = "") -> str:
        """Stop: cancel everything and return the head to rest (always allowed)."""
        t = self.clock() if t_press_ns is None else t_press_ns
        cue_id = self.journal.new_id()
        self._submit(self.cues.stop, cue_id, t, origin)
        return cue_id

    def resolve_timeout(self, choice: str, t_press_ns: int | None = None, origin: str = "") -> None:
        """The wizard's decision on the gated cue that timed out (one of ``TIMEOUT_CHOICES``)."""
        if choice not in TIMEOUT_CHOICES:
            raise ValueError(f"resolve_timeout: {choice!r} is not one of {', '.join(TIMEOUT_CHOICES)}")
        t = self.clock() if t_press_ns is None else t_press_ns
        self._submit(self.protocol.resolve_timeout, choice, t, origin)

    def cancel_armed(self, origin: str = "", t_press_ns: int | None = None) -> None:
        """Withdraw the cue waiting behind the gate before it fires: one a wizard armed, or a stage's
        own (its entry cue held until the participant looks). Recorded with who did it."""
        self._submit(self._do_cancel_armed, self.clock() if t_press_ns is None else t_press_ns, origin)

    def say(self, text: str, t_press_ns: int | None = None, origin: str = "") -> str:
        """The robot says ``text`` (the wizard's own line), a cue like the library's; returns its id."""
        cue_id = self.journal.new_id()
        self._submit(self.cues.say, cue_id, text, self.clock() if t_press_ns is None else t_press_ns, origin)
        return cue_id

    def mark(self, key: str, t_press_ns: int | None = None, origin: str = "") -> None:
        """Stamp the protocol's event marker on ``key`` at ``t_press_ns`` (the key press): recorded
        on ``MARKER_TOPIC`` and logged."""
        self._submit(self._do_mark, key, self.clock() if t_press_ns is None else t_press_ns, origin)

    def advance_stage(self, origin: str = "") -> None:
        self._submit(self.protocol.advance, origin)

    def audit(self, what: str, present: str) -> None:
        """Who is at the console (from the console): ``what`` happened (a browser admitted or gone,
        control taken), and ``present`` is who is there now. Recorded as a note when a session is
        open; each session also begins with who is present."""
        self._submit(self.protocol.audit, self.clock(), what, present)

    def refuse(self, what: str, why: str, origin: str = "") -> None:
        """Say that an action was refused (by the console: a wizard not in control, a bad gate):
        shown to ``origin``, logged, and recorded in the session."""
        self._submit(self.journal.refuse, self.clock(), what, why, origin)

    def start_protocol(self, origin: str = "") -> None:
        """Start the protocol, and the participant's session file (when ``cfg.autostart`` is off)."""
        self._submit(self.protocol.start, self.clock(), origin)

    def pause_protocol(self, origin: str = "") -> None:
        """Hold the protocol in its stage: no timer runs, no event moves it on, no cue of its own."""
        self._submit(self.protocol.pause, self.clock(), origin)

    def resume_protocol(self, origin: str = "") -> None:
        self._submit(self.protocol.resume, self.clock(), origin)

    def restart_stage(self, origin: str = "") -> None:
        """Enter the current stage again from its start (its timer full, its entry cues again)."""
        self._submit(self.protocol.restart, self.clock(), origin)

    def back_stage(self, origin: str = "") -> None:
        """Go back to the stage the protocol came from, from its start."""
        self._submit(self.protocol.back, self.clock(), origin)

    def next_participant(self, origin: str = "") -> None:
        """End this participant's session (the protocol ended, or is paused to end it early) and
        make ready for the next one: the next number, its condition; the file opens at Start."""
        self._submit(self.protocol.next_participant, self.clock(), origin)

    def record_choice(self, name: str, value: str, origin: str = "") -> None:
        self._submit(self.protocol.choice, name, value, self.clock(), origin)

    def note(self, text: str, origin: str = "") -> None:
        self._submit(self._do_note, self.clock(), text, origin)

    def set_lights(self, colour: str, origin: str = "") -> None:
        self._submit(self._do_lights, colour, origin)

    def reconnect_robot(self, origin: str = "") -> None:
        """Reconnect the robot's link now (``woz.health.reconnect``): logged and recorded."""
        self._submit(self._do_reconnect, self.clock(), origin)

    def set_gate_entry_cues(self, on: bool, origin: str = "") -> None:
        self._submit(self.protocol.set_gate_entry, bool(on), origin)

    def sync(self, timeout: float = 5.0) -> None:
        """Wait until every command submitted so far has been handled (tests, scripts)."""
        done = threading.Event()
        self._submit(done.set)
        if not done.wait(timeout):
            raise TimeoutError("the control thread did not answer")

    def _submit(self, fn: Callable[..., None], *args: Any) -> None:
        if self._stop.is_set():
            raise RuntimeError("the console has stopped")
        self._commands.put((fn, args))

    # the commands that need no part of their own (control thread)

    def _do_note(self, t: int, text: str, origin: str = "") -> None:
        if not self.recorder.is_open and self.cfg.record_dir is not None:
            why = "no session to record it in (the protocol has not started)"
            self.journal.refuse(t, f"note {text!r}", why, origin)
            return
        self.journal.record(ProtocolEvent(t, "note", text, origin or "wizard"))
        self.journal.note(t, "info", f"note: {text}" + (f" ({origin})" if origin else ""))

    def _do_mark(self, key: str, t: int, origin: str) -> None:
        marker = next((m for m in self.cfg.protocol.markers if m.key == key), None)
        if marker is None:
            self.journal.refuse(t, f"marker Shift+{key}", "no marker on that key in this protocol", origin)
            return
        if not self.recorder.is_open and self.cfg.record_dir is not None:
            self.journal.refuse(t, f"marker {marker.label}", "no session to record it in (press Start)", origin)
            return
        run = self.protocol.run
        stage = (run.stage_id if run is not None else None) or "-"
        detail = f"key=shift+{key}; stage={stage}" + (f"; {origin}" if origin else "")
        self.journal.record(ProtocolEvent(t, "note", marker.label, detail), MARKER_TOPIC)
        self.journal.note(t, "info", f"marker: {marker.label}" + (f" ({origin})" if origin else ""))

    def _do_lights(self, colour: str, origin: str = "") -> None:
        t = self.clock()
        try:
            self.robot.set_lights(colour)
        except (RobotUnavailableError, ValueError) as e:
            self.journal.note(t, "error", f"lights: {e}")
            return
        self.journal.record(ProtocolEvent(t, "note", f"lights={colour}", origin or "wizard"))

    def _do_reconnect(self, t: int, origin: str) -> None:
        what = reconnect(self.robot)
        self.journal.note(t, "info", f"reconnect: {what}" + (f" ({origin})" if origin else ""))
        self.journal.record(ProtocolEvent(t, "note", f"robot reconnect: {what}", origin or "wizard"))

    def _on_reading(self, t: int, participant: Any) -> None:
        """The participant's reading; an alert when they enter or leave the view: logged and recorded."""
        alert = self.reading.on_perception(t, participant)
        if alert is not None:
            self.journal.note(t, "info" if alert.kind == "entered" else "warn", alert.text)
            self.journal.record(ProtocolEvent(t, "note", alert.text, "console"))

    def _do_cancel_armed(self, t: int, origin: str) -> None:
        if self.cues.gate.armed is None:
            self.journal.refuse(t, "cancel armed cue", "no cue is armed", origin)
            return
        armed = self.cues.gate.armed
        run = self.protocol.run
        stage = (run.stage_id if run is not None else None) or "-"
        by = f"; {origin}" if origin else ""
        what = f"cancel {armed.cue.name}"  # the stage's own entry cue (source script) or one a wizard armed
        self.journal.record(ProtocolEvent(t, "note", what, f"cue={armed.cue_id}; {armed.source}; stage={stage}{by}"))
        self.cues.disarm(t, "cancelled by the operator" + by)

    # -- reading (any thread) -------------------------------------------------------------------

    def status(self) -> LiveStatus:
        return self._status

    def wait_frame(self, newer_than: int | None, timeout_s: float) -> None:
        """Block until a sensor frame other than index ``newer_than`` is the newest, or the loop
        stops, or ``timeout_s`` passes."""
        self.sensing.wait_frame(newer_than, timeout_s)

    def wait_update(self, newer_than: int | None, robot_seq: int, timeout_s: float) -> None:
        """As ``wait_frame``, and also until the robot's state counts on past ``robot_seq``."""
        self.sensing.wait_update(newer_than, robot_seq, timeout_s)

    @property
    def robot_seq(self) -> int:
        """Counts the robot's changes of state (its head moved, its display changed)."""
        return self.sensing.robot_seq

    def scene_frame(self) -> SceneFrame | None:
        """The live view now: the newest frame's points (downsampled once per frame), the people
        as last perceived, and the robot as it is."""
        return self.sensing.scene_frame()

    # -- control thread -------------------------------------------------------------------------

    def _control_loop(self) -> None:
        next_status = 0.0
        while not self._stop.is_set():
            try:
                fn, args = self._commands.get(timeout=0.02)
                fn(*args)
                self._drain_commands()  # everything queued, in order
            except queue.Empty:
                pass
            now = self.clock()
            self.cues.poll_robot()
            for p in self.sensing.perceptions():
                self.protocol.on_perception(p)  # presence first: it may move the stage on
                self.cues.on_perception(p.t_ns, p.participant)
                self._on_reading(p.t_ns, p.participant)
            self.cues.tick(now)
            self.protocol.tick(now)
            if time.monotonic() >= next_status:
                self._status = make_status(
                    self.clock(),
                    self.protocol,
                    self.cues,
                    self.recorder,
                    self.sensing,
                    self.robot,
                    self.journal,
                    self.reading,
                )
                next_status = time.monotonic() + 0.05
        # what was asked before stopping still happens (a last note, a choice)
        self._drain_commands()
        self.cues.poll_robot()

    def _drain_commands(self) -> None:
        while True:
            try:
                fn, args = self._commands.get_nowait()
            except queue.Empty:
                return
            fn(*args)
