"""pipelines.analysis.stats against scipy, pingouin, statsmodels and sums of squares by hand on
hand-made tables: each test is checked against something other than the library it runs on (the
RM-ANOVA is statsmodels', so pingouin and the hand decomposition check it; the mixed ANOVA is
pingouin's, so the hand decomposition and statsmodels' one-way ANOVA of subject means check it)."""

from __future__ import annotations

import math
import re

import numpy as np
import pandas as pd
import pingouin as pg
import pytest
from scipy import stats as sps
from statsmodels.formula.api import ols
from statsmodels.stats.anova import AnovaRM, anova_lm

from pipelines.analysis import stats

# 8 subjects x 3 stage groups (pre, cue-issuing, post), percentages: the shape of thesis §4.3.7.
RM = np.array(
    [
        [40.0, 61.0, 35.0],
        [22.0, 45.0, 30.0],
        [55.0, 58.0, 41.0],
        [31.0, 62.0, 29.0],
        [18.0, 20.0, 25.0],
        [47.0, 71.0, 50.0],
        [36.0, 39.0, 44.0],
        [29.0, 57.0, 21.0],
    ]
)


def _long(x: np.ndarray, levels: list[str]) -> pd.DataFrame:
    return pd.DataFrame(
        [{"s": i, "level": levels[j], "y": x[i, j]} for i in range(x.shape[0]) for j in range(x.shape[1])]
    )


def _rm_by_hand(x: np.ndarray) -> tuple[float, int, int]:
    """Textbook one-way RM-ANOVA: SS_total = SS_levels + SS_subjects + SS_error."""
    n, k = x.shape
    grand = x.mean()
    ss_levels = n * ((x.mean(axis=0) - grand) ** 2).sum()
    ss_subjects = k * ((x.mean(axis=1) - grand) ** 2).sum()
    ss_error = ((x - grand) ** 2).sum() - ss_levels - ss_subjects
    df1, df2 = k - 1, (k - 1) * (n - 1)
    return (ss_levels / df1) / (ss_error / df2), df1, df2


def test_rm_anova_equals_pingouin_and_the_sums_of_squares() -> None:
    r = stats.rm_anova(RM)
    df = _long(RM, ["pre", "cue", "post"])
    ref = pg.rm_anova(df, dv="y", within="level", subject="s", correction=False)
    assert r.statistic == pytest.approx(float(ref["F"].iloc[0]), rel=1e-10)
    assert r.p == pytest.approx(float(ref["p_unc"].iloc[0]), rel=1e-8)
    assert (r.df1, r.df2) == (2, 14)
    f, df1, df2 = _rm_by_hand(RM)
    assert r.statistic == pytest.approx(f, rel=1e-10)
    assert r.p == pytest.approx(sps.f.sf(f, df1, df2), rel=1e-8)


def test_rm_anova_of_two_subjects_and_undefined_tables() -> None:
    # Two participants with all three stage groups: pingouin's rm_anova fails there (its Mauchly test)
    two = RM[:2]
    r = stats.rm_anova(two)
    f, df1, df2 = _rm_by_hand(two)
    assert (r.df1, r.df2) == (2, 2)
    assert r.statistic == pytest.approx(f, rel=1e-10)
    assert r.p == pytest.approx(sps.f.sf(f, df1, df2), rel=1e-8)
    # no subject x level residual (each subject's values are its mean plus the level's effect)
    additive = np.array([[1.0, 3.0, 2.0], [11.0, 13.0, 12.0], [5.0, 7.0, 6.0]])
    for table in (np.full((4, 3), 25.0), additive, RM[:1]):
        r = stats.rm_anova(table)
        assert math.isnan(r.statistic) and math.isnan(r.p), table


def test_planned_contrast_is_the_rm_anova_of_the_contrasted_means() -> None:
    r = stats.planned_contrast(RM, [-0.5, 1.0, -0.5], "cue vs pre+post")
    two = np.column_stack([(RM[:, 0] + RM[:, 2]) / 2, RM[:, 1]])
    sm = AnovaRM(_long(two, ["prepost", "cue"]), "y", "s", within=["level"]).fit().anova_table
    assert r.statistic == pytest.approx(float(sm["F Value"].iloc[0]), rel=1e-10)
    assert r.p == pytest.approx(float(sm["Pr > F"].iloc[0]), rel=1e-8)
    assert (r.df1, r.df2) == (1, 7)  # F(1,7) as the thesis reports with 8 JA participants
    t = sps.ttest_rel(two[:, 1], two[:, 0])
    assert r.statistic == pytest.approx(t.statistic**2, rel=1e-10)
    assert r.mean_difference == pytest.approx(float((two[:, 1] - two[:, 0]).mean()))
    assert r.report().startswith("F(1,7)=")


def test_contrast_weights_are_checked() -> None:
    with pytest.raises(ValueError, match="sum to 0"):
        stats.planned_contrast(RM, [1, 1, 1])
    with pytest.raises(ValueError, match="weights for 3 levels"):
        stats.planned_contrast(RM, [1, -1])


# 3 conditions (unequal sizes) x Entry/Pass/Final displacement (m): the shape of ch.7.
MIXED = np.array(
    [
        [0.0, 0.12, 0.10],
        [0.0, -0.05, 0.02],
        [0.0, 0.20, 0.15],
        [0.0, 0.08, 0.11],
        [0.0, 0.61, 0.66],
        [0.0, 0.75, 0.70],
        [0.0, 0.52, 0.58],
        [0.0, 0.90, 0.83],
        [0.0, 1.20, 1.31],
        [0.0, 1.05, 1.15],
        [0.0, 1.32, 1.25],
    ]
)
GROUPS = ["Static"] * 4 + ["Dynamic"] * 4 + ["Responsive"] * 3


def _split_plot_by_hand(x: np.ndarray, groups: list[str]) -> dict[str, tuple[float, int, int]]:
    """Textbook split-plot ANOVA: SS_total = groups + subjects within groups + levels + groups x levels
    + residual; the between test's error is subjects within groups, the others' the residual."""
    g = np.array(groups)
    n, k = x.shape
    names = sorted(set(groups))
    a = len(names)
    grand = x.mean()
    ss_groups = sum(k * (g == m).sum() * (x[g == m].mean() - grand) ** 2 for m in names)
    ss_cells = sum((g == m).sum() * ((x[g == m].mean(axis=0) - grand) ** 2).sum() for m in names)
    ss_subjects = k * ((x.mean(axis=1) - grand) ** 2).sum()
    ss_levels = n * ((x.mean(axis=0) - grand) ** 2).sum()
    ss_inter = ss_cells - ss_groups - ss_levels
    ss_res = ((x - grand) ** 2).sum() - ss_subjects - ss_levels - ss_inter
    ms_sg = (ss_subjects - ss_groups) / (n - a)
    ms_res = ss_res / ((k - 1) * (n - a))
    df_res = (k - 1) * (n - a)
    return {
        "between": (ss_groups / (a - 1) / ms_sg, a - 1, n - a),
        "within": (ss_levels / (k - 1) / ms_res, k - 1, df_res),
        "interaction": (ss_inter / ((a - 1) * (k - 1)) / ms_res, (a - 1) * (k - 1), df_res),
    }


def test_mixed_anova_equals_the_sums_of_squares_and_a_one_way_anova_of_subject_means() -> None:
    r = stats.mixed_anova(MIXED, GROUPS)
    for part, (f, df1, df2) in _split_plot_by_hand(MIXED, GROUPS).items():
        ours = getattr(r, part)
        assert ours.statistic == pytest.approx(f, rel=1e-9), part
        assert ours.p == pytest.approx(sps.f.sf(f, df1, df2), rel=1e-6, abs=1e-300), part
        assert (ours.df1, ours.df2) == (df1, df2), part
    assert r.interaction.effect == "condition x point"
    # The between test is a one-way ANOVA of the subjects' means (statsmodels, not pingouin)
    means = pd.DataFrame({"g": GROUPS, "m": MIXED.mean(axis=1)})
    ref = anova_lm(ols("m ~ C(g)", data=means).fit())
    assert r.between.statistic == pytest.approx(float(ref["F"].iloc[0]), rel=1e-9)
    assert r.between.p == pytest.approx(float(ref["PR(>F)"].iloc[0]), rel=1e-6)
    assert r.ms_between_error == pytest.approx(3 * float(ref["mean_sq"].iloc[1]), rel=1e-12)


def test_mixed_anova_without_enough_subjects_is_undefined() -> None:
    # one subject per group: no error; 3 levels and one subject more than groups: pingouin cannot
    for n in (3, 4):
        r = stats.mixed_anova(MIXED[:n], ["a", "b", "c", "a"][:n])
        assert all(math.isnan(t.statistic) and math.isnan(t.p) for t in (r.between, r.within, r.interaction))
        assert (r.between.df1, r.between.df2) == (2, n - 3)


def test_pairwise_between_uses_the_between_subjects_error() -> None:
    r = stats.mixed_anova(MIXED, GROUPS)
    pw = {t.effect: t for t in stats.pairwise_between(MIXED, GROUPS, r.ms_between_error)}
    # By hand: subject means per group, pooled MS of subjects within groups (k = 3 levels).
    means = MIXED.mean(axis=1)
    g = np.array(GROUPS)
    ss = sum(((means[g == n] - means[g == n].mean()) ** 2).sum() for n in set(GROUPS)) * 3
    ms = ss / (len(GROUPS) - 3)
    assert r.ms_between_error == pytest.approx(ms)
    d = means[g == "Static"].mean() - means[g == "Dynamic"].mean()
    t = d / math.sqrt(ms / 3 * (1 / 4 + 1 / 4))
    got = pw["Static - Dynamic"]
    assert got.mean_difference == pytest.approx(d)
    assert got.statistic == pytest.approx(t)
    assert got.p == pytest.approx(2 * sps.t.sf(abs(t), len(GROUPS) - 3))


def test_fisher_exact_equals_scipy() -> None:
    table = [[9, 11], [1, 19]]
    r = stats.fisher_exact(table)
    odds, p = sps.fisher_exact(table)
    assert (r.statistic, r.p, r.n) == (pytest.approx(odds), pytest.approx(p), 40)
    assert stats.fisher_exact(table, alternative="greater").p == pytest.approx(
        sps.fisher_exact(table, alternative="greater")[1]
    )
    with pytest.raises(ValueError, match="2x2"):
        stats.fisher_exact([[1, 2, 3], [4, 5, 6]])
    assert math.isnan(stats.fisher_exact([[0, 0], [0, 0]]).p)


@pytest.mark.parametrize("alternative", ["two-sided", "greater", "less"])
@pytest.mark.parametrize("equal_var", [True, False])
def test_independent_t_equals_scipy_and_pingouin(alternative: str, equal_var: bool) -> None:
    control = [3, 2, 4, 3, 5, 1, 3, 4, 2, 6, 3]
    ja = [5, 7, 4, 6, 6, 3, 7, 5]
    r = stats.independent_t(control, ja, alternative=alternative, equal_var=equal_var)  # type: ignore[arg-type]
    ref = sps.ttest_ind(ja, control, alternative=alternative, equal_var=equal_var)
    assert r.statistic == pytest.approx(ref.statistic)
    assert r.p == pytest.approx(ref.pvalue)
    alt = {"two-sided": "two-sided", "greater": "greater", "less": "less"}[alternative]
    pgr = pg.ttest(ja, control, alternative=alt, correction=not equal_var)
    assert r.df1 == pytest.approx(float(pgr["dof"].iloc[0]))
    assert r.p == pytest.approx(float(pgr["p_val"].iloc[0]))


def test_reports_are_rounded_and_undefined_tests_say_why() -> None:
    r = stats.planned_contrast(RM, [-0.5, 1.0, -0.5])
    assert re.fullmatch(r"F\(1,7\)=\d+\.\d\d, (p=0\.\d{3,5}|p < 0\.001)", r.report()), r.report()
    assert stats.TestResult("contrast", "", 8.7154, 1, 7, 0.03621, 8).report() == "F(1,7)=8.72, p=0.0362"
    assert stats.TestResult("fisher_exact", "", 2.0, math.nan, math.nan, 1.0, 8).report() == "Fisher exact, p=1.00"
    one = stats.rm_anova(RM[:1])
    assert math.isnan(one.p) and one.report() == "not tested: needs ≥ 2 participants, has 1"
    assert stats.planned_contrast(RM[:1], [-0.5, 1.0, -0.5]).why_not == "needs ≥ 2 participants, has 1"
    flat = stats.rm_anova(np.tile([10.0, 20.0, 30.0], (4, 1)) + np.arange(4)[:, None])
    assert flat.report().startswith("not tested: no residual variance")
    t = stats.independent_t([3.0], [4.0, 5.0, 6.0])
    assert t.report() == "not tested: needs ≥ 2 participants in each group, has 1 and 3"
    m = stats.mixed_anova(MIXED[:4], ["a", "b", "c", "a"])
    assert m.between.why_not == "needs ≥ 5 participants over 3 groups, has 4"
    assert "nan" not in " ".join(x.report() for x in (one, flat, t, m.between, m.within))
