"""The statistical tests the thesis reports, on numpy / scipy only (pure core).

Every test returns a frozen ``TestResult``: the statistic (F, t, odds ratio), its degrees of freedom
and p, as the thesis writes them (``F(1,7)=8.715, p=0.036``; ``t[64] = 3.39``; Fisher ``p < 0.01``).

- ``rm_anova``: one-way repeated-measures ANOVA (sphericity assumed), F(k−1, (k−1)(n−1)) (thesis §4.3.7).
- ``planned_contrast``: a within-subject contrast, F(1, n−1) = t² of the per-subject contrast scores
  (how §4.3.7's "planned contrast of the pre and post cue-issuing states against the cue-issuing
  states" is tested; the same F as a repeated-measures ANOVA of the two contrasted means).
- ``mixed_anova``: split-plot ANOVA, one between factor (condition) and one within factor (measure
  point), unequal group sizes allowed (thesis ch.7): between, within and interaction F.
- ``pairwise_between``: LSD comparisons of the between factor's marginal means with the mixed
  ANOVA's between-subjects error term (SPSS' "pairwise comparisons", uncorrected as in the thesis).
- ``fisher_exact``: 2×2 Fisher exact probability test (two-sided by default; thesis §6.2.7).
- ``independent_t``: Student's (or Welch's) independent t-test; the thesis' planned Likert t-tests
  are directional (its t[47] = 1.69, p = 0.049 is one-sided), so ``alternative`` is a parameter.

Undefined results (too few subjects, zero variance) are NaN, never a made-up 0 or 1.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import stats as sps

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

    __test__ = False  # not a pytest test class, despite the name

    def report(self) -> str:
        """The result as the thesis writes it: ``F(1,7)=8.715, p=0.036``."""
        p = "p < 0.001" if self.p < 0.001 else f"p={self.p:.3f}"
        if self.test.startswith("fisher"):
            return f"Fisher exact, {p}"
        name = "t" if self.test.startswith("t") else "F"
        df = f"{self.df1:g}" if math.isnan(self.df2) else f"{self.df1:g},{self.df2:g}"
        return f"{name}({df})={self.statistic:.3f}, {p}"


def _f_p(f: float, df1: float, df2: float) -> float:
    return float(sps.f.sf(f, df1, df2)) if np.isfinite(f) and df2 > 0 else math.nan


def _matrix(data: np.ndarray | Sequence[Sequence[float]]) -> np.ndarray:
    x = np.asarray(data, dtype=float)
    if x.ndim != 2:
        raise ValueError(f"expected a (subjects, levels) table, got shape {x.shape}")
    if not np.isfinite(x).all():
        raise ValueError("the table has missing values: drop the subjects first (listwise, as SPSS does)")
    return x


def rm_anova(data: np.ndarray | Sequence[Sequence[float]], effect: str = "within") -> TestResult:
    """One-way repeated-measures ANOVA on a (subjects, levels) table, sphericity assumed."""
    x = _matrix(data)
    n, k = x.shape
    grand = x.mean()
    ss_cond = n * float(((x.mean(axis=0) - grand) ** 2).sum())
    ss_subj = k * float(((x.mean(axis=1) - grand) ** 2).sum())
    ss_err = float(((x - grand) ** 2).sum()) - ss_cond - ss_subj
    df1, df2 = k - 1, (k - 1) * (n - 1)
    f = (ss_cond / df1) / (ss_err / df2) if df1 > 0 and df2 > 0 and ss_err > 0 else math.nan
    return TestResult("rm_anova", effect, f, df1, df2, _f_p(f, df1, df2), n)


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
    return TestResult("contrast", effect, f, 1, n - 1, _f_p(f, 1, n - 1), n, mean)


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

    SS_total splits into groups, subjects within groups, levels, groups × levels and the residual
    (levels × subjects within groups); the between test uses subjects-within-groups as its error,
    the within and interaction tests the residual."""
    x = _matrix(data)
    g = np.asarray(groups, dtype=object)
    n, k = x.shape
    if g.shape != (n,):
        raise ValueError(f"{len(g)} group labels for {n} subjects")
    names = sorted(set(g.tolist()))
    a = len(names)
    grand = x.mean()
    subj_mean = x.mean(axis=1)
    level_mean = x.mean(axis=0)
    ss_groups = ss_cells = 0.0
    for name in names:
        xg = x[g == name]
        ss_groups += k * len(xg) * float((xg.mean() - grand) ** 2)
        ss_cells += len(xg) * float(((xg.mean(axis=0) - grand) ** 2).sum())
    ss_subjects = k * float(((subj_mean - grand) ** 2).sum())
    ss_levels = n * float(((level_mean - grand) ** 2).sum())
    ss_inter = ss_cells - ss_groups - ss_levels
    ss_total = float(((x - grand) ** 2).sum())
    ss_sg = ss_subjects - ss_groups
    ss_res = ss_total - ss_subjects - ss_levels - ss_inter
    df_b, df_sg = a - 1, n - a
    df_w, df_res = k - 1, (k - 1) * (n - a)
    df_i = (a - 1) * (k - 1)
    ms_sg = ss_sg / df_sg if df_sg > 0 else math.nan
    ms_res = ss_res / df_res if df_res > 0 else math.nan

    def test(ss: float, df: int, ms_err: float, df_err: int, effect: str) -> TestResult:
        f = (ss / df) / ms_err if df > 0 and ms_err > 0 else math.nan
        return TestResult("mixed_anova", effect, f, df, df_err, _f_p(f, df, df_err), n)

    return MixedAnova(
        test(ss_groups, df_b, ms_sg, df_sg, between),
        test(ss_levels, df_w, ms_res, df_res, within),
        test(ss_inter, df_i, ms_res, df_res, f"{between} x {within}"),
        ms_sg,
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
            out.append(TestResult("t_lsd", f"{b} - {a}", t, df, math.nan, p, len(xa) + len(xb), diff))
    return out


def paired_t(a: Sequence[float], b: Sequence[float], effect: str = "b - a") -> TestResult:
    """Paired t-test of b − a, two-sided (the within-factor pairwise comparisons)."""
    d = np.asarray(b, float) - np.asarray(a, float)
    n = len(d)
    sd = float(d.std(ddof=1)) if n > 1 else math.nan
    t = float(d.mean()) / (sd / math.sqrt(n)) if n > 1 and sd > 0 else math.nan
    p = float(2 * sps.t.sf(abs(t), n - 1)) if np.isfinite(t) else math.nan
    return TestResult("t_paired", effect, t, n - 1, math.nan, p, n, float(d.mean()) if n else math.nan)


def fisher_exact(
    table: np.ndarray | Sequence[Sequence[int]], effect: str = "", alternative: Alternative = "two-sided"
) -> TestResult:
    """2×2 Fisher exact probability test on counts [[a, b], [c, d]]; ``statistic`` is the odds ratio."""
    t = np.asarray(table)
    if t.shape != (2, 2) or (t < 0).any() or not np.issubdtype(t.dtype, np.integer):
        raise ValueError(f"a 2x2 table of counts is needed, got {t.tolist()}")
    if t.sum() == 0:
        return TestResult("fisher_exact", effect, math.nan, math.nan, math.nan, math.nan, 0, detail=str(t.tolist()))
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
        return TestResult("t_independent", effect, math.nan, math.nan, math.nan, math.nan, na + nb, diff)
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
    return TestResult(name, effect, t, df, math.nan, p, na + nb, diff, detail=alternative)
