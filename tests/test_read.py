"""The Read pipeline's stages on synthetic data with known truth and on the real recordings."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from sklearn.utils.estimator_checks import parametrize_with_checks

from pipelines.angles import circular_error_rad
from pipelines.messages import CameraIntrinsics, DepthFrame, PersonTruth, Transform
from pipelines.read.pipeline import Models, State, step
from pipelines.read.s1_points import to_sensor
from pipelines.read.s2_people import Person, Tracks, find_people, track
from pipelines.read.s3_head import fpye_rad, head, hss
from pipelines.read.s5_fusion import GPFusion
from pipelines.read.s6_look import gaze_target, p_looking
from pipelines.session import Session
from pipelines.session.ros_import import import_recording
from pipelines.sim.run import SimConfig, Simulation

from .test_real_data import read_biwi_depth

BAGS = ["2019-05-03-12-41-38.bag", "2019-05-03-12-42-18.bag", "2019-05-03-12-42-30.bag"]


@pytest.mark.parametrize("name", BAGS)
def test_person_and_head_found_in_the_real_bags(shared_data: Path, tmp_path: Path, name: str) -> None:
    with Session.open(import_recording(shared_data / "ros1-person-2m" / name, tmp_path / "s.mcap").out) as s:
        depth = s.depth()[0]
    people = find_people(to_sensor(depth, stride=2))
    ahead = [p for p in people if abs(p.y_m) < 0.4]  # the man stands in front of the robot
    assert len(ahead) == 1
    p = ahead[0]
    assert 1.6 < p.x_m < 2.2 and len(p.cloud) > 5000
    h = head(p)
    assert h is not None and len(h.cloud) > 300
    assert 0.1 < np.ptp(h.cloud[:, 1]) < 0.45  # head (and maybe a shoulder) wide, not a wall


def test_person_and_head_found_in_the_biwi_frame(shared_data: Path) -> None:
    depth = read_biwi_depth(shared_data / "biwi-frame" / "frame_00100_depth.bin")
    k = CameraIntrinsics(640, 480, 575.816, 575.816, 320.0, 240.0)
    (p,) = find_people(to_sensor(DepthFrame(0, depth, k), stride=2))
    h = head(p)
    assert h is not None
    # ground-truth head centre (optical mm: 74.08, -83.64, 913.94) in the sensor frame; the cloud's
    # centroid lies on the visible surface, a few cm nearer the camera than the head's centre
    truth = np.array([0.91394, -0.07408, 0.08364])
    assert np.linalg.norm(h.centre_m - truth) < 0.1
    assert h.centre_m[0] < truth[0]


def _sim_frames(name: str, seconds: float, **kw: object) -> list[tuple[DepthFrame, np.ndarray | None, list]]:
    sim = Simulation(SimConfig(name, seconds=seconds, **kw))  # type: ignore[arg-type]
    out = []
    for st in sim.frames():
        depth = next(m for m in st.messages if isinstance(m, DepthFrame))
        pose = next((m.T_parent_child for m in st.messages if isinstance(m, Transform)), None)
        if pose is None:
            pose = sim.scenario.rigs[0].T_base_camera()
        out.append((depth, pose, [m for m in st.messages if isinstance(m, PersonTruth) and m.camera == depth.camera]))
    return out


@pytest.fixture(scope="module")
def walk_frames() -> list:
    return _sim_frames("elevator-foyer", 6.0, seed=3, people=2)


def test_people_found_where_the_simulator_put_them(walk_frames: list) -> None:
    found, errors = 0, []
    n = 0
    for depth, pose, truths in walk_frames[::3]:
        people = find_people(to_sensor(depth, pose, stride=2))
        for t in truths:
            if not t.in_view or not 1.0 < t.x_m < 4.0:
                continue
            n += 1
            d = min((np.hypot(p.x_m - t.x_m, p.y_m - t.y_m) for p in people), default=np.inf)
            if d < 0.35:
                found += 1
                errors.append(d)
    assert n > 20 and found / n > 0.85 and np.median(errors) < 0.15, (n, found, np.median(errors))


def _frontal_person(rng: np.random.Generator) -> np.ndarray:
    """A person 2 m ahead facing the sensor: the visible half of an ellipsoid head on shoulders."""
    u, v = rng.uniform(-1, 1, (2, 3000))
    head = np.column_stack([2.0 - 0.09 * np.sqrt(np.clip(1 - u**2 - v**2, 0, 1)), 0.075 * u, 0.45 + 0.11 * v])
    head = head[u**2 + v**2 <= 1]
    a, b = rng.uniform(-1, 1, (2, 4000))
    body = np.column_stack([2.05 + 0.05 * a**2, 0.22 * a, -0.4 + 0.7 * (b + 1) / 2])  # shoulders and chest
    return np.concatenate([head, body]).astype(np.float32)


def _people(xyz: np.ndarray) -> list:
    from pipelines.read.s1_points import Cloud

    return find_people(Cloud(xyz, np.arange(len(xyz), dtype=np.int32), 1.25, False))


def test_a_flat_cut_out_of_a_person_is_not_a_person() -> None:
    """Same silhouette, no relief: a wall or a door seen edge-on passes the width tests, a head has depth."""
    rng = np.random.default_rng(4)
    pts = _frontal_person(rng)
    assert len(_people(pts)) == 1
    flat = pts.copy()
    flat[:, 0] = 2.0 + rng.normal(0, 0.001, len(flat))  # a poster of the person: 1 mm of sensor noise
    assert _people(flat) == []


def test_a_wall_beside_the_head_stays_out_of_the_head() -> None:
    """Walking beside a wall seen edge-on, the person's cluster takes in a strip of it (the
    evaluation walk's Sensor 1); its points at head height must not tilt the face plane."""
    rng = np.random.default_rng(5)
    pts = _frontal_person(rng)
    alone = head(_people(pts)[0])
    a, b, c = rng.uniform(0, 1, (3, 2000))  # as dense at head height as a fifth of the head's points
    strip = np.column_stack([1.9 + 0.3 * a, 0.26 + 0.01 * b, -0.4 + 0.95 * c]).astype(np.float32)
    merged = _people(np.concatenate([pts, strip]))
    assert len(merged) == 1 and alone is not None
    h = head(merged[0])
    assert h is not None and h.cloud[:, 1].max() < 0.2, "wall points in the head crop"
    assert abs(np.degrees(h.fpye_rad - alone.fpye_rad)) < 1.0
    assert np.linalg.norm(h.centre_m - alone.centre_m) < 0.01


def test_fpye_sign_follows_the_theta_convention() -> None:
    rng = np.random.default_rng(0)
    for yaw_deg in (-20.0, 0.0, 25.0):
        # a flat face plate 2 m ahead; its normal turned by yaw from the direction to the sensor
        a = np.radians(180 + yaw_deg)
        normal = np.array([np.cos(a), np.sin(a), 0.0])
        u = np.array([-normal[1], normal[0], 0.0])
        pts = (
            np.array([2.0, 0.0, 0.0])
            + rng.uniform(-0.08, 0.08, (400, 1)) * u
            + rng.uniform(-0.1, 0.1, (400, 1)) * [0, 0, 1.0]
        )
        assert np.degrees(fpye_rad(pts.astype(np.float32))) == pytest.approx(yaw_deg, abs=0.5)


def test_hss_is_scale_invariant(walk_frames: list) -> None:
    p = next(ps[0] for d, pose, _ in walk_frames[::10] if (ps := find_people(to_sensor(d, pose, stride=2))))
    h = head(p)
    assert h is not None and h.hss.shape == (20,) and h.hss[:3].max() > 0
    big = Person(p.x_m, p.y_m, p.top_z_m * 1.2, p.cloud * 1.2, p.pixel, p.confidence)
    np.testing.assert_allclose(hss(big, h.centre_m * 1.2), h.hss, atol=0.15)


def test_tracks_keep_ids() -> None:
    cloud = np.zeros((1, 3), np.float32)
    pix = np.zeros(1, np.int32)
    tracks = Tracks()
    ids = []
    for x in (2.0, 2.05, 2.1, 2.2):
        tracks, people = track(tracks, [Person(x, 0.0, 0.5, cloud, pix, 1.0), Person(3.0, 1.0, 0.5, cloud, pix, 1.0)])
        ids.append([p.track_id for p in people])
    assert ids == [[1, 2]] * 4
    tracks, _ = track(tracks, [])  # a missed frame
    tracks, people = track(tracks, [Person(2.25, 0.0, 0.5, cloud, pix, 1.0)])
    assert people[0].track_id == 1
    tracks, people = track(tracks, [Person(0.5, -1.5, 0.5, cloud, pix, 1.0)])
    assert people[0].track_id == 3


@parametrize_with_checks([GPFusion(max_samples=200, n_restarts_optimizer=0)])
def test_gp_fusion_follows_the_sklearn_contract(estimator, check) -> None:
    check(estimator)


def test_gp_fusion_regresses_angles_across_the_wrap() -> None:
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, (300, 3))
    y = np.pi * X[:, 0] + 0.2 * X[:, 1]  # crosses ±180°
    y = (y + np.pi) % (2 * np.pi) - np.pi
    m = GPFusion(max_samples=300).fit(X, y)
    Xt = rng.uniform(-0.95, 0.95, (100, 3))
    yt = (np.pi * Xt[:, 0] + 0.2 * Xt[:, 1] + np.pi) % (2 * np.pi) - np.pi
    pred, std = m.predict(Xt, return_std=True)
    assert np.degrees(circular_error_rad(pred, yt)).mean() < 5.0
    assert (std > 0).all() and m.score(Xt, yt) > -np.radians(5)


def test_gp_fusion_file_leaves_out_its_cholesky_factor_and_predicts_the_same(tmp_path) -> None:
    import joblib

    rng = np.random.default_rng(1)
    X = rng.uniform(-1, 1, (400, 3))
    m = GPFusion(max_samples=400, n_restarts_optimizer=0).fit(X, 0.8 * X[:, 0])
    joblib.dump(m, tmp_path / "m.joblib")
    back = joblib.load(tmp_path / "m.joblib")
    Xt = rng.uniform(-1, 1, (50, 3))
    for a, b in zip(m.predict(Xt, return_std=True), back.predict(Xt, return_std=True), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    assert (tmp_path / "m.joblib").stat().st_size < 400 * 400 * 8 / 2  # no N x N factor in it
    assert hasattr(m.gp_, "L_")  # saving leaves the fitted model whole


def test_looking_probability_and_target() -> None:
    assert p_looking(0.0, np.radians(2)) > 0.99
    assert p_looking(np.radians(30), np.radians(3)) < 0.01
    assert 0.4 < p_looking(np.radians(10), np.radians(3)) < 0.6  # on the edge of the ±10° band
    assert p_looking(0.0, np.radians(40)) < 0.3  # unsure: a wide std spreads the mass out
    head_m = np.array([2.0, 0.0, 0.4])
    landmarks = {"robot": (0.0, 0.0, 0.0), "left_object": (0.6, 1.0, -0.5), "right_object": (0.6, -1.0, -0.5)}
    assert gaze_target(head_m, 0.0, landmarks) == "robot"
    assert gaze_target(head_m, np.radians(-35), landmarks) == "left_object"  # their right, the robot's left
    assert gaze_target(head_m, np.radians(90), landmarks) == "other"
    assert gaze_target(head_m, 0.0, {}) == ""


def test_nobody_and_empty_frames_give_nothing() -> None:
    k = CameraIntrinsics.kinect_v1()
    for depth in (np.zeros((480, 640), np.uint16), np.full((480, 640), 3000, np.uint16)):
        _, out = step(Models(), State(), DepthFrame(0, depth, k))
        assert out == []


def test_temporal_filter_lowers_error_without_lag() -> None:
    from pipelines.read.s5_fusion import filter_yaw

    rng = np.random.default_rng(0)
    t_ns = np.arange(300) * 33_333_333
    rate = np.radians(30)  # a steady 30°/s turn, through ±180°
    truth = (np.pi - 1.0 + rate * t_ns / 1e9 + np.pi) % (2 * np.pi) - np.pi
    meas = truth + rng.normal(0, np.radians(5), len(t_ns))
    track, out = None, []
    for t, z in zip(t_ns, meas, strict=True):
        track = filter_yaw(track, int(t), float(z), np.radians(5))
        out.append(track.yaw_rad)
    out = np.array(out)
    raw_err = circular_error_rad(meas[30:], truth[30:]).mean()
    f_err = circular_error_rad(out[30:], truth[30:]).mean()
    assert f_err < 0.7 * raw_err
    signed = (out[30:] - truth[30:] + np.pi) % (2 * np.pi) - np.pi
    assert abs(signed.mean()) < rate / 30 / 2  # behind by less than half a frame on a steady turn


def _plane_depth(z_of_u: object = None) -> DepthFrame:
    k = CameraIntrinsics.kinect_v1()
    u = np.arange(k.width)[None, :].repeat(k.height, 0)
    z_mm = np.full((k.height, k.width), 1500.0) if z_of_u is None else z_of_u(u)  # type: ignore[operator]
    return DepthFrame(0, z_mm.astype(np.uint16), k)


def test_patch_features_are_rectangle_depth_differences() -> None:
    from pipelines.read.s4_fine import N_FEATURES, RECTS, patch_features

    pix = np.array([240 * 640 + 320, 200 * 640 + 300], np.int32)
    flat = patch_features(_plane_depth(), pix)
    assert flat.shape == (2, N_FEATURES) and np.abs(flat).max() < 1e-6  # a fronto-parallel wall: no relief
    # a ramp receding to the right: a rectangle further right is deeper, by its offset in metres
    ramp = patch_features(_plane_depth(lambda u: 1500.0 + 2.0 * (u - 320)), pix[:1])[0]
    k = CameraIntrinsics.kinect_v1()
    side_px = k.fx * 0.16 / 1.5
    dx = ((RECTS[:, 0, 0] + RECTS[:, 0, 2]) - (RECTS[:, 1, 0] + RECTS[:, 1, 2])) / 2 * side_px
    np.testing.assert_allclose(ramp, 2e-3 * dx, atol=2.5e-3)
    # missing depth is left out of the means instead of read as 0 m
    holes = _plane_depth()
    hole_mm = np.array(holes.depth_mm)
    hole_mm[::2, ::2] = 0
    assert np.abs(patch_features(DepthFrame(0, hole_mm, holes.intrinsics), pix)).max() < 1e-6


@pytest.fixture(scope="module")
def shipped() -> tuple:
    from pipelines.read.model import load

    return load(None)


def test_fine_estimator_operates_near_and_says_not_operating_far(shipped: tuple) -> None:
    from pipelines.read.s4_fine import FineConfig, fine_yaw

    _fusion, forest, _card = shipped
    errs, far = [], []
    for depth, pose, truths in _sim_frames("hye-eval-walk", 5.0, seed=4, population="test")[::2]:
        for p in find_people(to_sensor(depth, pose, stride=2)):
            h = head(p)
            t = min(truths, key=lambda t: np.hypot(t.x_m - p.x_m, t.y_m - p.y_m), default=None)
            if h is None or t is None or np.hypot(t.x_m - p.x_m, t.y_m - p.y_m) > 0.3:
                continue
            r = fine_yaw(forest, depth, p.cloud, p.pixel, p.top_z_m, h.centre_m)
            if np.hypot(*h.centre_m[:2]) > FineConfig().max_range_m:
                far.append(r)
            elif r.yaw_rad is not None and 1.5 < t.x_m:
                errs.append(np.degrees(circular_error_rad(r.yaw_rad, t.yaw_rad)))
    assert far and all(r.yaw_rad is None and "beyond" in r.reason for r in far)
    assert len(errs) > 20 and np.mean(errs) < 10.0, (len(errs), np.mean(errs))


def test_fine_forest_regresses_only_the_head_patches_asked_for(shipped: tuple) -> None:
    from pipelines.read.s4_fine import FineConfig, candidates, patch_features

    _fusion, forest, _card = shipped
    depth, pose, _truths = _sim_frames("hye-eval-walk", 1.0, seed=4, population="test")[-1]
    p = max(find_people(to_sensor(depth, pose, stride=2)), key=lambda p: len(p.cloud))
    X = patch_features(depth, p.pixel[candidates(p.cloud, p.pixel, p.top_z_m, FineConfig())])
    full, some = forest.predict(X), forest.predict(X, min_p_head=0.6)
    head = full[:, 0] >= 0.6
    assert 0 < head.sum() < len(X)  # a head and what is not one, as the forest sees them
    assert np.array_equal(full[:, 0], some[:, 0]) and np.array_equal(full[head], some[head])
    assert np.isnan(some[~head, 1:]).all() and np.isfinite(full).all()


def test_bayesian_fusion_is_the_map_of_prior_and_measurement() -> None:
    from pipelines.read.s5_fusion import FEATURES_25, HyeFusion

    rng = np.random.default_rng(1)
    n = 400
    yaw = rng.uniform(-np.pi, np.pi, n)
    X = np.zeros((n, len(FEATURES_25)))
    X[:, 1], X[:, 2] = np.sin(yaw), np.cos(yaw)  # informative stand-ins for FPYE / FPYE'
    X[:, 5:] = rng.normal(0, 1, (n, 20)) * 0.01
    X[:, 0] = np.where(rng.random(n) < 0.5, yaw + rng.normal(0, np.radians(2), n), np.nan)
    m = HyeFusion(max_samples=400, n_restarts_optimizer=0).fit(X, yaw)
    assert m.gp25_ is not None and np.degrees(np.sqrt(m.fine_var_rad2_)) == pytest.approx(2.0, abs=0.6)
    # predict asks each row's own GP only; it must answer as predict_methods does, rows with and without θ_fine
    mixed = X[:60]
    assert np.isfinite(mixed[:, 0]).any() and np.isnan(mixed[:, 0]).any()
    for method in ("gp", "bayes"):
        alone = m.set_params(method=method).predict(mixed, return_std=True)
        (mu, sd), (mu_all, sd_all) = alone, m.predict_methods(mixed)[method]
        np.testing.assert_allclose(mu, mu_all, rtol=0, atol=1e-12)  # fewer rows per product: last-bit rounding
        np.testing.assert_allclose(sd, sd_all, rtol=1e-5)  # σ is solved in float32: within 1e-5 of itself
    m.set_params(method="gp")
    q = X[:50].copy()
    q[:, 0] = np.nan
    both = m.predict_methods(q)
    np.testing.assert_allclose(both["bayes"][0], both["gp"][0])  # no θ_fine: the prior is the answer
    # a confident θ_fine across the ±180° wrap pulls the posterior over the wrap, not through 0
    q2 = X[:1].copy()
    q2[0, 1:3] = np.sin(np.radians(178)), np.cos(np.radians(178))
    q2[0, 0] = np.radians(-178)
    mu, sd = m.predict_methods(q2)["bayes"]
    prior_mu, prior_sd = m.gp24_.predict(q2[:, 1:], return_std=True)
    P, R = prior_sd[0] ** 2, m.fine_var_rad2_
    z = prior_mu[0] + ((q2[0, 0] - prior_mu[0] + np.pi) % (2 * np.pi) - np.pi)
    expected = (z / R + prior_mu[0] / P) / (1 / R + 1 / P)
    assert circular_error_rad(mu[0], expected) < 1e-9 and abs(abs(np.degrees(mu[0])) - 178) < 4
    assert sd[0] == pytest.approx(np.sqrt(P * R / (P + R)))


def test_background_learns_the_static_scene_but_never_the_people() -> None:
    from pipelines.read.s1_points import STABLE_FRAMES, learn_background, static_pixels

    k = CameraIntrinsics.kinect_v1()
    wall = np.full((k.height, k.width), 3000, np.uint16)
    person_px = np.zeros(k.height * k.width, bool)
    person_px.reshape(k.height, k.width)[100:300, 300:340] = True
    scene = wall.copy()
    scene[person_px.reshape(k.height, k.width)] = 2000
    rng = np.random.default_rng(0)
    bg = None
    for i in range(STABLE_FRAMES + 2):
        noisy = (scene + rng.integers(-15, 16, scene.shape)).astype(np.uint16)  # within the sensor's noise
        d = DepthFrame(i, noisy, k)
        cloud = to_sensor(d, stride=2)
        fg = to_sensor(d, stride=2, drop=static_pixels(bg, d, b"", 2))
        if i < STABLE_FRAMES:
            assert len(fg.xyz_m) == len(cloud.xyz_m)  # nothing is background before it has held
        on_person = cloud.pixel[person_px[cloud.pixel]]
        bg = learn_background(bg, d, 2, [on_person], b"")
    assert set(fg.pixel.tolist()) == set(on_person.tolist())  # the wall is gone, the person is all there
    # the person steps away: the wall behind them is new, farther depth, learned like the rest
    d = DepthFrame(99, wall, k)
    assert len(to_sensor(d, stride=2, drop=static_pixels(bg, d, b"", 2)).xyz_m) == len(on_person)
    for _ in range(STABLE_FRAMES):
        bg = learn_background(bg, d, 2, [], b"")
    assert len(to_sensor(d, stride=2, drop=static_pixels(bg, d, b"", 2)).xyz_m) == 0
    # another camera pose is another scene
    assert static_pixels(bg, d, b"moved", 2) is None


def test_background_keeps_people_found_against_a_wall(walk_frames: list) -> None:
    models, state = Models(), State()
    with_bg = []
    bare_state, bare = State(), []
    for depth, pose, _truths in walk_frames:
        state, est = step(models, state, depth, pose)
        bare_state, est0 = step(Models(background=False), bare_state, depth, pose)
        with_bg.append(len(est))
        bare.append(len(est0))
    assert sum(with_bg[30:]) >= sum(bare[30:]) > 0


def test_gp_with_a_base_estimate_falls_back_on_it_far_from_the_data() -> None:
    rng = np.random.default_rng(2)
    yaw = rng.uniform(-1.0, 1.0, 300)
    x1 = rng.uniform(-1.0, 1.0, 300)
    X = np.column_stack([yaw + 0.3 * np.sin(3 * x1), x1])  # column 0: an estimate, off by a function of x1
    m = GPFusion(max_samples=300, n_restarts_optimizer=0, base_column=0).fit(X, yaw)
    near = m.predict(X[:20])
    assert np.abs(near - yaw[:20]).max() < 0.05  # the correction was learnt
    far = np.array([[2.5, 40.0]])  # way outside the training inputs: no correction to trust
    assert m.predict(far)[0] == pytest.approx(2.5, abs=0.02)
    assert m.predict(far, return_std=True)[1][0] > 3 * m.predict(X[:1], return_std=True)[1][0]


def test_near_frontal_twins_answer_inside_the_gate_only() -> None:
    from pipelines.read.s5_fusion import FEATURES_25, HyeFusion

    rng = np.random.default_rng(2)
    n = 500
    yaw = rng.uniform(-np.radians(80), np.radians(80), n)
    X = np.zeros((n, len(FEATURES_25)))
    X[:, 1] = np.clip(yaw, -0.3, 0.3) + rng.normal(0, 0.02, n)  # a saturating stand-in for FPYE
    X[:, 2] = -X[:, 1]
    X[:, 0] = np.nan
    m = HyeFusion(max_samples=500, n_restarts_optimizer=0).fit(X, yaw)
    assert m.gp24_near_ is not None and m.gp25_near_ is None  # no θ_fine anywhere: no 25-D twin either
    assert len(m.gp24_near_.gp_.X_train_) == 2 * np.count_nonzero(np.abs(yaw) <= np.radians(30))  # and mirrored
    mu, sd = m.predict(X, return_std=True)
    inside = np.abs(m.gp24_.predict(X[:, 1:])) <= np.radians(m.gate_deg)
    assert inside.any() and (~inside).any()
    for gp, rows in ((m.gp24_near_, inside), (m.gp24_, ~inside)):
        ref_mu, ref_sd = gp.predict(X[rows, 1:], return_std=True)
        np.testing.assert_allclose(mu[rows], ref_mu, atol=1e-12)
        np.testing.assert_allclose(sd[rows], ref_sd, atol=1e-12)
    # without twins every row is the full-range GP's (near_yaw_deg=None)
    plain = HyeFusion(max_samples=500, n_restarts_optimizer=0, near_yaw_deg=None).fit(X, yaw)
    assert plain.gp24_near_ is None
    np.testing.assert_allclose(plain.predict(X), plain.gp24_.predict(X[:, 1:]), atol=1e-12)


def test_mirrored_twins_answer_a_mirrored_head_with_the_opposite_yaw() -> None:
    """The world is mirror-symmetric (y -> -y): the twins, trained on their samples and their mirror
    images, give a mirrored query minus the yaw; a person's own bias cannot survive as a correction."""
    from pipelines.read.s5_fusion import FEATURES_25, MIRROR_COLUMNS, HyeFusion, mirrored

    rng = np.random.default_rng(3)
    n = 300
    yaw = rng.uniform(-np.radians(30), np.radians(30), n)
    X = np.zeros((n, len(FEATURES_25)))
    X[:, 1] = yaw + 0.08 + rng.normal(0, 0.03, n)  # FPYE with one person's bias of 4.6°
    X[:, 2] = -X[:, 1]
    X[:, 0] = yaw - 0.05 + rng.normal(0, 0.03, n)  # θ_fine with a bias of its own
    X[:, 3] = rng.uniform(1, 3, n)
    X[:, 4] = rng.uniform(0, 1, n)  # only one side of the sensor, as in the walk
    X[:, 5:] = rng.normal(1, 0.1, (n, len(FEATURES_25) - 5))
    M, yy = mirrored(X, yaw)
    assert np.array_equal(yy, np.concatenate([yaw, -yaw])) and np.array_equal(M[n:, 5:], X[:, 5:])
    assert np.array_equal(M[n:, MIRROR_COLUMNS], -X[:, MIRROR_COLUMNS])
    q = X[:40]
    qm = mirrored(q, yaw[:40])[0][40:]
    fits = {m: HyeFusion(max_samples=1000, n_restarts_optimizer=0, mirror=m).fit(X, yaw) for m in (True, False)}
    for name in ("gp24_near_", "gp25_near_"):
        gp = getattr(fits[True], name)
        cols = slice(0, None) if name == "gp25_near_" else slice(1, None)
        np.testing.assert_allclose(gp.predict(qm[:, cols]), -gp.predict(q[:, cols]), atol=1e-6)
        plain = getattr(fits[False], name)  # trained on one side only: no such symmetry
        assert np.abs(plain.predict(qm[:, cols]) + plain.predict(q[:, cols])).max() > np.radians(1)


@pytest.mark.parametrize(
    ("x_m", "pan_deg", "body", "cut"),
    [
        (2.0, -28.0, 0, "head cut by the image's left edge"),
        (2.0, 28.0, 2, "head cut by the image's right edge"),
        (1.2, 0.0, 0, "head cut by the image's top edge"),  # a tall person close to the robot
        (2.0, -25.0, 2, "shoulders cut by the image's left edge"),
    ],
)
def test_a_head_the_camera_does_not_see_whole_is_unknown_not_not_looking(
    shipped: tuple, x_m: float, pan_deg: float, body: int, cut: str
) -> None:
    """The participant faces the robot (θ = 0: Looking). With the robot's head turned away, part of
    them leaves the image, and the features of what is left can put θ 20-30° off: a confident !L. A head
    not seen whole is unknown instead: no θ, no Looking decision, no target; seen whole, it is decided."""
    from .synthetic import person_in_view

    fusion, fine, _card = shipped
    models = Models(fusion=fusion, fine=fine, landmarks_m={"robot": (0.0, 0.0, 0.0)})
    _, (e,) = step(models, State(), *person_in_view(x_m, pan_deg, body))
    assert e.head_status == cut
    assert (e.looking, e.p_looking, e.yaw_rad, e.yaw_std_rad, e.target) == (None, None, None, None, "")
    assert e.fpye_rad is not None and e.hss is not None and e.head_cloud is not None  # seen, features kept
    _, (e,) = step(models, State(), *person_in_view(2.0, 0.0, body))  # the same person, all of them in view
    assert e.head_status == "" and e.looking is True and e.p_looking > 0.8 and e.target == "robot"


def test_turning_the_camera_away_never_makes_a_looking_participant_not_looking(shipped: tuple) -> None:
    """Panning the robot's head 0-31° either way from a participant who keeps facing it: every view
    is Looking or unknown, never Not Looking, and the views with the whole person well inside are decided."""
    from .synthetic import person_in_view

    fusion, fine, _card = shipped
    models = Models(fusion=fusion, fine=fine)
    seen: dict[str, list[float]] = {"L": [], "!L": [], "unknown": []}
    for body in (0, 2, 6):
        for pan in range(-31, 32, 2):
            _, est = step(models, State(), *person_in_view(2.0, float(pan), body))
            for e in est:
                seen["unknown" if e.looking is None else "L" if e.looking else "!L"].append(abs(pan))
    assert seen["!L"] == [], seen["!L"]
    assert len(seen["unknown"]) >= 6 and min(seen["unknown"]) >= 20  # only near the image's edge
    assert len(seen["L"]) >= 3 * 20 and max(seen["L"]) >= 20


def test_too_few_head_points_for_its_range_is_unknown() -> None:
    """A head seen as a sliver (a passer-by in front, a cut): less surface than any whole head shows."""
    from pipelines.read.s3_head import MIN_HEAD_AREA_M2, unseen, visible_area_m2

    rng = np.random.default_rng(4)
    pts = _frontal_person(rng)
    (p,) = _people(pts)
    h = head(p)
    k = CameraIntrinsics.kinect_v1()
    assert h is not None and visible_area_m2(h, k, 2) > MIN_HEAD_AREA_M2
    assert unseen(p, h, k, 2, None) == ""
    few = pts[(pts[:, 2] < 0.3) | (rng.uniform(size=len(pts)) < 0.05)]  # 5 % of the head's points
    (p,) = _people(few)
    h = head(p)
    assert h is not None and visible_area_m2(h, k, 2) < MIN_HEAD_AREA_M2
    assert unseen(p, h, k, 2, None) == "too few head points"
    assert unseen(p, None, k, 2, None) == "too few head points"


def test_codes_agreement_against_sklearn_and_every_threshold() -> None:
    from sklearn.metrics import cohen_kappa_score, roc_auc_score

    from pipelines.read.evaluation import codes_agreement

    rng = np.random.default_rng(0)
    coded = (rng.random(500) < 0.6).astype(int)
    p = np.clip(coded * 0.5 + rng.random(500) * 0.6, 0, 1)
    p[:20], coded[20:40] = np.nan, -1  # no estimate; not coded
    a = codes_agreement(p, coded)
    m = np.isfinite(p) & (coded >= 0)
    assert a.n_frames == m.sum() == 460 and a.n_looking == coded[m].sum()
    assert a.percent == pytest.approx(100 * np.mean((p[m] >= 0.5) == coded[m]))
    assert a.kappa == pytest.approx(cohen_kappa_score(coded[m], (p[m] >= 0.5).astype(int)))
    assert a.auc == pytest.approx(roc_auc_score(coded[m], p[m]))
    kappas = {t: cohen_kappa_score(coded[m], (p[m] >= t).astype(int)) for t in np.unique(p[m])}
    assert a.best_kappa == pytest.approx(max(kappas.values())) and kappas[a.best_threshold] == pytest.approx(
        a.best_kappa
    )
    one_class = codes_agreement(p, np.where(coded >= 0, 1, -1))
    assert np.isnan(one_class.auc) and np.isnan(one_class.best_threshold) and len(one_class.fpr) == 0
