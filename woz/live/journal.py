"""What the live loop says: the log the wizard reads, the refusals each wizard is told, the cue ids,
and the record (through the ``Recorder``) that every part writes to."""

from __future__ import annotations

import threading
from collections import deque

from pipelines.messages import Message, ProtocolEvent

from .config import LOG_TOPIC, Clock
from .recorder import Recorder

LOG_KEPT = 5000
"""Log lines kept for the page (all of them are in the session file, ``LOG_TOPIC``)."""


class Journal:
    """Shared by the parts of the live loop: ``note`` (the log), ``refuse`` (said, logged and
    recorded), ``record`` (the session file) and ``new_id`` (the next cue id)."""

    def __init__(self, clock: Clock, recorder: Recorder) -> None:
        self.clock = clock
        self.recorder = recorder
        self.log: deque[tuple[int, str, str]] = deque(maxlen=LOG_KEPT)
        """(t_ns, level, text), newest first."""
        self.refusals: deque[tuple[int, str, str]] = deque(maxlen=20)
        """Recent refusals, newest first: (sequence number, origin, what and why)."""
        self._refused = 0
        self._ids = 0
        self._ids_lock = threading.Lock()

    def note(self, t_ns: int, level: str, text: str) -> None:
        """A line of the log: shown in the page, and written to the session (``LOG_TOPIC``)."""
        self.log.appendleft((t_ns, level, text))
        # (a line said between two participants' sessions belongs to neither, and is only shown)
        self.record(ProtocolEvent(t_ns, "note", text, level), LOG_TOPIC)

    def record(self, msg: Message, topic: str | None = None, *, sensor: bool = False) -> None:
        self.recorder.record(msg, topic, sensor=sensor)

    def refuse(self, t: int, what: str, why: str, origin: str = "", *, record: bool = True) -> None:
        """A refused action: shown to the wizard who tried it, logged, and recorded (when a session is
        open; a refused cue is recorded as its ``suppressed`` event instead: ``record=False``)."""
        self._refused += 1
        self.refusals.appendleft((self._refused, origin, f"{what}: {why}"))
        self.note(t, "warn", f"refused: {what}: {why}" + (f" ({origin})" if origin else ""))
        if record:
            self.record(ProtocolEvent(t, "note", f"refused: {what}", f"{why}; {origin}" if origin else why))

    def new_id(self) -> str:
        with self._ids_lock:
            self._ids += 1
            return f"cue-{self._ids}"
