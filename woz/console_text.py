"""What the console's panels say, as markdown from the live loop's status (pure: tested without a browser)."""

from __future__ import annotations

import math

from pipelines.study.cues import CueLibrary
from pipelines.study.protocol import END, Protocol, Stage
from pipelines.study.protocol_run import stages_ahead
from viewer.frame import SceneFrame

from .live import LiveStatus


def _ms(v: float | None) -> str:
    return "–" if v is None else f"{v:.0f}"


def recording_markdown(s: LiveStatus) -> str:
    dropped = sum(s.dropped.values())
    if s.record_error:
        return f"<span style='color:#c00'>**RECORDING FAILED:** {s.record_error}</span>"
    if not s.recording_path:
        done = f"  \nfinished: `{s.sessions[-1]}`" if s.sessions else ""
        return ("**not recording**" if s.started else "**not recording yet**: the session file opens at Start") + done
    state = "● REC" if s.recording_sensors else "● REC (events only until the protocol's recording stage)"
    drops = f" · <span style='color:#c00'>**{dropped} dropped**</span>" if dropped else " · 0 dropped"
    return f"<span style='color:#c00'>{state}</span> {s.written} messages{drops}  \n`{s.recording_path}`"


def stage_markdown(s: LiveStatus) -> str:
    who = f"{s.participant} · " if s.participant else ""
    if not s.started:
        return (
            f"**Not started:** press **Start** (Home) when the participant is ready  \n"
            f"{s.protocol} · {who}condition **{s.condition}**"
        )
    if s.finished:
        return f"**Protocol {s.protocol} finished** · {who}condition **{s.condition}**"
    timer = f"{s.remaining_s:.1f} s left" if s.remaining_s is not None else f"{s.stage_elapsed_s:.1f} s in this stage"
    waits = {"timer": "", "manual": "advance by hand"}.get(s.stage_advance, f"waits for {s.stage_advance}")
    lines = [f"**{s.stage_title}** (`{s.stage_id}`)", f"{timer} · {waits}".rstrip(" ·")]
    if s.paused:
        lines.insert(0, "<span style='color:#b60'>**PAUSED**: no timer runs, no cue of the protocol's own</span>")
    if s.stage_description:
        lines.append(f"_{s.stage_description}_")
    lines.append(f"{s.protocol} · {who}condition **{s.condition}**")
    if s.choices:
        lines.append("choices: " + ", ".join(f"{k}={v}" for k, v in s.choices))
    return "  \n".join(lines)


def script_markdown(protocol: Protocol, library: CueLibrary, s: LiveStatus, n: int = 6) -> str:
    """The script: the stage now (highlighted) and the next ones this condition and these choices
    lead to, each with how it ends, its cues (* on entry) and the robot's lines; the stage Back
    returns to above them."""
    if s.started and s.finished:
        last = f" · Back returns to **{protocol.stage(s.history[-1]).title}**" if s.history else ""
        return f"_the protocol has ended_{last}"
    current = s.stage_id if s.started and s.stage_id else protocol.stages[0].id
    ahead = stages_ahead(protocol, s.condition, dict(s.choices), current, n)
    lines = []
    if s.history:
        lines += [f"<span style='color:#888'>↩ Back: {protocol.stage(s.history[-1]).title}</span>", ""]
    for i, sid in enumerate(ahead):
        st = protocol.stage(sid)
        mark = "PAUSED" if s.paused else "now" if s.started else "first"
        head = f"<span style='color:#06c'>▶ **{st.title}**</span> · _{mark}_" if i == 0 else f"{st.title}"
        lines.append(f"{i + 1}. {head} · `{sid}` · {_ends(st)}")
        lines += [f"    - {x}" for x in _stage_script(st, library, s.condition)]
    following = protocol.next_stage(ahead[-1], s.condition, dict(s.choices))
    tail = (
        "_then the end_"
        if following == END
        else f"_then back to {protocol.stage(following).title}_"
        if following in ahead
        else "_… more stages follow_"
    )
    lines += ["", tail]
    return "\n".join(lines)


def _ends(st: Stage) -> str:
    ends = {"timer": f"{st.duration_s or 0:g} s", "manual": "by hand", "event": f"on {st.event}"}.get(
        st.advance, f"on choice {st.choice}"
    )
    return ends + (" · branches" if st.branches else "")


def _stage_script(st: Stage, library: CueLibrary, condition: str) -> list[str]:
    """A stage's cues (* issued on entering it) and the lines the robot says in it (a line cue with its key)."""
    entry = st.on_enter_for(condition)
    cues = [library.get(c) for c in st.cues_for(condition) if c in library]
    key = {c.name: f"[{c.hotkey.upper()}]{'*' if c.name in entry else ''}" for c in cues}
    moves = [f"{c.label} {key[c.name]}" for c in cues if c.kind != "say"]
    out = ["cues: " + ", ".join(moves)] if moves else []
    out += [f"says {key[c.name]}: “{c.param('text')}”" for c in cues if c.kind == "say"]
    out += [f"says: “{u}”" for u in st.utterances]
    return out


def timing_markdown(s: LiveStatus, n: int = 5) -> str:
    if not s.timings:
        return "_no cues yet_"
    rows = ["| cue | sent | ack | start | end | |", "|---|--:|--:|--:|--:|---|"]
    for t in s.timings[:n]:
        gated = " ⧗" if t.gated != "none" else ""
        rows.append(
            f"| {t.cue}{gated} | {_ms(t.sent_ms)} | {_ms(t.ack_ms)} | {_ms(t.start_ms)} | {_ms(t.end_ms)} | "
            f"{t.outcome} |"
        )
    return "ms from the key press  \n" + "\n".join(rows)


def robot_markdown(s: LiveStatus) -> str:
    link = "connected" if s.robot.connected else f"<span style='color:#c00'>**DISCONNECTED:** {s.robot.detail}</span>"
    lines = [f"{link} · pan {s.pan_deg:+.1f}° · tilt {s.tilt_deg:+.1f}°", f"lights {s.lights} · arrows {s.display}"]
    if s.speaking:
        lines.append(f"says: _“{s.speaking}”_")
    return "  \n".join(lines)


def people_markdown(s: LiveStatus) -> str:
    if not s.people:
        return "_nobody tracked_"
    out = []
    for p in s.people:
        who = "**participant**" if p.participant else "other"
        look = (
            f"Looking ? ({p.head_status})"  # unknown, not Not Looking: the estimator does not see the whole head
            if p.head_status
            else "no estimate"
            if p.p_looking is None
            else f"{'Looking' if p.looking else 'not looking'} {p.p_looking:.2f}"
        )
        yaw = ""
        if p.sigma_rad is not None and p.facing_rad is not None:
            yaw = f" · σ {math.degrees(p.sigma_rad):.0f}°"
        zone = f" · {p.zone} zone" if p.zone else ""
        out.append(f"P{p.person_id} {who}: x {p.x_m:.2f} y {p.y_m:+.2f} m · {look}{yaw}{zone}")
    return "  \n".join(out)


def diagnostics_markdown(s: LiveStatus, view_hz: float, frame: SceneFrame | None) -> str:
    shown = f"frame #{frame.frame} @ {frame.t_ns // 1_000_000} ms" if frame is not None else "no frame yet"
    return (
        f"<small>view {view_hz:.1f} Hz · sensor {s.sensor_hz:.1f} Hz · pipeline {s.pipeline_hz:.1f} Hz · "
        f"{shown} · {s.source}{' (ended)' if s.source_finished else ''} · {s.model}</small>"
    )


# --------------------------------------------------------------------------------------------
# One browser
