"""Agreement between coders on per-frame codes (issue #6): Cohen's κ, Fleiss' κ, Krippendorff's α.

Labels are per-frame arrays of code indices, one per coder, ``-1`` where the coder did not code the
frame. The sampling unit is the frame (time-unit agreement, as in BORIS' IRR): every frame counts once.

Which frames count:

- ``percent_agreement``, ``cohen_kappa``, ``confusion_matrix``: frames coded by every coder given.
- ``fleiss_kappa``: frames coded by every coder (Fleiss' κ needs the same number of ratings per unit).
- ``krippendorff_alpha_nominal``: every frame with at least two values (Krippendorff's definition:
  a unit with one value cannot be paired and drops out; the others count with any number of values).

Undefined statistics are NaN (``null`` in JSON), never 0 or 1: no frame to compare, or **zero
variance** — both coders (all coders) used one and the same code on every compared frame. Then the
chance agreement is 1 and κ = 0/0; the coders agree perfectly but the data cannot show that they
agree beyond chance, so no number is claimed. ``percent_agreement`` (100 there) is still reported,
which is what a reader needs to tell "all agree on a constant" from "nothing to compare". This is
also what scikit-learn's ``cohen_kappa_score`` gives (NaN) in that case.

``percent_agreement`` is a percentage (0-100).

Boundary tolerance (``tolerated``, ``agreement_report(..., tolerance=N)``), as event-coding studies
report it: a frame where two coders differ counts as agreement when each has the other's code within
±N frames of it, i.e. they differ only in where a boundary lies. N = 0 is frame-exact agreement.

The JA-window decisions (one Looking / Not Looking decision per cue, ``CoderCodes.windows``) are a
group of their own, ``ja_window``, whose unit is the cue: a coder who did not decide a cue has no
value there.

``agreement_report`` computes all of them per code group of the scheme (plus the Looking view
``looking``, L/!L from ``CoderCodes.looking()``, where the scheme has a looking group), overall
(scope ``"all"``) and per stratum value (scope ``"stage=GL"``, ``"condition=JA"``). Codes of several
sessions pool frame by frame (``concat``). All counting is vectorised (``np.bincount``): every
statistic is a sum over frames, so it is counted once per cell of all strata jointly and summed per
scope (``benchmarks/bench_agreement.py`` times 100 sessions against the issue's 2 s).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from itertools import combinations
from typing import Any

import numpy as np

from pipelines.annotation.codes import UNCODED, CoderCodes, Scheme, Track

LOOKING_GROUP = "looking"
LOOKING_CODES = ("not_looking", "looking")  # index 0 = !L, 1 = L, as CoderCodes.looking() gives
WINDOW_GROUP = "ja_window"  # the JA-window Looking decisions, one unit per cue
ALL = "all"

StrataInput = Mapping[str, Any] | Sequence[Mapping[str, Any]]


# --------------------------------------------------------------------------------------------
# Statistics on label arrays


def _stack(a_list: Sequence[np.ndarray], n_codes: int | None = None) -> np.ndarray:
    """(coders, frames) int64 labels, checked: 1-D, equal lengths, values in -1 .. n_codes-1."""
    if len(a_list) == 0:
        raise ValueError("no coders given")
    arrays = [np.asarray(a) for a in a_list]
    for a in arrays:
        if a.ndim != 1:
            raise ValueError(f"labels must be 1-D per-frame arrays, got shape {a.shape}")
        if a.size and a.dtype.kind not in "iu":
            raise ValueError(f"labels must be integer code indices, got dtype {a.dtype}")
    if len({a.shape[0] for a in arrays}) != 1:
        raise ValueError(f"coders' label arrays differ in length: {[a.shape[0] for a in arrays]}")
    x = np.stack(arrays).astype(np.int64, copy=False)
    if x.size:
        lo, hi = int(x.min()), int(x.max())
        if lo < UNCODED:
            raise ValueError(f"label {lo} is below -1 (not coded)")
        if n_codes is not None and hi >= n_codes:
            raise ValueError(f"label {hi} is not a code index of {n_codes} codes")
    return x


def percent_agreement(a: np.ndarray, b: np.ndarray, *more: np.ndarray) -> float:
    """Percentage (0-100) of the frames coded by all coders given on which they all agree; NaN if none."""
    x = _stack([a, b, *more])
    both = (x >= 0).all(axis=0)
    n = int(both.sum())
    if n == 0:
        return math.nan
    y = x[:, both]
    return 100.0 * float((y == y[0]).all(axis=0).sum()) / n


def _confusions(a: np.ndarray, b: np.ndarray, k: int, cell: np.ndarray | None, n_cells: int) -> np.ndarray:
    """(n_cells, k, k) counts: rows a's code, columns b's code, over the frames coded by both."""
    valid = (a >= 0) & (b >= 0)
    idx = a * k + b
    if cell is not None:
        idx = idx + cell * (k * k)
    return np.bincount(idx[valid], minlength=n_cells * k * k).reshape(n_cells, k, k)


def confusion_matrix(a: np.ndarray, b: np.ndarray, n_codes: int) -> np.ndarray:
    """``C[i, j]``: frames that coder ``a`` coded ``i`` and coder ``b`` coded ``j`` (frames coded by both)."""
    x = _stack([a, b], n_codes)
    return _confusions(x[0], x[1], n_codes, None, 1)[0]


def kappa_from_confusions(conf: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cohen's κ, percent agreement and n per (..., k, k) confusion matrix.

    κ = (n·Σ C_ii − Σ r_c·c_c) / (n² − Σ r_c·c_c) with row sums r and column sums c: the usual
    (p_o − p_e) / (1 − p_e) multiplied out, so that zero variance (n² = Σ r·c) is found exactly in integers.
    """
    c = conf.astype(np.int64)
    n = c.sum(axis=(-1, -2))
    diag = np.trace(c, axis1=-2, axis2=-1)
    rc = (c.sum(axis=-1) * c.sum(axis=-2)).sum(axis=-1)
    den = n * n - rc
    with np.errstate(invalid="ignore", divide="ignore"):
        kappa = np.where(den > 0, (n * diag - rc) / np.where(den > 0, den, 1), np.nan)
        pa = np.where(n > 0, 100.0 * diag / np.where(n > 0, n, 1), np.nan)
    return kappa.astype(float), pa.astype(float), n


def cohen_kappa(a: np.ndarray, b: np.ndarray, n_codes: int) -> float:
    """Cohen's κ of two coders over the frames both coded; NaN with no frame or zero variance."""
    kappa, _, _ = kappa_from_confusions(confusion_matrix(a, b, n_codes))
    return float(kappa)


@dataclass(frozen=True)
class _Values:
    """Additive sufficient statistics of all coders' values, per cell (so cells sum to any scope).

    Fleiss, over frames all m coders coded: ``n`` frames, ``sq`` Σ_frames Σ_c n_fc², ``tot[c]``
    values of code c, ``agree`` frames all coders gave one code. Krippendorff, over frames with
    >= 2 values: ``d`` Σ_u (m_u² − Σ_c n_uc²)/(m_u − 1) (the off-diagonal coincidences), ``nc[c]``
    values of code c, ``units`` pairable frames.
    """

    m: int
    n: np.ndarray
    sq: np.ndarray
    tot: np.ndarray
    agree: np.ndarray
    d: np.ndarray
    nc: np.ndarray
    units: np.ndarray

    @classmethod
    def of(cls, x: np.ndarray, k: int, cell: np.ndarray | None = None, n_cells: int = 1) -> _Values:
        m, n_frames = x.shape
        cell = np.zeros(n_frames, np.int64) if cell is None else cell
        valid = x >= 0
        m_u = valid.sum(axis=0)
        # counts[c, f]: coders who gave code c to frame f; (k, frames) keeps each code's row contiguous.
        counts = np.bincount((x * n_frames + np.arange(n_frames))[valid], minlength=k * n_frames)
        counts = counts.reshape(k, n_frames)
        sq = (counts * counts).sum(axis=0)
        dump = n_cells  # frames that do not count go to one extra bin, cut off below

        def per_cell(use: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            at = np.where(use, cell, dump)
            per_code = np.bincount((at * k + x)[valid & use], minlength=(n_cells + 1) * k)
            return at, per_code.reshape(n_cells + 1, k)[:n_cells]

        full = m_u == m
        at_f, tot = per_cell(full)
        at_a, nc = per_cell(m_u >= 2)
        d_u = (m_u * m_u - sq) / np.maximum(m_u - 1, 1)
        agree = np.where(full & (counts.max(axis=0) == m), cell, dump)
        size = n_cells + 1
        return cls(
            m,
            np.bincount(at_f, minlength=size)[:n_cells],
            np.bincount(at_f, weights=sq, minlength=size)[:n_cells],
            tot,
            np.bincount(agree, minlength=size)[:n_cells],
            np.bincount(at_a, weights=d_u, minlength=size)[:n_cells],
            nc,
            np.bincount(at_a, minlength=size)[:n_cells],
        )

    def pooled(self, member: np.ndarray) -> _Values:
        """Sums over cells: ``member`` (scopes, cells) 0/1 gives one row per scope."""
        mm = member.astype(np.int64)
        f = member.astype(float)
        return _Values(
            self.m, mm @ self.n, f @ self.sq, mm @ self.tot, mm @ self.agree, f @ self.d, mm @ self.nc, mm @ self.units
        )

    def fleiss(self) -> np.ndarray:
        """Fleiss' κ = (P̄ − P̄e)/(1 − P̄e): P̄ mean of (Σ_c n_fc² − m)/(m(m − 1)), P̄e Σ_c p_c²."""
        m, nm = self.m, self.n * self.m
        tsq = (self.tot * self.tot).sum(axis=-1)
        # Zero variance (one code only) is Σ T² == (N·m)², exact in integers.
        ok = (self.n > 0) & (tsq != nm * nm) & (m >= 2)
        with np.errstate(invalid="ignore", divide="ignore"):
            p_bar = (self.sq - nm) / (nm * (m - 1))
            pe = tsq / (nm.astype(float) ** 2)
            return np.where(ok, (p_bar - pe) / (1.0 - pe), np.nan)

    def alpha(self) -> np.ndarray:
        """Krippendorff's nominal α = 1 − (n − 1)·Σ_{c≠k} o_ck / (n² − Σ_c n_c²)."""
        n = self.nc.sum(axis=-1)
        den = n * n - (self.nc * self.nc).sum(axis=-1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(den > 0, 1.0 - (n - 1.0) * self.d / np.where(den > 0, den, 1), np.nan)

    def percent_all_agree(self) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.n > 0, 100.0 * self.agree / np.maximum(self.n, 1), np.nan)


def fleiss_kappa(a_list: Sequence[np.ndarray], n_codes: int) -> float:
    """Fleiss' κ (1971) of two or more coders over the frames all of them coded; NaN if undefined."""
    x = _stack(a_list, n_codes)
    if x.shape[0] < 2:
        raise ValueError("Fleiss' kappa needs two or more coders")
    return float(_Values.of(x, n_codes).fleiss()[0])


def krippendorff_alpha_nominal(a_list: Sequence[np.ndarray], n_codes: int) -> float:
    """Krippendorff's α, nominal, with missing values (-1); units with fewer than 2 values drop out.

    From the coincidence matrix o: with m_u values in unit u and n_uc of them code c,
    Σ_{c≠k} o_ck = Σ_u (m_u² − Σ_c n_uc²) / (m_u − 1), n_c = Σ_u n_uc over pairable units, n = Σ n_c;
    α = 1 − (n − 1) · Σ_{c≠k} o_ck / (n² − Σ_c n_c²). The full matrix is never built.
    """
    x = _stack(a_list, n_codes)
    return float(_Values.of(x, n_codes).alpha()[0])


def _counts(x: np.ndarray, k: int) -> np.ndarray:
    """(frames, k): how many coders gave each code to each frame (uncoded values not counted)."""
    m, n = x.shape
    frame = np.broadcast_to(np.arange(n, dtype=np.int64), (m, n))
    return np.bincount((frame * k + x)[x >= 0], minlength=n * k).reshape(n, k)


def consensus(a_list: Sequence[np.ndarray], n_codes: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Majority vote per frame: ``(labels, agreement)``.

    ``labels[i]`` is the code most coders who coded frame i gave it; -1 where the top count is tied
    (no consensus, e.g. three coders with three different codes, or one against one) or no one coded
    it. ``agreement[i]`` is True where every coder coded the frame and all gave the same code.
    """
    x = _stack(a_list, n_codes)
    k = int(n_codes if n_codes is not None else max(int(x.max(initial=-1)) + 1, 1))
    counts = _counts(x, k)
    top = counts.max(axis=1)
    labels = counts.argmax(axis=1)
    tied = (counts == top[:, None]).sum(axis=1) > 1
    labels = np.where((top == 0) | tied, UNCODED, labels).astype(np.int16)
    agreement = top == x.shape[0]
    return labels, agreement


def disagreement(a_list: Sequence[np.ndarray]) -> np.ndarray:
    """Per frame: True where at least two coders coded it and not all the same (frames to review)."""
    x = _stack(a_list)
    coded = x >= 0
    hi = np.where(coded, x, np.iinfo(np.int64).min).max(axis=0)
    lo = np.where(coded, x, np.iinfo(np.int64).max).min(axis=0)
    return (coded.sum(axis=0) >= 2) & (hi != lo)


def _check_tolerance(tolerance: int) -> int:
    if isinstance(tolerance, bool) or not isinstance(tolerance, int | np.integer) or tolerance < 0:
        raise ValueError(f"boundary tolerance must be a whole number of frames >= 0, got {tolerance!r}")
    return int(tolerance)


def _bounds(n: int, lengths: Sequence[int] | None) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, the first and one-past-last frame of its session (pooled sessions never mix)."""
    if lengths is None:
        return np.zeros(n, np.int64), np.full(n, n, np.int64)
    lengths = np.asarray(lengths, np.int64)
    if int(lengths.sum()) != n:
        raise ValueError(f"session lengths {lengths.tolist()} do not add up to {n} frames")
    ends = np.cumsum(lengths)
    return np.repeat(ends - lengths, lengths), np.repeat(ends, lengths)


def _present(
    x: np.ndarray, code: np.ndarray, at: np.ndarray, tolerance: int, lo: np.ndarray, hi: np.ndarray
) -> np.ndarray:
    """For each frame i in ``at``: does ``x`` hold ``code[i]`` anywhere in frames i-N .. i+N of i's session?"""
    first = np.maximum(at - tolerance, lo[at])
    last = np.minimum(at + tolerance + 1, hi[at])
    want = code[at]
    out = np.zeros(len(at), bool)
    for c in np.unique(want[want >= 0]):  # one prefix sum per code: frames of x with code c before each frame
        cs = np.concatenate([[0], np.cumsum(x == c, dtype=np.int64)])
        sel = want == c
        out[sel] = cs[last[sel]] > cs[first[sel]]
    return out


def tolerated(a: np.ndarray, b: np.ndarray, tolerance: int, lengths: Sequence[int] | None = None) -> np.ndarray:
    """Frames where two coders differ only in where a boundary lies, within ±``tolerance`` frames.

    Frame i counts when both coded it, the codes differ, ``b`` has ``a[i]`` and ``a`` has ``b[i]``
    within i ± N frames (of the same session: ``lengths`` are the pooled sessions' frame counts).
    Both directions are asked for, so a one-frame blip of another code inside a run stays a
    disagreement; a boundary one coder put k frames later than the other is agreement for N >= k.
    """
    x = _stack([a, b])
    tol = _check_tolerance(tolerance)
    a, b = x[0], x[1]
    differ = (a >= 0) & (b >= 0) & (a != b)
    if tol == 0 or not differ.any():
        return np.zeros(len(a), bool)
    lo, hi = _bounds(len(a), lengths)
    at = np.flatnonzero(differ)  # only the frames where they differ are asked about
    out = np.zeros(len(a), bool)
    out[at] = _present(b, a, at, tol, lo, hi) & _present(a, b, at, tol, lo, hi)
    return out


def tolerate(a: np.ndarray, b: np.ndarray, tolerance: int, lengths: Sequence[int] | None = None) -> np.ndarray:
    """``b`` with every ``tolerated`` frame given ``a``'s code: what a confusion matrix of the pair
    with boundary tolerance counts (a tolerated frame is agreement, on the first coder's code)."""
    b = np.asarray(b)
    return np.where(tolerated(a, b, tolerance, lengths), np.asarray(a), b).astype(np.int64)


def differing(a_list: Sequence[np.ndarray], tolerance: int = 0, lengths: Sequence[int] | None = None) -> np.ndarray:
    """Per frame: True where at least two coders coded it differently and some pair of them does
    not differ only in a boundary within ±``tolerance`` frames (``disagreement`` at tolerance 0)."""
    x = _stack(a_list)
    out = disagreement(list(x))
    if _check_tolerance(tolerance) == 0 or not out.any():
        return out
    open_ = np.zeros(x.shape[1], bool)
    for i, j in combinations(range(len(x)), 2):
        pair = (x[i] >= 0) & (x[j] >= 0) & (x[i] != x[j])
        open_ |= pair & ~tolerated(x[i], x[j], tolerance, lengths)
    return out & open_


# --------------------------------------------------------------------------------------------
# Several sessions, several groups: coders' codes in, report out


def _check_coders(coders: Sequence[CoderCodes]) -> None:
    if not coders:
        raise ValueError("no coders' codes given")
    names = [c.coder for c in coders]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup is not None:
        raise ValueError(f"coder '{dup}' is given twice")
    first = coders[0]
    for c in coders[1:]:
        if c.n_frames != first.n_frames:
            raise ValueError(f"coders '{first.coder}' and '{c.coder}' coded different frame counts")
        if c.scheme.groups != first.scheme.groups:  # ``source`` (the file) may differ; the codes may not
            raise ValueError(f"coders '{first.coder}' and '{c.coder}' used different coding schemes")


def concat(sessions: Sequence[Sequence[CoderCodes]]) -> list[CoderCodes]:
    """Several sessions' coders as one: each coder's frame tracks end to end, session after session.

    A coder missing from a session counts as not having coded its frames. Coders appear in order of
    first appearance. Per-session codes and window decisions are not carried (frame indices shift).
    """
    sessions = [list(s) for s in sessions]
    if not any(sessions):
        raise ValueError("no sessions' codes given")
    for s in sessions:
        if s:
            _check_coders(s)
    scheme: Scheme = next(s for s in sessions if s)[0].scheme
    names = list(dict.fromkeys(c.coder for s in sessions for c in s))
    lengths = [s[0].n_frames if s else 0 for s in sessions]
    for s in sessions:
        if s and s[0].scheme.groups != scheme.groups:
            raise ValueError("sessions were coded with different coding schemes")
    out = []
    for name in names:
        tracks = {}
        for g in scheme.frame_groups:
            code, source = [], []
            for s, n in zip(sessions, lengths, strict=True):
                c = next((c for c in s if c.coder == name), None)
                tr = c.tracks[g.name] if c is not None else Track.empty(n)
                code.append(tr.code)
                source.append(tr.source)
            tracks[g.name] = Track(np.concatenate(code).astype(np.int16), np.concatenate(source).astype(np.int8))
        out.append(CoderCodes(name, scheme, sum(lengths), tracks))
    return out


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


def consensus_codes(coders: Sequence[CoderCodes], name: str = "consensus") -> CoderCodes:
    """The coders' majority vote as one more coder's codes (ties and uncoded frames: -1), for the
    consensus track and for labelled data; sources are all ``manual``."""
    _check_coders(coders)
    first = coders[0]
    tracks = {}
    for g in first.scheme.frame_groups:
        labels, _ = consensus([c.tracks[g.name].code for c in coders], len(g.codes))
        tracks[g.name] = Track(labels.astype(np.int16), np.zeros(first.n_frames, np.int8))
    return CoderCodes(name, first.scheme, first.n_frames, tracks)


def disagreement_track(coders: Sequence[CoderCodes]) -> np.ndarray:
    """Per frame: True where coders differ in any frame group (the track the UI jumps along)."""
    _check_coders(coders)
    out = np.zeros(coders[0].n_frames, bool)
    for g in coders[0].scheme.frame_groups:
        out |= disagreement([c.tracks[g.name].code for c in coders])
    return out
