"""Health, as a Foxglove or rqt user watches it: the rate of every topic written to the session, the
messages the writer dropped, and the robot's link (connected, disconnected or simulated; the age of
its last joint state) with a reconnect.

``TopicRates`` is the pure part (a sliding window of write times per topic, fed by the recorder);
``link_state`` and ``reconnect`` read and act on a ``woz.robot.Robot``; ``health_markdown`` is
what the console's Health panel says.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass
from typing import Any

from .robot import Robot, SimulatedRobot

RATE_WINDOW_S = 2.0


class TopicRates:
    """Messages per second per topic over the last ``window_s`` (thread-safe: many writers)."""

    def __init__(self, window_s: float = RATE_WINDOW_S) -> None:
        self.window_s = window_s
        self._t: dict[str, deque[float]] = {}
        self._lock = threading.Lock()

    def add(self, topic: str, t_s: float) -> None:
        """One message on ``topic`` at ``t_s`` (a monotonic clock, seconds)."""
        with self._lock:
            q = self._t.setdefault(topic, deque())
            q.append(t_s)
            self._trim(q, t_s)

    def rates(self, now_s: float) -> dict[str, float]:
        """Every topic seen (in the order first seen) with its rate at ``now_s``: the messages in the
        window over its length (0 for a topic gone quiet)."""
        with self._lock:
            out = {}
            for topic, q in self._t.items():
                self._trim(q, now_s)
                out[topic] = len(q) / self.window_s
            return out

    def clear(self) -> None:
        with self._lock:
            self._t.clear()

    def _trim(self, q: deque[float], now_s: float) -> None:
        while q and now_s - q[0] > self.window_s:
            q.popleft()


@dataclass(frozen=True)
class LinkState:
    """The robot's link, for the Health panel."""

    kind: str
    """"simulated" or the robot's name (its URL)."""
    connected: bool
    detail: str = ""
    last_message_s: float | None = None
    """Seconds since its last joint state (None: none yet)."""


def link_state(robot: Robot, now_ns: int) -> LinkState:
    """The robot's link now (``now_ns`` on the clock its joint states are stamped with)."""
    h = robot.health()
    js = robot.joint_state()
    age = None if js is None else max(0.0, (now_ns - js.t_ns) / 1e9)
    kind = "simulated" if isinstance(robot, SimulatedRobot) else robot.name
    return LinkState(kind, h.connected, h.detail, age)


def reconnect(robot: Robot) -> str:
    """Reconnect the robot's link now (a new link to rosbridge, not waiting for the backoff); what was
    done, in words. A simulated robot is always connected (unless a drill cut its link: restored)."""
    if isinstance(robot, SimulatedRobot):
        if robot.health().connected:
            return "simulated robot: always connected"
        robot.reconnect()
        return "simulated robot: link restored"
    fn = getattr(robot, "reconnect", None)
    if fn is None:
        return f"{robot.name}: this robot cannot reconnect from the console"
    fn()
    return f"{robot.name}: reconnecting"


def health_markdown(
    rates: tuple[tuple[str, float], ...], dropped: dict[str, int], link: LinkState, recording: bool
) -> str:
    """The Health panel: the link, then a table of topics with their rates and drops."""
    age = "no joint state yet" if link.last_message_s is None else f"last joint state {link.last_message_s:.1f} s ago"
    if link.kind == "simulated":
        state = "simulated robot: always connected" if link.connected else f"simulated robot: **{link.detail}**"
    elif link.connected:
        state = f"**connected** `{link.kind}`"
    else:
        state = f"<span style='color:#c00'>**DISCONNECTED** `{link.kind}`: {link.detail}</span>"
    lines = [f"{state} · {age}"]
    topics = dict(rates)
    for t in dropped:
        topics.setdefault(t, 0.0)
    if not topics:
        lines.append("_nothing written yet_" if recording else "_not recording: no topic rates_")
        return "  \n".join(lines)
    lines += ["", "| topic | Hz | dropped |", "|---|--:|--:|"]
    for topic, hz in sorted(topics.items()):
        d = dropped.get(topic, 0)
        lines.append(f"| `{topic}` | {hz:.1f} | {f'**{d}**' if d else '0'} |")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# The panel (gui handles from viser, passed in: this module never imports viser)


def add_health_panel(gui: Any, widgets: dict[str, Any], control: list[Any] | None, act: Any, loop: Any) -> None:
    """The Health text into ``widgets["health"]``; for a wizard (``control`` given) a Reconnect
    button, through ``loop.reconnect_robot`` (logged and recorded)."""
    widgets["health"] = gui.add_markdown("")
    if control is not None:
        b = gui.add_button("Reconnect robot", color="gray", hint="A new link to the robot now")
        b.on_click(act(lambda e, t, o: loop.reconnect_robot(o)))
        control.append(b)
