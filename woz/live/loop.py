"""``LiveLoop``: the live loop's parts wired together, its three threads, and the wizard's commands.

Every command is put on one queue and applied by the control thread, in order (see ``woz.live``).
"""

from __future__ import annotations

import dataclasses
import math
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from pipelines.messages import (
    CueCommand,
    CueEvent,
    CueGate,
    ProtocolEvent,
)
from pipelines.session import SessionError
from pipelines.study.cues import Cue, CueError, GateConfig, GateDecision, GateState, gate_start, gate_step
from pipelines.study.cues import plan_cue as _plan_cue
from pipelines.study.protocol import (
    ProtocolRun,
    advance,
    allowed_cues,
    ending_cues,
    entry_cues,
    on_event,
    pause,
    record_choice,
    remaining_s,
    resume,
    start,
    tick,
)
from viewer.frame import PersonView, SceneFrame, view_cloud

from ..perception import Perceived, Perception, Presence, ReadPipeline, aim
from ..robot import Robot, RobotEvent, RobotHealth, RobotUnavailableError
from ..sources import SensorFrame, Source
from .config import SAFE_KINDS, SIM_EVENTS_TOPIC, TIMEOUT_CHOICES, TIMINGS_SHOWN, Clock, LiveConfig, participant_id
from .journal import Journal
from .recorder import Recorder


@dataclass(frozen=True)
class CueTiming:
    """One cue as the console shows it: its latencies from the key press (ms) and its outcome."""

    cue_id: str
    cue: str
    source: str
    gated: str
    t_press_ns: int
    queued_ms: float | None = None
    sent_ms: float | None = None
    ack_ms: float | None = None
    start_ms: float | None = None
    end_ms: float | None = None
    outcome: str = "running"


@dataclass(frozen=True)
class LiveStatus:
    """A snapshot of the console's state for the UI (built by the control thread)."""

    t_ns: int = 0
    protocol: str = ""
    condition: str = ""
    stage_id: str | None = None
    stage_title: str = ""
    stage_description: str = ""
    stage_advance: str = ""
    stage_elapsed_s: float = 0.0
    remaining_s: float | None = None
    finished: bool = False
    started: bool = False
    """A participant's session is under way (False: waiting for a wizard to press Start)."""
    paused: bool = False
    participant: str = ""
    allowed: tuple[str, ...] = ()
    choices: tuple[tuple[str, str], ...] = ()
    armed: str = ""
    """The armed cue's gate, in words ("" when none)."""
    armed_cue: str = ""
    gate_timeout: str = ""
    """A gated cue that timed out and waits for the wizard's decision (``TIMEOUT_CHOICES``), in
    words ("" when none)."""
    gate_entry_cues: bool = False
    robot: RobotHealth = field(default_factory=lambda: RobotHealth(True))
    pan_deg: float = 0.0
    tilt_deg: float = 0.0
    speaking: str = ""
    display: str = "off"
    lights: str = "off"
    recording_path: str = ""
    recording_sensors: bool = False
    written: int = 0
    dropped: dict[str, int] = field(default_factory=dict)
    record_error: str = ""
    timings: tuple[CueTiming, ...] = ()
    people: tuple[PersonView, ...] = ()
    log: tuple[tuple[int, str, str], ...] = ()
    """Recent (t_ns, level "info" / "warn" / "error", text), newest first."""
    model: str = ""
    sensor_hz: float = 0.0
    pipeline_hz: float = 0.0
    source: str = ""
    source_finished: bool = False
    sim_events: tuple[str, ...] = ()
    sessions: tuple[str, ...] = ()
    """The session files finished so far (one per participant)."""
    refusals: tuple[tuple[int, str, str], ...] = ()
    """Recent refused actions, newest first: (sequence number, origin, what and why)."""


@dataclass
class _OpenCue:
    cue: Cue
    source: str
    gated: str
    t_press: int
    stage: str | None
    timing: CueTiming
    origin: str = ""
    """Who asked for it (said in its first event's detail)."""
    told: bool = False


@dataclass
class _Armed:
    cue_id: str
    cue: Cue
    cfg: GateConfig
    state: GateState
    source: str
    last: GateDecision | None = None


@dataclass(frozen=True)
class _TimedOut:
    """A gated cue whose gate timed out, until the wizard decides (or the stage moves on)."""

    cue_id: str
    cue: Cue
    cfg: GateConfig
    waited_s: float


class _Rate:
    """Events per second over the last ``window_s``."""

    def __init__(self, window_s: float = 2.0) -> None:
        self._t: deque[float] = deque()
        self._w = window_s

    def tick(self) -> None:
        now = time.monotonic()
        self._t.append(now)
        while self._t and now - self._t[0] > self._w:
            self._t.popleft()

    @property
    def hz(self) -> float:
        if len(self._t) < 2 or time.monotonic() - self._t[-1] > self._w:
            return 0.0
        return (len(self._t) - 1) / max(1e-9, self._t[-1] - self._t[0])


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
        self.cfg = cfg
        self.source = source
        self.robot = robot
        self.clock = clock
        self.layout = source.layout
        self.perception = perception or ReadPipeline(self.layout, cfg.model)
        self._stop = threading.Event()
        self._commands: queue.Queue[tuple[Callable[..., None], tuple[Any, ...]]] = queue.Queue()
        self._perceptions: queue.Queue[Perceived] = queue.Queue(maxsize=8)
        self._threads: list[threading.Thread] = []
        self.recorder = Recorder(source, robot, self._recording_failed, sensors=not cfg.protocol.record_from)
        self.journal = Journal(clock, self.recorder)
        self._present = ""
        self._sim_events: deque[str] = deque(maxlen=12)
        self._timings: list[CueTiming] = []
        self._open: dict[str, _OpenCue] = {}
        self._armed: _Armed | None = None
        self._timed_out: _TimedOut | None = None
        self._presence = Presence()
        self._perceived: Perceived | None = None
        self._gate_entry = cfg.gate_entry_cues
        self._frame_cv = threading.Condition()
        self._frame: SensorFrame | None = None
        self._sensor_rate, self._pipeline_rate = _Rate(), _Rate()
        self._cloud_cache: tuple[int, np.ndarray, np.ndarray, np.ndarray | None] | None = None
        self._status = LiveStatus()
        self._run: ProtocolRun | None = None
        self._started = False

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
            self._begin(t0, "autostart")
        else:
            self.journal.note(t0, "info", f"{self.cfg.protocol.name}: waiting for a wizard to press Start")
        for name, target in (("control", self._control_loop), ("pipeline", self._pipeline_loop)):
            self._threads.append(threading.Thread(target=self._guard(target), name=f"live-{name}", daemon=True))
        self._threads.append(threading.Thread(target=self._guard(self._sensor_loop), name="live-sensor", daemon=True))
        for t in self._threads:
            t.start()

    def stop(self) -> Any:
        """Stop the threads, the robot and the source, and finish the session file; returns the
        writer's stats (None when not recording). Safe to call more than once."""
        if not self._stop.is_set():
            self._stop.set()
            with self._frame_cv:
                self._frame_cv.notify_all()
            for t in self._threads:
                t.join(timeout=10.0)
            try:
                if self._run is not None:
                    self._end_session(self.clock(), "console stopped")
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
                self.journal.note(
                    self.clock(), "error", f"{threading.current_thread().name} stopped: {type(e).__name__}: {e}"
                )
                raise

        return run

    def _begin(self, t0: int, origin: str) -> None:
        """One participant's session: its file opens, and the protocol runs from its first stage."""
        self.recorder.begin(t0, self.cfg)
        run, events = start(self.cfg.protocol, self.cfg.condition, t0, trial=self.cfg.participant)
        events = [
            dataclasses.replace(e, detail=f"{e.detail}; {self.cfg.assignment}")
            if e.kind == "condition" and self.cfg.assignment
            else e
            for e in events
        ]
        self._run = run
        self.journal.record(ProtocolEvent(t0, "note", "protocol started", origin))
        if self._present:
            self.journal.record(ProtocolEvent(t0, "note", "present", self._present))
        self._after_protocol(events)
        who = f"{self.cfg.participant}, " if self.cfg.participant else ""
        self.journal.note(t0, "info", f"{self.cfg.protocol.name} started: {who}condition {self.cfg.condition}")

    def _end_session(self, t: int, why: str) -> None:
        """Finish the participant's session: what is under way is cancelled, and the file closed
        (SessionError if closing it fails: it is in ``status()`` too)."""
        if self._armed is not None:
            self._disarm(t, "session ended")
        for c in list(self._open.values()):
            self._cue_event(t, c, "suppressed", "session ended")
        self._timed_out = None
        self.journal.record(ProtocolEvent(t, "note", "session ended", why))
        self._run = None
        self.recorder.close()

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
        self._submit(self._do_trigger, cue_id, cue, source, gated, gate, t, origin)
        return cue_id

    def stop_robot(self, t_press_ns: int | None = None, origin: str = "") -> str:
        """Stop: cancel everything and return the head to rest (always allowed)."""
        t = self.clock() if t_press_ns is None else t_press_ns
        cue_id = self.journal.new_id()
        self._submit(self._do_stop, cue_id, t, origin)
        return cue_id

    def resolve_timeout(self, choice: str, t_press_ns: int | None = None, origin: str = "") -> None:
        """The wizard's decision on the gated cue that timed out (one of ``TIMEOUT_CHOICES``)."""
        if choice not in TIMEOUT_CHOICES:
            raise ValueError(f"resolve_timeout: {choice!r} is not one of {', '.join(TIMEOUT_CHOICES)}")
        t = self.clock() if t_press_ns is None else t_press_ns
        self._submit(self._do_resolve, choice, t, origin)

    def cancel_armed(self, origin: str = "") -> None:
        self._submit(self._do_cancel_armed, self.clock(), origin)

    def advance_stage(self, origin: str = "") -> None:
        self._submit(self._do_advance, origin)

    def audit(self, what: str, present: str) -> None:
        """Who is at the console (from the console): ``what`` happened (a browser admitted or gone,
        control taken), and ``present`` is who is there now. Recorded as a note when a session is
        open; each session also begins with who is present."""
        self._submit(self._do_audit, self.clock(), what, present)

    def refuse(self, what: str, why: str, origin: str = "") -> None:
        """Say that an action was refused (by the console: a wizard not in control, a bad gate):
        shown to ``origin``, logged, and recorded in the session."""
        self._submit(self.journal.refuse, self.clock(), what, why, origin)

    def start_protocol(self, origin: str = "") -> None:
        """Start the protocol, and the participant's session file (when ``cfg.autostart`` is off)."""
        self._submit(self._do_start_protocol, self.clock(), origin)

    def pause_protocol(self, origin: str = "") -> None:
        """Hold the protocol in its stage: no timer runs, no event moves it on, no cue of its own."""
        self._submit(self._do_pause, self.clock(), origin)

    def resume_protocol(self, origin: str = "") -> None:
        self._submit(self._do_resume, self.clock(), origin)

    def next_participant(self, origin: str = "") -> None:
        """End this participant's session (the protocol ended, or is paused to end it early) and
        make ready for the next one: the next number, its condition; the file opens at Start."""
        self._submit(self._do_next_participant, self.clock(), origin)

    def record_choice(self, name: str, value: str, origin: str = "") -> None:
        self._submit(self._do_choice, name, value, self.clock(), origin)

    def note(self, text: str, origin: str = "") -> None:
        self._submit(self._do_note, self.clock(), text, origin)

    def set_lights(self, colour: str, origin: str = "") -> None:
        self._submit(self._do_lights, colour, origin)

    def set_gate_entry_cues(self, on: bool, origin: str = "") -> None:
        self._submit(self._do_gate_entry, bool(on), origin)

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

    # -- reading ------------------------------------------------------------------------------

    def status(self) -> LiveStatus:
        return self._status

    def wait_frame(self, newer_than: int | None, timeout_s: float) -> None:
        """Block until a sensor frame other than index ``newer_than`` is the newest, or the loop
        stops, or ``timeout_s`` passes."""
        with self._frame_cv:
            self._frame_cv.wait_for(
                lambda: self._stop.is_set() or (self._frame is not None and self._frame.index != newer_than), timeout_s
            )

    def scene_frame(self) -> SceneFrame | None:
        """The live view now: the newest frame's points (downsampled once per frame), the people
        as last perceived, and the robot as it is."""
        f = self._frame
        if f is None or f.depth is None:
            return None
        cached = self._cloud_cache
        if cached is None or cached[0] != f.index:
            pts = view_cloud(f.depth, f.T_base_optical, self.cfg.cloud_stride)
            img = None if f.color is None else np.ascontiguousarray(f.color.rgb[::2, ::2])
            cached = self._cloud_cache = (f.index, pts, img)
        _index, pts, img = cached
        perceived = self._perceived
        pan, tilt = self._pan_tilt()
        disp = self.robot.display
        people = perceived.people if perceived else ()
        return SceneFrame(f.t_ns, f.index, pts, people, pan, tilt, disp.mode, disp.lit, self.robot.lights, img)

    def _pan_tilt(self) -> tuple[float, float]:
        js = self.robot.joint_state()
        if js is None:
            return 0.0, 0.0
        try:
            return js.position_rad("head_pan"), js.position_rad("head_tilt")
        except ValueError:
            return 0.0, 0.0

    # -- sensor thread ------------------------------------------------------------------------

    def _sensor_loop(self) -> None:
        for f in self.source.frames(self._stop):
            self._sensor_rate.tick()
            for m, topic in f.record:
                self.journal.record(m, topic, sensor=True)
            for e in f.sim_events:
                self.journal.record(e, SIM_EVENTS_TOPIC)
                self._sim_events.appendleft(f"{e.kind} {e.value}" + (f" ({e.detail})" if e.detail else ""))
            with self._frame_cv:
                self._frame = f
                self._frame_cv.notify_all()
            if self._stop.is_set():
                break
        if self.source.finished:
            self.journal.note(self.clock(), "info", f"{self.source.label}: end of the recording")

    # -- pipeline thread ----------------------------------------------------------------------

    def _pipeline_loop(self) -> None:
        done = -1
        min_dt = 1.0 / self.cfg.pipeline_hz
        next_t = 0.0
        while not self._stop.is_set():
            self.wait_frame(done, 0.5)
            f = self._frame
            if self._stop.is_set():
                break
            if f is None or f.index == done:
                continue
            wait = next_t - time.monotonic()
            if wait > 0:
                self._stop.wait(wait)
                continue
            next_t = time.monotonic() + min_dt
            done = f.index
            out = self.perception(f)
            if out is None:
                continue
            p, records = out
            self._pipeline_rate.tick()
            for m in records:
                self.journal.record(m, sensor=True)
            self._perceived = p
            try:
                self._perceptions.put_nowait(p)
            except queue.Full:  # the control thread is behind: it will read the newest
                pass

    # -- control thread -------------------------------------------------------------------------

    def _control_loop(self) -> None:
        next_status = 0.0
        while not self._stop.is_set():
            try:
                fn, args = self._commands.get(timeout=0.02)
                fn(*args)
                while True:  # everything queued, in order
                    try:
                        fn, args = self._commands.get_nowait()
                    except queue.Empty:
                        break
                    fn(*args)
            except queue.Empty:
                pass
            now = self.clock()
            self._robot_news()
            while True:
                try:
                    p = self._perceptions.get_nowait()
                except queue.Empty:
                    break
                self._on_perception(p)
            self._gate_tick(now)
            if self._run is not None:
                self._run, events = tick(self._run, now)
                self._after_protocol(events)
            if time.monotonic() >= next_status:
                self._status = self._make_status(self.clock())
                next_status = time.monotonic() + 0.05
        # what was asked before stopping still happens (a last note, a choice)
        while True:
            try:
                fn, args = self._commands.get_nowait()
            except queue.Empty:
                break
            fn(*args)
        self._robot_news()

    # protocol

    def _protocol_events(self, events: list[ProtocolEvent]) -> None:
        for e in events:
            self.journal.record(e)

    def _after_protocol(self, events: list[ProtocolEvent]) -> None:
        self._protocol_events(events)
        assert self._run is not None
        for e in events:
            if e.kind == "stage":
                if e.value == self.cfg.protocol.record_from and not self.recorder.recording_sensors:
                    self.recorder.recording_sensors = True
                    self.journal.note(e.t_ns, "info", f"recording sensors from stage {e.value}")
                title = self._run.stage.title if self._run.stage and self._run.stage_id == e.value else e.value
                self.journal.note(e.t_ns, "info", f"stage {title} ({e.detail})")
            elif e.kind == "choice":
                self.journal.note(e.t_ns, "info", f"choice {e.value}")
        if any(e.kind == "stage" for e in events):
            if self._timed_out is not None:  # the stage it was about is over: nothing left to decide
                self.journal.note(self.clock(), "info", f"{self._timed_out.cue.label}: timed out; its stage has ended")
                self._timed_out = None
            for name in entry_cues(self._run):
                cue = self.cfg.cues.get(name)
                gated = self._gate_entry and cue.kind == "joint_attention"
                self._do_trigger(self.journal.new_id(), name, "script", gated, None, self.clock())

    def _do_advance(self, origin: str = "") -> None:
        t = self.clock()
        run = self._run
        why = (
            "the protocol has not started"
            if run is None
            else "the protocol has already ended"
            if run.finished
            else "the protocol is paused (resume it first)"
            if run.paused
            else ""
        )
        if why:
            self.journal.refuse(t, "next stage", why, origin)
            return
        assert run is not None
        self._run, events = advance(run, t)
        self._after_protocol(_by(events, origin))

    def _do_start_protocol(self, t: int, origin: str) -> None:
        if self._run is not None:
            why = "it has ended: Next participant starts a new session" if self._run.finished else "it is running"
            self.journal.refuse(t, "start", why, origin)
            return
        try:
            self._begin(t, origin)
        except SessionError as e:
            self.recorder.fail(str(e))
            self.journal.note(t, "error", f"start: {e}")

    def _do_pause(self, t: int, origin: str) -> None:
        run = self._run
        if run is None or run.finished or run.paused:
            why = "it has not started" if run is None else "it has ended" if run.finished else "it is paused already"
            self.journal.refuse(t, "pause", why, origin)
            return
        self._run, events = pause(run, t)
        if self._armed is not None:  # an armed cue would fire by itself
            self._disarm(t, "protocol paused")
        self._after_protocol(_by(events, origin))
        self.journal.note(t, "info", "protocol paused: no timer runs, no cue of its own")

    def _do_resume(self, t: int, origin: str) -> None:
        if self._run is None or not self._run.paused:
            self.journal.refuse(t, "resume", "the protocol is not paused", origin)
            return
        self._run, events = resume(self._run, t)
        self._after_protocol(_by(events, origin))
        self.journal.note(t, "info", "protocol resumed")

    def _do_next_participant(self, t: int, origin: str) -> None:
        run = self._run
        if run is not None and not (run.finished or run.paused):
            why = "the protocol is running (pause it to end this session early)"
            self.journal.refuse(t, "next participant", why, origin)
            return
        if run is not None:
            try:
                self._end_session(t, "next participant" + (f"; {origin}" if origin else ""))
            except SessionError as e:
                self.journal.note(t, "error", f"recording: {e}")
        n = self.cfg.participant_no + 1
        condition, assignment = (
            self.cfg.assign(n) if self.cfg.assign is not None else (self.cfg.condition, self.cfg.assignment)
        )
        self.cfg = dataclasses.replace(
            self.cfg, participant=participant_id(n), participant_no=n, condition=condition, assignment=assignment
        )
        self.journal.note(
            t, "info", f"next participant {participant_id(n)}, condition {condition}: press Start when ready"
        )

    def _waits_for(self, cue: str) -> bool:
        """Whether the stage now running waits for ``cue`` to be done (said, or completed)."""
        if self._run is None:
            return False
        s = self._run.stage
        return (
            s is not None and s.advance == "event" and s.event in ("cue_done", "said") and cue in ending_cues(self._run)
        )

    def _do_resolve(self, choice: str, t: int, origin: str = "") -> None:
        pending = self._timed_out
        if pending is None or self._run is None:
            self.journal.refuse(t, f"timed-out cue: {choice}", "no timed-out cue waits for a decision", origin)
            return
        self._timed_out = None
        name = pending.cue.name
        stage = self._run.stage_id or "end"
        by = f"; {origin}" if origin else ""
        self.journal.record(
            ProtocolEvent(t, "note", f"gate timeout: {choice}", f"cue={name} {pending.cue_id}; stage={stage}{by}")
        )
        self.journal.note(t, "info", f"{pending.cue.label} (timed out): {choice}")
        if choice == "retry":
            self._do_trigger(self.journal.new_id(), name, "operator", True, pending.cfg, t, origin)
        elif choice == "fire":
            self._do_trigger(self.journal.new_id(), name, "operator", False, None, t, origin)
        elif self._waits_for(name) and not self._run.paused:  # skip: the stage it held goes on without it
            self._run, events = advance(self._run, t, f"skip ({name} timed out)")
            self._after_protocol(_by(events, origin))

    def _do_choice(self, name: str, value: str, t: int, origin: str = "") -> None:
        if self._run is None:
            self.journal.refuse(t, f"choice {name}={value}", "no session (the protocol has not started)", origin)
            return
        try:
            self._run, events = record_choice(self._run, t, name, value)
        except ValueError as e:
            self.journal.refuse(t, f"choice {name}={value}", str(e), origin)
            return
        self._after_protocol(_by(events, origin))

    def _do_event(self, t: int, event: str) -> None:
        if self._run is None:  # no protocol to tell
            return
        self._run, events = on_event(self._run, t, event)
        self._after_protocol(events)

    def _do_note(self, t: int, text: str, origin: str = "") -> None:
        if not self.recorder.is_open and self.cfg.record_dir is not None:
            self.journal.refuse(
                t, f"note {text!r}", "no session to record it in (the protocol has not started)", origin
            )
            return
        self.journal.record(ProtocolEvent(t, "note", text, origin or "wizard"))

    def _do_lights(self, colour: str, origin: str = "") -> None:
        t = self.clock()
        try:
            self.robot.set_lights(colour)
        except (RobotUnavailableError, ValueError) as e:
            self.journal.note(t, "error", f"lights: {e}")
            return
        self.journal.record(ProtocolEvent(t, "note", f"lights={colour}", origin or "wizard"))

    def _do_gate_entry(self, on: bool, origin: str = "") -> None:
        self._gate_entry = on
        self.journal.record(ProtocolEvent(self.clock(), "note", f"gate_entry_cues={on}", origin or "wizard"))

    def _do_audit(self, t: int, what: str, present: str) -> None:
        self._present = present
        self.journal.record(ProtocolEvent(t, "note", what, f"present: {present}" if present else "present: nobody"))
        self.journal.note(t, "info", what)

    def _do_cancel_armed(self, t: int, origin: str) -> None:
        if self._armed is None:
            self.journal.refuse(t, "cancel armed cue", "no cue is armed", origin)
            return
        self._disarm(t, "cancelled by the operator" + (f"; {origin}" if origin else ""))

    # cues

    def _do_trigger(
        self,
        cue_id: str,
        name: str,
        source: str,
        gated: bool,
        gate: GateConfig | None,
        t_press: int,
        origin: str = "",
    ) -> None:
        run = self._run
        if name not in self.cfg.cues:
            self.journal.refuse(t_press, f"cue {name}", f"not in cue library '{self.cfg.cues.name}'", origin)
            return
        cue = self.cfg.cues.get(name)
        cfg = gate or cue.gate
        gate_kind = ("when_looking" if cfg.condition == "looking" else "in_zone") if gated else "none"
        side = dict(cue.params).get("side", "")
        target = f"{side}_object" if side else ("participant" if cue.kind == "mutual_gaze" else "")
        self.journal.record(CueCommand(t_press, cue_id, name, source, gate_kind, target))  # type: ignore[arg-type]
        stage = run.stage_id if run is not None else None
        timing = CueTiming(cue_id, name, source, gate_kind, t_press)
        oc = _OpenCue(cue, source, gate_kind, t_press, stage, timing, origin)
        self._open[cue_id] = oc
        refused = ""
        if source == "operator" and cue.kind not in SAFE_KINDS:
            if run is None:
                refused = "the protocol has not started"
            elif name not in allowed_cues(run):
                refused = f"not allowed in stage {stage or 'end'}"
        if gated and run is not None and run.paused:
            refused = "the protocol is paused (a gated cue would fire by itself)"
        if refused:
            self._cue_event(self.clock(), oc, "suppressed", refused)  # (its record)
            self.journal.refuse(self.clock(), cue.label, refused, origin, record=False)
            return
        if gated:
            if self._armed is not None:
                self._disarm(self.clock(), f"replaced by {name}")
            t = self.clock()
            self._armed = _Armed(cue_id, cue, cfg, gate_start(t), source)
            self._cue_event(t, oc, "queued", f"gate: {_gate_words(cfg)}")
            self.journal.record(
                CueGate(
                    t, cue_id, name, "armed", cfg.condition, cfg.p_threshold, cfg.hold_ms, cfg.timeout_s, cfg.fallback
                )
            )
            return
        self._perform(oc)

    def _do_stop(self, cue_id: str, t_press: int, origin: str = "") -> None:
        if self._armed is not None:
            self._disarm(self.clock(), "stopped")
        stop_cue = next((c for c in self.cfg.cues.cues if c.kind == "stop"), None)
        name = stop_cue.name if stop_cue else "stop"
        self.journal.record(CueCommand(t_press, cue_id, name, "operator"))
        cue = stop_cue or Cue("stop", "STOP", "0", "stop")
        stage = self._run.stage_id if self._run is not None else None
        timing = CueTiming(cue_id, name, "operator", "none", t_press)
        oc = _OpenCue(cue, "operator", "none", t_press, stage, timing, origin)
        self._open[cue_id] = oc
        self._perform(oc)

    def _perform(self, oc: _OpenCue, decision: GateDecision | None = None) -> None:
        """Plan the cue on what is seen now and send it to the robot."""
        t = self.clock()
        health = self.robot.health()
        if not health.connected:
            self._cue_event(t, oc, "failed", f"robot disconnected: {health.detail}")
            return
        participant = self._participant()
        who = None if participant is None else aim(self.robot.head_position_m, participant)
        objects = {k.split("_")[0]: aim(self.robot.head_position_m, v) for k, v in self.layout.objects.items()}
        try:
            plan = _plan_cue(oc.cue, who, objects, self.robot.rest_pan_tilt_rad)
        except CueError as e:
            self._cue_event(t, oc, "failed", str(e).split(": ", 1)[-1])
            return
        try:
            if oc.cue.kind == "stop":
                self.robot.stop(oc.timing.cue_id)
            else:
                self.robot.perform(oc.timing.cue_id, plan)
        except RobotUnavailableError as e:
            self._cue_event(self.clock(), oc, "failed", str(e))
            return
        detail = "" if decision is None else _decision_words(decision)
        looking = None if decision is None else decision.looking
        self._cue_event(self.clock(), oc, "sent", detail, looking)

    def _participant(self) -> tuple[float, float, float] | None:
        p = self._perceived
        if p is None or p.participant is None or self.clock() - p.t_ns > 2e9:
            return None
        q = p.participant
        return q.head_m or (q.x_m, q.y_m, 1.55)

    def _cue_event(self, t: int, oc: _OpenCue, phase: str, detail: str = "", looking: bool | None = None) -> None:
        cue_id = oc.timing.cue_id
        said = detail
        if oc.origin and not oc.told:  # the cue's first event says who asked for it
            said, oc.told = (f"{detail}; {oc.origin}" if detail else oc.origin), True
        self.journal.record(CueEvent(t, cue_id, oc.cue.name, phase, max(0, t - oc.t_press), looking, said))  # type: ignore[arg-type]
        ms = max(0, t - oc.t_press) / 1e6
        tm = oc.timing
        if phase == "queued":
            tm = dataclasses.replace(tm, queued_ms=ms)
        elif phase == "sent":
            tm = dataclasses.replace(tm, sent_ms=ms)
        elif phase == "acknowledged":
            tm = dataclasses.replace(tm, ack_ms=ms)
        elif phase == "started":
            tm = dataclasses.replace(tm, start_ms=ms)
        elif phase == "completed":
            tm = dataclasses.replace(tm, end_ms=ms, outcome="completed")
        else:
            tm = dataclasses.replace(tm, outcome=f"{phase}: {detail}" if detail else phase)
        oc.timing = tm
        # newest first; a deque(maxlen) built from a full list would drop the newest, not the oldest
        self._timings = [tm, *(x for x in self._timings if x.cue_id != cue_id)][:TIMINGS_SHOWN]
        if phase in ("completed", "suppressed", "failed"):
            self._open.pop(cue_id, None)
            if phase != "completed":
                self.journal.note(t, "warn", f"{oc.cue.label}: {phase}" + (f" ({detail})" if detail else ""))

    def _robot_news(self) -> None:
        events, states = self.robot.poll()
        for s in states:
            self.journal.record(s, sensor=True)
        for ev in events:
            self._on_robot_event(ev)

    def _on_robot_event(self, ev: RobotEvent) -> None:
        oc = self._open.get(ev.cue_id)
        if oc is None:
            return
        phase = {
            "acknowledged": "acknowledged",
            "started": "started",
            "completed": "completed",
            "refused": "suppressed",
            "failed": "failed",
        }[ev.kind]
        self._cue_event(ev.t_ns, oc, phase, ev.detail)
        if self._run is None:
            return
        # Only the stage's own cue, issued in the stage now running, may end it: a late "done" of an
        # earlier stage's cue must not skip the stage that followed, nor a Neutral or a Stop stand in
        # for a JA cue that was never made.
        own = oc.cue.name in ending_cues(self._run)
        if ev.kind == "completed" and own and oc.stage == self._run.stage_id and oc.stage is not None:
            self._do_event(ev.t_ns, "said" if oc.cue.kind == "say" else "cue_done")

    # perception and the gate

    def _on_perception(self, p: Perceived) -> None:
        q = p.participant
        for event in self._presence.update(p.t_ns, bool(p.people), q is not None and q.zone is not None):
            self._do_event(p.t_ns, event)
        if self._armed is not None:
            self._gate_sample(p.t_ns, q)

    def _gate_tick(self, now: int) -> None:
        """No perception for a while (sensor stalled): the gate still times out."""
        a = self._armed
        if a is None:
            return
        last = a.state.last_ns if a.state.last_ns is not None else a.state.started_ns
        if now - last > 0.5e9:
            self._gate_sample(now, None)

    def _gate_sample(self, t: int, q: PersonView | None) -> None:
        a = self._armed
        assert a is not None
        if t < (a.state.last_ns if a.state.last_ns is not None else a.state.started_ns):
            return  # a frame from before the cue was armed
        # a head the camera does not see whole is unknown: no Looking sample, the gate waits on
        p_look = None if q is None or q.head_status else q.p_looking
        a.state, d = gate_step(a.cfg, a.state, t, p_look, q is not None and q.zone is not None)
        a.last = d
        if d.status == "waiting":
            return
        self._armed = None
        oc = self._open.get(a.cue_id)
        issue = d.cue_to_issue(a.cue.name)
        yaw = sigma = None
        if q is not None and q.facing_rad is not None and q.head_m is not None:
            # θ as the estimator reports it: the facing direction relative to the line to the robot
            to_robot = math.atan2(
                self.robot.head_position_m[1] - q.head_m[1], self.robot.head_position_m[0] - q.head_m[0]
            )
            yaw = float(math.remainder(q.facing_rad - to_robot, math.tau))
            sigma = q.sigma_rad
        self.journal.record(
            CueGate(
                t,
                a.cue_id,
                a.cue.name,
                d.status,
                a.cfg.condition,
                a.cfg.p_threshold,
                a.cfg.hold_ms,
                a.cfg.timeout_s,
                a.cfg.fallback,
                d.waited_s,
                d.held_ms,
                q.person_id if q else 0,
                d.p_looking,
                d.looking,
                d.in_zone,
                yaw,
                sigma,
                issue or "",
            )
        )
        if oc is None:
            return
        if issue == a.cue.name:
            self._perform(oc, d)
            return
        why = f"gate timed out after {d.waited_s:.1f} s"
        if q is not None and q.head_status:
            why += f" (Looking unknown: {q.head_status})"
        self._cue_event(t, oc, "suppressed", f"{why}; fallback {issue}" if issue else why, d.looking)
        if issue:
            self._do_trigger(self.journal.new_id(), issue, "gate", False, None, t)
        # the cue was not made: the wizard decides what now (a stage waiting for it would wait forever)
        self._timed_out = _TimedOut(a.cue_id, a.cue, a.cfg, d.waited_s)
        self.journal.note(t, "warn", f"{a.cue.label}: gate timed out: retry, fire now or skip?")

    def _disarm(self, t: int, why: str) -> None:
        a = self._armed
        if a is None:
            return
        self._armed = None
        d = a.last
        self.journal.record(
            CueGate(
                t,
                a.cue_id,
                a.cue.name,
                "cancelled",
                a.cfg.condition,
                a.cfg.p_threshold,
                a.cfg.hold_ms,
                a.cfg.timeout_s,
                a.cfg.fallback,
                (t - a.state.started_ns) / 1e9,
                d.held_ms if d else 0.0,
                0,
                d.p_looking if d else None,
                d.looking if d else None,
                d.in_zone if d else False,
            )
        )
        oc = self._open.get(a.cue_id)
        if oc is not None:
            self._cue_event(t, oc, "suppressed", why)

    # status

    def _make_status(self, t: int) -> LiveStatus:
        run = self._run  # None: waiting for Start
        s = run.stage if run is not None else None
        a = self._armed
        armed = ""
        if a is not None:
            d = a.last
            held = d.held_ms if d else 0.0
            waited = (t - a.state.started_ns) / 1e9
            seen = "nobody seen" if d is None or d.p_looking is None else f"P(Looking) {d.p_looking:.2f}"
            q = self._perceived.participant if self._perceived is not None else None
            if d is not None and d.p_looking is None and q is not None and q.head_status:
                seen = f"Looking unknown: {q.head_status}"
            if a.cfg.condition == "in_zone":
                seen = "in the zone" if d and d.in_zone else "not in the zone"
            armed = (
                f"{a.cue.label}: waiting for {_gate_words(a.cfg)} — held {held:.0f}/{a.cfg.hold_ms:.0f} ms, "
                f"{waited:.1f}/{a.cfg.timeout_s:g} s; {seen}"
            )
        timed_out = ""
        if self._timed_out is not None:
            c = self._timed_out
            held = "; the stage waits for it" if self._waits_for(c.cue.name) else ""
            timed_out = f"{c.cue.label}: the gate timed out after {c.waited_s:.1f} s, the cue was not made{held}"
        pan, tilt = self._pan_tilt()
        written, err, dropped = self.recorder.counts()
        recording = self.recorder.is_open
        perceived = self._perceived
        stale = perceived is None or t - perceived.t_ns > 2e9
        held_at = t if run is None or run.paused_since_ns is None else run.paused_since_ns
        return LiveStatus(
            t_ns=t,
            protocol=self.cfg.protocol.name,
            condition=self.cfg.condition,
            stage_id=run.stage_id if run is not None else None,
            stage_title=s.title if s else ("(end)" if run is not None else "(not started)"),
            stage_description=s.description if s else "",
            stage_advance=(f"{s.advance} {s.event or s.choice}".strip() if s else ""),
            stage_elapsed_s=(held_at - run.stage_started_ns) / 1e9 if run is not None else 0.0,
            remaining_s=remaining_s(run, t) if run is not None else None,
            finished=run is not None and run.finished,
            started=run is not None,
            paused=run is not None and run.paused,
            participant=self.cfg.participant,
            allowed=allowed_cues(run) if run is not None else (),
            choices=run.choices if run is not None else (),
            armed=armed,
            armed_cue=a.cue.name if a else "",
            gate_timeout=timed_out,
            gate_entry_cues=self._gate_entry,
            robot=self.robot.health(),
            pan_deg=math.degrees(pan),
            tilt_deg=math.degrees(tilt),
            speaking=self.robot.speaking,
            display=self.robot.display.mode,
            lights=self.robot.lights,
            recording_path=str(self.session_path) if recording else "",
            recording_sensors=self.recorder.recording_sensors and recording,
            written=written,
            dropped=dropped,
            record_error=err,
            timings=tuple(self._timings),
            people=() if stale or perceived is None else perceived.people,
            log=tuple(self.journal.log),
            model=self.perception.status,
            sensor_hz=self._sensor_rate.hz,
            pipeline_hz=self._pipeline_rate.hz,
            source=self.source.label,
            source_finished=self.source.finished,
            sim_events=tuple(self._sim_events),
            sessions=tuple(str(p) for p, _stats, _cues in self.sessions),
            refusals=tuple(self.journal.refusals),
        )


def _by(events: list[ProtocolEvent], origin: str) -> list[ProtocolEvent]:
    """The events a wizard's command caused, with who gave it in their detail."""
    return (
        [dataclasses.replace(e, detail=f"{e.detail}; {origin}" if e.detail else origin) for e in events]
        if origin
        else events
    )


def _gate_words(cfg: GateConfig) -> str:
    cond = f"P(Looking) ≥ {cfg.p_threshold:g}" if cfg.condition == "looking" else "interaction zone"
    return f"{cond} for {cfg.hold_ms:g} ms (timeout {cfg.timeout_s:g} s, then {cfg.fallback})"


def _decision_words(d: GateDecision) -> str:
    p = "none" if d.p_looking is None else f"{d.p_looking:.3f}"
    return f"gate={d.status} waited_s={d.waited_s:.3f} held_ms={d.held_ms:.0f} p_looking={p} in_zone={d.in_zone}"
