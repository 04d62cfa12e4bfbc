"""What the console shows: ``LiveStatus``, a snapshot of every part of the live loop, built by its
control thread (``make_status``) about 20 times a second and read by the GUI from any thread."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

from pipelines.study.protocol_run import allowed_cues, remaining_s, stage_elapsed_s
from viewer.frame import PersonView

from ..health import LinkState, link_state
from ..reading_view import Alert, Reading, ReadingSample
from ..robot import Robot, RobotHealth
from .cues import CueManager, CueTiming
from .journal import Journal
from .protocol_runner import ProtocolRunner
from .recorder import Recorder
from .sensing import Sensing, pan_tilt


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
    history: tuple[str, ...] = ()
    """The stages left on the way to this one, oldest first (Back returns to the last)."""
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
    topic_hz: tuple[tuple[str, float], ...] = ()
    """Messages written to the session per second, per topic (``woz.health``)."""
    link: LinkState = field(default_factory=lambda: LinkState("simulated", True))
    reading: tuple[ReadingSample, ...] = ()
    """The participant over the last 30 s, oldest first (``woz.reading_view``)."""
    alerts: tuple[Alert, ...] = ()
    """Recent alerts of the participant entering or leaving the view, newest first."""


def make_status(
    t: int,
    runner: ProtocolRunner,
    cues: CueManager,
    recorder: Recorder,
    sensing: Sensing,
    robot: Robot,
    journal: Journal,
    reading: Reading,
) -> LiveStatus:
    """Everything the console shows at ``t``, one field group per part."""
    return LiveStatus(
        t_ns=t,
        **_protocol(t, runner),
        **_cues(t, cues, runner, sensing),
        **_robot(robot),
        **_recording(recorder),
        **_sensing(t, sensing),
        log=tuple(journal.log),
        refusals=tuple(journal.refusals),
        link=link_state(robot, t),
        reading=tuple(reading.samples),
        alerts=tuple(reading.alerts),
    )


def _protocol(t: int, runner: ProtocolRunner) -> dict[str, Any]:
    run = runner.run  # None: waiting for Start
    s = run.stage if run is not None else None
    return {
        "protocol": runner.cfg.protocol.name,
        "condition": runner.cfg.condition,
        "stage_id": run.stage_id if run is not None else None,
        "stage_title": s.title if s else ("(end)" if run is not None else "(not started)"),
        "stage_description": s.description if s else "",
        "stage_advance": (f"{s.advance} {s.event or s.choice}".strip() if s else ""),
        "stage_elapsed_s": stage_elapsed_s(run, t) if run is not None else 0.0,
        "remaining_s": remaining_s(run, t) if run is not None else None,
        "finished": run is not None and run.finished,
        "started": run is not None,
        "paused": run is not None and run.paused,
        "history": run.history if run is not None else (),
        "participant": runner.cfg.participant,
        "allowed": allowed_cues(run) if run is not None else (),
        "choices": run.choices if run is not None else (),
        "gate_entry_cues": runner.gate_entry,
    }


def _cues(t: int, cues: CueManager, runner: ProtocolRunner, sensing: Sensing) -> dict[str, Any]:
    gate = cues.gate
    q = sensing.perceived.participant if sensing.perceived is not None else None
    timed_out = ""
    if gate.timed_out is not None:
        c = gate.timed_out
        held = "; the stage waits for it" if runner.waits_for(c.cue.name) else ""
        timed_out = f"{c.cue.label}: the gate timed out after {c.waited_s:.1f} s, the cue was not made{held}"
    a = gate.armed
    return {
        "armed": gate.armed_words(t, q),
        "armed_cue": a.cue.name if a else "",
        "gate_timeout": timed_out,
        "timings": tuple(cues.timings),
    }


def _robot(robot: Robot) -> dict[str, Any]:
    pan, tilt = pan_tilt(robot)
    return {
        "robot": robot.health(),
        "pan_deg": math.degrees(pan),
        "tilt_deg": math.degrees(tilt),
        "speaking": robot.speaking,
        "display": robot.display.mode,
        "lights": robot.lights,
    }


def _recording(recorder: Recorder) -> dict[str, Any]:
    written, err, dropped = recorder.counts()
    recording = recorder.is_open
    return {
        "recording_path": str(recorder.path) if recording else "",
        "recording_sensors": recorder.recording_sensors and recording,
        "written": written,
        "dropped": dropped,
        "record_error": err,
        "sessions": tuple(str(p) for p, _stats, _cues in recorder.sessions),
        "topic_hz": tuple(recorder.rates.rates(time.monotonic()).items()),
    }


def _sensing(t: int, sensing: Sensing) -> dict[str, Any]:
    perceived = sensing.perceived
    stale = perceived is None or t - perceived.t_ns > 2e9
    return {
        "people": () if stale or perceived is None else perceived.people,
        "model": sensing.perception.status,
        "sensor_hz": sensing.sensor_rate.hz,
        "pipeline_hz": sensing.pipeline_rate.hz,
        "source": sensing.source.label,
        "source_finished": sensing.source.finished,
        "sim_events": tuple(sensing.sim_events),
    }
