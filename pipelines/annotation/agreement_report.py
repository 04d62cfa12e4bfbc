"""The agreement report (issue #6): ``agreement_report`` computes every statistic of
``pipelines.annotation.agreement`` per code group of the scheme (plus the Looking view ``looking``,
L/!L from ``CoderCodes.looking()``, where the scheme has a looking group), overall (scope ``"all"``)
and per stratum value (scope ``"stage=GL"``, ``"condition=JA"``), with an optional ±N-frame boundary
tolerance.

The JA-window decisions (one Looking / Not Looking decision per cue, ``CoderCodes.windows``) are a
group of their own, ``ja_window``, whose unit is the cue: a coder who did not decide a cue has no
value there.

All counting is vectorised (``np.bincount``): every statistic is a sum over frames, so it is counted
once per cell of all strata jointly and summed per scope (``benchmarks/bench_agreement.py`` times 100
sessions against the issue's 2 s).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from itertools import combinations
from typing import Any

import numpy as np

from pipelines.annotation.agreement import (
    _check_coders,
    _check_tolerance,
    _confusions,
    _Values,
    concat,
    kappa_from_confusions,
    tolerate,
)
from pipelines.annotation.codes import UNCODED, CoderCodes

LOOKING_GROUP = "looking"
LOOKING_CODES = ("not_looking", "looking")  # index 0 = !L, 1 = L, as CoderCodes.looking() gives
WINDOW_GROUP = "ja_window"  # the JA-window Looking decisions, one unit per cue
ALL = "all"

StrataInput = Mapping[str, Any] | Sequence[Mapping[str, Any]]


def concat_strata(per_session: Sequence[Mapping[str, Any]], n_frames: Sequence[int]) -> dict[str, np.ndarray]:
    """Per-session strata as one per-frame array per name; a plain string labels the whole session
    (e.g. its condition). Every session must give the same names."""
    if len(per_session) != len(n_frames):
        raise ValueError(f"{len(per_session)} sessions' strata for {len(n_frames)} sessions")
    if not per_session:
        return {}
    keys = list(per_session[0])
    out: dict[str, np.ndarray] = {}
    for key in keys:
        parts = []
        for i, (st, n) in enumerate(zip(per_session, n_frames, strict=True)):
            if set(st) != set(keys):
                raise ValueError(f"session {i}'s strata are {sorted(st)}, not {sorted(keys)}")
            v = st[key]
            parts.append(np.full(n, v, dtype=object) if isinstance(v, str) else _stratum(key, v, n))
        out[key] = np.concatenate(parts) if parts else np.array([], dtype=object)
    return out


def _stratum(name: str, labels: Any, n: int) -> np.ndarray:
    a = np.asarray(labels, dtype=object)
    if a.shape != (n,):
        raise ValueError(f"stratum '{name}' has {a.shape} labels for {n} frames")
    return a


def _factorize(name: str, labels: Any, n: int) -> tuple[np.ndarray, list[str]]:
    """(per-frame index, sorted values); frames labelled None or "" get -1 (in no value's scope)."""
    a = _stratum(name, labels, n)
    if n == 0:
        return np.zeros(0, np.int64), []
    # Strata come in runs (stages) or per session: compare neighbours once, then look at one label per run.
    starts = np.flatnonzero(np.concatenate([[True], a[1:] != a[:-1]]))
    run_labels = ["" if v is None else str(v) for v in a[starts]]
    values = sorted(set(run_labels) - {""})
    index = {v: i for i, v in enumerate(values)} | {"": -1}
    run_idx = np.array([index[v] for v in run_labels], np.int64)
    return np.repeat(run_idx, np.diff(np.append(starts, n))), values


@dataclass(frozen=True)
class PairRow:
    """Two coders on one code group in one scope. ``confusion[i][j]``: frames the first coder coded
    ``codes[i]`` and the second ``codes[j]`` (cues, for ``ja_window``; with boundary tolerance a
    tolerated frame is on the diagonal, at the first coder's code)."""

    coders: tuple[str, str]
    group: str
    scope: str
    kappa: float
    percent_agreement: float
    n_frames: int
    codes: tuple[str, ...]
    confusion: tuple[tuple[int, ...], ...]


@dataclass(frozen=True)
class MultiRow:
    """Three or more coders on one code group in one scope. ``n_frames``: frames all coded (Fleiss'
    κ, percent agreement of all); ``n_pairable``: frames with >= 2 values (Krippendorff's α)."""

    coders: tuple[str, ...]
    group: str
    scope: str
    fleiss_kappa: float
    krippendorff_alpha: float
    percent_agreement: float
    n_frames: int
    n_pairable: int


def _num(x: float) -> float | None:
    return None if math.isnan(x) else float(x)


def _fmt(x: float, pct: bool = False) -> str:
    if math.isnan(x):
        return "–"
    return f"{x:.1f}%" if pct else f"{x:.3f}"


@dataclass(frozen=True)
class AgreementReport:
    coders: tuple[str, ...]
    n_frames: int
    groups: Mapping[str, tuple[str, ...]]  # group -> code names (confusion order)
    scopes: tuple[str, ...]
    pairwise: tuple[PairRow, ...]
    multi: tuple[MultiRow, ...]
    tolerance: int = 0
    """±frames of boundary tolerance of the frame groups' pairwise rows (``tolerate``)."""
    units: Mapping[str, str] = field(default_factory=dict)
    """group -> what a row's ``n_frames`` counts: ``frame``, or ``cue`` (group ``ja_window``)."""

    def unit(self, group: str) -> str:
        return self.units.get(group, "frame")

    def to_dict(self) -> dict[str, Any]:
        """Plain data: NaN statistics become None."""
        return {
            "coders": list(self.coders),
            "n_frames": self.n_frames,
            "tolerance_frames": self.tolerance,
            "groups": [{"name": g, "codes": list(c), "unit": self.unit(g)} for g, c in self.groups.items()],
            "scopes": list(self.scopes),
            "pairwise": [
                {
                    "coders": list(r.coders),
                    "group": r.group,
                    "scope": r.scope,
                    "kappa": _num(r.kappa),
                    "percent_agreement": _num(r.percent_agreement),
                    "n_frames": r.n_frames,
                    "codes": list(r.codes),
                    "confusion": [list(row) for row in r.confusion],
                }
                for r in self.pairwise
            ],
            "multi": [
                {
                    "coders": list(r.coders),
                    "group": r.group,
                    "scope": r.scope,
                    "fleiss_kappa": _num(r.fleiss_kappa),
                    "krippendorff_alpha": _num(r.krippendorff_alpha),
                    "percent_agreement": _num(r.percent_agreement),
                    "n_frames": r.n_frames,
                    "n_pairable": r.n_pairable,
                }
                for r in self.multi
            ],
        }

    def to_json(self, indent: int | None = 2) -> str:
        """One JSON object (strict JSON: undefined statistics are ``null``)."""
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    def to_markdown(self) -> str:
        """Tables for the terminal: per group, pairwise and multi-coder rows per scope, and the
        confusion matrices of the whole input."""
        out = [f"# Agreement: {len(self.coders)} coders ({', '.join(self.coders)}), {self.n_frames:,} frames", ""]
        if self.tolerance:
            out += [
                f"Boundary tolerance ±{self.tolerance} frames: a frame where two coders differ only in where a "
                "boundary lies within it counts as agreement (pairwise rows; Fleiss' κ and α are frame-exact).",
                "",
            ]
        else:
            out += ["Boundary tolerance: none (frame-exact).", ""]
        for g, codes in self.groups.items():
            unit = self.unit(g)
            title = f"## {g}" + (" (JA-window Looking decisions, one per cue)" if unit == "cue" else "")
            out += [title, "", f"| scope | coders | Cohen's κ | agreement | {unit}s |", "|---|---|---:|---:|---:|"]
            out += [
                f"| {r.scope} | {r.coders[0]} × {r.coders[1]} | {_fmt(r.kappa)} | "
                f"{_fmt(r.percent_agreement, True)} | {r.n_frames:,} |"
                for r in self.pairwise
                if r.group == g
            ]
            multi = [r for r in self.multi if r.group == g]
            if multi:
                out += ["", f"| scope | Fleiss' κ | Krippendorff's α | all agree | {unit}s (all coded) |"]
                out += ["|---|---:|---:|---:|---:|"]
                out += [
                    f"| {r.scope} | {_fmt(r.fleiss_kappa)} | {_fmt(r.krippendorff_alpha)} | "
                    f"{_fmt(r.percent_agreement, True)} | {r.n_frames:,} |"
                    for r in multi
                ]
            for r in (r for r in self.pairwise if r.group == g and r.scope == ALL):
                out += ["", f"Confusion ({ALL}): rows {r.coders[0]}, columns {r.coders[1]}", ""]
                out += ["| | " + " | ".join(codes) + " |", "|---|" + "---:|" * len(codes)]
                out += [
                    f"| {c} | " + " | ".join(f"{v:,}" for v in row) + " |"
                    for c, row in zip(codes, r.confusion, strict=True)
                ]
            out.append("")
        return "\n".join(out)


def _group_labels(coders: Sequence[CoderCodes]) -> dict[str, tuple[tuple[str, ...], np.ndarray]]:
    """group -> (code names, (coders, frames) labels), the Looking view last."""
    scheme = coders[0].scheme
    out = {}
    for g in scheme.frame_groups:
        out[g.name] = (g.names, np.stack([c.tracks[g.name].code for c in coders]).astype(np.int64))
    if scheme.looking_group is not None:
        if LOOKING_GROUP in out:
            raise ValueError(f"scheme '{scheme.name}' has a group named '{LOOKING_GROUP}', the Looking view's name")
        out[LOOKING_GROUP] = (LOOKING_CODES, np.stack([c.looking() for c in coders]).astype(np.int64))
    return out


def _normalise(
    coders: Sequence[CoderCodes] | Sequence[Sequence[CoderCodes]], strata: StrataInput | None
) -> tuple[list[CoderCodes], Mapping[str, Any], list[list[CoderCodes]]]:
    """(pooled coders, per-frame strata, the per-session lists: one for a single session)."""
    if coders and not isinstance(coders[0], CoderCodes):  # a list of per-session lists
        sessions = [list(s) for s in coders]  # type: ignore[arg-type]
        joined = concat(sessions)
        if strata is not None and not isinstance(strata, Mapping):
            strata = concat_strata(list(strata), [s[0].n_frames if s else 0 for s in sessions])
        return joined, strata or {}, sessions
    if strata is not None and not isinstance(strata, Mapping):
        raise ValueError("per-session strata need per-session coders' codes")
    return list(coders), strata or {}, [list(coders)]  # type: ignore[list-item]


def _window_units(sessions: Sequence[Sequence[CoderCodes]], names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """The JA-window decisions as units of their own: ((coders, cues) labels, 1 Looking, 0 Not
    Looking, -1 not decided by that coder; each cue's window's last frame in the pooled frames)."""
    labels: list[list[int]] = [[] for _ in names]
    frames: list[int] = []
    offset = 0
    for s in sessions:
        decided = {c.coder: {w.cue_t_ns: w for w in c.windows} for c in s}
        for t in sorted({t for d in decided.values() for t in d}):
            frames.append(offset + next(d[t].last_frame for d in decided.values() if t in d))
            for row, name in zip(labels, names, strict=True):
                w = decided.get(name, {}).get(t)
                row.append(UNCODED if w is None else int(w.looking))
        offset += s[0].n_frames if s else 0
    return np.array(labels, np.int64).reshape(len(names), len(frames)), np.array(frames, np.int64)


def _cells(st: Mapping[str, Any], n: int) -> tuple[np.ndarray, int, list[str], np.ndarray]:
    """Frames into cells of all strata jointly: (cell per frame, cells, scope names, membership).

    Every statistic here sums over frames, so it is computed once per cell and summed per scope
    (``all``: every cell; ``stage=GL``: the cells whose stage is GL) instead of once per scope.
    """
    cell = np.zeros(n, np.int64)
    n_cells = 1
    digits = []
    for key, labels in st.items():
        idx, values = _factorize(key, labels, n)
        cell += (idx + 1) * n_cells  # digit 0: the frame has no label in this stratum
        digits.append((key, values, n_cells))
        n_cells *= len(values) + 1
    names = [ALL]
    rows = [np.ones(n_cells, bool)]
    cells = np.arange(n_cells)
    for key, values, stride in digits:
        digit = (cells // stride) % (len(values) + 1)
        for v, value in enumerate(values):
            names.append(f"{key}={value}")
            rows.append(digit == v + 1)
    return cell, n_cells, names, np.stack(rows)


def agreement_report(
    coders: Sequence[CoderCodes] | Sequence[Sequence[CoderCodes]],
    strata: StrataInput | None = None,
    tolerance: int = 0,
) -> AgreementReport:
    """Agreement of all coders on every frame group (and ``looking``), overall and per stratum value.

    ``coders``: the coders' codes of one session, or a list of per-session lists (pooled with
    ``concat``). ``strata``: name -> per-frame labels (e.g. ``{"stage": ..., "condition": ...}``);
    for per-session lists, a list of per-session mappings (a plain string labels a whole session).
    Frames labelled None or "" are in scope ``all`` only. Pairwise rows for every coder pair;
    multi-coder rows (Fleiss, Krippendorff) for three or more coders. ``tolerance``: ±N frames of
    boundary tolerance for the pairwise rows of frame groups (``tolerate``; the multi-coder rows stay
    frame-exact). Where coders made JA-window decisions, group ``ja_window`` has one unit per cue.
    """
    tol = _check_tolerance(tolerance)
    cc, st, sessions = _normalise(coders, strata)
    _check_coders(cc)
    n = cc[0].n_frames
    cell, n_cells, scopes, member = _cells(st, n)
    names = tuple(c.coder for c in cc)
    lengths = [s[0].n_frames if s else 0 for s in sessions]
    rows = _Rows(names, scopes, member, n_cells)
    groups = _group_labels(cc)
    for g, (codes, x) in groups.items():
        rows.add(g, codes, x, cell, tol, lengths)
    units = dict.fromkeys(groups, "frame")
    windows, cue_frames = _window_units(sessions, names)
    if windows.shape[1]:
        if WINDOW_GROUP in groups:
            raise ValueError(f"scheme '{cc[0].scheme.name}' has a group named '{WINDOW_GROUP}', the windows' name")
        groups[WINDOW_GROUP] = (LOOKING_CODES, windows)
        units[WINDOW_GROUP] = "cue"
        rows.add(WINDOW_GROUP, LOOKING_CODES, windows, cell[cue_frames], 0, None)
    order = list(groups)
    rows.pairwise.sort(key=lambda r: (order.index(r.group), scopes.index(r.scope)))  # stable: pairs in order
    return AgreementReport(
        names,
        n,
        {g: c for g, (c, _) in groups.items()},
        tuple(scopes),
        tuple(rows.pairwise),
        tuple(rows.multi),
        tol,
        units,
    )


@dataclass
class _Rows:
    """The report's rows, group by group: every pair's Cohen's κ, and Fleiss / Krippendorff for 3+."""

    names: tuple[str, ...]
    scopes: list[str]
    member: np.ndarray
    n_cells: int
    pairwise: list[PairRow] = field(default_factory=list)
    multi: list[MultiRow] = field(default_factory=list)

    def add(
        self,
        g: str,
        codes: tuple[str, ...],
        x: np.ndarray,
        cell: np.ndarray,
        tolerance: int,
        lengths: Sequence[int] | None,
    ) -> None:
        k, names, member = len(codes), self.names, self.member.astype(np.int64)
        for i, j in combinations(range(len(names)), 2):
            b = tolerate(x[i], x[j], tolerance, lengths) if tolerance else x[j]
            conf = np.tensordot(member, _confusions(x[i], b, k, cell, self.n_cells), axes=1)
            kappa, pa, nn = kappa_from_confusions(conf)
            for s, scope in enumerate(self.scopes):
                confusion = tuple(tuple(int(v) for v in row) for row in conf[s])
                self.pairwise.append(
                    PairRow((names[i], names[j]), g, scope, float(kappa[s]), float(pa[s]), int(nn[s]), codes, confusion)
                )
        if len(names) >= 3:
            v = _Values.of(x, k, cell, self.n_cells).pooled(self.member)
            fk, alpha, pa_all = v.fleiss(), v.alpha(), v.percent_all_agree()
            for s, scope in enumerate(self.scopes):
                self.multi.append(
                    MultiRow(
                        names, g, scope, float(fk[s]), float(alpha[s]), float(pa_all[s]), int(v.n[s]), int(v.units[s])
                    )
                )
