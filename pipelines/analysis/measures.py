"""The thesis' gaze measures (§4.2) per participant and stage, and its look statistics (§5.1).

Input is one participant's per-frame gaze location (a code name such as ``left_object``,
``right_object``, ``robot``, ``other``; None where not coded or not seen) with the frames' times and
stages. Everything here is a pure function of those arrays; ``pipelines/analysis/inputs.py`` builds
them from sessions and codes.

**Time.** A frame lasts until the next frame (the last one as long as the median frame), so
sessions with an uneven frame rate (the thesis' Kinect logged 0.5-5 Hz) weigh frames by time.
Frames with no code count nowhere: percentages are of the coded time.

**Fixations and saccades.** A *fixation* is a run of frames with one code. Runs shorter than
``min_dwell_s`` (default ``MIN_DWELL_S`` = 0.1 s, the usual lower bound of a fixation) are glances
in passing, not fixations: they are dropped, and the fixations either side of them (or of uncoded
frames) merge when they have the same code, so A, brief B, A is one look at A. A *saccade* is an
entry into a location: every fixation after the participant's first (the first was not entered
under observation). A saccade counts in the stage of its first frame. Time measures use the raw
per-frame codes (a dropped glance's time still counts where it was).

**Measures** (thesis §4.2; values are percentages 0-100; OB = both objects, JA the object of the
robot's JA cue, CH the object the participant chose, ! the other one):

=================  ============================================================
``%t(OBvs!OB)``    time at OB / all coded time
``%s(OBvs!OB)``    saccades to OB / all saccades
``%t(JAvsTotal)``  time at JA / all coded time (JA condition only); ``%s`` saccades
``%t(!JAvsTotal)`` time at !JA / all coded time; ``%s`` saccades
``%t(CHvsTotal)``  time at CH / all coded time; ``%s`` saccades
``%t(!CHvsTotal)`` time at !CH / all coded time; ``%s`` saccades
``%t(CHvs!CH)``    time at CH / time at either object; ``%s`` saccades
=================  ============================================================

A measure whose denominator is zero (no saccade in a stage, no look at an object) is undefined
and gives no row. **Stage groups** (§4.3.7): ``pre`` = IS and IW, ``cue-issuing`` = GL and PG,
``post`` = AC; each group is measured over its frames pooled, next to the single stages.

**Looks** (§5.1): a look is a fixation on a Looking code (the robot), with the same minimum
dwell and merging (a look's length runs from its first to its last frame). Per participant: the
number of looks, their lengths, and the % of the coded time spent Looking.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

MIN_DWELL_S = 0.1
OBJECTS = ("left_object", "right_object")
ROBOT_GAZE_CODES = ("robot",)  # the gaze codes that count as Looking at the robot
STAGE_GROUPS: Mapping[str, tuple[str, ...]] = {"pre": ("IS", "IW"), "cue-issuing": ("GL", "PG"), "post": ("AC",)}
"""Thesis §4.3.7: pre cue-issuing (IS & IW), cue-issuing (GL & PG), post cue-issuing (AC)."""
GROUP_CONTRAST = (-0.5, 1.0, -0.5)
"""The planned contrast over (pre, cue-issuing, post): cue-issuing against pre and post."""
MEASURES = (
    "%t(OBvs!OB)",
    "%s(OBvs!OB)",
    "%t(JAvsTotal)",
    "%s(JAvsTotal)",
    "%t(!JAvsTotal)",
    "%s(!JAvsTotal)",
    "%t(CHvsTotal)",
    "%s(CHvsTotal)",
    "%t(!CHvsTotal)",
    "%s(!CHvsTotal)",
    "%t(CHvs!CH)",
    "%s(CHvs!CH)",
)


@dataclass(frozen=True)
class Fixation:
    """A run of one code (after dropping runs shorter than the minimum dwell and merging)."""

    code: str
    first: int
    last: int
    start_s: float
    end_s: float

    @property
    def length_s(self) -> float:
        return self.end_s - self.start_s


@dataclass(frozen=True)
class MeasureRow:
    participant: str
    condition: str
    stage: str
    measure: str
    value: float


@dataclass(frozen=True)
class GazeRecord:
    """One participant's gaze: per frame the time (s), its duration, the code and the stage."""

    participant: str
    condition: str
    t_s: np.ndarray
    code: np.ndarray
    """Object array of code names, None where not coded."""
    stage: np.ndarray
    """Object array of stage names, "" outside any stage."""
    ja_object: str | None = None
    chosen: str | None = None

    def __post_init__(self) -> None:
        n = len(self.t_s)
        if self.code.shape != (n,) or self.stage.shape != (n,):
            raise ValueError(f"{self.participant}: t_s, code and stage must have one value per frame")

    @property
    def dur_s(self) -> np.ndarray:
        return frame_durations(self.t_s)


def frame_durations(t_s: np.ndarray) -> np.ndarray:
    """Each frame lasts until the next; the last as long as the median frame interval."""
    t = np.asarray(t_s, float)
    if len(t) < 2:
        return np.zeros(len(t))
    d = np.diff(t)
    return np.append(d, float(np.median(d)))


def fixations(code: np.ndarray, t_s: np.ndarray, min_dwell_s: float = MIN_DWELL_S) -> list[Fixation]:
    """Runs of one code, runs shorter than ``min_dwell_s`` dropped, equal neighbours merged."""
    code = np.asarray(code, dtype=object)
    dur = frame_durations(t_s)
    t = np.asarray(t_s, float)
    runs: list[Fixation] = []
    i, n = 0, len(code)
    while i < n:
        j = i
        while j + 1 < n and code[j + 1] == code[i]:
            j += 1
        if code[i] is not None and float(dur[i : j + 1].sum()) >= min_dwell_s - 1e-9:
            c = str(code[i])
            if runs and runs[-1].code == c:  # same code across a dropped glance or an uncoded gap
                runs[-1] = Fixation(c, runs[-1].first, j, runs[-1].start_s, float(t[j] + dur[j]))
            else:
                runs.append(Fixation(c, i, j, float(t[i]), float(t[j] + dur[j])))
        i = j + 1
    return runs


def saccade_frames(code: np.ndarray, t_s: np.ndarray, min_dwell_s: float = MIN_DWELL_S) -> list[tuple[int, str]]:
    """(first frame, location) of every saccade: each fixation after the first."""
    return [(f.first, f.code) for f in fixations(code, t_s, min_dwell_s)[1:]]


def _pct(num: float, den: float) -> float:
    return 100.0 * num / den if den > 0 else math.nan


def _measures_of(
    code: np.ndarray, dur: np.ndarray, sacc: Sequence[str], ja: str | None, ch: str | None
) -> dict[str, float]:
    coded = np.array([c is not None for c in code], bool)
    total = float(dur[coded].sum())

    def t(locs: Iterable[str]) -> float:
        s = set(locs)
        return float(dur[[c in s for c in code]].sum()) if len(code) else 0.0

    def s(locs: Iterable[str]) -> int:
        st = set(locs)
        return sum(1 for c in sacc if c in st)

    n = len(sacc)
    out = {"%t(OBvs!OB)": _pct(t(OBJECTS), total), "%s(OBvs!OB)": _pct(s(OBJECTS), n)}
    for name, obj in (("JA", ja), ("CH", ch)):
        if obj not in OBJECTS:
            continue
        other = next(o for o in OBJECTS if o != obj)
        out[f"%t({name}vsTotal)"] = _pct(t([obj]), total)
        out[f"%s({name}vsTotal)"] = _pct(s([obj]), n)
        out[f"%t(!{name}vsTotal)"] = _pct(t([other]), total)
        out[f"%s(!{name}vsTotal)"] = _pct(s([other]), n)
        if name == "CH":
            out["%t(CHvs!CH)"] = _pct(t([obj]), t(OBJECTS))
            out["%s(CHvs!CH)"] = _pct(s([obj]), s(OBJECTS))
    return out


def gaze_measures(
    rec: GazeRecord,
    min_dwell_s: float = MIN_DWELL_S,
    groups: Mapping[str, Sequence[str]] = STAGE_GROUPS,
) -> list[MeasureRow]:
    """Every §4.2 measure of one participant, per stage (in order of appearance) and stage group."""
    dur = rec.dur_s
    sacc = saccade_frames(rec.code, rec.t_s, min_dwell_s)
    sacc_stage = [(rec.stage[f], c) for f, c in sacc]
    stages = [s for s in dict.fromkeys(rec.stage.tolist()) if s]
    scopes: list[tuple[str, set[str]]] = [(s, {s}) for s in stages]
    scopes += [(g, set(members)) for g, members in groups.items() if set(members) & set(stages)]
    rows = []
    for scope, members in scopes:
        m = np.array([s in members for s in rec.stage], bool)
        in_scope = [c for s, c in sacc_stage if s in members]
        values = _measures_of(rec.code[m], dur[m], in_scope, rec.ja_object, rec.chosen)
        for name in MEASURES:
            v = values.get(name, math.nan)
            if math.isfinite(v):
                rows.append(MeasureRow(rec.participant, rec.condition, scope, name, v))
    return rows


# --------------------------------------------------------------------------------------------
# Looks (thesis §5.1)


@dataclass(frozen=True)
class LookStats:
    participant: str
    condition: str
    n_looks: int
    look_lengths_s: tuple[float, ...]
    looking_s: float
    coded_s: float
    first_s: float
    """Time of the participant's first coded frame (the start of their interaction)."""

    @property
    def percent_looking(self) -> float:
        return _pct(self.looking_s, self.coded_s)

    @property
    def mean_look_s(self) -> float:
        return float(np.mean(self.look_lengths_s)) if self.look_lengths_s else math.nan


def look_stats(
    participant: str,
    condition: str,
    code: np.ndarray,
    t_s: np.ndarray,
    min_dwell_s: float = MIN_DWELL_S,
    looking_codes: Sequence[str] = ROBOT_GAZE_CODES,
) -> LookStats:
    """Looks at the robot (fixations on a Looking code) and the % of coded time Looking."""
    code = np.asarray(code, dtype=object)
    lk = set(looking_codes)
    looking = np.array([None if c is None else ("L" if c in lk else "!L") for c in code], dtype=object)
    dur = frame_durations(t_s)
    coded = np.array([c is not None for c in code], bool)
    looks = [f for f in fixations(looking, t_s, min_dwell_s) if f.code == "L"]
    first = float(np.asarray(t_s)[coded][0]) if coded.any() else math.nan
    return LookStats(
        participant,
        condition,
        len(looks),
        tuple(f.length_s for f in looks),
        float(dur[looking == "L"].sum()),
        float(dur[coded].sum()),
        first,
    )


@dataclass(frozen=True)
class LookSummary:
    """§5.1's summary: number of looks (x̄, σ over participants), look length (over all looks),
    % of time Looking (over participants). σ with n − 1."""

    n_participants: int
    looks_mean: float
    looks_sd: float
    length_mean_s: float
    length_sd_s: float
    percent_mean: float
    percent_sd: float


def _mean_sd(x: Sequence[float]) -> tuple[float, float]:
    a = np.asarray(x, float)
    a = a[np.isfinite(a)]
    return (float(a.mean()) if len(a) else math.nan, float(a.std(ddof=1)) if len(a) > 1 else math.nan)


def summarize_looks(stats: Sequence[LookStats]) -> LookSummary:
    n_m, n_sd = _mean_sd([s.n_looks for s in stats])
    l_m, l_sd = _mean_sd([x for s in stats for x in s.look_lengths_s])
    p_m, p_sd = _mean_sd([s.percent_looking for s in stats])
    return LookSummary(len(stats), n_m, n_sd, l_m, l_sd, p_m, p_sd)


def looking_over_time(
    tracks: Sequence[tuple[np.ndarray, np.ndarray]],
    step_s: float = 0.5,
    looking_codes: Sequence[str] = ROBOT_GAZE_CODES,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fig. 5.6: at each time since each participant's start, how many are Looking and how many
    are still interacting. ``tracks``: (t_s, code) per participant; a participant is interacting
    from their first to their last coded frame."""
    spans = []
    for t_s, code in tracks:
        coded = np.array([c is not None for c in code], bool)
        if coded.any():
            t = np.asarray(t_s, float)
            spans.append((t[coded] - t[coded][0], np.asarray(code, dtype=object)[coded], t[coded][-1] - t[coded][0]))
    end = max((s[2] for s in spans), default=0.0)
    grid = np.arange(0.0, end + step_s, step_s)
    n_look = np.zeros(len(grid), int)
    n_in = np.zeros(len(grid), int)
    lk = set(looking_codes)
    for rel, code, length in spans:
        idx = np.clip(np.searchsorted(rel, grid, side="right") - 1, 0, len(rel) - 1)
        inside = grid <= length + 1e-9
        n_in += inside
        n_look += inside & np.array([code[i] in lk for i in idx], bool)
    return grid, n_look, n_in


# --------------------------------------------------------------------------------------------
# Lateral displacement (thesis ch.7)

POINTS = ("Entry", "Pass", "Final")


@dataclass(frozen=True)
class Displacement:
    """Lateral position change (m, + toward the device's arrows) from the Entry position, at the
    Entry, Pass and Final measure points (Entry is 0 by definition, as in the thesis' Fig. 7.4)."""

    participant: str
    condition: str
    entry_m: float
    pass_m: float
    final_m: float

    @classmethod
    def from_positions(
        cls, participant: str, condition: str, entry_y_m: float, pass_y_m: float, final_y_m: float
    ) -> Displacement:
        return cls(participant, condition, 0.0, pass_y_m - entry_y_m, final_y_m - entry_y_m)

    @property
    def values(self) -> tuple[float, float, float]:
        return (self.entry_m, self.pass_m, self.final_m)
