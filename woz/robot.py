"""The robot behind the console: one small interface, and the simulated robot that implements it.

The console talks to every robot the same way: ``perform(cue_id, plan)`` with a ``CuePlan`` from
``pipelines.study.cues.plan_cue`` (head goals, words, or a passenger-information display mode),
``stop()``, ``set_lights(colour)``, ``health()``, and ``poll()`` for what happened since: the
robot's acknowledgements, motion/speech starts and ends (``RobotEvent``) and its joint states.
Commands are asynchronous, as on a real robot: ``perform`` returns once the command is sent and
the robot reports acceptance, start and end later. A robot that cannot be reached raises
``RobotUnavailableError`` with the reason, so the console refuses the cue and says why.

``SimulatedRobot`` is a RobotAssist-like 2-DOF head (pan -110..64°, tilt -45..80°, thesis
§4.3.3) at up to ~150°/s (§2.2.2). Its head moves in real time on a thread of its own (joint
states at 50 Hz), from the moment a command reaches it; with a ``Simulation`` it drives that
simulation's robot, whose camera it carries (each frame renders the head as it is then), and the
simulated participants see its cues. It speaks through espeak-ng when that is installed (and not
muted), and otherwise only "shows" the words for about as long as saying them would take.

Another robot (e.g. one over rosbridge) implements the same methods: publish the goals and the
words on its topics in ``perform``, hand its joint states to a ``woz.cue_lifecycle.CueLifecycle``
(which turns them into acceptance, start and end, the same for every robot) in ``poll``, and
report its link in ``health``, and call ``_state_changed`` when a new joint state is in (the
console draws the head as soon as it moves: ``on_state``).
"""

from __future__ import annotations

import shutil
import struct
import subprocess
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from pipelines.messages import RobotState
from pipelines.robot_model import HEAD_POSITION_M, JOINTS, MAX_HEAD_SPEED_RAD_S, REST_PAN_TILT_RAD, clamp_pan_tilt
from pipelines.sim.robot import Move, SimRobot
from pipelines.study.cues import CuePlan, HeadGoal

from .cue_lifecycle import CueLifecycle, DisplayState, RobotEvent

if TYPE_CHECKING:
    from pipelines.sim.run import Simulation

Clock = Callable[[], int]
__all__ = [
    "LIGHTS",
    "REST_PAN_TILT_RAD",
    "DisplayState",
    "Robot",
    "RobotEvent",
    "RobotHealth",
    "RobotUnavailableError",
    "SimulatedRobot",
    "Speech",
    "clamp_goal",
    "wav_seconds",
]

LIGHTS = ("off", "white", "green", "red", "blue")
FIRST_STEP_S = 0.003
"""The simulated head's first step after it takes up a command: by then a full-speed head has moved
past ``woz.cue_lifecycle.MOVED_RAD`` (0.2°), so the motion's start is seen then."""


class RobotUnavailableError(Exception):
    """The robot cannot take commands now (disconnected); ``str(e)`` says why."""


@dataclass(frozen=True)
class RobotHealth:
    connected: bool
    detail: str = ""
    """Why not connected (or a note on the link when connected)."""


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

    def on_state(self, fn: Callable[[], None]) -> None:
        """Call ``fn`` whenever the robot's state shown in the view changes (its head's pose, the
        display), on the robot's thread: ``fn`` must only wake someone."""
        self.__dict__.setdefault("_state_listeners", []).append(fn)

    def _state_changed(self) -> None:
        for fn in self.__dict__.get("_state_listeners", ()):
            fn()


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


class SimulatedRobot(Robot):
    """The simulated RobotAssist head (see the module docstring).

    Commands are queued and wake the head's thread, which takes them up at once and steps the
    head every ``1 / rate_hz`` s by the time that passed; acknowledgement, motion start and motion
    end are observed there. A simulation's frames read the head's pose (``Simulation.drive_robot``)
    and tell its participants of the social cues taken up since the last frame.
    """

    name = "sim"

    def __init__(
        self,
        sim: Simulation | None = None,
        *,
        rate_hz: float = 50.0,
        mute: bool = False,
        clock: Clock = time.time_ns,
    ) -> None:
        self._sim = sim
        self._head: SimRobot = sim.scenario.robot if sim is not None else SimRobot()
        self._clock = clock
        self._io = threading.Lock()  # commands in, events out: never held while the head steps
        self._head_lock = threading.Lock()  # the head's pose and moves: stepped here, read by the simulation
        self._wake = threading.Event()  # a command came: take it up now, not at the next step
        self._heard: list[str] = []  # social cues taken up, for the simulation's participants (under _io)
        self._shown: tuple[float, float, str, bool] | None = None  # the state last reported to on_state
        self._pending: list[tuple[str, CuePlan | None]] = []  # (cue id, plan); None: stop
        self._life = CueLifecycle()  # under _io
        self._speech = Speech(mute)
        self._display = DisplayState()
        self._lights = "off"
        self._connected = True
        self._link_detail = ""
        self._reconnect_at: float | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._rate_hz = rate_hz
        self._observe(clock())
        if sim is not None:
            sim.drive_robot = self._frame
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
        self._wake.set()

    def stop(self, cue_id: str = "stop") -> None:
        with self._io:
            self._check_link()
            self._pending.append((cue_id, None))
        self._wake.set()

    def set_lights(self, colour: str) -> None:
        if colour not in LIGHTS:
            raise ValueError(f"lights: {colour!r} is not one of {', '.join(LIGHTS)}")
        with self._io:
            self._check_link()
            self._lights = colour

    def poll(self) -> tuple[list[RobotEvent], list[RobotState]]:
        with self._io:
            return self._life.take()

    def joint_state(self) -> RobotState | None:
        return self._life.last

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
        self._wake.set()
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

    def _run(self) -> None:
        period = 1.0 / self._rate_hz
        t0 = last = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            self._wake.clear()
            with self._head_lock:
                # the head moves by the time that really passed (a late step neither slows it down
                # nor, by catching up in a burst, makes it faster than its speed limit), then takes
                # up what was commanded meanwhile: that moves it from now on
                self._head.step(now - t0, min(now - last, 0.25))
                taken = bool(self._pending)
                self._apply(self._clock(), now - t0)
            self._observe(self._clock())
            last = now
            # a command just taken up: its motion is observed a moment later (not a period later)
            wait = FIRST_STEP_S if taken else period - (time.monotonic() - now)
            self._wake.wait(max(0.0, wait))

    def _frame(self) -> tuple[float, float]:
        """A simulation's frame (on its thread): its participants hear of the social cues taken up
        since the last one, and it renders the head as it is now."""
        with self._io:
            heard, self._heard = self._heard, []
        for name in heard:
            assert self._sim is not None
            self._sim.hear_cue(name)
        with self._head_lock:
            return self._head.pan_rad, self._head.tilt_rad

    def _check_link(self) -> None:
        self._maybe_reconnect()
        if not self._connected:
            raise RobotUnavailableError(f"robot disconnected: {self._link_detail}")

    def _maybe_reconnect(self) -> None:
        if not self._connected and self._reconnect_at is not None and time.monotonic() >= self._reconnect_at:
            self._connected, self._link_detail, self._reconnect_at = True, "reconnected", None

    def _event(self, t_ns: int, cue_id: str, kind: str, detail: str = "") -> None:
        with self._io:
            self._life.emit(t_ns, cue_id, kind, detail)  # type: ignore[arg-type]

    def _apply(self, t_ns: int, t_s: float) -> None:
        """Take up the queued commands (under ``_head_lock``; ``t_s``: the head's clock)."""
        with self._io:
            pending, self._pending = self._pending, []
        for cue_id, plan in pending:
            if plan is None or plan.cancel_queue:
                with self._io:
                    self._life.cancel_all(t_ns, f"stopped by {cue_id}")
                self._speech.cancel()
                goals = plan.goals if plan is not None else (HeadGoal(*self.rest_pan_tilt_rad, MAX_HEAD_SPEED_RAD_S),)
                self._start_head(t_ns, t_s, cue_id, plan.cue if plan else "stop", goals, cancel=True)
            elif plan.goals:
                with self._io:
                    busy = self._life.head_busy or self._head.cue
                if busy is not None:
                    self._event(t_ns, cue_id, "refused", f"head busy with {busy}")
                    continue
                self._start_head(t_ns, t_s, cue_id, plan.cue, plan.goals, social=plan.kind == "joint_attention")
            elif plan.text:
                if self._speech.active:
                    self._event(t_ns, cue_id, "refused", "already speaking")
                    continue
                self._speech.say(plan.text)
                self._send_timed(t_ns, cue_id, plan, "espeak-ng" if self._speech.engine else "words shown")
            elif plan.display_mode:
                self._send_timed(t_ns, cue_id, plan, plan.display_mode)
            else:
                self._event(t_ns, cue_id, "failed", f"nothing to do for a {plan.kind} cue")

    def _send_timed(self, t_ns: int, cue_id: str, plan: CuePlan, start_detail: str) -> None:
        now = time.monotonic()
        with self._io:
            self._life.timed_sent(cue_id, plan, plan.duration_s, now, start=start_detail)
            self._life.take_up_timed(t_ns, now)

    def _start_head(
        self,
        t_ns: int,
        t_s: float,
        cue_id: str,
        name: str,
        goals: Sequence[HeadGoal],
        *,
        cancel: bool = False,
        social: bool = False,
    ) -> None:
        moves = [Move(g.pan_rad, g.tilt_rad, g.hold_s, g.speed_rad_s) for g in map(clamp_goal, goals)]
        if not self._head.perform(name, moves, t_s, cancel):  # another cue on the head (e.g. the scenario's own)
            self._event(t_ns, cue_id, "refused", f"head busy with {self._head.cue}")
            return
        with self._io:
            self._life.head_taken(t_ns, cue_id, name, (self._head.pan_rad, self._head.tilt_rad))
            if social and self._sim is not None:  # the participants react to a glance (Simulation.hear_cue)
                self._heard.append(name)

    def _observe(self, t_ns: int) -> None:
        """What the head did this cycle: the lifecycle hears of its pose, of its moves' end, and of the time."""
        pan, tilt = self._head.pan_rad, self._head.tilt_rad
        head_done = self._head.cue is None  # all its moves done
        speaking = self._speech.active
        now = time.monotonic()
        with self._io:
            self._maybe_reconnect()
            self._life.head_moved(t_ns, pan, tilt)
            if head_done:
                self._life.head_done(t_ns)
            self._life.observe_timed(t_ns, now, speaking)
            self._display = self._life.display(now)
            self._life.joint_state(RobotState(t_ns, JOINTS, (pan, tilt)))
        shown = (pan, tilt, self._display.mode, self._display.lit)
        if shown != self._shown:
            self._shown = shown
            self._state_changed()
