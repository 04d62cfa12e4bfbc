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

Boundary tolerance (``tolerated``; ``agreement_report(..., tolerance=N)``), as event-coding studies
report it: a frame where two coders differ counts as agreement when each has the other's code within
±N frames of it, i.e. they differ only in where a boundary lies. N = 0 is frame-exact agreement.

Codes of several sessions pool frame by frame (``concat``). ``agreement_report``
(``pipelines.annotation.agreement_report``) computes all of them per code group, scope and stratum.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import combinations

import numpy as np

from pipelines.annotation.codes import UNCODED, CoderCodes, Scheme, Track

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
# Several coders' codes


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
