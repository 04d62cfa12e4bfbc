"""Coders' codes in other tools' files: tidy CSV (read and write), ELAN ``.eaf`` (write and read
back) and BORIS's events table (write; the BORIS project is ``pipelines.session.boris``).

Every function takes the session's frame times ``t_ns`` (one per frame, increasing, ns since the
epoch) next to the codes: files carry times, the codes are per frame, and the frame times are what
maps one to the other. Bad input raises ``InterchangeError`` (a ``ValueError`` and a
``SessionError``): one line naming the file and the line, tier or row. Writes are atomic: a temp file
in the same folder, fsync, ``os.replace`` (a crash leaves the old file or the new one, never half).

**Tidy CSV**: exactly the columns ``t_ns,frame,coder,group,code,source``, one row per coded frame
per coder per frame group (``pipelines.annotation.codes.tidy_rows``), and ``session_id`` last where the
session's id is given (gazewoz's exports always give it). Reading checks every row against the
scheme and the session (``t_ns`` must be its frame's time, ``session_id`` where present must be
the session's) and refuses a frame coded twice. A coder with no coded frame has no rows, so is not
read back. Exact round trip, sources included.

**ELAN**: one tier per coder per frame group, id ``coder/group`` (ANNOTATOR = the coder), with
a controlled vocabulary of the group's code names; one annotation per run of equal code and source.
Times are integer milliseconds from the session's first frame ``t_ns[0]``:
``ms(i) = round((t_ns[i] − t_ns[0]) / 1e6)``. A run of frames a..b is the annotation
``[ms(a), ms(b + 1))``; the last frame ends one median frame interval after its start. Reading maps
an annotation ``[start, end)`` back to the frames with ``start <= ms(i) < end``, which gives exactly
the frames written (needs frames >= 1 ms apart, checked on writing). The header stores
``gazewoz_t0_ns``, ``gazewoz_n_frames`` and ``gazewoz_session_id``; reading refuses a file made for
another session. The
source of each annotation is kept on a dependent tier ``coder/group/source``
(Symbolic_Association), so the round trip is exact for sources too; a file without it (made in
ELAN) reads as ``manual``. Tiers without a ``/`` (other annotation) are ignored; an annotation
that covers no frame, overlaps another, or holds a value not in the scheme is refused.

**BORIS**: a BORIS project (``.boris``) in ``pipelines.session.boris`` (written and read back);
here its flat tabular events export (BORIS 7's "Export events" layout) with the columns
``BORIS_COLUMNS``: each coder is one observation (``Observation id`` = ``observation_id/coder``),
each run a state event as a START and a STOP row (``Behavior`` = code, ``Behavioral category`` =
group, ``Comment`` on START = the source), ``Time`` in seconds from the first frame, 3 decimals;
``Observation date`` is the first frame's time (UTC), ``Total length`` the session's, ``FPS`` from
the median frame interval; ``Description`` names the session's id.
STOP is at the start of the frame after the run (the state holds until changed), so the next
code's START has the same time and is listed after it. BORIS 8 and later export more columns
(``Observation duration``, ``Media duration (s)``, ``Behavior type`` for START/STOP, ...);
the analysis columns keep their names.
"""

from __future__ import annotations

import csv
import io
import mimetypes
import re
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any

import numpy as np

from pipelines.annotation.codes import (
    SOURCES,
    CodeGroup,
    CoderCodes,
    CodeRow,
    Scheme,
    Track,
    from_rows,
    runs,
    tidy_rows,
)
from pipelines.session.atomic import atomic_path, atomic_write
from pipelines.session.errors import SessionError

CSV_COLUMNS = ("t_ns", "frame", "coder", "group", "code", "source")
SESSION_COLUMN = "session_id"
BORIS_COLUMNS = (
    "Observation id",
    "Observation date",
    "Description",
    "Media file",
    "Total length",
    "FPS",
    "Subject",
    "Behavior",
    "Behavioral category",
    "Comment",
    "Status",
    "Time",
)
EAF_FORMAT = "1"
_INT_RE = re.compile(r"-?[0-9]+")


class InterchangeError(SessionError, ValueError):
    """A codes file cannot be read or written: one line naming the file and the place."""


# --------------------------------------------------------------------------------------------
# Shared


def _as_list(codes: CoderCodes | Sequence[CoderCodes]) -> list[CoderCodes]:
    out = [codes] if isinstance(codes, CoderCodes) else list(codes)
    if not out:
        raise ValueError("no coders' codes to write")
    names = [c.coder for c in out]
    if len(set(names)) != len(names):
        raise ValueError(f"a coder is given twice ({', '.join(names)})")
    for c in out[1:]:
        if c.scheme.groups != out[0].scheme.groups or c.n_frames != out[0].n_frames:
            raise ValueError(f"coders '{out[0].coder}' and '{c.coder}' are not codes of one session and scheme")
    return out


def _frame_times(t_ns: Any, n_frames: int | None, where: str) -> np.ndarray:
    t = np.asarray(t_ns)
    if t.ndim != 1 or (t.size and t.dtype.kind not in "iu"):
        raise ValueError(f"{where}: frame times must be a 1-D integer array (ns), got {t.dtype} {t.shape}")
    if n_frames is not None and len(t) != n_frames:
        raise ValueError(f"{where}: {len(t)} frame times for codes of {n_frames} frames")
    if len(t) > 1 and not (np.diff(t) > 0).all():
        raise ValueError(f"{where}: frame times must increase")
    return t.astype(np.int64)


def _frame_step_ns(t: np.ndarray) -> int:
    """The session's usual frame interval: how long the last frame's code lasts."""
    return int(np.median(np.diff(t))) if len(t) > 1 else 0


# --------------------------------------------------------------------------------------------
# Tidy CSV


def write_csv(
    path: str | Path, codes: CoderCodes | Sequence[CoderCodes], t_ns: Any, session_id: str | None = None
) -> None:
    """The coders' codes as the tidy table ``t_ns,frame,coder,group,code,source`` (atomically), with
    a last column ``session_id`` when it is given."""
    coders = _as_list(codes)
    t = _frame_times(t_ns, coders[0].n_frames, str(path))
    tail = () if session_id is None else (session_id,)

    def write(f: IO[bytes]) -> None:
        text = io.TextIOWrapper(f, encoding="utf-8", newline="", write_through=False)
        w = csv.writer(text, lineterminator="\n")
        w.writerow(CSV_COLUMNS + (() if session_id is None else (SESSION_COLUMN,)))
        for c in coders:
            w.writerows((r.t_ns, r.frame, r.coder, r.group, r.code, r.source, *tail) for r in tidy_rows(c, t))
        text.flush()
        text.detach()  # leave the binary file open for the fsync

    atomic_write(path, write)


def read_csv_rows(path: str | Path) -> tuple[list[CodeRow], list[int], set[str]]:
    """The rows of a tidy CSV, the file line of each and the session ids it names (none without a
    ``session_id`` column), with the table's shape checked (columns, six or seven fields a row,
    integer ``t_ns`` and ``frame``, a coder name); not yet against a scheme."""
    path = Path(path)
    rows: list[CodeRow] = []
    lines: list[int] = []
    session_ids: set[str] = set()

    def fail(line: int, msg: str) -> InterchangeError:
        return InterchangeError(f"{path}: line {line}: {msg}")

    try:
        with open(path, encoding="utf-8-sig", newline="") as f:
            reader = csv.reader(f, strict=True)
            line = 1  # where the record being read starts (a quoted field may span lines)
            try:
                header = next(reader, None)
                if header is None:
                    raise InterchangeError(f"{path}: empty file, expected the header {','.join(CSV_COLUMNS)}")
                columns = tuple(h.strip() for h in header)
                if columns not in (CSV_COLUMNS, (*CSV_COLUMNS, SESSION_COLUMN)):
                    raise fail(1, f"the columns must be exactly {','.join(CSV_COLUMNS)}, got {','.join(header)}")
                while True:
                    line = reader.line_num + 1
                    fields = next(reader, None)
                    if fields is None:
                        break
                    if len(fields) != len(columns):
                        if not fields:
                            continue  # a blank line
                        raise fail(line, f"{len(columns)} fields expected, got {len(fields)}")
                    if len(columns) > len(CSV_COLUMNS):
                        session_ids.add(fields.pop().strip())
                    t_txt, frame_txt, coder, group, code, source = fields
                    try:
                        row = CodeRow(int(t_txt), int(frame_txt), coder, group, code, source)
                    except ValueError:
                        bad = ("t_ns", t_txt) if not _INT_RE.fullmatch(t_txt.strip()) else ("frame", frame_txt)
                        raise fail(line, f"{bad[0]} {bad[1]!r} is not an integer") from None
                    if not coder:
                        raise fail(line, "empty coder name")
                    rows.append(row)
                    lines.append(line)
            except csv.Error as e:
                raise fail(line, f"not CSV ({e})") from None
    except FileNotFoundError:
        raise InterchangeError(f"{path}: no such file") from None
    except UnicodeDecodeError:
        raise InterchangeError(f"{path}: not UTF-8 text") from None
    except IsADirectoryError:
        raise InterchangeError(f"{path}: is a folder, not a CSV file") from None
    return rows, lines, session_ids


def _check_session(path: Path, named: set[str], session_id: str | None) -> None:
    if session_id is not None and named - {session_id}:
        other = sorted(named - {session_id})[0]
        raise InterchangeError(f"{path}: made for another session (session id {other}; this one is {session_id})")


def read_csv(path: str | Path, scheme: Scheme, t_ns: Any, session_id: str | None = None) -> dict[str, CoderCodes]:
    """Coders' codes from a tidy CSV of this session: every row checked against the scheme, the
    frame times and, where the table names one, ``session_id`` (a table made for another session
    is refused, not misaligned)."""
    path = Path(path)
    t = _frame_times(t_ns, None, str(path))
    rows, lines, named = read_csv_rows(path)
    _check_session(path, named, session_id)
    n = len(t)
    times = t.tolist()  # Python ints: one comparison per row, no numpy scalar each time
    groups = {g.name: (g, frozenset(g.names)) for g in scheme.groups}
    sources = frozenset(SOURCES)
    seen: set[tuple[str, str, int]] = set()
    for r, line in zip(rows, lines, strict=True):
        where = f"{path}: line {line}"
        if r.group not in groups:
            names = ", ".join(g.name for g in scheme.frame_groups)
            raise InterchangeError(f"{where}: no code group '{r.group}' in scheme '{scheme.name}' ({names})")
        g, codes = groups[r.group]
        if g.scope != "frame":
            raise InterchangeError(f"{where}: group '{r.group}' is coded once per session, not per frame")
        if r.code not in codes:
            raise InterchangeError(f"{where}: '{r.code}' is not a code of group '{g.name}' ({', '.join(g.names)})")
        if r.source not in sources:
            raise InterchangeError(f"{where}: source '{r.source}' is not one of {', '.join(SOURCES)}")
        if not (0 <= r.frame < n):
            raise InterchangeError(f"{where}: frame {r.frame} outside the session's {n} frames")
        if times[r.frame] != r.t_ns:
            raise InterchangeError(f"{where}: t_ns {r.t_ns} is not frame {r.frame}'s time ({times[r.frame]})")
        key = (r.coder, r.group, r.frame)
        if key in seen:
            raise InterchangeError(f"{where}: coder '{r.coder}' codes frame {r.frame} of '{r.group}' twice")
        seen.add(key)
    try:
        return from_rows(rows, scheme, t)
    except ValueError as e:  # checked above; kept so that a future check still names the line
        m = re.match(r"row (\d+): (.*)", str(e))
        raise InterchangeError(f"{path}: line {lines[int(m[1]) - 1]}: {m[2]}" if m else f"{path}: {e}") from None


# --------------------------------------------------------------------------------------------
# ELAN


def _frame_ms(t: np.ndarray, where: str) -> tuple[np.ndarray, int]:
    """Frame start times in ms from the first frame, and where the last frame ends."""
    ms = (t - t[0] + 500_000) // 1_000_000
    if len(ms) > 1 and not (np.diff(ms) > 0).all():
        i = int(np.flatnonzero(np.diff(ms) <= 0)[0])
        raise ValueError(f"{where}: frames {i} and {i + 1} are under 1 ms apart; ELAN times cannot tell them apart")
    step = max(1, round(_frame_step_ns(t) / 1e6))
    return ms, int(ms[-1]) + step


def _source_tier(tier: str) -> str:
    return f"{tier}/source"


def write_eaf(
    path: str | Path,
    codes: CoderCodes | Sequence[CoderCodes],
    t_ns: Any,
    *,
    media: str | None = None,
    relative_media: str | None = None,
    session_id: str | None = None,
) -> None:
    """The coders' codes as an ELAN file (atomically): tiers ``coder/group`` with their sources on
    ``coder/group/source``; ``media`` (a URL, ELAN's ``MEDIA_URL``) optionally links the session's
    video, ``relative_media`` its URL relative to the file (``RELATIVE_MEDIA_URL``, which ELAN
    tries first when the folder has moved); the video's time 0 is the file's."""
    import pympi

    coders = _as_list(codes)
    where = str(path)
    t = _frame_times(t_ns, coders[0].n_frames, where)
    if len(t) == 0:
        raise ValueError(f"{where}: a session without frames has nothing to annotate")
    ms, last_end = _frame_ms(t, where)
    scheme = coders[0].scheme
    eaf = pympi.Elan.Eaf(author="gazewoz")
    eaf.remove_tier("default")
    eaf.header = {"MEDIA_FILE": "", "TIME_UNITS": "milliseconds"}
    if media is not None:
        eaf.add_linked_file(media, relpath=relative_media, mimetype=mimetypes.guess_type(media)[0] or "video/*")
    for key, value in (
        ("gazewoz_format", EAF_FORMAT),
        ("gazewoz_t0_ns", str(int(t[0]))),
        ("gazewoz_n_frames", str(len(t))),
        ("gazewoz_scheme", scheme.name),
        *([] if session_id is None else [("gazewoz_session_id", session_id)]),
    ):
        eaf.add_property(key, value)
    eaf.add_language("und", "http://cdb.iso.org/lg/CDB-00130975-001", "undetermined (und)")
    eaf.add_controlled_vocabulary("source")
    for s in SOURCES:
        eaf.add_cv_entry("source", s, [(s, "und", None)])
    eaf.add_linguistic_type("gazewoz-source", constraints="Symbolic_Association", timealignable=False)
    eaf.linguistic_types["gazewoz-source"]["CONTROLLED_VOCABULARY_REF"] = "source"
    for g in scheme.frame_groups:
        eaf.add_controlled_vocabulary(g.name)
        for c in g.codes:
            eaf.add_cv_entry(g.name, c.name, [(c.name, "und", c.label)])
        eaf.add_linguistic_type(f"gazewoz-{g.name}")
        eaf.linguistic_types[f"gazewoz-{g.name}"]["CONTROLLED_VOCABULARY_REF"] = g.name
    n = len(t)
    for c in coders:
        for g in scheme.frame_groups:
            tier, src = f"{c.coder}/{g.name}", _source_tier(f"{c.coder}/{g.name}")
            eaf.add_tier(tier, ling=f"gazewoz-{g.name}", ann=c.coder)
            eaf.add_tier(src, ling="gazewoz-source", parent=tier, ann=c.coder)
            for first, last, code, source in runs(c.tracks[g.name]):
                end = int(ms[last + 1]) if last + 1 < n else last_end
                eaf.add_annotation(tier, int(ms[first]), end, g.codes[code].name)
                # pympi's add_ref_annotation searches the parent tier on every call (quadratic in the
                # runs); the parent is the annotation just added, so link it directly through the
                # documented ``tiers`` structure: {tier: (aligned {id: ...}, refs {id: (parent, value,
                # previous, svg)}, attributes, ordinal)}.
                parent = next(reversed(eaf.tiers[tier][0]))
                rid = eaf.generate_annotation_id()
                eaf.annotations[rid] = src
                eaf.tiers[src][1][rid] = (parent, SOURCES[source], None, None)
    # ELAN numbers the annotations a coder adds after lastUsedAnnotation; pympi leaves it at 0.
    eaf.properties = [(k, v) for k, v in eaf.properties if k != "lastUsedAnnotation"]
    eaf.properties.insert(0, ("lastUsedAnnotation", eaf.maxaid))
    data = pympi.Elan.to_string(eaf, encoding="UTF-8")
    atomic_write(path, lambda f: f.write(data))


def _tier_frames(
    where: str, group: CodeGroup, anns: list[tuple[int, int, str]], ms: np.ndarray
) -> list[tuple[int, int, int, int, int]]:
    """(first frame, last frame, code, start ms, end ms) per annotation, in time order."""
    out = []
    prev_end = None
    for start, end, value in sorted(anns):
        value = (value or "").strip()
        at = f"{where}: annotation {start}-{end} ms"
        if value not in group.names:
            raise InterchangeError(f"{at}: '{value}' is not a code of group '{group.name}' ({', '.join(group.names)})")
        if prev_end is not None and start < prev_end:
            raise InterchangeError(f"{at}: overlaps the annotation before it (codes in a group are exclusive)")
        lo, hi = int(np.searchsorted(ms, start, "left")), int(np.searchsorted(ms, end, "left"))
        if hi <= lo:
            raise InterchangeError(f"{at}: covers no frame of the session")
        out.append((lo, hi - 1, group.index(value), start, end))
        prev_end = end
    return out


def read_eaf(path: str | Path, scheme: Scheme, t_ns: Any, session_id: str | None = None) -> dict[str, CoderCodes]:
    """Coders' codes from an ELAN file of this session (see the module doc for the mapping)."""
    import pympi

    path = Path(path)
    t = _frame_times(t_ns, None, str(path))
    if not path.is_file():
        raise InterchangeError(f"{path}: no such file")
    try:
        eaf = pympi.Elan.Eaf(str(path), suppress_version_warning=True)
    except Exception as e:  # pympi raises bare Exceptions and XML / key errors alike
        raise InterchangeError(f"{path}: not an ELAN .eaf file ({type(e).__name__}: {e})".splitlines()[0]) from None
    units = eaf.header.get("TIME_UNITS", "milliseconds")
    if units != "milliseconds":
        raise InterchangeError(f"{path}: time units '{units}', only milliseconds are read")
    props = dict(eaf.get_properties())
    _check_session(path, {props["gazewoz_session_id"]} if "gazewoz_session_id" in props else set(), session_id)
    if "gazewoz_t0_ns" in props and props["gazewoz_t0_ns"] != str(int(t[0]) if len(t) else ""):
        raise InterchangeError(
            f"{path}: made for a session whose first frame is at {props['gazewoz_t0_ns']} ns, not this one's"
            f" ({int(t[0]) if len(t) else 'no frames'})"
        )
    if "gazewoz_n_frames" in props and props["gazewoz_n_frames"] != str(len(t)):
        raise InterchangeError(f"{path}: made for a session of {props['gazewoz_n_frames']} frames, not {len(t)}")
    ms, _ = _frame_ms(t, str(path)) if len(t) else (np.zeros(0, np.int64), 0)
    frame_groups = {g.name: g for g in scheme.frame_groups}
    tracks: dict[str, dict[str, Track]] = {}
    for tier in eaf.get_tier_names():
        params = eaf.get_parameters_for_tier(tier)
        if params.get("PARENT_REF") or "/" not in tier:
            continue  # source tiers are read with their parent; tiers without '/' are not gazewoz codes
        coder, gname = tier.rsplit("/", 1)
        where = f"{path}: tier '{tier}'"
        if gname not in frame_groups:
            raise InterchangeError(f"{where}: no frame group '{gname}' in scheme '{scheme.name}'")
        if not coder:
            raise InterchangeError(f"{where}: empty coder name")
        g = frame_groups[gname]
        if eaf.tiers[tier][1]:
            raise InterchangeError(f"{where}: holds reference annotations, not time-aligned codes")
        spans = _tier_frames(where, g, eaf.get_annotation_data_for_tier(tier), ms)
        sources: dict[tuple[int, int], str] = {}
        src = _source_tier(tier)
        if src in eaf.tiers:
            for start, end, value, _parent_value in eaf.get_ref_annotation_data_for_tier(src):
                value = (value or "").strip()
                if value not in SOURCES:
                    raise InterchangeError(
                        f"{path}: tier '{src}': annotation {start}-{end} ms: source '{value}' is not one of "
                        f"{', '.join(SOURCES)}"
                    )
                sources[(start, end)] = value
        tr = tracks.setdefault(coder, {x: Track.empty(len(t)) for x in frame_groups})[gname]
        for first, last, code, start, end in spans:
            tr.code[first : last + 1] = code
            tr.source[first : last + 1] = SOURCES.index(sources.get((start, end), "manual"))
    return {c: CoderCodes(c, scheme, len(t), tr) for c, tr in tracks.items()}


# --------------------------------------------------------------------------------------------
# BORIS


def boris_events(
    codes: CoderCodes | Sequence[CoderCodes],
    t_ns: Any,
    *,
    observation_id: str,
    media_file: str = "",
    description: str = "",
    subject: str = "",
) -> list[dict[str, str]]:
    """Rows of the BORIS events table (``BORIS_COLUMNS``): per coder, per run, START and STOP."""
    coders = _as_list(codes)
    t = _frame_times(t_ns, coders[0].n_frames, observation_id)
    n = len(t)
    if n == 0:
        return []
    step = _frame_step_ns(t)
    t0 = int(t[0])
    end_ns = int(t[-1]) + step
    common = {
        "Observation date": datetime.fromtimestamp(t0 / 1e9, UTC).strftime("%Y-%m-%d %H:%M:%S"),
        "Description": description,
        "Media file": media_file,
        "Total length": f"{(end_ns - t0) / 1e9:.3f}",
        "FPS": f"{1e9 / step:.3f}" if step else "NA",
        "Subject": subject,
    }
    out: list[dict[str, str]] = []
    for c in coders:
        obs = f"{observation_id}/{c.coder}"
        rows: list[tuple[tuple[int, int, int], dict[str, str]]] = []
        for gi, g in enumerate(c.scheme.frame_groups):
            for first, last, code, source in runs(c.tracks[g.name]):
                start = int(t[first])
                stop = int(t[last + 1]) if last + 1 < n else end_ns
                # Time order; at one instant a STOP (rank 0) before the START (1) it makes way for,
                # but a zero-length event (a one-frame session) stops after it starts (2).
                for status, when, rank, comment in (
                    ("START", start, 1, SOURCES[source]),
                    ("STOP", stop, 0 if stop > start else 2, ""),
                ):
                    row = {"Observation id": obs, **common, "Behavior": g.codes[code].name}
                    row |= {"Behavioral category": g.name, "Comment": comment, "Status": status}
                    row["Time"] = f"{(when - t0) / 1e9:.3f}"
                    rows.append(((when, rank, gi), row))
        out += [row for _, row in sorted(rows, key=lambda r: r[0])]
    return out


def write_boris(
    path: str | Path,
    codes: CoderCodes | Sequence[CoderCodes],
    t_ns: Any,
    *,
    observation_id: str,
    media_file: str = "",
    description: str = "",
    subject: str = "",
) -> None:
    """The BORIS events table as CSV (atomically); see ``boris_events``."""
    rows = boris_events(
        codes, t_ns, observation_id=observation_id, media_file=media_file, description=description, subject=subject
    )

    def write(f: IO[bytes]) -> None:
        text = io.TextIOWrapper(f, encoding="utf-8", newline="")
        w = csv.DictWriter(text, fieldnames=BORIS_COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
        text.flush()
        text.detach()

    atomic_write(path, write)


__all__ = [
    "BORIS_COLUMNS",
    "CSV_COLUMNS",
    "SESSION_COLUMN",
    "InterchangeError",
    "atomic_path",
    "atomic_write",
    "boris_events",
    "read_csv",
    "read_csv_rows",
    "read_eaf",
    "write_boris",
    "write_csv",
    "write_eaf",
]
