"""The robot behind the console: one small interface, and the simulated robot that implements it.

The console talks to every robot the same way: ``perform(cue_id, plan)`` with a ``CuePlan`` from
``pipelines.study.cues.plan_cue`` (head goals, words, or a passenger-information display mode),
``stop()``, ``set_lights(colour)``, ``health()``, and ``poll()`` for what happened since: the
robot's acknowledgements, motion/speech starts and ends (``RobotEvent``) and its joint states.
Commands are asynchronous, as on a real robot: ``perform`` returns once the command is sent and
the robot reports acceptance, start and end later. A robot that cannot be reached raises
``RobotUnavailableError`` with the reason, so the console refuses the cue and says why.

``SimulatedRobot`` is a RobotAssist-like 2-DOF head (pan -110..64°, tilt -45..80°, thesis
§4.3.3) at up to ~150°/s (§2.2.2). With a ``Simulation`` it drives that simulation's robot, whose
camera it carries, and the simulated participants see its cues; on its own it runs its head at
30 Hz. It speaks through espeak-ng when that is installed (and not muted), and otherwise only
"shows" the words for about as long as saying them would take.

Another robot (e.g. one over rosbridge) implements the same methods: publish the goals and the
words on its topics in ``perform``, report acceptance, start and end from its feedback and joint
states in ``poll``, and its link in ``health``.
"""

from __future__ import annotations

import math
import shutil
import struct
import subprocess
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, TypeVar

from pipelines.messages import RobotState
from pipelines.robot_model import HEAD_POSITION_M, JOINTS, MAX_HEAD_SPEED_RAD_S, REST_PAN_TILT_RAD, clamp_pan_tilt
from pipelines.sim.robot import Move, SimRobot
from pipelines.study.cues import CuePlan, HeadGoal

if TYPE_CHECKING:
    from pipelines.sim.run import Simulation

T = TypeVar("T")
Clock = Callable[[], int]
LIGHTS = ("off", "white", "green", "red", "blue")
_MOVED_RAD = math.radians(0.2)  # a joint change larger than this is motion, not noise


class RobotUnavailableError(Exception):
    """The robot cannot take commands now (disconnected); ``str(e)`` says why."""


@dataclass(frozen=True)
class RobotHealth:
    connected: bool
    detail: str = ""
    """Why not connected (or a note on the link when connected)."""


@dataclass(frozen=True)
class RobotEvent:
    """What the robot reports about a command: accepted, refused, begun, finished (or failed)."""

    t_ns: int
    cue_id: str
    kind: Literal["acknowledged", "refused", "started", "completed", "failed"]
    detail: str = ""


@dataclass(frozen=True)
class DisplayState:
    """The passenger-information arrows (thesis §7.2.1): mode and whether they are lit now."""

    mode: str = "off"
    direction: str = "left"
    lit: bool = False


def clamp_goal(g: HeadGoal) -> HeadGoal:
    """A goal within the head's joint limits and speed (plans are clamped already; the robot
    clamps again whatever reaches it, so no caller can drive the head past its limits)."""
    return HeadGoal(
        *clamp_pan_tilt(g.pan_rad, g.tilt_rad),
        float(min(max(g.speed_rad_s, 1e-3), MAX_HEAD_SPEED_RAD_S)),
        float(max(g.hold_s, 0.0)),
    )


class Robot(ABC):
    """What the console needs of a robot (see the module docstring)."""

    name: str = "robot"
    joint_names: tuple[str, ...] = JOINTS
    head_position_m: tuple[float, float, float] = HEAD_POSITION_M
    """The head's pivot in the base frame, for aiming it at people and objects."""
    rest_pan_tilt_rad: tuple[float, float] = REST_PAN_TILT_RAD

    @abstractmethod
    def health(self) -> RobotHealth: ...

    @abstractmethod
    def perform(self, cue_id: str, plan: CuePlan) -> None:
        """Send a cue; RobotUnavailableError if it cannot be sent. The outcome comes through ``poll``."""

    @abstractmethod
    def stop(self, cue_id: str = "stop") -> None:
        """Cancel all motion and speech and return the head to rest (RobotUnavailableError if unreachable)."""

    @abstractmethod
    def set_lights(self, colour: str) -> None: ...

    @abstractmethod
    def poll(self) -> tuple[list[RobotEvent], list[RobotState]]:
        """Events and joint states since the last call (oldest first)."""

    @abstractmethod
    def joint_state(self) -> RobotState | None:
        """The latest joint state, if any."""

    @property
    def speaking(self) -> str:
        """What the robot is saying now ("" when silent)."""
        return ""

    @property
    def display(self) -> DisplayState:
        return DisplayState()

    @property
    def lights(self) -> str:
        return "off"

    def close(self) -> None:  # noqa: B027 - robots without resources need no cleanup
        """Stop talking to the robot."""


# --------------------------------------------------------------------------------------------
# Speech


class Speech:
    """Say one line at a time, for as long as saying it takes.

    With espeak-ng installed (and not ``mute``), the line is synthesised to a WAV in the background.
    The WAV's length is how long the line lasts, and it is played through ``aplay``/``paplay``
    when there is one. Without espeak-ng, the line is only shown, for ``seconds_for(text)``. The
    robot "has said" the line when that time is up, sound or not, so protocols that wait for
    "said" move on either way.
    """

    WORDS_PER_S = 2.6  # about 155 words a minute, near espeak-ng's default rate

    def __init__(self, mute: bool = False, clock: Callable[[], float] = time.monotonic) -> None:
        self.engine = None if mute else shutil.which("espeak-ng")
        self.player = None if mute else (shutil.which("aplay") or shutil.which("paplay"))
        self._clock = clock
        self._lock = threading.Lock()
        self._serial = 0
        self._play: subprocess.Popen[bytes] | None = None
        self._until: float | None = None
        self.text = ""

    @classmethod
    def seconds_for(cls, text: str) -> float:
        return max(0.8, len(text.split()) / cls.WORDS_PER_S + 0.3)

    def say(self, text: str) -> None:
        self.cancel()
        with self._lock:
            self._serial += 1
            serial, t0 = self._serial, self._clock()
            self.text, self._until = text, t0 + self.seconds_for(text)
        if self.engine is not None:
            threading.Thread(target=self._speak, args=(serial, t0, text), name="speech", daemon=True).start()

    def _speak(self, serial: int, t0: float, text: str) -> None:
        try:
            wav = subprocess.run([self.engine or "", "--stdout", text], capture_output=True, timeout=20).stdout
        except (OSError, subprocess.TimeoutExpired):
            return  # keep the estimate
        seconds = wav_seconds(wav)
        with self._lock:
            if serial != self._serial or seconds is None:
                return
            self._until = t0 + seconds
            if self.player is not None:
                try:
                    self._play = subprocess.Popen(
                        [self.player, "-q"] if self.player.endswith("aplay") else [self.player],
                        stdin=subprocess.PIPE,
                        stdout=subprocess.DEVNULL,
                        stderr=subprocess.DEVNULL,
                    )
                    assert self._play.stdin is not None
                    self._play.stdin.write(wav)
                    self._play.stdin.close()
                except OSError:  # no sound device: the line still lasts as long
                    self._play = None

    @property
    def active(self) -> bool:
        with self._lock:
            return self._until is not None and self._clock() < self._until

    def cancel(self) -> None:
        with self._lock:
            self._serial += 1
            if self._play is not None and self._play.poll() is None:
                self._play.terminate()
            self._play, self._until, self.text = None, None, ""


def wav_seconds(wav: bytes) -> float | None:
    """Length of a PCM WAV (espeak-ng streams it with a placeholder size, so count the bytes)."""
    if len(wav) < 44 or wav[:4] != b"RIFF" or wav[8:12] != b"WAVE":
        return None
    channels, rate = struct.unpack_from("<HI", wav, 22)
    bits = struct.unpack_from("<H", wav, 34)[0]
    i = wav.find(b"data", 12)
    if i < 0 or not rate or not channels or not bits:
        return None
    return (len(wav) - i - 8) / (rate * channels * bits / 8)


# --------------------------------------------------------------------------------------------
# The simulated robot


@dataclass
class _HeadCue:
    cue_id: str
    name: str
    start: tuple[float, float]
    started: bool = False


@dataclass
class _TimedCue:
    cue_id: str
    kind: str
    plan: CuePlan
    t0: float


class SimulatedRobot(Robot):
    """The simulated RobotAssist head (see the module docstring).

    Commands are queued and reach the head at its next control cycle: the simulation's frame
    (``cycle``, called by the live loop around ``Simulation.step``) or, without a simulation,
    the robot's own 30 Hz thread. Acknowledgement, motion start and motion end are observed there.
    """

    name = "sim"

    def __init__(
        self,
        sim: Simulation | None = None,
        *,
        rate_hz: float = 30.0,
        mute: bool = False,
        clock: Clock = time.time_ns,
    ) -> None:
        self._sim = sim
        self._head: SimRobot = sim.scenario.robot if sim is not None else SimRobot()
        self._clock = clock
        self._io = threading.Lock()  # commands in, events out: never held while the head steps
        self._pending: list[tuple[str, CuePlan | None]] = []  # (cue id, plan); None: stop
        self._events: list[RobotEvent] = []
        self._states: list[RobotState] = []
        self._head_cue: _HeadCue | None = None
        self._timed: list[_TimedCue] = []  # speech and display cues running
        self._speech = Speech(mute)
        self._display = DisplayState()
        self._display_plan: tuple[CuePlan, float] | None = None
        self._lights = "off"
        self._connected = True
        self._link_detail = ""
        self._reconnect_at: float | None = None
        self._last: RobotState | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._rate_hz = rate_hz
        self._observe(clock())
        if sim is not None:  # observe the head as soon as it has moved, not after the frame is rendered
            sim.after_robot = lambda: self._observe(self._clock())
        else:
            self._thread = threading.Thread(target=self._run, name="sim-robot", daemon=True)
            self._thread.start()

    # -- the interface ------------------------------------------------------------------------

    def health(self) -> RobotHealth:
        with self._io:
            self._maybe_reconnect()
            return RobotHealth(self._connected, self._link_detail)

    def perform(self, cue_id: str, plan: CuePlan) -> None:
        with self._io:
            self._check_link()
            self._pending.append((cue_id, plan))

    def stop(self, cue_id: str = "stop") -> None:
        with self._io:
            self._check_link()
            self._pending.append((cue_id, None))

    def set_lights(self, colour: str) -> None:
        if colour not in LIGHTS:
            raise ValueError(f"lights: {colour!r} is not one of {', '.join(LIGHTS)}")
        with self._io:
            self._check_link()
            self._lights = colour

    def poll(self) -> tuple[list[RobotEvent], list[RobotState]]:
        with self._io:
            events, states = self._events, self._states
            self._events, self._states = [], []
        return events, states

    def joint_state(self) -> RobotState | None:
        return self._last

    @property
    def speaking(self) -> str:
        return self._speech.text if self._speech.active else ""

    @property
    def display(self) -> DisplayState:
        return self._display

    @property
    def lights(self) -> str:
        return self._lights

    @property
    def pan_tilt_rad(self) -> tuple[float, float]:
        return self._head.pan_rad, self._head.tilt_rad

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._speech.cancel()

    # -- simulating a link failure (tests, drills) --------------------------------------------

    def disconnect(self, reason: str = "link lost", reconnect_after_s: float | None = None) -> None:
        """Drop the link: commands are refused with ``reason``; with ``reconnect_after_s`` it comes
        back by itself, as a real robot's link does when the console reconnects."""
        with self._io:
            self._connected, self._link_detail = False, reason
            self._reconnect_at = None if reconnect_after_s is None else time.monotonic() + reconnect_after_s

    def reconnect(self) -> None:
        with self._io:
            self._connected, self._link_detail, self._reconnect_at = True, "", None

    # -- the control cycle --------------------------------------------------------------------

    def cycle(self, advance: Callable[[], T]) -> T:
        """One control cycle around ``advance`` (which steps the simulation, and so the head):
        queued commands reach the head first; the simulation reports back once the head has
        moved (``Simulation.after_robot``), and that is when motion is observed."""
        self._apply(self._clock())
        return advance()

    def _run(self) -> None:
        period = 1.0 / self._rate_hz
        t0 = last = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            # the head moves by the time that really passed (a late cycle neither slows it down nor,
            # by catching up in a burst, makes it faster than its speed limit)
            self._apply(self._clock())
            self._head.step(now - t0, min(now - last, 0.25))
            self._observe(self._clock())
            last = now
            self._stop.wait(max(0.0, period - (time.monotonic() - now)))

    def _check_link(self) -> None:
        self._maybe_reconnect()
        if not self._connected:
            raise RobotUnavailableError(f"robot disconnected: {self._link_detail}")

    def _maybe_reconnect(self) -> None:
        if not self._connected and self._reconnect_at is not None and time.monotonic() >= self._reconnect_at:
            self._connected, self._link_detail, self._reconnect_at = True, "reconnected", None

    def _event(self, t_ns: int, cue_id: str, kind: str, detail: str = "") -> None:
        with self._io:
            self._events.append(RobotEvent(t_ns, cue_id, kind, detail))  # type: ignore[arg-type]

    def _apply(self, t_ns: int) -> None:
        with self._io:
            pending, self._pending = self._pending, []
        for cue_id, plan in pending:
            if plan is None or plan.cancel_queue:
                self._cancel_all(t_ns, f"stopped by {cue_id}")
                goals = plan.goals if plan is not None else (HeadGoal(*self.rest_pan_tilt_rad, MAX_HEAD_SPEED_RAD_S),)
                self._start_head(t_ns, cue_id, plan.cue if plan else "stop", goals, cancel=True, social=False)
            elif plan.goals:
                if self._head_cue is not None or self._head.cue is not None:
                    busy = self._head_cue.name if self._head_cue else self._head.cue
                    self._event(t_ns, cue_id, "refused", f"head busy with {busy}")
                    continue
                self._start_head(t_ns, cue_id, plan.cue, plan.goals, social=plan.kind == "joint_attention")
            elif plan.text:
                if self._speech.active:
                    self._event(t_ns, cue_id, "refused", "already speaking")
                    continue
                self._event(t_ns, cue_id, "acknowledged")
                self._speech.say(plan.text)
                self._event(t_ns, cue_id, "started", "espeak-ng" if self._speech.engine else "words shown")
                self._timed.append(_TimedCue(cue_id, "say", plan, time.monotonic()))
            elif plan.display_mode:
                self._event(t_ns, cue_id, "acknowledged")
                self._timed = [c for c in self._timed if c.kind != "display"]  # a new mode replaces a flash
                self._display_plan = (plan, time.monotonic())
                self._event(t_ns, cue_id, "started", plan.display_mode)
                self._timed.append(_TimedCue(cue_id, "display", plan, time.monotonic()))
            else:
                self._event(t_ns, cue_id, "failed", f"nothing to do for a {plan.kind} cue")

    def _start_head(
        self, t_ns: int, cue_id: str, name: str, goals: Sequence[HeadGoal], *, cancel: bool = False, social: bool
    ) -> None:
        moves = [Move(g.pan_rad, g.tilt_rad, g.hold_s, g.speed_rad_s) for g in map(clamp_goal, goals)]
        if self._sim is not None:
            ok = self._sim.perform(name, moves, cancel=cancel, social=social)
        else:
            ok = self._head.perform(name, moves, 0.0, cancel)
        if not ok:  # another cue on the head (e.g. the scenario's own)
            self._event(t_ns, cue_id, "refused", f"head busy with {self._head.cue}")
            return
        self._event(t_ns, cue_id, "acknowledged")
        self._head_cue = _HeadCue(cue_id, name, (self._head.pan_rad, self._head.tilt_rad))

    def _cancel_all(self, t_ns: int, why: str) -> None:
        if self._head_cue is not None:
            self._event(t_ns, self._head_cue.cue_id, "failed", why)
            self._head_cue = None
        for c in self._timed:
            self._event(t_ns, c.cue_id, "failed", why)
        self._timed = []
        self._speech.cancel()

    def _observe(self, t_ns: int) -> None:
        with self._io:
            self._maybe_reconnect()
        pan, tilt = self._head.pan_rad, self._head.tilt_rad
        hc = self._head_cue
        if hc is not None:
            if not hc.started and max(abs(pan - hc.start[0]), abs(tilt - hc.start[1])) > _MOVED_RAD:
                hc.started = True
                self._event(t_ns, hc.cue_id, "started")
            if self._head.cue is None:  # all its moves done
                if not hc.started:
                    self._event(t_ns, hc.cue_id, "started", "no motion needed")
                self._event(t_ns, hc.cue_id, "completed")
                self._head_cue = None
        now = time.monotonic()
        still = []
        for c in self._timed:
            done = not self._speech.active if c.kind == "say" else now - c.t0 >= c.plan.duration_s
            if done:
                self._event(t_ns, c.cue_id, "completed")
            else:
                still.append(c)
        self._timed = still
        if self._display_plan is not None:
            plan, t0 = self._display_plan
            self._display = DisplayState(plan.display_mode, plan.direction, plan.arrows_lit(now - t0))
        state = RobotState(t_ns, JOINTS, (pan, tilt))
        self._last = state
        with self._io:
            self._states.append(state)
            if len(self._states) > 1000:  # nobody polls: keep the newest only
                del self._states[:-1000]
