"""Human codes: the coding scheme (a TOML file) and one coder's codes of one session.

Scheme format (``pipelines/annotation/schemes/thesis.toml`` is the built-in default, the thesis' scheme)::

    name = "thesis"                  # required
    description = "..."              # optional
    [[groups]]                       # one table per code group
    name = "gaze"                    # required, lower-case identifier: the CSV's `group`
    label = "Gaze target"            # required
    scope = "frame"                  # "frame" (default): a state code per frame; "session": one per session
    [[groups.codes]]
    name = "robot"                   # required, lower-case identifier: the CSV's `code`
    label = "Robot"                  # required
    hotkey = "s"                     # one key a-z / 0-9, unique in the scheme (optional for session codes)
    looking = true                   # optional: this code means Looking (L) / Not Looking (!L)

Codes within a group are mutually exclusive. A frame code is a *state*: it holds until changed
(``coding`` carries the current code onto every frame the coder steps over). A group whose codes
carry ``looking`` yields Looking / Not Looking per frame (thesis: robot ⇒ L, anything else ⇒ !L).

A coder's codes (``CoderCodes``) are dense per-frame tracks: for each frame group an int16 array of
code indices (-1: not coded) and an int8 array of sources (``SOURCES``). ``tidy_rows`` and
``from_rows`` convert to and from the tidy one-row-per-frame table of the CSV interchange.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from pipelines._toml import IDENT_RE, SLUG_RE, Table, builtin_files, read_toml, resolve

SOURCES = ("manual", "prefill_confirmed", "prefill_changed")
"""Where a stored code came from: typed by the coder, or a pipeline prefill they confirmed or changed."""
UNCODED = -1
CODE_HOTKEYS = "abcdefghijklmnopqrstuvwxyz0123456789"
"""Keys a scheme may bind a code to on the coding page."""
Scope = Literal["frame", "session"]


@dataclass(frozen=True)
class Code:
    name: str
    label: str
    hotkey: str = ""
    looking: bool | None = None


@dataclass(frozen=True)
class CodeGroup:
    name: str
    label: str
    codes: tuple[Code, ...]
    scope: Scope = "frame"

    def __post_init__(self) -> None:
        names = [c.name for c in self.codes]
        if len(set(names)) != len(names):
            raise ValueError(f"group '{self.name}': code names repeat")
        if not self.codes:
            raise ValueError(f"group '{self.name}': no codes")
        if self.scope not in ("frame", "session"):
            raise ValueError(f"group '{self.name}': scope must be 'frame' or 'session', got {self.scope!r}")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.codes)

    def index(self, code: str) -> int:
        try:
            return self.names.index(code)
        except ValueError:
            raise ValueError(f"'{code}' is not a code of group '{self.name}' ({', '.join(self.names)})") from None

    @property
    def has_looking(self) -> bool:
        return any(c.looking is not None for c in self.codes)


@dataclass(frozen=True)
class Scheme:
    name: str
    groups: tuple[CodeGroup, ...]
    description: str = ""
    source: str = ""

    def __post_init__(self) -> None:
        names = [g.name for g in self.groups]
        if len(set(names)) != len(names):
            raise ValueError("group names repeat")
        keys = [c.hotkey for g in self.groups for c in g.codes if c.hotkey]
        dup = next((k for k in keys if keys.count(k) > 1), None)
        if dup is not None:
            raise ValueError(f"hotkey '{dup}' is used twice")
        if sum(g.has_looking for g in self.groups) > 1:
            raise ValueError("only one group may say which codes mean Looking")

    def group(self, name: str) -> CodeGroup:
        for g in self.groups:
            if g.name == name:
                return g
        raise ValueError(f"no code group '{name}' in scheme '{self.name}' ({', '.join(g.name for g in self.groups)})")

    @property
    def frame_groups(self) -> tuple[CodeGroup, ...]:
        return tuple(g for g in self.groups if g.scope == "frame")

    @property
    def session_groups(self) -> tuple[CodeGroup, ...]:
        return tuple(g for g in self.groups if g.scope == "session")

    @property
    def looking_group(self) -> CodeGroup | None:
        return next((g for g in self.groups if g.has_looking), None)

    def by_hotkey(self, key: str) -> tuple[CodeGroup, Code] | None:
        for g in self.groups:
            for c in g.codes:
                if c.hotkey and c.hotkey == key.lower():
                    return g, c
        return None

    def to_dict(self) -> dict[str, Any]:
        """The scheme as plain data (stored in every sidecar, so codes stay readable without the file)."""
        return {
            "name": self.name,
            "description": self.description,
            "groups": [
                {
                    "name": g.name,
                    "label": g.label,
                    "scope": g.scope,
                    "codes": [
                        {"name": c.name, "label": c.label, "hotkey": c.hotkey}
                        | ({} if c.looking is None else {"looking": c.looking})
                        for c in g.codes
                    ],
                }
                for g in self.groups
            ],
        }


def parse_scheme(data: Mapping[str, Any], source: str) -> Scheme:
    """A scheme from parsed TOML (or ``Scheme.to_dict``); ValueError naming ``source`` and the place."""
    top = Table(data, source)
    name = top.text("name", pattern=SLUG_RE)
    description = top.text("description", "")
    groups = []
    for t in top.tables("groups", required=True):
        gname = t.text("name", pattern=IDENT_RE)
        t.where = f"{source}: group '{gname}'"
        label, scope = t.text("label"), t.text("scope", "frame")
        codes = []
        for c in t.tables("codes", required=True):
            cname = c.text("name", pattern=IDENT_RE)
            c.where = f"{t.where}: code '{cname}'"
            hotkey = c.text("hotkey", "")
            if hotkey and (len(hotkey) != 1 or hotkey not in CODE_HOTKEYS):
                c.fail(f"hotkey {hotkey!r} must be one key, a-z or 0-9")
            if not hotkey and scope == "frame":
                c.fail("frame codes need a hotkey")
            looking = c.raw("looking")
            if looking is not None and not isinstance(looking, bool):
                c.fail("'looking' must be true or false")
            codes.append(Code(cname, c.text("label"), hotkey, looking))
            c.done()
        t.done()
        try:
            groups.append(CodeGroup(gname, label, tuple(codes), scope))  # type: ignore[arg-type]
        except ValueError as e:
            raise ValueError(f"{source}: {e}") from None
    top.done()
    try:
        return Scheme(name, tuple(groups), description, source)
    except ValueError as e:
        raise ValueError(f"{source}: {e}") from None


def builtin_schemes() -> dict[str, Path]:
    return builtin_files("annotation/schemes")


def load_scheme(name_or_path: str | Path = "thesis") -> Scheme:
    """A built-in scheme by name (``"thesis"``) or a scheme file."""
    path = resolve(name_or_path, builtin_schemes(), "coding scheme")
    return parse_scheme(read_toml(path), str(path))


# --------------------------------------------------------------------------------------------
# One coder's codes


@dataclass(frozen=True)
class Track:
    """One frame group's codes: ``code[i]`` indexes the group's codes (-1 not coded), ``source[i]`` SOURCES."""

    code: np.ndarray
    source: np.ndarray

    @classmethod
    def empty(cls, n_frames: int) -> Track:
        return cls(np.full(n_frames, UNCODED, np.int16), np.zeros(n_frames, np.int8))

    @property
    def coded(self) -> np.ndarray:
        return self.code != UNCODED


@dataclass(frozen=True)
class WindowDecision:
    """Thesis ch.6 window mode: one Looking / Not Looking decision on the frames before a JA cue."""

    cue_t_ns: int
    cue: str
    looking: bool
    first_frame: int
    last_frame: int


@dataclass(frozen=True)
class CoderCodes:
    coder: str
    scheme: Scheme
    n_frames: int
    tracks: Mapping[str, Track]
    session_codes: Mapping[str, str] = field(default_factory=dict)
    windows: tuple[WindowDecision, ...] = ()

    @classmethod
    def empty(cls, coder: str, scheme: Scheme, n_frames: int) -> CoderCodes:
        return cls(coder, scheme, n_frames, {g.name: Track.empty(n_frames) for g in scheme.frame_groups})

    def names(self, group: str) -> np.ndarray:
        """The group's code names per frame (object array; None where not coded)."""
        g = self.scheme.group(group)
        lut = np.array([*g.names, None], dtype=object)
        return lut[self.tracks[group].code]  # -1 picks the trailing None

    def looking(self) -> np.ndarray:
        """Per frame: 1 Looking, 0 Not Looking, -1 not coded (from the scheme's looking group)."""
        g = self.scheme.looking_group
        if g is None:
            raise ValueError(f"scheme '{self.scheme.name}' has no group that says which codes mean Looking")
        lut = np.array([{True: 1, False: 0, None: -1}[c.looking] for c in g.codes] + [-1], np.int8)
        return lut[self.tracks[g.name].code]


def runs(track: Track) -> list[tuple[int, int, int, int]]:
    """Run-length form ``[(first_frame, last_frame, code, source)]`` of the coded frames."""
    c, s = track.code.astype(np.int32), track.source.astype(np.int32)
    if len(c) == 0:
        return []
    change = np.flatnonzero((np.diff(c) != 0) | (np.diff(s) != 0)) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change - 1, [len(c) - 1]])
    return [(int(a), int(b), int(c[a]), int(s[a])) for a, b in zip(starts, ends, strict=True) if c[a] != UNCODED]


def from_runs(n_frames: int, rr: Iterable[Sequence[int]]) -> Track:
    t = Track.empty(n_frames)
    for a, b, code, source in rr:
        if not (0 <= a <= b < n_frames):
            raise ValueError(f"run {a}..{b} outside the session's {n_frames} frames")
        t.code[a : b + 1] = code
        t.source[a : b + 1] = source
    return t


@dataclass(frozen=True)
class CodeRow:
    """One row of the tidy interchange table: ``t_ns,frame,coder,group,code,source``."""

    t_ns: int
    frame: int
    coder: str
    group: str
    code: str
    source: str


def tidy_rows(codes: CoderCodes, t_ns: np.ndarray) -> list[CodeRow]:
    """One row per coded frame per frame group, in frame order within each group."""
    rows = []
    for g in codes.scheme.frame_groups:
        tr = codes.tracks[g.name]
        for i in np.flatnonzero(tr.coded):
            rows.append(
                CodeRow(int(t_ns[i]), int(i), codes.coder, g.name, g.codes[tr.code[i]].name, SOURCES[tr.source[i]])
            )
    return rows


def from_rows(rows: Iterable[CodeRow], scheme: Scheme, t_ns: np.ndarray) -> dict[str, CoderCodes]:
    """Coders' codes from tidy rows. A row's frame must agree with its ``t_ns`` (a table made for a
    different session is refused rather than misaligned); a frame coded twice in a group is refused."""
    n = len(t_ns)
    out: dict[str, dict[str, Track]] = {}
    for k, r in enumerate(rows, 1):
        if not (0 <= r.frame < n):
            raise ValueError(f"row {k}: frame {r.frame} outside the session's {n} frames")
        if int(t_ns[r.frame]) != r.t_ns:
            raise ValueError(f"row {k}: t_ns {r.t_ns} is not frame {r.frame}'s time ({int(t_ns[r.frame])})")
        g = scheme.group(r.group)
        if g.scope != "frame":
            raise ValueError(f"row {k}: group '{r.group}' is coded once per session, not per frame")
        if r.source not in SOURCES:
            raise ValueError(f"row {k}: source '{r.source}' is not one of {', '.join(SOURCES)}")
        if r.coder not in out:  # not setdefault: its default (n-frame tracks) would be built for every row
            out[r.coder] = {x.name: Track.empty(n) for x in scheme.frame_groups}
        tracks = out[r.coder]
        tr = tracks[g.name]
        if tr.code[r.frame] != UNCODED:
            raise ValueError(f"row {k}: coder '{r.coder}' codes frame {r.frame} of '{r.group}' twice")
        tr.code[r.frame] = g.index(r.code)
        tr.source[r.frame] = SOURCES.index(r.source)
    return {c: CoderCodes(c, scheme, n, tr) for c, tr in out.items()}


# --------------------------------------------------------------------------------------------
# Prefill: codes proposed by the Read pipeline, for the coder to confirm or correct


@dataclass(frozen=True)
class Prefill:
    """Per frame, the looking group's code the pipeline proposes (-1: no estimate), with the
    probability of that code (P(Looking) for a Looking code, else 1 - P(Looking))."""

    group: str
    code: np.ndarray
    confidence: np.ndarray
    yaw_deg: np.ndarray

    def review_order(self, how: Literal["confidence", "transitions"]) -> np.ndarray:
        """Frames to review: lowest confidence first, or each frame where the proposal changes."""
        has = np.flatnonzero(self.code != UNCODED)
        if how == "confidence":
            return has[np.argsort(self.confidence[has], kind="stable")]
        c = self.code[has]
        return has[np.concatenate([[True], c[1:] != c[:-1]])] if len(has) else has


def prefill_codes(
    scheme: Scheme,
    frame_t_ns: np.ndarray,
    est_t_ns: np.ndarray,
    p_looking: np.ndarray,
    target: Sequence[str],
    yaw_deg: np.ndarray,
    tolerance_ns: int = 100_000_000,
) -> Prefill:
    """Proposals for every frame from the participant's estimates (sorted by ``est_t_ns``; NaN
    P(Looking) where θ was not estimated): the nearest estimate within ``tolerance_ns``. Looking
    gives the group's Looking code; otherwise the gaze target when it names one of the group's
    codes, else ``other`` (or the group's first Not Looking code)."""
    g = scheme.looking_group
    if g is None:
        raise ValueError(f"scheme '{scheme.name}' has no group that says which codes mean Looking")
    yes = next(i for i, c in enumerate(g.codes) if c.looking)
    no_codes = [i for i, c in enumerate(g.codes) if c.looking is False]
    fallback = g.names.index("other") if "other" in g.names else no_codes[0]
    n = len(frame_t_ns)
    code = np.full(n, UNCODED, np.int16)
    conf = np.full(n, np.nan, np.float32)
    yaw = np.full(n, np.nan, np.float32)
    if len(est_t_ns) == 0:
        return Prefill(g.name, code, conf, yaw)
    j = np.clip(np.searchsorted(est_t_ns, frame_t_ns), 1, len(est_t_ns) - 1) if len(est_t_ns) > 1 else np.zeros(n, int)
    if len(est_t_ns) > 1:
        j = np.where(np.abs(est_t_ns[j - 1] - frame_t_ns) <= np.abs(est_t_ns[j] - frame_t_ns), j - 1, j)
    near = (np.abs(est_t_ns[j] - frame_t_ns) <= tolerance_ns) & np.isfinite(p_looking[j])
    for i in np.flatnonzero(near):
        p = float(p_looking[j[i]])
        if p >= 0.5:
            code[i], conf[i] = yes, p
        else:
            t = target[j[i]]
            code[i] = g.names.index(t) if t in g.names and g.codes[g.names.index(t)].looking is False else fallback
            conf[i] = 1.0 - p
        yaw[i] = yaw_deg[j[i]]
    return Prefill(g.name, code, conf, yaw)
