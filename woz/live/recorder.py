"""The live loop's recorder: one session file per participant (``SessionWriter``), opened when the
protocol starts and closed when the participant's session ends.

Every part writes to it from its own thread (a write is a queue put: it never blocks). Sensor
messages (frames, joint states, the live estimates) are written only from the protocol's
recording stage on (``Protocol.record_from``); events, cues and notes always. A failed write is
reported once (``on_error``) and kept in ``error`` for the status.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pipelines.messages import CueCommand, Message
from pipelines.session import SessionError, SessionMetadata, SessionWriter, topic_of
from pipelines.session.metadata import SceneLayout

from ..health import TopicRates
from ..robot import Robot
from ..sources import Source
from .config import LiveConfig


class Recorder:
    """The session file of the participant now under way (none between two participants)."""

    def __init__(self, source: Source, robot: Robot, on_error: Callable[[str], None], sensors: bool = True) -> None:
        self.source = source
        self.robot = robot
        self._on_error = on_error
        self._lock = threading.Lock()  # the counts and the error, read by the status
        self._writer_lock = threading.Lock()  # a writer is swapped (next participant) between two writes
        self._writer: SessionWriter | None = None
        self._written = 0
        self._error = ""
        self._cues = 0
        self.recording_sensors = sensors
        """Sensor messages are written (False until the protocol's recording stage)."""
        self.path: Path | None = None
        """The session file now (or last) written."""
        self.stats: Any = None
        """The last closed writer's stats."""
        self.sessions: list[tuple[Path, Any, int]] = []
        """Every session file finished: (path, the writer's stats, cues commanded)."""
        self.rates = TopicRates()
        """Messages written per second, per topic (the Health panel)."""

    @property
    def is_open(self) -> bool:
        return self._writer is not None

    def begin(self, t0: int, cfg: LiveConfig) -> None:
        """A participant's session: counts from zero, its file opened (when recording), and the
        sensor's static transforms written first."""
        self.recording_sensors = not cfg.protocol.record_from
        self._cues = 0
        self.rates.clear()
        with self._lock:
            self._written = 0
        if cfg.record_dir is not None:
            self._open(t0, cfg)
        for m in self.source.static(t0):
            self.record(m, "/tf_static")

    def record(self, msg: Message, topic: str | None = None, *, sensor: bool = False) -> None:
        if sensor and not self.recording_sensors:
            return
        try:
            with self._writer_lock:  # (a write is a queue put: never blocks)
                w = self._writer
                if w is None:
                    return
                ok = w.write(msg, topic)
                if ok and isinstance(msg, CueCommand):
                    self._cues += 1
        except SessionError as e:
            with self._lock:
                first = not self._error
                self._error = str(e)
            if first:
                self._on_error(str(e))
            return
        if ok:
            self.rates.add(topic or topic_of(msg), time.monotonic())
            with self._lock:
                self._written += 1

    def close(self) -> None:
        """Close the session file (if one is open) and add it to ``sessions``; SessionError if
        closing it fails (it is in ``error`` too)."""
        with self._writer_lock:
            w, self._writer = self._writer, None
        if w is None:
            return
        try:
            self.stats = w.close()
        except SessionError as e:
            self.fail(str(e))
            raise
        finally:
            assert self.path is not None
            self.sessions.append((self.path, self.stats, self._cues))

    def fail(self, error: str) -> None:
        """Keep an error of the recording (a file that would not open or close) for the status."""
        with self._lock:
            self._error = error

    def counts(self) -> tuple[int, str, dict[str, int]]:
        """(messages written, the error or "", dropped messages by topic) for the status."""
        w = self._writer
        with self._lock:
            written, err = self._written, self._error
        return written, err, w.dropped if w is not None else {}

    # -- the session file ------------------------------------------------------------------------

    def _open(self, t0: int, cfg: LiveConfig) -> None:
        path = self._new_path(t0, cfg)
        writer = SessionWriter(path, self._metadata(t0, cfg), config=self._config(cfg), queue_size=1024)
        with self._writer_lock:
            self._writer = writer
        self.path = path

    @staticmethod
    def _new_path(t0: int, cfg: LiveConfig) -> Path:
        d = cfg.record_dir
        assert d is not None
        d.mkdir(parents=True, exist_ok=True)
        stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(t0 / 1e9))
        who = cfg.participant or "p"
        path = d / f"{stamp}-{cfg.protocol.name}-{who}-{cfg.condition}.mcap"
        k = 1
        while path.exists():
            k += 1
            path = d / f"{stamp}-{cfg.protocol.name}-{who}-{cfg.condition}-{k}.mcap"
        return path

    def _metadata(self, t0: int, cfg: LiveConfig) -> SessionMetadata:
        return SessionMetadata(
            participant_id=cfg.participant,
            protocol=cfg.protocol.name,
            condition=cfg.condition,
            seed=cfg.seed,
            source=self.source.label,
            start_time_ns=t0,
            # the scene as the console knows it (a scenario's, or a replayed session's); a camera in an
            # unknown room has only the default layout, which says nothing: none is written
            landmarks=None if self.source.layout == SceneLayout() else self.source.layout,
            extra={
                "robot": self.robot.name,
                "cue_library": cfg.cues.name,
                "assignment": cfg.assignment,
                "console": "gazewoz woz",
            },
        )

    def _config(self, cfg: LiveConfig) -> dict[str, Any]:
        return {
            "woz": {
                "protocol": cfg.protocol.source or cfg.protocol.name,
                "cue_library": cfg.cues.source or cfg.cues.name,
                "condition": cfg.condition,
                "assignment": cfg.assignment,
                "pipeline_hz": cfg.pipeline_hz,
                "gate_entry_cues": cfg.gate_entry_cues,
                "robot": self.robot.name,
                "sensor": self.source.label,
                "sensor_hz": self.source.rate_hz,
                **cfg.extra_config,
            },
            **self.source.config(),
        }
