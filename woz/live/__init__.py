"""The live loop of the WoZ console: sensor in, Read pipeline, protocol, cues, robot, recording.

The sensor sources are in ``woz.sources``, the perception (Read pipeline or ground truth, in the
robot's base frame) in ``woz.perception``, the robot in ``woz.robot``. Three threads, each owning
its part, so that a slow stage never blocks a faster one:

- **sensor**: frames from the source in real time (the synthetic world, stepped together with
  the simulated robot, or a recorded session replayed as if live), stamped with the wall clock
  and recorded;
- **pipeline**: the Read pipeline's pure ``step`` on the newest frame (frames that arrive while
  it works are skipped, so it runs at whatever rate the machine allows, up to ``pipeline_hz``);
  each person's head-yaw estimate is recorded and goes to the control thread;
- **control**: the protocol state machine, the wizard's commands, the cue gate and every cue's
  timing. Everything the wizard does goes through a queue into this one thread, so concurrent
  clicks (viser runs callbacks on a thread pool) are applied one at a time, in order.

One session file records it all (``SessionWriter``): sensor frames, joint states, cues with
their timing (key press -> sent -> acknowledged -> motion start -> motion end, ``CueCommand``
and ``CueEvent``), the gate (``CueGate``), protocol events, the live estimates, notes and
choices. ``stop()`` finishes the file; an error or a drop of the writer is in ``status()`` at
once. Times are the wall clock (``time.time_ns``) throughout, the clock of the key presses.

The parts, in the order of the data flow, each in its own module:

- ``config``: what a run is given (``LiveConfig``);
- ``recorder``: the session file of each participant (``Recorder``);
- ``journal``: the log the wizard reads, the refusals, the cue ids (``Journal``);
- ``loop``: ``LiveLoop``, which wires the parts, runs the threads and takes the wizard's commands.
"""

from .config import SAFE_KINDS, SIM_EVENTS_TOPIC, TIMEOUT_CHOICES, TIMINGS_SHOWN, Clock, LiveConfig, participant_id
from .loop import CueTiming, LiveLoop, LiveStatus

__all__ = [
    "SAFE_KINDS",
    "SIM_EVENTS_TOPIC",
    "TIMEOUT_CHOICES",
    "TIMINGS_SHOWN",
    "Clock",
    "CueTiming",
    "LiveConfig",
    "LiveLoop",
    "LiveStatus",
    "participant_id",
]
