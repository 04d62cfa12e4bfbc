"""Agreement statistics: hand-computed tables, scikit-learn and krippendorff on the same data, the report."""

from __future__ import annotations

import json
import math
import warnings

import krippendorff
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from sklearn.metrics import cohen_kappa_score
from sklearn.metrics import confusion_matrix as sk_confusion

from pipelines.annotation.agreement import (
    cohen_kappa,
    concat,
    confusion_matrix,
    consensus,
    consensus_codes,
    disagreement,
    disagreement_track,
    fleiss_kappa,
    krippendorff_alpha_nominal,
    percent_agreement,
)
from pipelines.annotation.agreement_report import LOOKING_CODES, agreement_report, concat_strata
from pipelines.annotation.codes import CoderCodes, Track, load_scheme

SCHEME = load_scheme("thesis")


def _pairs_table(table: list[list[int]]) -> tuple[np.ndarray, np.ndarray]:
    """Two coders' labels from a 2-D contingency table (rows: coder A's code, columns: coder B's)."""
    a, b = [], []
    for i, row in enumerate(table):
        for j, count in enumerate(row):
            a += [i] * count
            b += [j] * count
    return np.array(a), np.array(b)


def _coder(name: str, n: int, rng: np.random.Generator | None = None, **codes: np.ndarray) -> CoderCodes:
    """A coder of the thesis scheme: given groups' codes, the others random (or uncoded without rng)."""
    tracks = {}
    for g in SCHEME.frame_groups:
        if g.name in codes:
            code = np.asarray(codes[g.name], np.int16)
        elif rng is not None:
            code = rng.integers(-1, len(g.codes), n).astype(np.int16)
        else:
            code = np.full(n, -1, np.int16)
        tracks[g.name] = Track(code, np.zeros(n, np.int8))
    return CoderCodes(name, SCHEME, n, tracks)


# --------------------------------------------------------------------------------------------
# Hand-computed tables


@pytest.mark.parametrize(
    ("table", "kappa", "pa"),
    [
        # Wikipedia, "Cohen's kappa", simple example: p_o = 0.7, p_e = 0.5 -> κ = 0.4.
        ([[20, 5], [10, 15]], 0.4, 70.0),
        # Wikipedia, same percent agreement, different κ: p_e = 0.54 -> 0.1304; p_e = 0.46 -> 0.2593.
        ([[45, 15], [25, 15]], (0.60 - 0.54) / (1 - 0.54), 60.0),
        ([[25, 35], [5, 35]], (0.60 - 0.46) / (1 - 0.46), 60.0),
    ],
)
def test_cohen_kappa_hand_tables(table: list[list[int]], kappa: float, pa: float) -> None:
    a, b = _pairs_table(table)
    assert cohen_kappa(a, b, 2) == pytest.approx(kappa, abs=1e-12)
    assert percent_agreement(a, b) == pytest.approx(pa)
    assert confusion_matrix(a, b, 2).tolist() == table
    assert confusion_matrix(b, a, 2).tolist() == np.array(table).T.tolist()


# Fleiss (1971) as in Wikipedia "Fleiss' kappa": 10 subjects, 14 raters, 5 categories, κ = 0.210
# (P̄ = 0.378, P̄e = 0.213).
FLEISS_TABLE = [
    [0, 0, 0, 0, 14],
    [0, 2, 6, 4, 2],
    [0, 0, 3, 5, 6],
    [0, 3, 9, 2, 0],
    [2, 2, 8, 1, 1],
    [7, 7, 0, 0, 0],
    [3, 2, 6, 3, 0],
    [2, 5, 3, 2, 2],
    [6, 5, 2, 1, 0],
    [0, 2, 2, 3, 7],
]


def test_fleiss_kappa_fleiss_1971_table() -> None:
    # Fleiss' κ depends only on how many raters chose each category per subject: rater r gets the
    # r-th rating of each subject's row.
    ratings = np.array([np.repeat(np.arange(5), row) for row in FLEISS_TABLE]).T  # (14 raters, 10 subjects)
    kappa = fleiss_kappa(list(ratings), 5)
    assert round(kappa, 3) == 0.210
    n, m = 10, 14
    p_j = np.array(FLEISS_TABLE).sum(0) / (n * m)
    assert p_j.round(3).tolist() == [0.143, 0.2, 0.279, 0.15, 0.229]


# Krippendorff (2011), "Computing Krippendorff's Alpha-Reliability", the example with missing values:
# 4 observers, 12 units, values 1..5; nominal α = 0.743.
NAN = np.nan
KRIPP = np.array(
    [
        [1, 2, 3, 3, 2, 1, 4, 1, 2, NAN, NAN, NAN],
        [1, 2, 3, 3, 2, 2, 4, 1, 2, 5, NAN, 3],
        [NAN, 3, 3, 3, 2, 3, 4, 2, 2, 5, 1, NAN],
        [1, 2, 3, 3, 2, 4, 4, 1, 2, 5, 1, NAN],
    ]
)


def test_krippendorff_alpha_textbook_example() -> None:
    labels = np.where(np.isnan(KRIPP), -1, KRIPP - 1).astype(int)
    alpha = krippendorff_alpha_nominal(list(labels), 5)
    assert round(alpha, 3) == 0.743
    assert alpha == pytest.approx(krippendorff.alpha(reliability_data=KRIPP, level_of_measurement="nominal"))
    # Unit 12 has one value and drops out; removing it changes nothing.
    assert krippendorff_alpha_nominal(list(labels[:, :11]), 5) == pytest.approx(alpha)


def test_zero_variance_is_nan_but_percent_agreement_is_reported() -> None:
    a = np.zeros(20, int)
    assert math.isnan(cohen_kappa(a, a, 3))
    assert percent_agreement(a, a) == 100.0
    assert math.isnan(fleiss_kappa([a, a, a], 3))
    assert math.isnan(krippendorff_alpha_nominal([a, a, a], 3))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert math.isnan(cohen_kappa_score(a, a))  # scikit-learn agrees: undefined
    # Constant but different codes: chance agreement 0, observed 0 -> κ = 0, not undefined.
    assert cohen_kappa(a, a + 1, 3) == 0.0
    # Nothing coded by both.
    assert math.isnan(cohen_kappa(np.array([0, -1]), np.array([-1, 1]), 2))
    assert math.isnan(percent_agreement(np.array([0, -1]), np.array([-1, 1])))


def test_bad_labels_are_refused() -> None:
    with pytest.raises(ValueError, match="length"):
        cohen_kappa(np.zeros(3, int), np.zeros(4, int), 2)
    with pytest.raises(ValueError, match="not a code index"):
        cohen_kappa(np.array([0, 2]), np.array([0, 1]), 2)
    with pytest.raises(ValueError, match="below -1"):
        fleiss_kappa([np.array([0, -2]), np.array([0, 1])], 2)
    with pytest.raises(ValueError, match="integer"):
        cohen_kappa(np.array([0.0, 1.0]), np.array([0, 1]), 2)


# --------------------------------------------------------------------------------------------
# Against scikit-learn and krippendorff on random data


@st.composite
def coders_labels(draw, min_coders: int = 2, max_coders: int = 5, missing: bool = True):
    k = draw(st.integers(2, 5))
    n = draw(st.integers(2, 200))
    m = draw(st.integers(min_coders, max_coders))
    lo = -1 if missing else 0
    x = draw(arrays(np.int64, (m, n), elements=st.integers(lo, k - 1)))
    return k, x


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(coders_labels(2, 2))
def test_cohen_and_confusion_match_sklearn(data) -> None:
    k, x = data
    a, b = x
    both = (a >= 0) & (b >= 0)
    ours = confusion_matrix(a, b, k)
    if both.sum() == 0:  # scikit-learn refuses empty input
        assert ours.sum() == 0 and math.isnan(cohen_kappa(a, b, k))
        return
    assert ours.tolist() == sk_confusion(a[both], b[both], labels=list(range(k))).tolist()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        theirs = cohen_kappa_score(a[both], b[both], labels=list(range(k)))
    assert _same(cohen_kappa(a, b, k), float(theirs))
    assert percent_agreement(a, b) == pytest.approx(100 * np.mean(a[both] == b[both]))


@settings(max_examples=200, deadline=None)
@given(coders_labels(2, 6))
def test_krippendorff_matches_the_krippendorff_package(data) -> None:
    k, x = data
    values = x[x >= 0]
    pairable = ((x >= 0).sum(0) >= 2).sum()
    ours = krippendorff_alpha_nominal(list(x), k)
    if pairable == 0 or len(np.unique(values)) < 2:
        return  # the package refuses these (one value in the domain); ours is NaN or defined by the formula
    rel = np.where(x >= 0, x, np.nan).astype(float)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        theirs = krippendorff.alpha(reliability_data=rel, level_of_measurement="nominal", value_domain=list(range(k)))
    assert _same(ours, float(theirs))


def _fleiss_by_the_book(x: np.ndarray, k: int) -> float:
    """Fleiss (1971) subject by subject, straight from the definition (frames coded by all)."""
    x = x[:, (x >= 0).all(0)]
    m, n = x.shape
    counts = np.array([[np.sum(x[:, i] == j) for j in range(k)] for i in range(n)])
    p_i = [(sum(c * c for c in row) - m) / (m * (m - 1)) for row in counts]
    p_j = counts.sum(0) / (n * m)
    p_bar, pe = float(np.mean(p_i)), float(np.sum(p_j**2))
    return (p_bar - pe) / (1 - pe) if pe < 1 else math.nan


@settings(max_examples=150, deadline=None)
@given(coders_labels(2, 6))
def test_fleiss_matches_the_definition_and_scotts_pi_for_two(data) -> None:
    k, x = data
    if not (x >= 0).all(0).any():
        assert math.isnan(fleiss_kappa(list(x), k))
        return
    assert _same(fleiss_kappa(list(x), k), _fleiss_by_the_book(x, k))
    if x.shape[0] == 2:
        a, b = x[:, (x >= 0).all(0)]
        p = np.bincount(np.concatenate([a, b]), minlength=k) / (2 * len(a))  # Scott's π: pooled marginals
        pe = float(np.sum(p * p))
        pi = (np.mean(a == b) - pe) / (1 - pe) if pe < 1 else math.nan
        assert _same(fleiss_kappa([a, b], k), float(pi))


# --------------------------------------------------------------------------------------------
# Properties


@settings(max_examples=100, deadline=None)
@given(coders_labels(2, 4), st.randoms(use_true_random=False))
def test_symmetry_and_relabelling_invariance(data, rnd) -> None:
    k, x = data
    a, b = x[0], x[1]
    assert _same(cohen_kappa(a, b, k), cohen_kappa(b, a, k))
    assert _same(percent_agreement(a, b), percent_agreement(b, a))
    perm = list(range(k))
    rnd.shuffle(perm)
    lut = np.array([*perm, -1])  # -1 stays -1
    y = lut[x]
    assert _same(cohen_kappa(y[0], y[1], k), cohen_kappa(a, b, k))
    assert _same(fleiss_kappa(list(y), k), fleiss_kappa(list(x), k))
    assert _same(krippendorff_alpha_nominal(list(y), k), krippendorff_alpha_nominal(list(x), k))
    order = rnd.sample(range(len(x)), len(x))  # coders' order does not matter for Fleiss / Krippendorff
    assert _same(fleiss_kappa(list(x[order]), k), fleiss_kappa(list(x), k))
    assert _same(krippendorff_alpha_nominal(list(x[order]), k), krippendorff_alpha_nominal(list(x), k))


@settings(max_examples=100, deadline=None)
@given(coders_labels(1, 1), st.integers(2, 5))
def test_identical_coders(data, m) -> None:
    k, x = data
    a = x[0]
    labels, agree = consensus([a] * m, k)
    assert labels.tolist() == a.tolist()
    assert agree.tolist() == (a >= 0).tolist()
    assert not disagreement([a] * m).any()
    coded = a[a >= 0]
    if len(np.unique(coded)) >= 2:  # perfect agreement with variance -> exactly 1
        assert cohen_kappa(a, a, k) == 1.0
        assert fleiss_kappa([a] * m, k) == pytest.approx(1.0)
        assert krippendorff_alpha_nominal([a] * m, k) == pytest.approx(1.0)
    if len(coded):
        assert percent_agreement(a, a) == 100.0


def test_consensus_majority_ties_and_disagreement() -> None:
    a = np.array([0, 1, 2, -1, 0, 2, -1])
    b = np.array([0, 1, 1, -1, -1, 2, 1])
    c = np.array([1, 2, 0, -1, -1, 2, 1])
    labels, agree = consensus([a, b, c], 3)
    # 2 of 3 | 2 of 3 | all differ (tie) | nobody | one coder | all agree | 2 coders agree, 1 uncoded
    assert labels.tolist() == [0, 1, -1, -1, 0, 2, 1]
    assert agree.tolist() == [False, False, False, False, False, True, False]
    assert disagreement([a, b, c]).tolist() == [True, True, True, False, False, False, False]
    # One against one is a tie.
    assert consensus([np.array([0]), np.array([1])], 2)[0].tolist() == [-1]


# --------------------------------------------------------------------------------------------
# The report


def _three_coders(n: int = 600, seed: int = 3) -> list[CoderCodes]:
    rng = np.random.default_rng(seed)
    truth = {g.name: rng.integers(0, len(g.codes), n) for g in SCHEME.frame_groups}
    out = []
    for name in ("alice", "bob", "carol"):
        codes = {}
        for g in SCHEME.frame_groups:
            c = truth[g.name].copy()
            flip = rng.random(n) < 0.25
            c[flip] = rng.integers(0, len(g.codes), flip.sum())
            c[rng.random(n) < 0.05] = -1
            codes[g.name] = c
        out.append(_coder(name, n, **codes))
    return out


def test_report_rows_per_group_pair_and_stratum() -> None:
    coders = _three_coders()
    n = coders[0].n_frames
    stage = np.array(["GL", "S1", "S2"], dtype=object)[np.arange(n) * 3 // n]
    stage[:10] = None  # frames outside any stage: in "all" only
    condition = np.where(np.arange(n) % 2, "JA", "noJA")
    report = agreement_report(coders, {"stage": stage, "condition": condition})
    assert report.coders == ("alice", "bob", "carol")
    assert list(report.groups) == ["gaze", "point", "pickup", "looking"]
    assert report.groups["looking"] == LOOKING_CODES
    assert report.scopes == ("all", "stage=GL", "stage=S1", "stage=S2", "condition=JA", "condition=noJA")
    assert len(report.pairwise) == 4 * 6 * 3 and len(report.multi) == 4 * 6

    masks = {
        "all": np.ones(n, bool),
        "stage=GL": stage == "GL",
        "stage=S1": stage == "S1",
        "stage=S2": stage == "S2",
        "condition=JA": condition == "JA",
        "condition=noJA": condition == "noJA",
    }
    labels = {g.name: [c.tracks[g.name].code for c in coders] for g in SCHEME.frame_groups}
    labels["looking"] = [c.looking() for c in coders]
    names = [c.coder for c in coders]
    for r in report.pairwise:
        i, j = names.index(r.coders[0]), names.index(r.coders[1])
        k = len(report.groups[r.group])
        a, b = labels[r.group][i][masks[r.scope]], labels[r.group][j][masks[r.scope]]
        assert r.kappa == pytest.approx(cohen_kappa(a, b, k))
        assert r.percent_agreement == pytest.approx(percent_agreement(a, b))
        assert r.n_frames == int(((a >= 0) & (b >= 0)).sum())
        assert [list(row) for row in r.confusion] == confusion_matrix(a, b, k).tolist()
        assert r.codes == report.groups[r.group]
    for r in report.multi:
        k = len(report.groups[r.group])
        xs = [x[masks[r.scope]] for x in labels[r.group]]
        assert r.fleiss_kappa == pytest.approx(fleiss_kappa(xs, k))
        assert r.krippendorff_alpha == pytest.approx(krippendorff_alpha_nominal(xs, k))
        assert r.percent_agreement == pytest.approx(percent_agreement(*xs))
        assert r.n_frames == int(np.all([x >= 0 for x in xs], axis=0).sum())
        assert r.n_pairable == int((np.sum([x >= 0 for x in xs], axis=0) >= 2).sum())


def test_two_coders_have_no_multi_rows_and_no_looking_without_a_looking_group() -> None:
    coders = _three_coders()[:2]
    report = agreement_report(coders)
    assert report.multi == () and report.scopes == ("all",)
    assert {r.coders for r in report.pairwise} == {("alice", "bob")}
    data = SCHEME.to_dict()
    for g in data["groups"]:
        for c in g["codes"]:
            c.pop("looking", None)
    from pipelines.annotation.codes import parse_scheme

    plain = parse_scheme(data, "test")
    recoded = [CoderCodes(c.coder, plain, c.n_frames, c.tracks) for c in coders]
    assert "looking" not in agreement_report(recoded).groups


def test_json_shape_and_null_for_undefined() -> None:
    n = 50
    same = np.zeros(n, int)  # both constant, same code: κ undefined
    coders = [_coder("a", n, gaze=same, point=np.arange(n) % 3), _coder("b", n, gaze=same, point=np.arange(n) % 3)]
    doc = json.loads(agreement_report(coders, {"stage": np.array(["x"] * n)}).to_json())
    assert set(doc) >= {"pairwise", "multi", "coders", "groups", "scopes", "n_frames"}
    whole = [r for r in doc["pairwise"] if r["scope"] == "all"]
    assert {r["group"] for r in whole} == {"gaze", "point", "pickup", "looking"}
    for r in doc["pairwise"]:
        assert set(r) >= {"coders", "group", "kappa", "percent_agreement", "n_frames", "scope", "confusion"}
        assert r["coders"] == ["a", "b"]
    gaze = next(r for r in whole if r["group"] == "gaze")
    assert gaze["kappa"] is None and gaze["percent_agreement"] == 100.0 and gaze["n_frames"] == n
    assert gaze["confusion"][0][0] == n
    point = next(r for r in whole if r["group"] == "point")
    assert point["kappa"] == 1.0
    pickup = next(r for r in whole if r["group"] == "pickup")  # nobody coded it
    assert pickup["kappa"] is None and pickup["percent_agreement"] is None and pickup["n_frames"] == 0
    looking = next(r for r in whole if r["group"] == "looking")  # left_object everywhere: !L constant
    assert looking["confusion"] == [[n, 0], [0, 0]]


def test_markdown_lists_groups_scopes_and_confusions() -> None:
    coders = _three_coders(n=90)
    md = agreement_report(coders, {"stage": np.array(["GL"] * 45 + ["S1"] * 45)}).to_markdown()
    for text in ("## gaze", "## looking", "stage=GL", "alice × bob", "Fleiss' κ", "Krippendorff's α", "Confusion"):
        assert text in md
    assert "| left_object | robot | right_object | other |" in md


def test_sessions_pool_frame_by_frame() -> None:
    rng = np.random.default_rng(7)
    s1 = [_coder("alice", 40, rng), _coder("bob", 40, rng), _coder("carol", 40, rng)]
    s2 = [_coder("bob", 25, rng), _coder("alice", 25, rng)]  # carol did not code session 2
    pooled = concat([s1, s2])
    assert [c.coder for c in pooled] == ["alice", "bob", "carol"]
    assert all(c.n_frames == 65 for c in pooled)
    gaze = {c.coder: c.tracks["gaze"].code for c in pooled}
    assert gaze["alice"].tolist() == s1[0].tracks["gaze"].code.tolist() + s2[1].tracks["gaze"].code.tolist()
    assert (gaze["carol"][40:] == -1).all()

    stage1 = np.array(["GL"] * 20 + ["S1"] * 20, dtype=object)
    strata = [{"stage": stage1, "condition": "JA"}, {"stage": np.array(["S1"] * 25), "condition": "noJA"}]
    nested = agreement_report([s1, s2], strata)
    flat = agreement_report(pooled, concat_strata(strata, [40, 25]))
    assert nested.to_json() == flat.to_json()
    row = next(
        r for r in nested.pairwise if r.group == "gaze" and r.scope == "condition=JA" and r.coders == ("alice", "bob")
    )
    assert row.kappa == pytest.approx(cohen_kappa(s1[0].tracks["gaze"].code, s1[1].tracks["gaze"].code, 4))
    # Pooling is not averaging: κ over both sessions comes from the pooled table.
    row = next(r for r in nested.pairwise if r.group == "gaze" and r.scope == "all" and r.coders == ("alice", "bob"))
    assert row.kappa == pytest.approx(cohen_kappa(gaze["alice"], gaze["bob"], 4))


def test_report_refuses_mismatched_coders() -> None:
    with pytest.raises(ValueError, match="different frame counts"):
        agreement_report([_coder("a", 10), _coder("b", 11)])
    with pytest.raises(ValueError, match="twice"):
        agreement_report([_coder("a", 10), _coder("a", 10)])
    with pytest.raises(ValueError, match="stratum 'stage'"):
        agreement_report([_coder("a", 10), _coder("b", 10)], {"stage": np.array(["x"] * 9)})


def test_consensus_codes_and_disagreement_track() -> None:
    n = 6
    a = _coder("a", n, gaze=[0, 1, 2, 3, -1, 1], point=[0] * n, pickup=[1] * n)
    b = _coder("b", n, gaze=[0, 1, 3, 3, -1, 1], point=[0] * n, pickup=[1] * n)
    c = _coder("c", n, gaze=[0, 2, 1, 3, 2, 1], point=[0, 0, 0, 0, 0, 1], pickup=[1] * n)
    cons = consensus_codes([a, b, c])
    assert cons.coder == "consensus"
    assert cons.tracks["gaze"].code.tolist() == [0, 1, -1, 3, 2, 1]
    assert cons.tracks["point"].code.tolist() == [0] * n
    assert disagreement_track([a, b, c]).tolist() == [False, True, True, False, False, True]
