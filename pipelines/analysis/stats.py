"""The statistical tests the thesis reports (pure core): the ANOVAs through statsmodels and pingouin,
the rest on scipy.

Every test returns a frozen ``TestResult``: the statistic (F, t, odds ratio), its degrees of freedom
and p, as the thesis writes them (``F(1,7)=8.715, p=0.036``; ``t[64] = 3.39``; Fisher ``p < 0.01``).

- ``rm_anova``: one-way repeated-measures ANOVA (sphericity assumed), F(k−1, (k−1)(n−1)) (thesis §4.3.7),
  statsmodels' ``AnovaRM`` (pingouin's ``rm_anova`` always runs Mauchly's test, which divides by zero
  with 3 levels and 2 subjects, a table §4.3.7's analysis can meet).
- ``planned_contrast``: a within-subject contrast, F(1, n−1) = t² of the per-subject contrast scores
  (how §4.3.7's "planned contrast of the pre and post cue-issuing states against the cue-issuing
  states" is tested; the same F as a repeated-measures ANOVA of the two contrasted means).
- ``mixed_anova``: split-plot ANOVA, one between factor (condition) and one within factor (measure
  point), unequal group sizes allowed (thesis ch.7): between, within and interaction F, pingouin's
  ``mixed_anova`` (statsmodels has no between factor in ``AnovaRM``).
- ``pairwise_between``: LSD comparisons of the between factor's marginal means with the mixed
  ANOVA's between-subjects error term (SPSS' "pairwise comparisons", uncorrected as in the thesis).
- ``fisher_exact``: 2×2 Fisher exact probability test (two-sided by default; thesis §6.2.7).
- ``independent_t``: Student's (or Welch's) independent t-test; the thesis' planned Likert t-tests
  are directional (its t[47] = 1.69, p = 0.049 is one-sided), so ``alternative`` is a parameter.

Undefined results (too few subjects, zero variance) are NaN, never a made-up 0 or 1, and ``why_not``
says why in words (``needs ≥ 2 participants, has 1``), which ``report()`` shows instead of the result.
"""

from __future__ import annotations

import contextlib
import math
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import pandas as pd
import pingouin as pg
from scipy import stats as sps
from statsmodels.stats.anova import AnovaRM

from pipelines.analysis.fmt import fmt_p, fmt_stat

Alternative = Literal["two-sided", "greater", "less"]


@dataclass(frozen=True)
class TestResult:
    """One test: ``statistic`` (F, t or odds ratio) with ``df1``/``df2`` (NaN where not applicable)."""

    test: str
    effect: str
    statistic: float
    df1: float
    df2: float
    p: float
    n: int
    mean_difference: float = math.nan
    detail: str = ""
    why_not: str = ""
    """Where ``p`` is NaN: why the test could not be run, in words (``needs ≥ 2 participants, has 1``)."""

    __test__ = False  # not a pytest test class, despite the name

    def report(self) -> str:
        """The result as the thesis writes it, rounded for people: ``F(1,7)=8.72, p=0.0362``; an
        undefined test says why: ``not tested: needs ≥ 2 participants, has 1``."""
        if not math.isfinite(self.p):
            return f"not tested: {self.why_not or 'undefined'}"
        p = fmt_p(self.p)
        if self.test.startswith("fisher"):
            return f"Fisher exact, {p}"
        name = "t" if self.test.startswith("t") else "F"
        df1, df2 = (f"{d:.1f}".removesuffix(".0") for d in (self.df1, self.df2))
        df = df1 if math.isnan(self.df2) else f"{df1},{df2}"
        return f"{name}({df})={fmt_stat(self.statistic)}, {p}"


def needs(k: int, n: int, who: str = "participants") -> str:
    """``needs ≥ 2 participants, has 1``: the reason a test is not run."""
    return f"needs ≥ {k} {who}, has {n}"


NO_VARIANCE = "no variance: every participant's values are the same"


def _f_p(f: float, df1: float, df2: float) -> float:
    return float(sps.f.sf(f, df1, df2)) if np.isfinite(f) and df2 > 0 else math.nan


def _matrix(data: np.ndarray | Sequence[Sequence[float]]) -> np.ndarray:
    x = np.asarray(data, dtype=float)
    if x.ndim != 2:
        raise ValueError(f"expected a (subjects, levels) table, got shape {x.shape}")
    if not np.isfinite(x).all():
        raise ValueError("the table has missing values: drop the subjects first (listwise, as SPSS does)")
    return x


def _long(x: np.ndarray, groups: np.ndarray | None = None) -> pd.DataFrame:
    """A (subjects, levels) table in the long form the libraries read: one row per subject and level."""
    n, k = x.shape
    d: dict[str, np.ndarray] = {
        "subject": np.repeat(np.arange(n), k),
        "level": np.tile(np.arange(k), n),
        "y": x.ravel(),
    }
    if groups is not None:
        d["group"] = np.repeat(groups, k)
    return pd.DataFrame(d)


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Around the library calls: a zero error term's 0/0 is said as NaN by ``_defined``, and pingouin's
    own use of a pandas keyword deprecated in pandas 3 is not the user's concern."""
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="The inplace keyword", module="pingouin")
        yield


def _defined(f: float, p: float) -> tuple[float, float]:
    """F and p where F is defined; NaN for both where the error term is zero (F infinite or 0/0)."""
    return (float(f), float(p)) if np.isfinite(f) else (math.nan, math.nan)


def rm_anova(data: np.ndarray | Sequence[Sequence[float]], effect: str = "within") -> TestResult:
    """One-way repeated-measures ANOVA on a (subjects, levels) table, sphericity assumed."""
    x = _matrix(data)
    n, k = x.shape
    df1, df2 = k - 1, (k - 1) * (n - 1)
    if df1 < 1 or df2 < 1:
        why = needs(2, k, "levels") if df1 < 1 else needs(2, n)
        return TestResult("rm_anova", effect, math.nan, df1, df2, math.nan, n, why_not=why)
    # No subject x level residual (up to rounding): F is undefined, where AnovaRM would give 0 or noise
    resid = x - x.mean(axis=1, keepdims=True) - x.mean(axis=0) + x.mean()
    if np.abs(resid).max() <= 1e-12 * np.abs(x).max():
        why = "no residual variance: every participant's values change alike across the levels"
        return TestResult("rm_anova", effect, math.nan, df1, df2, math.nan, n, why_not=why)
    with _quiet():
        row = AnovaRM(_long(x), "y", "subject", within=["level"]).fit().anova_table.iloc[0]
    f, p = _defined(row["F Value"], row["Pr > F"])
    return TestResult("rm_anova", effect, f, df1, df2, p, n, why_not="" if math.isfinite(p) else NO_VARIANCE)


def planned_contrast(
    data: np.ndarray | Sequence[Sequence[float]], weights: Sequence[float], effect: str = "contrast"
) -> TestResult:
    """A within-subject contrast Σ w_j·x_ij (weights summing to 0), F(1, n−1) = n·L̄² / s²_L.

    ``mean_difference`` is the mean contrast score: with weights (−½, 1, −½) it is the cue-issuing
    mean minus the mean of pre and post, the thesis' δx̄."""
    x = _matrix(data)
    w = np.asarray(weights, float)
    if w.shape != (x.shape[1],):
        raise ValueError(f"{len(w)} contrast weights for {x.shape[1]} levels")
    if abs(w.sum()) > 1e-9 or not np.any(w):
        raise ValueError(f"contrast weights must sum to 0 and not all be 0, got {list(weights)}")
    score = x @ w
    n = len(score)
    var = float(score.var(ddof=1)) if n > 1 else math.nan
    mean = float(score.mean()) if n else math.nan
    f = n * mean * mean / var if n > 1 and var > 0 else math.nan
    why = needs(2, n) if n < 2 else "" if var > 0 else "no variance: the contrast is the same for every participant"
    return TestResult("contrast", effect, f, 1, n - 1, _f_p(f, 1, n - 1), n, mean, why_not=why)


@dataclass(frozen=True)
class MixedAnova:
    between: TestResult
    within: TestResult
    interaction: TestResult
    ms_between_error: float
    """The between-subjects error mean square (subjects within groups), for pairwise comparisons."""


def mixed_anova(
    data: np.ndarray | Sequence[Sequence[float]],
    groups: Sequence[str],
    between: str = "condition",
    within: str = "point",
) -> MixedAnova:
    """Split-plot ANOVA on a (subjects, levels) table with each subject's group (sphericity assumed).

    The between test uses subjects-within-groups as its error, the within and interaction tests the
    residual (levels x subjects within groups). That between error is k times the error mean square
    of a one-way ANOVA of the subjects' means, which is how it is had here.

    Undefined (NaN) without a subject more than groups, and also with 3 levels and exactly one more:
    pingouin's Mauchly test, run even uncorrected, divides by zero there (ch.7's tables have at
    least two passers-by per condition)."""
    x = _matrix(data)
    g = np.asarray(groups, dtype=object)
    n, k = x.shape
    if g.shape != (n,):
        raise ValueError(f"{len(g)} group labels for {n} subjects")
    a = len(set(g.tolist()))
    if n - a < 1 or (k == 3 and n - a == 1):
        why = needs(a + (2 if k == 3 else 1), n, f"participants over {a} groups")
        return MixedAnova(
            TestResult("mixed_anova", between, math.nan, a - 1, n - a, math.nan, n, why_not=why),
            TestResult("mixed_anova", within, math.nan, k - 1, (k - 1) * (n - a), math.nan, n, why_not=why),
            TestResult(
                "mixed_anova",
                f"{between} x {within}",
                math.nan,
                (a - 1) * (k - 1),
                (k - 1) * (n - a),
                math.nan,
                n,
                why_not=why,
            ),
            math.nan,
        )
    long = _long(x, g)
    means = pd.DataFrame({"group": g, "y": x.mean(axis=1)})
    with _quiet():
        aov = pg.mixed_anova(long, dv="y", within="level", subject="subject", between="group", correction=False)
        one_way = pg.anova(means, dv="y", between="group", detailed=True).set_index("Source")
    aov = aov.set_index("Source").reindex(columns=["DF1", "DF2", "F", "p_unc"])
    ms_sg = k * float(one_way.loc["Within", "MS"])

    def test(source: str, effect: str) -> TestResult:
        r = aov.loc[source]
        f, p = _defined(r["F"], r["p_unc"]) if r["DF1"] > 0 and r["DF2"] > 0 else (math.nan, math.nan)
        why = "" if math.isfinite(p) else NO_VARIANCE
        return TestResult("mixed_anova", effect, f, int(r["DF1"]), int(r["DF2"]), p, n, why_not=why)

    return MixedAnova(
        test("group", between), test("level", within), test("Interaction", f"{between} x {within}"), ms_sg
    )


def pairwise_between(
    data: np.ndarray | Sequence[Sequence[float]], groups: Sequence[str], ms_between_error: float
) -> list[TestResult]:
    """LSD t-tests between every pair of groups' marginal means (over the within levels).

    t = (M_a − M_b) / √(MS_S/G / k · (1/n_a + 1/n_b)), df = N − groups; two-sided."""
    x = _matrix(data)
    g = np.asarray(groups, dtype=object)
    n, k = x.shape
    names = sorted(set(g.tolist()))
    df = n - len(names)
    out = []
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            xa, xb = x[g == a].mean(axis=1), x[g == b].mean(axis=1)
            diff = float(xb.mean() - xa.mean())
            se = math.sqrt(ms_between_error / k * (1 / len(xa) + 1 / len(xb))) if df > 0 else math.nan
            t = diff / se if se > 0 else math.nan
            p = float(2 * sps.t.sf(abs(t), df)) if np.isfinite(t) else math.nan
            why = needs(len(names) + 1, n, "participants (more than groups)") if df <= 0 else ""
            why = why or ("" if math.isfinite(p) else NO_VARIANCE)
            out.append(TestResult("t_lsd", f"{b} - {a}", t, df, math.nan, p, len(xa) + len(xb), diff, why_not=why))
    return out


def paired_t(a: Sequence[float], b: Sequence[float], effect: str = "b - a") -> TestResult:
    """Paired t-test of b − a, two-sided (the within-factor pairwise comparisons)."""
    d = np.asarray(b, float) - np.asarray(a, float)
    n = len(d)
    sd = float(d.std(ddof=1)) if n > 1 else math.nan
    t = float(d.mean()) / (sd / math.sqrt(n)) if n > 1 and sd > 0 else math.nan
    p = float(2 * sps.t.sf(abs(t), n - 1)) if np.isfinite(t) else math.nan
    why = needs(2, n) if n < 2 else "" if math.isfinite(p) else "no variance: every difference is the same"
    return TestResult("t_paired", effect, t, n - 1, math.nan, p, n, float(d.mean()) if n else math.nan, why_not=why)


def fisher_exact(
    table: np.ndarray | Sequence[Sequence[int]], effect: str = "", alternative: Alternative = "two-sided"
) -> TestResult:
    """2×2 Fisher exact probability test on counts [[a, b], [c, d]]; ``statistic`` is the odds ratio."""
    t = np.asarray(table)
    if t.shape != (2, 2) or (t < 0).any() or not np.issubdtype(t.dtype, np.integer):
        raise ValueError(f"a 2x2 table of counts is needed, got {t.tolist()}")
    if t.sum() == 0:
        why = needs(1, 0)
        return TestResult(
            "fisher_exact", effect, math.nan, math.nan, math.nan, math.nan, 0, detail=str(t.tolist()), why_not=why
        )
    odds, p = sps.fisher_exact(t, alternative=alternative)
    return TestResult(
        "fisher_exact", effect, float(odds), math.nan, math.nan, float(p), int(t.sum()), detail=str(t.tolist())
    )


def independent_t(
    a: Sequence[float],
    b: Sequence[float],
    effect: str = "b - a",
    alternative: Alternative = "two-sided",
    equal_var: bool = True,
) -> TestResult:
    """Independent t-test of mean(b) − mean(a): Student's (pooled variance) or Welch's.

    ``alternative="greater"`` tests mean(b) > mean(a)."""
    xa, xb = np.asarray(a, float), np.asarray(b, float)
    xa, xb = xa[np.isfinite(xa)], xb[np.isfinite(xb)]
    na, nb = len(xa), len(xb)
    diff = float(xb.mean() - xa.mean()) if na and nb else math.nan
    if na < 2 or nb < 2:
        why = f"needs ≥ 2 participants in each group, has {na} and {nb}"
        return TestResult("t_independent", effect, math.nan, math.nan, math.nan, math.nan, na + nb, diff, why_not=why)
    va, vb = float(xa.var(ddof=1)), float(xb.var(ddof=1))
    if equal_var:
        df = na + nb - 2
        se = math.sqrt(((na - 1) * va + (nb - 1) * vb) / df * (1 / na + 1 / nb))
    else:
        se = math.sqrt(va / na + vb / nb)
        df = (va / na + vb / nb) ** 2 / ((va / na) ** 2 / (na - 1) + (vb / nb) ** 2 / (nb - 1)) if se > 0 else math.nan
    t = diff / se if se > 0 else math.nan
    if not np.isfinite(t):
        p = math.nan
    elif alternative == "two-sided":
        p = float(2 * sps.t.sf(abs(t), df))
    elif alternative == "greater":
        p = float(sps.t.sf(t, df))
    else:
        p = float(sps.t.cdf(t, df))
    name = "t_independent" if equal_var else "t_welch"
    why = "" if math.isfinite(p) else "no variance: the answers within each group are all the same"
    return TestResult(name, effect, t, df, math.nan, p, na + nb, diff, detail=alternative, why_not=why)
