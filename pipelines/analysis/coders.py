"""Who coded the study's gaze and how well the coders agree: the head of the analysis report.

Cohen's κ per pair of coders over the frames both coded, pooled over the sessions both coded (frame by
frame, as ``agreement`` pools), on the scheme's gaze group and on Looking / Not Looking. With
``--source estimates`` and coded sessions, the estimator is compared with the coders' consensus the same way.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import combinations

import numpy as np

from pipelines.analysis.inputs import StudySession
from pipelines.annotation.agreement import confusion_matrix, consensus_codes, kappa_from_confusions
from pipelines.annotation.codes import CoderCodes

ESTIMATOR = "estimator"


@dataclass(frozen=True)
class PairAgreement:
    """Two coders (or the estimator and the coders' consensus) over the sessions both coded."""

    coders: tuple[str, str]
    sessions: int
    n_frames: int
    """Frames both coded (gaze group)."""
    kappa: float
    """Cohen's κ on the gaze group; NaN where undefined (no frame, or one code only)."""
    percent: float
    kappa_looking: float
    """Cohen's κ on Looking / Not Looking."""


@dataclass(frozen=True)
class CodingSummary:
    source: str
    coders: tuple[tuple[str, tuple[str, ...]], ...]
    """(session file, its coders) per session."""
    pairs: tuple[PairAgreement, ...]
    estimator: PairAgreement | None = None
    """The estimates against the coders' consensus (``--source estimates`` on coded sessions)."""

    @property
    def all_coders(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(c for _, cs in self.coders for c in cs))


def _labels(c: CoderCodes) -> tuple[np.ndarray, np.ndarray, int]:
    """Gaze-group code indices and Looking (1/0, -1 uncoded) per frame, and the gaze group's size."""
    g = c.scheme.looking_group
    if g is None:
        raise ValueError(f"the coding scheme '{c.scheme.name}' has no gaze (looking) group")
    return c.tracks[g.name].code.astype(np.int64), c.looking().astype(np.int64), len(g.codes)


def _pair(names: tuple[str, str], pieces: Sequence[tuple[np.ndarray, ...]], k: int) -> PairAgreement:
    """κ and agreement of (a gaze, b gaze, a Looking, b Looking) label arrays pooled over sessions."""
    gaze = sum((confusion_matrix(a, b, k) for a, b, _, _ in pieces), np.zeros((k, k), np.int64))
    look = sum((confusion_matrix(a, b, 2) for _, _, a, b in pieces), np.zeros((2, 2), np.int64))
    kappa, pa, n = kappa_from_confusions(gaze)
    kappa_l, _, _ = kappa_from_confusions(look)
    return PairAgreement(names, len(pieces), int(n), float(kappa), float(pa), float(kappa_l))


def _estimates_labels(s: StudySession) -> tuple[np.ndarray, np.ndarray] | None:
    """The estimates as the coders' gaze indices and Looking, where the session is coded."""
    if not s.coders or s.gaze is None:
        return None
    g = s.coders[0].scheme.looking_group
    if g is None:
        return None
    index = {c.name: i for i, c in enumerate(g.codes)}
    looking = {c.name: int(bool(c.looking)) for c in g.codes}
    code = np.array([index.get(x, -1) if x is not None else -1 for x in s.gaze], np.int64)
    look = np.array([looking.get(x, -1) if x is not None else -1 for x in s.gaze], np.int64)
    return code, look


def coding_summary(sessions: Sequence[StudySession], source: str) -> CodingSummary:
    """The coders of each session and their pairwise κ (see the module's docstring)."""
    per_session = tuple((s.path.name, tuple(c.coder for c in s.coders)) for s in sessions)
    names = list(dict.fromkeys(c.coder for s in sessions for c in s.coders))
    pairs = []
    k = 0
    for a, b in combinations(names, 2):
        pieces = []
        for s in sessions:
            by = {c.coder: c for c in s.coders}
            if a in by and b in by:
                (ga, la, k), (gb, lb, _) = _labels(by[a]), _labels(by[b])
                pieces.append((ga, gb, la, lb))
        if pieces:
            pairs.append(_pair((a, b), pieces, k))
    estimator = None
    if source == "estimates":
        pieces = []
        for s in sessions:
            est = _estimates_labels(s)
            if est is not None:
                ref = s.coders[0] if len(s.coders) == 1 else consensus_codes(list(s.coders))
                gr, lr, k = _labels(ref)
                pieces.append((est[0], gr, est[1], lr))
        if pieces:
            estimator = _pair((ESTIMATOR, "coders"), pieces, k)
    return CodingSummary(source, per_session, tuple(pairs), estimator)


def kappa_text(x: float) -> str:
    """κ to 2 decimals; undefined κ (one code only, or no frame both coded) says so."""
    return "undefined (one code only)" if math.isnan(x) else f"{x:.2f}"
