"""What the coding page says, as text: the frame's facts and codes, the edit line, the one red line
of a failed action, and the page commands' keys. Pure functions of the workstation's state."""

from __future__ import annotations

import html
from typing import Any

from pipelines.session.errors import SessionError

from .workstation import FrameInfo, Workstation

ADAPT_KEY = "U"
MARK_KEY = "M"


def info_markdown(i: FrameInfo) -> str:
    parts = [f"**frame {i.frame + 1} / {i.n_frames}** · {i.t_s:.3f} s · `t_ns {i.t_ns}`"]
    parts.append(f"stage **{i.stage or '–'}**" + (f" · condition **{i.condition}**" if i.condition else ""))
    if i.robot_pan_tilt_deg is not None:
        pan, tilt = i.robot_pan_tilt_deg
        side = "its left" if pan > 5 else "its right" if pan < -5 else "ahead"
        cue = f" · cue **{i.cue}**" if i.cue else ""
        parts.append(f"robot looks {side}: pan {pan:+.0f}°, tilt {tilt:+.0f}°{cue}")
    if i.choices:
        parts.append(f"choices: {i.choices}")
    return "  \n".join(parts)


def codes_markdown(i: FrameInfo) -> str:
    """The frame's codes as stored (with their source), and the prefill's proposal with what → does with it."""
    rows = []
    for g, v in i.codes.items():
        if v is None:
            rows.append(f"{g}: –")
        else:
            rows.append(f"{g}: **{v[0]}**" + ("" if v[1] == "manual" else f" _({v[1].replace('_', ' ')})_"))
    if i.proposal is not None:
        group, code, p = i.proposal
        then = " · → confirms it for this frame" if i.codes.get(group) is None else ""
        rows.append(f"prefill: {code} (p = {p:.2f}){then}")
    if i.others_disagree:
        said = dict(i.others_coded)
        who = ", ".join(f"{c} ({html.escape(said[c])})" if c in said else c for c in i.others_disagree)
        rows.append(f"<span style='color:#c00'>differs from {who}</span>")
    if i.acceptance is not None:
        rows.append(i.acceptance.line())
    return "  \n".join(rows)


def adapt_hotkey(ws: Workstation) -> tuple[str, str | None]:
    """The adapt command's key and modifier: U, or Shift+U where the scheme codes with U."""
    return command_key(ws, ADAPT_KEY)


def command_key(ws: Workstation, key: str) -> tuple[str, str | None]:
    """A page command's key and modifier: the key, or Shift+key where the scheme codes with it."""
    return key, ("shift" if ws.scheme.by_hotkey(key) is not None else None)


def edit_markdown(ws: Workstation, line: str) -> str:
    """What the last undo, redo or clear did, and the range a clear would uncode while a frame is marked."""
    if ws.mark is None:
        return line
    first, last = ws.selection()
    marked = f"marked frame {ws.mark + 1}: Clear uncodes frames {first + 1}–{last + 1}, a code codes them"
    return "  \n".join(x for x in (line, marked) if x)


def problem_line(e: BaseException, path: Any = None) -> str:
    """An error as one readable line (the session's path shortened to its name)."""
    if isinstance(e, OSError) and e.strerror:
        text = f"{e.filename}: {e.strerror}" if e.filename else e.strerror
    else:
        text = str(e).strip()
        if not isinstance(e, SessionError | ValueError):
            text = f"{type(e).__name__}: {text}" if text else type(e).__name__
    line = (text.splitlines() or [type(e).__name__])[0]
    return line.replace(str(path), path.name) if path is not None else line


def status_markdown(problem: str | None) -> str:
    return "" if not problem else f"<span style='color:#c00'>⚠ {html.escape(problem)}</span>"
