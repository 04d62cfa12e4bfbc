"""Codes as labels and adapting Read to them (pipelines.read.labels, pipelines.read.adapt)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.angles import wrap_rad
from pipelines.annotation.codes import CoderCodes, Track, load_scheme
from pipelines.read.adapt import (
    MIN_PER_CLASS,
    AdaptedFusion,
    LookingCalibrator,
    YawResidual,
    adapt,
    look_features,
    yaw_labels,
)
from pipelines.read.labels import (
    HEAD_SHARE,
    OBJECT,
    OTHER,
    ROBOT,
    CodedDataset,
    code_kinds,
    frame_labels,
)
from pipelines.read.perception import facing_yaw_rad
from pipelines.read.s6_look import gaze_target, nearest_target


def _coder(name: str, code: list[int]) -> CoderCodes:
    scheme = load_scheme()
    n = len(code)
    empty = CoderCodes.empty(name, scheme, n)
    track = Track(np.array(code, np.int16), np.zeros(n, np.int8))
    return CoderCodes(name, scheme, n, {**empty.tracks, scheme.looking_group.name: track})


def test_the_thesis_scheme_gives_one_looking_code_two_objects_and_other() -> None:
    kinds, names = code_kinds(load_scheme())
    assert dict(zip(names, kinds.tolist(), strict=True)) == {
        "left_object": OBJECT,
        "robot": ROBOT,
        "right_object": OBJECT,
        "other": OTHER,
    }


def test_consensus_drops_the_frames_where_two_coders_disagree_and_counts_them() -> None:
    ann = _coder("ann", [1, 1, 0, -1, 3, 3])
    bob = _coder("bob", [1, 3, 0, 2, -1, 3])
    code, dropped, who = frame_labels([ann, bob])
    # frame 1: 1 vs 3 (tie, dropped); frame 3, 4: only one coder coded it (a majority of one)
    assert code.tolist() == [1, -1, 0, 2, 3, 3] and dropped == 1 and who == "ann+bob"
    code, dropped, who = frame_labels([ann, bob], "bob")
    assert code.tolist() == [1, 3, 0, 2, -1, 3] and dropped == 0 and who == "bob"
    with pytest.raises(ValueError, match="no codes of coder 'cy'"):
        frame_labels([ann, bob], "cy")
    with pytest.raises(ValueError, match="nobody has coded"):
        frame_labels([])


@settings(max_examples=60, deadline=None)
@given(
    st.floats(1.0, 3.0),
    st.floats(-1.5, 1.5),
    st.floats(-2.0, 2.0),
    st.floats(-2.0, 2.0),
)
def test_a_head_facing_an_object_by_its_direction_has_that_object_as_its_gaze_target(
    hx: float, hy: float, ox: float, oy: float
) -> None:
    head, obj = (hx, hy, 1.6), (ox, oy, 0.8)
    if np.hypot(ox - hx, oy - hy) < 0.3:
        return
    yaw = facing_yaw_rad(head, obj)
    assert -np.pi <= yaw <= np.pi
    assert gaze_target(np.array(head), yaw, {"box": obj}) == "box"


@settings(max_examples=80, deadline=None)
@given(
    st.floats(1.0, 3.0),
    st.floats(-1.5, 1.5),
    st.floats(-1.2, 1.2),
    st.lists(st.tuples(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0)), min_size=1, max_size=3),
)
def test_the_prefills_gaze_target_from_rows_is_the_live_pipelines(
    hx: float, hy: float, yaw: float, objects: list[tuple[float, float]]
) -> None:
    head = np.array([hx, hy, 1.6])
    marks = {f"o{k}": (ox, oy, 0.8) for k, (ox, oy) in enumerate(objects) if np.hypot(ox - hx, oy - hy) > 0.3}
    if not marks:
        return
    off = wrap_rad(np.array([facing_yaw_rad(head, xyz) for xyz in marks.values()]) - yaw)  # as the rows hold them
    assert nearest_target(tuple(marks), off) == gaze_target(head, yaw, marks)


def _dataset(n: int, rng: np.random.Generator, band_deg: float) -> CodedDataset:
    """Frames whose base θ̂ runs over ±40° and whose coders call Looking |θ̂| < band_deg."""
    yaw = np.radians(rng.uniform(-40, 40, n))
    X = np.zeros((n, 25))
    X[:, 0], X[:, 1], X[:, 2] = yaw, yaw, -yaw
    X[:, 3], X[:, 4] = rng.uniform(1, 3, n), rng.uniform(-1, 1, n)
    X[:, 5:] = rng.normal(0, 0.01, (n, 20))
    kind = np.where(np.abs(np.degrees(yaw)) < band_deg, ROBOT, OTHER).astype(np.int8)
    z = np.zeros(n)
    return CodedDataset(
        X, yaw, np.full(n, np.radians(4)), z, kind, np.full(n, np.nan), np.zeros(n, np.int64), z.astype(np.int64)
    )


def test_the_calibrator_learns_where_the_coders_put_the_edge_of_looking() -> None:
    rng = np.random.default_rng(0)
    data = _dataset(2000, rng, band_deg=6.0)
    cal = LookingCalibrator().fit(look_features(data.X, data.yaw_rad, data.std_rad), data.looking)
    test = _dataset(2000, np.random.default_rng(1), band_deg=6.0)
    p = cal.predict_proba(look_features(test.X, test.yaw_rad, test.std_rad))[:, 1]
    assert np.mean((p >= 0.5) == test.looking) > 0.97
    # the shipped rule (±10° band) calls the 6-10° heads Looking; the calibrator does not
    between = (np.abs(np.degrees(test.yaw_rad)) > 7) & (np.abs(np.degrees(test.yaw_rad)) < 10)
    assert between.sum() > 50 and np.mean(p[between] < 0.5) > 0.9
    assert cal.get_params() == {"C": 1.0} and hasattr(cal, "logistic_")


def test_the_calibrator_refuses_a_single_class() -> None:
    data = _dataset(400, np.random.default_rng(0), band_deg=90.0)  # everyone Looking
    with pytest.raises(ValueError, match=f"each needs at least {MIN_PER_CLASS}"):
        LookingCalibrator().fit(look_features(data.X, data.yaw_rad, data.std_rad), data.looking)


def test_yaw_labels_pull_to_the_band_push_out_of_it_and_take_the_objects_head_share() -> None:
    yaw = np.radians([0.0, 15.0, -15.0, 5.0, -20.0, 30.0])
    kind = np.array([ROBOT, ROBOT, ROBOT, OTHER, OBJECT, OTHER], np.int8)
    obj = np.array([np.nan, np.nan, np.nan, np.nan, np.radians(-35.0), np.nan])
    n = len(yaw)
    z = np.zeros(n)
    data = CodedDataset(np.zeros((n, 25)), yaw, z, z, kind, obj, z.astype(np.int64), z.astype(np.int64))
    rows, r, noise = yaw_labels(data)
    # a Looking frame inside the band and a Not Looking one outside say nothing beyond θ̂
    assert rows.tolist() == [1, 2, 3, 4]
    np.testing.assert_allclose(np.degrees(r), [-5.0, 5.0, 5.0, HEAD_SHARE * -35.0 + 20.0], atol=1e-9)
    assert np.all(noise > 0)


def test_the_residual_corrects_a_constant_bias_and_falls_back_to_zero_far_from_its_data() -> None:
    rng = np.random.default_rng(0)
    Z = np.column_stack([rng.uniform(-0.3, 0.3, 400), rng.normal(0, 0.1, (400, 4))])
    r = np.full(400, np.radians(6.0)) + rng.normal(0, np.radians(2.0), 400)
    res = YawResidual(max_samples=300).fit(Z, r, np.full(400, np.radians(3.0)))
    near = res.predict(Z[:50])
    assert np.degrees(near).mean() == pytest.approx(6.0, abs=1.5)
    far = res.predict(np.column_stack([np.full(5, 50.0), np.full((5, 4), 50.0)]))
    assert np.all(np.abs(np.degrees(far)) < 0.5)


def test_adapt_starts_again_from_an_adapted_models_base_and_says_why_theta_was_left() -> None:
    from pipelines.read.model import load

    fusion, _fine, _card = load()
    data = _dataset(600, np.random.default_rng(0), band_deg=8.0)
    adapted, record = adapt(fusion, data)
    assert isinstance(adapted, AdaptedFusion) and adapted.base is fusion
    assert record["yaw_adapted"] is False and "not asked for" in str(record["yaw_not_adapted_because"])
    _, record = adapt(fusion, data, yaw=True)  # asked for, but the codes hold no θ label here
    assert record["yaw_adapted"] is False and "θ labels" in str(record["yaw_not_adapted_because"])
    again, _ = adapt(adapted, data, yaw=False)
    assert again.base is fusion and again.yaw is None
    mu, sd = fusion.predict(data.X[:20], return_std=True)
    assert np.all(sd > 0)
    mu2, sd2, p = adapted.estimate(data.X[:20])
    np.testing.assert_array_equal(mu, mu2)  # no θ correction: the base's θ and σ
    np.testing.assert_array_equal(sd, sd2)
    assert np.all((p >= 0) & (p <= 1))


def test_the_calibrators_regularisation_is_chosen_on_held_out_sessions_when_there_are_three() -> None:
    from pipelines.read.adapt import C_GRID, choose_C

    data = _dataset(900, np.random.default_rng(0), band_deg=6.0)
    F = look_features(data.X, data.yaw_rad, data.std_rad)
    C, how = choose_C(F, data.looking, np.zeros(900, np.int64))
    assert C == min(C_GRID) and "too few to cross-validate" in how
    C, how = choose_C(F, data.looking, np.arange(900) % 3)
    assert C in C_GRID and "cross-validated over 3 sessions" in how
    # a sharp edge at 6°: the least regularised fits it best on held-out sessions
    assert C == max(C_GRID)
