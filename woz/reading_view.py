"""The reading a wizard trusts at a glance: the participant's state now, a P(Looking) and θ timeline
of the last 30 s, and an alert each time the participant comes into or goes out of the view.

Pure (no viser): the live loop's control thread feeds ``Reading.on_perception`` every perception;
the status carries its samples and alerts; the console turns the samples into a uPlot chart
(``timeline_data``) and each new alert into a notification.

States: "looking" / "not looking" (an estimate), "no estimate" (the head is seen but the model
gave nothing), "head not in view" (the participant is tracked but the head is cut by the image's
edge: Looking unknown, never "not looking"), "not in view" (nobody tracked). "In the view" means
an estimate is possible: the first three.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from viewer.frame import PersonView

State = Literal["looking", "not looking", "no estimate", "head not in view", "not in view"]
IN_VIEW: tuple[State, ...] = ("looking", "not looking", "no estimate")
WINDOW_S = 30.0
DEBOUNCE_S = 0.5


@dataclass(frozen=True)
class ReadingSample:
    """The participant as one perception saw them."""

    t_ns: int
    state: State
    p_looking: float | None = None
    theta_deg: float | None = None
    why: str = ""
    """Why not in view, in words ("head cut by the image's left edge", "nobody tracked")."""


def sample_of(t_ns: int, person: PersonView | None) -> ReadingSample:
    """What the reading shows of ``person`` (the participant, None: nobody tracked) at ``t_ns``."""
    if person is None:
        return ReadingSample(t_ns, "not in view", why="nobody tracked")
    if person.head_status:
        return ReadingSample(t_ns, "head not in view", why=person.head_status)
    theta = None if person.theta_rad is None else math.degrees(person.theta_rad)
    if person.p_looking is None:
        return ReadingSample(t_ns, "no estimate", theta_deg=theta)
    state: State = "looking" if person.looking else "not looking"
    return ReadingSample(t_ns, state, float(person.p_looking), theta)


@dataclass(frozen=True)
class Alert:
    """The participant came into (``entered``) or went out of (``left``) the view."""

    seq: int
    t_ns: int
    kind: Literal["entered", "left"]
    text: str


class PresenceAlerts:
    """One alert per transition into or out of the view, once the new state has held ``debounce_s``
    (a flicker shorter than that says nothing). Starts out of the view: a participant there from the
    start is announced once."""

    def __init__(self, debounce_s: float = DEBOUNCE_S) -> None:
        self.debounce_ns = int(debounce_s * 1e9)
        self.in_view = False
        self._since: int | None = None  # when the state opposite to ``in_view`` began
        self._seq = 0

    def update(self, s: ReadingSample) -> Alert | None:
        now_in = s.state in IN_VIEW
        if now_in == self.in_view:
            self._since = None
            return None
        if self._since is None:
            self._since = s.t_ns
        if s.t_ns - self._since < self.debounce_ns:
            return None
        self.in_view, self._since = now_in, None
        self._seq += 1
        if now_in:
            return Alert(self._seq, s.t_ns, "entered", "participant in view")
        return Alert(self._seq, s.t_ns, "left", f"participant out of view ({s.why})")


class Reading:
    """The last ``window_s`` of samples and the recent alerts (control thread writes, status copies)."""

    def __init__(self, window_s: float = WINDOW_S, debounce_s: float = DEBOUNCE_S) -> None:
        self.window_ns = int(window_s * 1e9)
        self.samples: deque[ReadingSample] = deque()
        self.alerts: deque[Alert] = deque(maxlen=10)
        """Recent alerts, newest first."""
        self._presence = PresenceAlerts(debounce_s)

    def on_perception(self, t_ns: int, participant: PersonView | None) -> Alert | None:
        """Take one perception; the alert it completes, if any."""
        s = sample_of(t_ns, participant)
        self.samples.append(s)
        while self.samples and t_ns - self.samples[0].t_ns > self.window_ns:
            self.samples.popleft()
        alert = self._presence.update(s)
        if alert is not None:
            self.alerts.appendleft(alert)
        return alert


def timeline_data(
    samples: tuple[ReadingSample, ...], now_ns: int, threshold: float, window_s: float = WINDOW_S
) -> tuple[np.ndarray, ...]:
    """The chart's columns: seconds before ``now_ns`` (negative), P(Looking), θ (deg), the Looking
    threshold, and the out-of-view band (at 0 where the head is not in view, else NaN). Where there is
    no estimate, P and θ are NaN (a gap, never 0); a gap is also kept where samples are more than
    1 s apart (no perceptions came). Empty samples give two NaN rows spanning the window."""
    xs: list[float] = []
    ps: list[float] = []
    ths: list[float] = []
    out: list[float] = []
    nan = math.nan
    last: int | None = None
    for s in samples:
        x = (s.t_ns - now_ns) / 1e9
        if x < -window_s:
            continue
        if last is not None and s.t_ns - last > 1e9:
            xs.append((last - now_ns) / 1e9 + 1e-3)  # nothing came in between: a gap, not a line
            ps.append(nan)
            ths.append(nan)
            out.append(nan)
        last = s.t_ns
        xs.append(x)
        ps.append(nan if s.p_looking is None else s.p_looking)
        ths.append(nan if s.theta_deg is None else s.theta_deg)
        out.append(0.0 if s.state not in IN_VIEW else nan)
    if not xs:
        xs, ps, ths, out = [-window_s, 0.0], [nan, nan], [nan, nan], [nan, nan]
    x = np.array(xs)
    return x, np.array(ps), np.array(ths), np.full(len(x), threshold), np.array(out)


def reading_markdown(samples: tuple[ReadingSample, ...], threshold: float) -> str:
    """The participant's state now, in one line (the newest sample)."""
    if not samples:
        return "_no perception yet_"
    s = samples[-1]
    if s.state == "not in view":
        return "<span style='color:#888'>**NOT IN VIEW**: nobody tracked</span>"
    if s.state == "head not in view":
        return f"<span style='color:#b60'>**HEAD NOT IN VIEW**: {s.why}; Looking unknown</span>"
    theta = "" if s.theta_deg is None else f" · θ {s.theta_deg:+.0f}°"
    if s.state == "no estimate":
        return f"**no estimate** (head in view){theta}"
    colour = "#080" if s.state == "looking" else "#c00"
    return (
        f"<span style='color:{colour}'>**{s.state.upper()}**</span> "
        f"P(Looking) {s.p_looking:.2f} (threshold {threshold:.2f}){theta}"
    )


# --------------------------------------------------------------------------------------------
# The panel (gui handles from viser, passed in: this module never imports viser)

CHART_HZ = 2.0
"""How often the chart is sent (≤ 5 Hz: ~20 kB each, and a software-rendered page redraws it)."""


def _dots(colour: str, size: float) -> dict[str, Any]:
    # Dots, not lines: the chart's columns are float arrays, which cannot hold uPlot's null (its gap),
    # and a line joins the points either side of a NaN. A NaN dot is simply not drawn: a gap.
    return {"stroke": colour, "width": 0, "points": {"show": True, "size": size, "stroke": colour, "fill": colour}}


def _chart_config(threshold: float) -> dict[str, Any]:
    return {
        "series": (
            {"label": "s"},
            {"label": "P(Looking)", "scale": "p", **_dots("#1a7f37", 4)},
            {"label": "θ °", "scale": "deg", **_dots("#e08000", 3)},
            {"label": f"gate ≥ {threshold:.2f}", "scale": "p", "stroke": "#555", "width": 1, "dash": [6, 4]},
            {"label": "head not in view", "scale": "p", **_dots("#d03030", 8)},
        ),
        "scales": {
            "x": {"time": False, "range": (-WINDOW_S, 0.0)},
            "p": {"range": (0.0, 1.0)},
            "deg": {"range": (-90.0, 90.0)},
        },
        "axes": (
            {"label": "s"},
            {"scale": "p", "label": "P(Looking)", "size": 40},
            {"scale": "deg", "side": 1, "label": "θ °", "size": 40, "grid": {"show": False}},
        ),
    }


def add_reading_panel(gui: Any, widgets: dict[str, Any], threshold: float) -> None:
    """The participant's state now and the timeline, into ``widgets["reading"]`` and ``["timeline"]``."""
    widgets["reading"] = gui.add_markdown("_no perception yet_")
    cfg = _chart_config(threshold)
    widgets["timeline"] = gui.add_uplot(timeline_data((), 0, threshold), **cfg, aspect=1.8, title="last 30 s")
    widgets["timeline_threshold"] = threshold


def update_reading_panel(
    widgets: dict[str, Any], samples: tuple[ReadingSample, ...], now_ns: int, threshold: float
) -> None:
    """Send the state's text (when it changed) and the chart (the caller paces it at ``CHART_HZ``)."""
    text = reading_markdown(samples, threshold)
    if widgets["reading"].content != text:
        widgets["reading"].content = text
    chart = widgets["timeline"]
    if widgets.get("timeline_threshold") != threshold:
        chart.series = _chart_config(threshold)["series"]
        widgets["timeline_threshold"] = threshold
    chart.data = timeline_data(samples, now_ns, threshold)
