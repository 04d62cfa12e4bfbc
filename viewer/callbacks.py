"""Web-UI callbacks run one at a time, in the order their messages arrived.

viser hands a plain callback to a thread pool, whose threads may take a lock in any order: two
quick key presses of a coder (label, next frame) could be applied the other way round on a busy
machine. A coroutine callback viser awaits on its event loop, message by message. So the
callbacks ``InOrder.wrap`` makes are coroutines that only queue the call (the event loop is
never blocked), and one worker thread runs the queue under the UI's lock.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable, Coroutine
from typing import Any

log = logging.getLogger(__name__)


class InOrder:
    """One worker thread that runs queued UI callbacks in arrival order, under ``lock``."""

    def __init__(self, lock: Any, name: str = "ui-callbacks") -> None:
        self._lock = lock
        self._queue: queue.SimpleQueue[tuple[Callable[..., None], tuple[Any, ...]] | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def wrap(
        self, fn: Callable[..., None], stamp: Callable[[], int] | None = None
    ) -> Callable[[Any], Coroutine[Any, Any, None]]:
        """A viser callback that queues ``fn(event)``, or ``fn(event, stamp())`` with the time of
        arrival (a key press is stamped when it arrives, not when its turn comes)."""

        async def queued(event: Any) -> None:
            self._queue.put((fn, (event,) if stamp is None else (event, stamp())))

        return queued

    def _run(self) -> None:
        while (item := self._queue.get()) is not None:
            fn, args = item
            try:
                with self._lock:
                    fn(*args)
            except Exception:  # one failed action must not stop the ones after it
                log.exception("UI callback failed")

    def drain(self, timeout_s: float = 5.0) -> None:
        """Wait until everything queued so far has run."""
        done = threading.Event()
        self._queue.put((lambda: done.set(), ()))
        done.wait(timeout_s)

    def stop(self) -> None:
        self._queue.put(None)
        self._thread.join(timeout=2.0)
