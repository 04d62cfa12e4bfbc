"""Coders' sidecar files: one JSON file per coder next to the session, never the session itself.

``p01.mcap`` coded by alice gives ``p01.codes.alice.json``::

    {"format": "gazewoz.codes", "version": 1,
     "session": {"file": "p01.mcap", "session_id": "9f1c...", "frame_topic": "/camera/color/...",
                 "n_frames": 1800, "first_t_ns": ..., "last_t_ns": ...},
     "coder": "alice", "scheme": {...the scheme, in full...},
     "tracks": {"gaze": [[first_frame, last_frame, code_index, source_index], ...], ...},
     "session_codes": {"gender": "female"},
     "windows": [{"cue_t_ns": ..., "cue": "ja_left", "looking": true, "first_frame": .., "last_frame": ..}],
     "saved_ns": ...}

``session_id`` is the session's unique id (``Session.session_id``): codes are read only for the
session they were made for, whatever the files are called. Tracks are run-length encoded (a
one-hour session is a few kB). Every save writes a temporary file in the same folder, fsyncs it
and renames it over the old one, so a kill at any moment leaves either the previous or the new
file, whole: at most the label being entered is lost.
"""

from __future__ import annotations

import json
import re
import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from pathlib import Path

from pipelines.annotation.codes import SOURCES, CoderCodes, WindowDecision, from_runs, parse_scheme, runs
from pipelines.session.atomic import atomic_write
from pipelines.session.errors import SessionError
from pipelines.session.reader import Session

FORMAT = "gazewoz.codes"
VERSION = 1
CODER_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]*$")


@dataclass(frozen=True)
class SessionRef:
    """Which session, and which frames of it, a coder's codes index."""

    file: str
    session_id: str
    frame_topic: str
    n_frames: int
    first_t_ns: int
    last_t_ns: int
    legacy_ids: tuple[str, ...] = ()
    """The ids sidecars written before sessions had unique ids gave this session (not saved)."""

    def to_dict(self) -> dict[str, object]:
        d = asdict(self)
        del d["legacy_ids"]
        return d

    def check(self, got: SessionRef, where: str) -> None:
        """Refuse (one line) codes or a file made for another session or other frames of it."""
        if got.session_id != self.session_id and not ("@" in got.session_id and got.session_id in self.legacy_ids):
            raise SessionError(
                f"{where}: made for another session ({got.file}, session id {got.session_id}); "
                f"this is {self.file}, session id {self.session_id}"
            )
        if got.n_frames != self.n_frames or got.first_t_ns != self.first_t_ns or got.frame_topic != self.frame_topic:
            raise SessionError(
                f"{where}: codes of other frames ({got.file}: {got.n_frames} frames of "
                f"{got.frame_topic}; this session has {self.n_frames} of {self.frame_topic})"
            )


RESERVED = ("consensus",)
"""Not a coder's name: the coders' majority vote goes by it in exports."""


def check_coder(coder: str) -> str:
    if coder in RESERVED:
        raise ValueError(f"coder name {coder!r} is reserved for the coders' majority vote")
    if not CODER_RE.match(coder):
        raise ValueError(f"coder name {coder!r}: use letters, digits, _ and - (it becomes part of a file name)")
    return coder


def sidecar_path(session: Path, coder: str) -> Path:
    return session.with_name(f"{session.stem}.codes.{check_coder(coder)}.json")


def find_sidecars(session: Path) -> dict[str, Path]:
    """Every coder's sidecar of a session, by coder."""
    prefix = f"{session.stem}.codes."
    out = {}
    for p in sorted(session.parent.glob(f"{session.stem}.codes.*.json")):
        coder = p.name[len(prefix) : -len(".json")]
        if CODER_RE.match(coder) and coder not in RESERVED:
            out[coder] = p
    return out


def save_codes(path: Path, codes: CoderCodes, ref: SessionRef) -> None:
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "session": ref.to_dict(),
        "coder": codes.coder,
        "scheme": codes.scheme.to_dict(),
        "sources": list(SOURCES),
        "tracks": {g: [list(r) for r in runs(t)] for g, t in codes.tracks.items()},
        "session_codes": dict(codes.session_codes),
        "windows": [asdict(w) for w in codes.windows],
        "saved_ns": time.time_ns(),
    }
    text = json.dumps(doc, separators=(",", ":")) + "\n"
    atomic_write(path, lambda f: f.write(text.encode("utf-8")))


def load_codes(path: Path, ref: SessionRef | None = None) -> CoderCodes:
    """A coder's codes; with ``ref``, refused (one line) unless they index that session's frames."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SessionError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise SessionError(f"{path}: not a gazewoz codes file ({e})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise SessionError(f"{path}: not a gazewoz codes file")
    if doc.get("version") != VERSION:
        raise SessionError(f"{path}: codes format version {doc.get('version')} (this gazewoz reads {VERSION})")
    try:
        got = SessionRef(**{k: v for k, v in doc["session"].items() if k != "legacy_ids"})
        if ref is not None:
            ref.check(got, str(path))
        scheme = parse_scheme(doc["scheme"], f"{path}: scheme")
        tracks = {g.name: from_runs(got.n_frames, doc["tracks"].get(g.name, [])) for g in scheme.frame_groups}
        session_codes = {str(k): str(v) for k, v in doc.get("session_codes", {}).items()}
        for g, v in session_codes.items():
            scheme.group(g).index(v)
        windows = tuple(WindowDecision(**w) for w in doc.get("windows", []))
        return CoderCodes(str(doc["coder"]), scheme, got.n_frames, tracks, session_codes, windows)
    except SessionError:
        raise
    except (KeyError, TypeError, ValueError) as e:
        raise SessionError(f"{path}: damaged codes file ({type(e).__name__}: {e})") from None


def load_all(session: Path, ref: SessionRef | None = None) -> list[CoderCodes]:
    return [load_codes(p, ref) for p in find_sidecars(session).values()]


def refuse_repeats(sessions: Iterable[tuple[Path, str]]) -> None:
    """One line (SessionError) where a session is given twice, by the same path, another name or a
    copy of the file (its session id): pooled frames would count it twice."""
    seen: dict[str, Path] = {}
    for path, session_id in sessions:
        if session_id in seen:
            same = "given twice" if Path(path) == seen[session_id] else f"the same session as {seen[session_id]}"
            raise SessionError(f"{path}: {same} (session id {session_id}); each session counts once")
        seen[session_id] = Path(path)


def session_id(path: Path) -> str:
    """The id of the session in ``path`` (``Session.session_id``)."""
    with Session.open(path) as s:
        return s.session_id
