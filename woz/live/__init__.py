"""The live loop of the WoZ console: sensor in, Read pipeline, protocol, cues, robot, recording.

The sensor sources are in ``woz.sources``, the perception (Read pipeline or ground truth, in the
robot's base frame) in ``woz.perception``, the robot in ``woz.robot``. The loop is made of parts
with one job each, in the order of the data flow:

- ``sensing``: the **sensor** thread (frames in real time, recorded) and the **perception** thread
  (the Read pipeline on the newest frame; frames that arrive while it works are skipped);
- ``gate``: a cue held back until the participant is Looking (or in the zone), and its timeout;
- ``cues``: every cue from the key press to its end, through the gate and the robot, with its timing;
- ``protocol_runner``: one participant's session and the protocol's stages, moved by the clock,
  the participant's presence, the cues' ends and the wizard's commands;
- ``recorder``: one session file per participant; ``journal``: the log, refusals and cue ids;
- ``status``: the snapshot the GUI reads (``LiveStatus``);
- ``loop``: ``LiveLoop``, which wires the parts and runs the **control** thread: the wizard's
  commands, the robot's news, the perceptions, the gate and the protocol's timers. Everything the
  wizard does goes through a queue into this one thread, so concurrent clicks (viser runs callbacks
  on a thread pool) are applied one at a time, in order. A slow thread never blocks a faster one.

One session file records it all (``SessionWriter``): sensor frames, joint states, cues with
their timing (key press -> sent -> acknowledged -> motion start -> motion end, ``CueCommand``
and ``CueEvent``), the gate (``CueGate``), protocol events, the live estimates, notes and
choices. ``stop()`` finishes the file; an error or a drop of the writer is in ``status()`` at
once. Times are the wall clock (``time.time_ns``) throughout, the clock of the key presses.
"""

from .config import SAFE_KINDS, SIM_EVENTS_TOPIC, TIMEOUT_CHOICES, TIMINGS_SHOWN, Clock, LiveConfig, participant_id
from .cues import CueTiming
from .loop import LiveLoop
from .status import LiveStatus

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
