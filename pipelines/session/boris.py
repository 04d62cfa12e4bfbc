"""Coders' codes as a BORIS project (``.boris``) and back.

The file follows BORIS's own project format, ``project_format_version`` "7.0": the format of
BORIS 8 and 9 (its source: ``boris/config.py`` names the keys, ``boris/project_functions.py``
``open_project_json`` and ``check_project_integrity`` read and check them,
``boris/observation_operations.py`` writes an observation; checked against BORIS 9.8). A project
is one JSON object:

- **ethogram** (``behaviors_conf``): one *State event* per code of each frame group, its
  behavioural category (``behavioral_categories``) the group, its key the code's hotkey, its
  description the group's and code's labels, and as ``excluded`` the group's other codes (so a
  coder going on in BORIS stops one code of a group by starting another). A code name that two
  groups share is written ``group.code``.
- **one observation per coder**, id ``SESSION/CODER``: each run of equal code and source
  is a START and a STOP event ``[time, subject, behaviour, modifier, comment(, frame index)]``;
  no focal subject, no modifier; the START's comment is the run's source. Times are seconds
  from the session's first frame in whole milliseconds (as the ELAN export:
  ``ms(i) = round((t_ns[i] − t_ns[0]) / 1e6)``), a run of frames a..b is ``[ms(a), ms(b + 1))``
  and the last frame ends one median frame interval after its start. Events are in BORIS's own
  order (the list sorted: time, subject, behaviour, modifier, comment), so at one instant the
  STOP of a run (empty comment) comes before the START of the next run of the same code.
- **media**: with a video of the session (``pipelines.session.video``) the observation is of
  type MEDIA with the video on player 1, its length and frame rate in ``media_info``, offset 0
  (video time 0 is the first frame) and each event's frame index in the video; without one it
  is a LIVE observation, which BORIS opens without media.
- the coder, the session's id, its first frame's time, its frame count and the scheme are
  independent variables (``independent_variables``, type text), so each observation shows who
  coded it and reading refuses a project made for another session.

Reading maps a state interval ``[start, stop)`` back to the frames with ``start <= ms(i) <
stop``: exactly the frames written, with their sources (a comment that is not a source reads as
``manual``). Point events, unpaired state events, behaviours outside the scheme and
overlapping codes of one group are refused with one line naming the file, observation and time.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from decimal import ROUND_HALF_EVEN, Decimal, InvalidOperation
from pathlib import Path
from typing import Any

import numpy as np

from pipelines.annotation.codes import SOURCES, CodeGroup, CoderCodes, Scheme, Track, runs
from pipelines.session.atomic import atomic_write
from pipelines.session.interchange import (
    InterchangeError,
    _as_list,
    _check_session,
    _frame_ms,
    _frame_times,
    _tier_frames,
)

PROJECT_FORMAT = "7.0"
N_PLAYERS = 8  # BORIS's players per media observation (cfg.N_PLAYER)
STATE_EVENT = "State event"
VARIABLES = ("coder", "gazewoz_session_id", "gazewoz_t0_ns", "gazewoz_n_frames", "gazewoz_scheme")


@dataclass(frozen=True)
class BorisMedia:
    """The session's video as the observation's media: its path relative to the project file."""

    file: str
    duration_s: float
    fps: float


def behaviour_names(scheme: Scheme) -> dict[tuple[str, str], str]:
    """The ethogram's behaviour code of each (group, code): the code's name, ``group.code`` where
    two frame groups share it."""
    names = [c.name for g in scheme.frame_groups for c in g.codes]
    return {
        (g.name, c.name): c.name if names.count(c.name) == 1 else f"{g.name}.{c.name}"
        for g in scheme.frame_groups
        for c in g.codes
    }


def _ethogram(scheme: Scheme) -> dict[str, dict[str, Any]]:
    names = behaviour_names(scheme)
    out: dict[str, dict[str, Any]] = {}
    for g in scheme.frame_groups:
        for c in g.codes:
            out[str(len(out))] = {
                "type": STATE_EVENT,
                "key": c.hotkey,
                "code": names[(g.name, c.name)],
                "description": f"{g.label}: {c.label}",
                "color": "",
                "category": g.name,
                "modifiers": {},
                "excluded": ",".join(names[(g.name, o.name)] for o in g.codes if o.name != c.name),
                "coding map": "",
            }
    return out


def _events(c: CoderCodes, t: np.ndarray, ms: np.ndarray, last_end: int, media: BorisMedia | None) -> list[list[Any]]:
    names = behaviour_names(c.scheme)
    n = len(t)
    rows: list[tuple[int, str, str]] = []
    for g in c.scheme.frame_groups:
        for first, last, code, source in runs(c.tracks[g.name]):
            behaviour = names[(g.name, g.codes[code].name)]
            rows.append((int(ms[first]), behaviour, SOURCES[source]))
            rows.append((int(ms[last + 1]) if last + 1 < n else last_end, behaviour, ""))
    rows.sort()  # BORIS's order: time, then behaviour, then comment (subject and modifier are empty)
    out: list[list[Any]] = []
    for when, behaviour, comment in rows:
        event: list[Any] = [when / 1000, "", behaviour, "", comment]
        if media is not None:
            event.append(max(0, int(np.ceil(when / 1000 * media.fps - 0.5))))
        out.append(event)
    return out


def _observation(
    c: CoderCodes, t: np.ndarray, events: list[list[Any]], variables: dict[str, str], media: BorisMedia | None
) -> dict[str, Any]:
    obs: dict[str, Any] = {
        "file": {},
        "type": "LIVE",
        "date": datetime.fromtimestamp(int(t[0]) / 1e9, UTC).strftime("%Y-%m-%dT%H:%M:%S"),
        "description": f"coded by {c.coder} in gazewoz (session {variables['gazewoz_session_id']})",
        "time offset": 0.0,
        "events": events,
        "observation time interval": [0, 0],
        "independent_variables": {"coder": c.coder, **variables},
        "visualize_spectrogram": False,
        "visualize_waveform": False,
        "media_creation_date_as_offset": False,
        "media_scan_sampling_duration": 0,
        "image_display_duration": 1,
        "close_behaviors_between_videos": False,
    }
    if media is None:
        obs |= {"scan_sampling_time": 0, "start_from_current_time": False, "start_from_current_epoch_time": False}
    else:
        obs["type"] = "MEDIA"
        obs["file"] = {str(i + 1): [media.file] if i == 0 else [] for i in range(N_PLAYERS)}
        obs["media_info"] = {
            "length": {media.file: round(media.duration_s, 3)},
            "fps": {media.file: media.fps},
            "hasVideo": {media.file: True},
            "hasAudio": {media.file: False},
            "offset": {"1": 0.0},
        }
    return obs


def boris_project(
    codes: CoderCodes | Sequence[CoderCodes],
    t_ns: Any,
    *,
    observation_id: str,
    session_id: str = "",
    media: BorisMedia | None = None,
) -> dict[str, Any]:
    """The BORIS project (a JSON object) of the coders' codes: see the module doc."""
    coders = _as_list(codes)
    t = _frame_times(t_ns, coders[0].n_frames, observation_id)
    if len(t) == 0:
        raise ValueError(f"{observation_id}: a session without frames has nothing to code")
    ms, last_end = _frame_ms(t, observation_id)
    scheme = coders[0].scheme
    variables = {
        "gazewoz_session_id": session_id,
        "gazewoz_t0_ns": str(int(t[0])),
        "gazewoz_n_frames": str(len(t)),
        "gazewoz_scheme": scheme.name,
    }
    groups = [g.name for g in scheme.frame_groups]
    return {
        "time_format": "hh:mm:ss",
        "project_name": observation_id,
        "project_date": datetime.fromtimestamp(int(t[0]) / 1e9, UTC).strftime("%Y-%m-%dT%H:%M:%S"),
        "project_description": f"gazewoz codes of session {observation_id} ({session_id}), scheme {scheme.name}",
        "project_format_version": PROJECT_FORMAT,
        "subjects_conf": {},
        "behaviors_conf": _ethogram(scheme),
        "behavioral_categories": groups,
        "behavioral_categories_config": {str(i): {"name": g, "color": ""} for i, g in enumerate(groups)},
        "independent_variables": {
            str(i): {"label": v, "description": "", "type": "text", "default value": "", "possible values": ""}
            for i, v in enumerate(VARIABLES)
        },
        "coding_map": {},
        "behaviors_coding_map": [],
        "converters": {},
        "observations": {
            f"{observation_id}/{c.coder}": _observation(c, t, _events(c, t, ms, last_end, media), variables, media)
            for c in coders
        },
    }


def write_boris_project(
    path: str | Path,
    codes: CoderCodes | Sequence[CoderCodes],
    t_ns: Any,
    *,
    observation_id: str,
    session_id: str = "",
    media: BorisMedia | None = None,
) -> None:
    """The coders' codes as a BORIS project file (atomically); see ``boris_project``."""
    project = boris_project(codes, t_ns, observation_id=observation_id, session_id=session_id, media=media)
    data = json.dumps(project, ensure_ascii=False, indent=1).encode("utf-8")
    atomic_write(path, lambda f: f.write(data))


# --------------------------------------------------------------------------------------------
# Reading


def _load(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise InterchangeError(f"{path}: no such file")
    try:
        project = json.loads(path.read_text(encoding="utf-8"), parse_float=Decimal)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InterchangeError(f"{path}: not a BORIS project (not JSON: {e})".splitlines()[0]) from None
    if not isinstance(project, dict) or "project_format_version" not in project:
        raise InterchangeError(f"{path}: not a BORIS project (no project_format_version)")
    for key in ("behaviors_conf", "observations"):
        if not isinstance(project.get(key), dict):
            raise InterchangeError(f"{path}: BORIS project without '{key}'")
    return project


def _behaviours(project: dict[str, Any], scheme: Scheme) -> dict[str, tuple[CodeGroup, str] | str]:
    """Each ethogram behaviour's (frame group, code), or why it is no gazewoz code (refused where
    an event uses it: a behaviour a coder added in BORIS and never coded is let be)."""
    groups = {g.name: g for g in scheme.frame_groups}
    out: dict[str, tuple[CodeGroup, str] | str] = {}
    for b in project["behaviors_conf"].values():
        code, category = str(b.get("code", "")), str(b.get("category", ""))
        g = groups.get(category)
        name = code.removeprefix(f"{category}.") if g is not None else code
        if g is None or name not in g.names:
            out[code] = "is not a code of the scheme"
        elif "state" not in str(b.get("type", "")).lower():
            out[code] = "is a point event; gazewoz codes are state events"
        else:
            out[code] = (g, name)
    return out


def _ms(path: Path, obs_id: str, value: Any) -> int:
    try:
        return int((Decimal(value) * 1000).to_integral_value(ROUND_HALF_EVEN))
    except (InvalidOperation, TypeError, ValueError):
        raise InterchangeError(f"{path}: observation '{obs_id}': event time {value!r} is not a number") from None


def _check_variables(path: Path, obs_id: str, variables: dict[str, Any], t: np.ndarray) -> None:
    where = f"{path}: observation '{obs_id}'"
    t0, n = variables.get("gazewoz_t0_ns"), variables.get("gazewoz_n_frames")
    if t0 not in (None, "") and str(t0) != (str(int(t[0])) if len(t) else ""):
        raise InterchangeError(f"{where}: made for a session whose first frame is at {t0} ns, not this one's")
    if n not in (None, "") and str(n) != str(len(t)):
        raise InterchangeError(f"{where}: made for a session of {n} frames, not {len(t)}")


def _intervals(
    path: Path, obs_id: str, events: list[Any], behaviours: dict[str, tuple[CodeGroup, str] | str]
) -> dict[str, list[tuple[int, int, str, str]]]:
    """Per frame group, the observation's state intervals (start ms, stop ms, code, source)."""
    where = f"{path}: observation '{obs_id}'"
    open_: dict[tuple[str, str, str], tuple[int, str]] = {}
    out: dict[str, list[tuple[int, int, str, str]]] = {}
    for e in events:
        if not isinstance(e, list) or len(e) < 5:
            raise InterchangeError(f"{where}: event {e!r} is not [time, subject, behaviour, modifier, comment]")
        when, subject, behaviour, modifier, comment = _ms(path, obs_id, e[0]), str(e[1]), str(e[2]), str(e[3]), e[4]
        known = behaviours.get(behaviour, "is not a code of the scheme")
        if isinstance(known, str):
            raise InterchangeError(f"{where}: at {when / 1000:.3f} s: behaviour '{behaviour}' {known}")
        key = (subject, behaviour, modifier)
        if key in open_:  # BORIS pairs a state event's occurrences in order: START, STOP, START, ...
            start, source = open_.pop(key)
            g, code = known
            out.setdefault(g.name, []).append((start, when, code, source))
        else:
            open_[key] = (when, str(comment).strip())
    if open_:
        (_, behaviour, _), (start, _) = next(iter(open_.items()))
        raise InterchangeError(f"{where}: behaviour '{behaviour}' started at {start / 1000:.3f} s is never stopped")
    return out


def read_boris_project(
    path: str | Path, scheme: Scheme, t_ns: Any, session_id: str | None = None
) -> dict[str, CoderCodes]:
    """Coders' codes from a BORIS project of this session (see the module doc for the mapping)."""
    path = Path(path)
    t = _frame_times(t_ns, None, str(path))
    project = _load(path)
    behaviours = _behaviours(project, scheme)
    ms, _ = _frame_ms(t, str(path)) if len(t) else (np.zeros(0, np.int64), 0)
    frame_groups = {g.name: g for g in scheme.frame_groups}
    out: dict[str, CoderCodes] = {}
    for obs_id, obs in project["observations"].items():
        if not isinstance(obs, dict) or not isinstance(obs.get("events"), list):
            raise InterchangeError(f"{path}: observation '{obs_id}' has no events list")
        variables = obs.get("independent_variables") or {}
        sid = variables.get("gazewoz_session_id")
        _check_session(path, {str(sid)} if sid else set(), session_id)
        _check_variables(path, obs_id, variables, t)
        coder = str(variables.get("coder") or str(obs_id).rsplit("/", 1)[-1]).strip()
        if not coder:
            raise InterchangeError(f"{path}: observation '{obs_id}': no coder")
        if coder in out:
            raise InterchangeError(f"{path}: observation '{obs_id}': coder '{coder}' has another observation")
        tracks = {g: Track.empty(len(t)) for g in frame_groups}
        for gname, spans in _intervals(path, obs_id, obs["events"], behaviours).items():
            g = frame_groups[gname]
            where = f"{path}: observation '{obs_id}', group '{gname}'"
            sources = {(a, b): s for a, b, _, s in spans}
            for first, last, code, start, end in _tier_frames(where, g, [(a, b, c) for a, b, c, _ in spans], ms):
                source = sources[(start, end)]
                tracks[gname].code[first : last + 1] = code
                tracks[gname].source[first : last + 1] = SOURCES.index(source if source in SOURCES else "manual")
        out[coder] = CoderCodes(coder, scheme, len(t), tracks)
    return out


__all__ = [
    "PROJECT_FORMAT",
    "BorisMedia",
    "behaviour_names",
    "boris_project",
    "read_boris_project",
    "write_boris_project",
]
