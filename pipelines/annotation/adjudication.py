"""Adjudicating coders' disagreements: episodes to walk, decisions on them, the consensus they make.

An **episode** (``Episode``) is a run of consecutive frames of one frame group on which the coders
differ (at least two coded the frame, with different codes) and each coder's code stays the same,
so "take ann's code" or "it is ``robot``" settles all of it. ``disagreement_episodes`` lists them
in group and frame order; with ``tolerance`` N, frames where coders differ only in where a boundary
lies within ±N frames are left out (``agreement.differing``).

A **decision** (``Decision``) settles one episode (or a part of one: the episodes of a tolerance
listing lie inside those at tolerance 0): the adjudicator ``decided_by`` takes one ``coder``'s code
or names a ``code``. ``take`` makes the decisions "this coder's code" for many episodes at once;
``read_choices`` reads an adjudicator's choices from the CSV ``episodes_csv`` writes (its ``chosen``
column filled in with a coder's or a code's name).

The **consensus** (``adjudicate``): a frame on which every coder who coded it gave the same code
keeps that code; a decided frame gets the decision's code (a later decision over an earlier one);
an undecided disagreement frame stays uncoded (-1) and is in ``Consensus.open``. Session codes and
JA-window decisions are kept where the coders who gave one agree. Saved like a coder's sidecar as
``SESSION.codes.consensus.json`` (``CONSENSUS``: the reserved name no coder's sidecar takes), with
``Consensus.to_dict()`` under ``"adjudication"``: every decision with its ``decided_by``, the coders
it was between (``from_coders``) and what each had coded.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipelines.annotation.agreement import _check_coders, differing
from pipelines.annotation.codes import UNCODED, CoderCodes, Track, WindowDecision

CONSENSUS = "consensus"
"""The consensus' coder name (and sidecar: ``SESSION.codes.consensus.json``)."""
CHOSEN = "chosen"
"""The episodes CSV's column for the adjudicator's choice: a coder's name or a code's."""
EPISODE_COLUMNS = ("group", "first_frame", "last_frame", "first_t_ns", "last_t_ns", "n_frames")
CODE_COLUMN = "code."  # + coder: that coder's code in the episode ("" where not coded)


@dataclass(frozen=True)
class Episode:
    """Frames ``first_frame`` .. ``last_frame`` (inclusive) of ``group`` where the coders differ;
    ``codes``: (coder, code name, None where that coder did not code), every coder given."""

    group: str
    first_frame: int
    last_frame: int
    first_t_ns: int
    last_t_ns: int
    codes: tuple[tuple[str, str | None], ...]

    @property
    def n_frames(self) -> int:
        return self.last_frame - self.first_frame + 1

    @property
    def coders(self) -> tuple[str, ...]:
        """The coders who coded the episode's frames (between whose codes it is decided)."""
        return tuple(c for c, code in self.codes if code is not None)

    def code_of(self, coder: str) -> str | None:
        for c, code in self.codes:
            if c == coder:
                return code
        raise ValueError(f"no coder {coder!r} in this episode ({', '.join(c for c, _ in self.codes)})")

    def describe(self) -> str:
        codes = ", ".join(f"{c} {code or '(not coded)'}" for c, code in self.codes)
        return f"{self.group} frames {self.first_frame}-{self.last_frame}: {codes}"


@dataclass(frozen=True)
class Decision:
    """The adjudicator ``decided_by`` settles ``episode``: ``coder``'s code, or ``code``, not both."""

    episode: Episode
    decided_by: str
    coder: str | None = None
    code: str | None = None
    decided_ns: int = 0

    def __post_init__(self) -> None:
        if (self.coder is None) == (self.code is None):
            raise ValueError("a decision takes one coder's code or names one code, not both or neither")
        if not self.decided_by:
            raise ValueError("a decision says who decided it")
        if self.coder is not None and self.episode.code_of(self.coder) is None:
            raise ValueError(f"coder {self.coder!r} did not code {self.episode.describe()}")

    @property
    def chosen(self) -> str:
        """The code the episode's frames get."""
        return self.code if self.code is not None else str(self.episode.code_of(str(self.coder)))

    def to_dict(self) -> dict[str, Any]:
        e = self.episode
        return {
            "group": e.group,
            "first_frame": e.first_frame,
            "last_frame": e.last_frame,
            "first_t_ns": e.first_t_ns,
            "last_t_ns": e.last_t_ns,
            "codes": dict(e.codes),
            "from_coders": list(e.coders),
            "code": self.chosen,
            "coder": self.coder,
            "decided_by": self.decided_by,
            "decided_ns": self.decided_ns,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Decision:
        codes = tuple((str(c), None if v is None else str(v)) for c, v in d["codes"].items())
        frames = (int(d["first_frame"]), int(d["last_frame"]), int(d["first_t_ns"]), int(d["last_t_ns"]))
        e = Episode(str(d["group"]), *frames, codes)
        coder = d.get("coder")
        return cls(
            e,
            str(d["decided_by"]),
            None if coder is None else str(coder),
            None if coder is not None else str(d["code"]),
            int(d.get("decided_ns", 0)),
        )


@dataclass(frozen=True)
class Consensus:
    """The adjudicated codes (coder ``consensus``), the decisions they carry, the episodes still open."""

    codes: CoderCodes
    coders: tuple[str, ...]
    decisions: tuple[Decision, ...]
    open: tuple[Episode, ...] = field(default=())

    def to_dict(self) -> dict[str, Any]:
        """What the consensus sidecar keeps under ``"adjudication"``."""
        return {
            "coders": list(self.coders),
            "decisions": [d.to_dict() for d in self.decisions],
            "open_episodes": len(self.open),
            "open_frames": sum(e.n_frames for e in self.open),
        }


def decisions_from_dict(doc: Mapping[str, Any]) -> tuple[Decision, ...]:
    """The decisions of a ``Consensus.to_dict()`` (a consensus sidecar's ``"adjudication"``)."""
    return tuple(Decision.from_dict(d) for d in doc.get("decisions", []))


# --------------------------------------------------------------------------------------------
# Episodes


def _labels(coders: Sequence[CoderCodes], group: str) -> np.ndarray:
    return np.stack([c.tracks[group].code for c in coders]).astype(np.int64)


def _groups(coders: Sequence[CoderCodes], group: str | None) -> list[str]:
    scheme = coders[0].scheme
    if group is None:
        return [g.name for g in scheme.frame_groups]
    if scheme.group(group).scope != "frame":
        raise ValueError(f"group '{group}' is coded once per session, not per frame")
    return [group]


def _check_times(coders: Sequence[CoderCodes], t_ns: np.ndarray) -> np.ndarray:
    t = np.asarray(t_ns, np.int64)
    if t.shape != (coders[0].n_frames,):
        raise ValueError(f"{t.shape[0] if t.ndim else 0} frame times for {coders[0].n_frames} frames")
    return t


def _episode(coders: Sequence[CoderCodes], group: str, x: np.ndarray, t: np.ndarray, a: int, b: int) -> Episode:
    names = coders[0].scheme.group(group).names
    codes = tuple((c.coder, None if x[i, a] < 0 else names[x[i, a]]) for i, c in enumerate(coders))
    return Episode(group, a, b, int(t[a]), int(t[b]), codes)


def disagreement_episodes(
    coders: Sequence[CoderCodes],
    t_ns: np.ndarray,
    group: str | None = None,
    tolerance: int = 0,
    decided: Mapping[str, np.ndarray] | None = None,
) -> tuple[Episode, ...]:
    """The episodes of every frame group (or ``group``), in group then frame order.

    ``t_ns``: each frame's time. ``tolerance``: leave out boundary differences within ±N frames.
    ``decided``: group -> per-frame mask of frames already settled (left out: the open episodes).
    """
    _check_coders(coders)
    t = _check_times(coders, t_ns)
    out = []
    for g in _groups(coders, group):
        x = _labels(coders, g)
        mask = differing(list(x), tolerance)
        if decided is not None and g in decided:
            mask &= ~np.asarray(decided[g], bool)
        if not mask.any():
            continue
        # A run starts where the mask starts, or where any coder's code changes inside it.
        change = np.concatenate([[True], (x[:, 1:] != x[:, :-1]).any(axis=0) | ~mask[:-1]])
        starts = np.flatnonzero(mask & change)
        ends = np.flatnonzero(mask & np.concatenate([change[1:] | ~mask[1:], [True]]))
        out += [_episode(coders, g, x, t, int(a), int(b)) for a, b in zip(starts, ends, strict=True)]
    return tuple(out)


def episode_at(coders: Sequence[CoderCodes], t_ns: np.ndarray, group: str, first: int, last: int) -> Episode:
    """The frames ``first`` .. ``last`` of ``group`` as an episode of these codes; ValueError unless
    the coders differ on every one of them with the same codes (so one decision settles them)."""
    _check_coders(coders)
    t = _check_times(coders, t_ns)
    _groups(coders, group)
    if not (0 <= first <= last < len(t)):
        raise ValueError(f"frames {first}-{last} are outside the session's {len(t)} frames")
    x = _labels(coders, group)
    span = x[:, first : last + 1]
    if not differing(list(span)).all() or (span != span[:, :1]).any():
        raise ValueError(f"{group} frames {first}-{last}: not one disagreement episode of the coders' codes now")
    return _episode(coders, group, x, t, first, last)


def take(episodes: Iterable[Episode], coder: str, decided_by: str, decided_ns: int = 0) -> tuple[Decision, ...]:
    """Decisions "``coder``'s code" for each of ``episodes`` the coder coded (the others stay open)."""
    return tuple(Decision(e, decided_by, coder=coder, decided_ns=decided_ns) for e in episodes if e.code_of(coder))


# --------------------------------------------------------------------------------------------
# The consensus


def is_current(decision: Decision, coders: Sequence[CoderCodes], t_ns: np.ndarray) -> bool:
    """Whether the decision's episode is still one of the coders' codes (they may have recoded it since)."""
    e = decision.episode
    try:
        return episode_at(coders, t_ns, e.group, e.first_frame, e.last_frame) == e
    except ValueError:
        return False


def _agreed(x: np.ndarray) -> np.ndarray:
    """Per frame: the code every coder who coded it gave, -1 where none coded it or they differ."""
    coded = x >= 0
    hi = np.where(coded, x, -1).max(axis=0)
    lo = np.where(coded, x, np.iinfo(np.int64).max).min(axis=0)
    return np.where(coded.any(axis=0) & (hi == lo), hi, UNCODED)


def _agreed_windows(coders: Sequence[CoderCodes]) -> tuple[WindowDecision, ...]:
    by_cue: dict[int, list[WindowDecision]] = {}
    for c in coders:
        for w in c.windows:
            by_cue.setdefault(w.cue_t_ns, []).append(w)
    return tuple(ws[0] for _, ws in sorted(by_cue.items()) if len({w.looking for w in ws}) == 1)


def _agreed_session_codes(coders: Sequence[CoderCodes]) -> dict[str, str]:
    out = {}
    for g in coders[0].scheme.session_groups:
        given = {c.session_codes[g.name] for c in coders if g.name in c.session_codes}
        if len(given) == 1:
            out[g.name] = given.pop()
    return out


def adjudicate(
    coders: Sequence[CoderCodes], t_ns: np.ndarray, decisions: Sequence[Decision] = (), name: str = CONSENSUS
) -> Consensus:
    """The consensus of ``coders`` with ``decisions`` applied in order (see the module's docstring).

    ValueError where a decision is not an episode of these codes now (``is_current``), names a
    code its group does not have, or takes a coder who is not one of them.
    """
    _check_coders(coders)
    t = _check_times(coders, t_ns)
    scheme, n = coders[0].scheme, coders[0].n_frames
    names = {c.coder for c in coders}
    labels = {g.name: _agreed(_labels(coders, g.name)) for g in scheme.frame_groups}
    decided = {g: np.zeros(n, bool) for g in labels}
    for d in decisions:
        e = d.episode
        if d.coder is not None and d.coder not in names:
            raise ValueError(f"decision on {e.describe()}: {d.coder!r} is not one of the coders")
        if not is_current(d, coders, t):
            raise ValueError(f"decision on {e.describe()}: the coders' codes there are not that episode now")
        labels[e.group][e.first_frame : e.last_frame + 1] = scheme.group(e.group).index(d.chosen)
        decided[e.group][e.first_frame : e.last_frame + 1] = True
    tracks = {g: Track(c.astype(np.int16), np.zeros(n, np.int8)) for g, c in labels.items()}
    codes = CoderCodes(name, scheme, n, tracks, _agreed_session_codes(coders), _agreed_windows(coders))
    still = disagreement_episodes(coders, t, decided=decided)
    return Consensus(codes, tuple(c.coder for c in coders), tuple(decisions), still)


# --------------------------------------------------------------------------------------------
# The episodes as a table for the adjudicator, and the choices read back from it


def episodes_csv(episodes: Iterable[Episode], coders: Sequence[str], session: str = "") -> str:
    """CSV text: ``session``, the episode's columns, ``code.CODER`` per coder, an empty ``chosen``."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["session", *EPISODE_COLUMNS, *(CODE_COLUMN + c for c in coders), CHOSEN])
    for e in episodes:
        codes = dict(e.codes)
        w.writerow(
            [
                session,
                e.group,
                e.first_frame,
                e.last_frame,
                e.first_t_ns,
                e.last_t_ns,
                e.n_frames,
                *(codes.get(c) or "" for c in coders),
                "",
            ]
        )
    return buf.getvalue()


def _choice(e: Episode, chosen: str, coders: Sequence[str], codes: Sequence[str]) -> tuple[str | None, str | None]:
    """(coder, code) of a ``chosen`` cell: a coder's name takes their code, else a code's name."""
    as_code = chosen in codes
    if chosen in coders:
        if as_code and e.code_of(chosen) != chosen:
            raise ValueError(f"{chosen!r} is both a coder and a code of '{e.group}'; write the code the coder gave")
        return chosen, None
    if as_code:
        return None, chosen
    raise ValueError(
        f"{chosen!r} is neither a coder ({', '.join(coders)}) nor a code of '{e.group}' ({', '.join(codes)})"
    )


def read_choices(
    text: str,
    coders: Sequence[CoderCodes],
    t_ns: np.ndarray,
    decided_by: str,
    session: str = "",
    decided_ns: int = 0,
) -> tuple[Decision, ...]:
    """The decisions of an episodes CSV's rows whose ``chosen`` is filled in (and whose ``session``
    is ``session`` or empty). Each row's frames must still be one episode of the coders' codes, at
    the row's times; ValueError naming the row otherwise."""
    rows = csv.DictReader(io.StringIO(text))
    header = rows.fieldnames or []
    missing = [c for c in ("group", "first_frame", "last_frame", "first_t_ns", CHOSEN) if c not in header]
    if missing:
        raise ValueError(f"not an episodes table: no column {missing[0]!r}")
    t = _check_times(coders, t_ns)
    names = [c.coder for c in coders]
    out = []
    for k, row in enumerate(rows, 2):  # row 1 is the header
        chosen = (row.get(CHOSEN) or "").strip()
        if not chosen or (session and row.get("session") not in ("", None, session)):
            continue
        try:
            group, first, last = row["group"], int(row["first_frame"]), int(row["last_frame"])
            e = episode_at(coders, t, group, first, last)
            if int(row["first_t_ns"]) != e.first_t_ns:
                raise ValueError(f"first_t_ns {row['first_t_ns']} is not frame {first}'s time ({e.first_t_ns})")
            coder, code = _choice(e, chosen, names, coders[0].scheme.group(group).names)
            out.append(Decision(e, decided_by, coder, code, decided_ns))
        except (TypeError, ValueError) as err:
            raise ValueError(f"row {k}: {err}") from None
    return tuple(out)
