"""The Read pipeline's stages on synthetic data with known truth and on the real recordings."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from sklearn.utils.estimator_checks import parametrize_with_checks

from pipelines.angles import circular_error_rad
from pipelines.messages import CameraIntrinsics, DepthFrame, PersonTruth, Transform
from pipelines.pipeline import Models, State, run, step
from pipelines.s1_points import to_sensor
from pipelines.s2_people import Person, Tracks, find_people, track
from pipelines.s3_head import fpye_rad, head, hss
from pipelines.s5_fusion import GPFusion
from pipelines.s6_look import gaze_target, p_looking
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


def test_live_and_offline_agree(walk_frames: list) -> None:
    models = Models()
    frames = [(d, Transform(d.t_ns, "base_link", d.frame_id, pose)) for d, pose, _ in walk_frames[::2]]
    offline = list(run(iter(frames), models))
    state, live = State(), []
    for d, tf in frames:  # one frame at a time, as the console calls it
        state, out = step(models, state, d, tf.T_parent_child)
        live += out
    assert len(live) == len(offline) > 0
    for a, b in zip(live, offline, strict=True):
        assert (a.frame, a.person, a.x_m, a.fpye_rad, a.hss) == (b.frame, b.person, b.x_m, b.fpye_rad, b.hss)


def test_nobody_and_empty_frames_give_nothing() -> None:
    k = CameraIntrinsics.kinect_v1()
    for depth in (np.zeros((480, 640), np.uint16), np.full((480, 640), 3000, np.uint16)):
        _, out = step(Models(), State(), DepthFrame(0, depth, k))
        assert out == []


def test_temporal_filter_lowers_error_without_lag() -> None:
    from pipelines.s5_fusion import filter_yaw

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
