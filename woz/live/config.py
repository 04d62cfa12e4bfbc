"""What a live run is given (``LiveConfig``) and the few names every part of it shares."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pipelines.study.cues import CueLibrary
from pipelines.study.protocol import Protocol

Clock = Callable[[], int]
SIM_EVENTS_TOPIC = "/gazewoz/sim/events"
"""A simulated participant's own scripted events (their stages and choices), kept apart from the
wizard's protocol on ``/gazewoz/protocol``."""
LOG_TOPIC = "/gazewoz/log"
"""Every line of the console's log (``ProtocolEvent`` note: value the text, detail its level)."""
MARKER_TOPIC = "/gazewoz/markers"
"""The wizard's event markers (``ProtocolEvent`` note: value the label, detail key and who), stamped
at the key press."""
TIMINGS_SHOWN = 12
"""How many cues the status keeps for the timing table (the newest always among them)."""
TIMEOUT_CHOICES = ("retry", "fire", "skip")
"""What the wizard may do with a gated cue that timed out: arm it again, fire it now (ungated), or
go on without it (a stage waiting for it ends)."""
SAFE_KINDS = ("stop", "neutral")
"""Cues the operator may issue in any stage: Stop, and the neutral pose (looking away, §6.2.5)."""


@dataclass(frozen=True)
class LiveConfig:
    """What a live run needs besides its source and robot."""

    protocol: Protocol
    cues: CueLibrary
    condition: str
    record_dir: Path | None = Path("sessions")
    """None: record nothing (tests of the loop alone)."""
    participant: str = ""
    seed: int = 0
    assignment: str = ""
    """How the condition was assigned (``seed=.. participant=.. block=..``), for the record."""
    participant_no: int = 1
    """The participant's number; "next participant" counts on from it (ids ``participant_id(n)``)."""
    assign: Callable[[int], tuple[str, str]] | None = None
    """Participant number -> (condition, how it was assigned), for the next participant (None: the
    same condition and assignment)."""
    autostart: bool = True
    """Start the protocol, and its session file, at ``start()``; False: when a wizard starts it
    (``start_protocol``), as ``gazewoz woz`` does."""
    pipeline_hz: float = 8.0
    """The most the Read pipeline runs per second (it skips frames when slower)."""
    gate_entry_cues: bool = False
    """Hold the protocol's joint-attention entry cues behind the gate (closed loop)."""
    model: Path | None = None
    """The head-yaw model (default: the shipped one)."""
    cloud_stride: int = 4
    """The live view's point cloud: every n-th depth pixel in each direction (4: ~19k points)."""
    extra_config: dict[str, Any] = field(default_factory=dict)


def participant_id(n: int) -> str:
    """The id of participant number ``n`` (as ``gazewoz woz --participant`` names them)."""
    return f"P{n:02d}"
