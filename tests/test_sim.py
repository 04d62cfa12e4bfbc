"""The synthetic world against its models: sensor noise, geometry, people, behaviour, sessions."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pipelines.angles import circular_error_rad
from pipelines.messages import CameraIntrinsics, ColorFrame, DepthFrame, PersonTruth
from pipelines.session import Session
from pipelines.sim.behaviour import head_goal
from pipelines.sim.camera import NoisePool, SensorModel
from pipelines.sim.geometry import Box, rot_z
from pipelines.sim.people import POPULATION_SIZE, SPLITS, PersonPose, anatomy, make_body, population
from pipelines.sim.run import SimConfig, Simulation, truth
from pipelines.sim.scenarios import MATERIALS, SCENARIOS, BoxChoice, ElevatorFoyer
from pipelines.sim.world import CameraRig, Material, World

from .conftest import ROOT

K = CameraIntrinsics.kinect_v1()
WALL = [Material("wall", (200, 200, 200))]


def wall_world(distance_m: float, yaw_deg: float = 25.0) -> World:
    wall = Box(np.array([distance_m, 0.0, 1.25]), rot_z(np.radians(yaw_deg)), np.array([0.01, 3.0, 3.0]), 0)
    return World(WALL, [wall], [])


@pytest.mark.parametrize("z0", [1.0, 2.0, 3.0])
def test_depth_noise_and_step_match_the_kinect_model(z0: float) -> None:
    from benchmarks.sensor_model import measure  # the same measurement the benchmark prints

    sigma_coeff, step_m, valid = measure(z0)
    model = SensorModel()
    assert sigma_coeff == pytest.approx(model.sigma_coeff, rel=0.10)
    assert step_m == pytest.approx(2.85e-3 * z0**2, rel=0.10)
    assert step_m == pytest.approx(model.step_m(z0, K.fx), rel=0.05)
    assert valid > 0.95  # a matte wall at a moderate angle returns everywhere


def test_range_limits() -> None:
    rig = CameraRig()
    noise = NoisePool(np.random.default_rng(0))
    for d, valid in ((0.4, False), (4.5, True), (5.5, False)):
        depth = wall_world(d, yaw_deg=0.0).render(rig, rig.T_base_camera(), {}, noise).depth_mm
        assert (depth[200:280, 280:360] > 0).mean() > 0.95 if valid else not depth.any()


def test_projector_shadow_left_of_foreground_edges() -> None:
    rig = CameraRig()
    fore = Box(np.array([1.5, 0.0, 1.25]), np.eye(3), np.array([0.05, 0.2, 0.3]), 0)
    back = Box(np.array([3.0, 0.0, 1.25]), np.eye(3), np.array([0.01, 3.0, 3.0]), 0)
    world = World(WALL, [fore, back], [])
    depth = world.render(rig, rig.T_base_camera(), {}, NoisePool(np.random.default_rng(0))).depth_mm
    row = depth[240]
    fg = np.flatnonzero((row > 1300) & (row < 1600))
    left_gap = np.flatnonzero(row[: fg[0]] == 0)
    expected_px = K.fx * 0.075 * (1 / 1.45 - 1 / 3.0)  # f b (1/z_near - 1/z_far)
    run = fg[0] - left_gap[-1] if left_gap.size else 0
    assert left_gap.size and abs(len([g for g in left_gap if g > fg[0] - 2 * expected_px]) - expected_px) <= 3
    assert run == 1  # the shadow band ends at the foreground edge
    assert (row[fg[-1] + 2 : fg[-1] + 12] > 2500).all()  # and no shadow on the right side


def test_population_is_seeded_varied_and_split_by_identity() -> None:
    everyone = population()
    assert len(everyone) == POPULATION_SIZE >= 50
    assert {b.split for b in everyone} == {"train", "val", "test"}
    ids = {s: {b.identity for b in population(s)} for s in SPLITS}
    assert not (ids["train"] & ids["test"]) and not (ids["train"] & ids["val"]) and not (ids["val"] & ids["test"])
    assert make_body(7) == make_body(7) and make_body(7) != make_body(8)
    heights = [b.height_m for b in everyone]
    assert 1.5 <= min(heights) < 1.6 and 1.85 < max(heights) <= 1.95
    shares = [b.head_turn_fraction for b in everyone]
    assert min(shares) < 0.4 and max(shares) > 0.8  # eye-movers and head-movers (§6.2.7)
    assert any(b.glasses for b in everyone) and any(b.hat for b in everyone)
    assert len({b.hair_length for b in everyone}) > 2


def test_head_yaw_truth_follows_the_convention() -> None:
    scn = BoxChoice(population("test"), seed=0, seconds=40)
    body = population("test")[0]
    agent = scn.agents[0]
    agent.body = body
    rig = CameraRig()
    T = rig.T_base_camera()
    for head_yaw_deg in (0.0, 30.0, -45.0):
        pose = PersonPose(2.0, 0.0, np.pi, np.radians(head_yaw_deg))
        t = truth(agent, pose, "robot", scn, rig, T, 0)
        # facing the camera and turned to the person's own left gives theta > 0
        assert np.degrees(t.yaw_rad) == pytest.approx(head_yaw_deg, abs=0.5)
        assert t.x_m == pytest.approx(2.0) and abs(t.y_m) < 1e-9 and t.in_view and t.looking
    # off to the side: theta is relative to the direction head -> sensor, not to the x axis
    pose = PersonPose(2.0, 1.0, np.pi + np.arctan2(1.0, 2.0), 0.0)
    assert abs(truth(agent, pose, "robot", scn, rig, T, 0).yaw_rad) < np.radians(1.5)


def test_gaze_is_split_between_head_and_eyes() -> None:
    head = np.array([1.2, 0.0, 1.6])
    target = head + np.array([-np.cos(np.radians(35)), -np.sin(np.radians(35)), 0.0])  # 35° to the side
    eye_mover = head_goal(head, np.pi, target, share=0.3)[0]
    head_mover = head_goal(head, np.pi, target, share=0.8)[0]
    assert np.degrees(eye_mover) == pytest.approx(10.5, abs=1.0)
    assert np.degrees(head_mover) == pytest.approx(28.0, abs=1.0)
    down = head_goal(head, np.pi, np.array([0.5, 0.3, 0.78]), share=0.8)[1]
    assert np.degrees(down) > 35  # looking down at objects on a table is represented


def _run(cfg: SimConfig, n: int) -> list:
    sim = Simulation(cfg)
    return [sim.step() for _ in range(n)]


def test_same_seed_same_output() -> None:
    a = _run(SimConfig("elevator-foyer", seconds=2, seed=5), 12)
    b = _run(SimConfig("elevator-foyer", seconds=2, seed=5), 12)
    c = _run(SimConfig("elevator-foyer", seconds=2, seed=6), 12)
    for sa, sb in zip(a, b, strict=True):
        assert len(sa.messages) == len(sb.messages)
        for ma, mb in zip(sa.messages, sb.messages, strict=True):
            if isinstance(ma, DepthFrame):
                np.testing.assert_array_equal(ma.depth_mm, mb.depth_mm)
            elif isinstance(ma, PersonTruth):
                assert ma == mb
    assert any(
        not np.array_equal(x.depth_mm, y.depth_mm)
        for sa, sc in zip(a, c, strict=True)
        for x, y in zip(sa.messages, sc.messages, strict=False)
        if isinstance(x, DepthFrame) and isinstance(y, DepthFrame)
    )


def test_elevator_looks_match_the_thesis_statistics() -> None:
    scn = ElevatorFoyer(population("train"), seed=2, seconds=6000, people=2)
    looks, lengths, shares = [], [], []
    for a in scn.agents:
        ts = np.arange(a.enter_s, a.exit_s, 0.05)
        on = np.array([scn.targets[a.gaze(t)].category == "robot" for t in ts])
        starts = np.flatnonzero(np.diff(on.astype(int)) == 1)
        looks.append(len(starts) + int(on[0]))
        edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
        lengths += list((edges[1::2] - edges[::2]) * 0.05)
        shares.append(on.mean())
    assert len(looks) > 100
    assert np.mean(looks) == pytest.approx(3.5, abs=0.5) and np.std(looks) == pytest.approx(2.4, abs=0.8)
    assert np.mean(lengths) == pytest.approx(2.1, abs=0.4)
    assert np.mean(shares) == pytest.approx(0.24, abs=0.06)


def test_box_choice_influence_depends_on_looking_at_cue_time() -> None:
    outcomes = {True: [], False: []}
    for seed in range(400):
        scn = BoxChoice(population("test"), seed=seed, seconds=40, condition="JA")
        a = scn.agents[0]
        looking = bool(seed % 2)
        scn.on_cue(a.memo["cue_at"], "ja_left", {a.track_id: looking})
        first, second = a.memo["first"], scn.final_choice(a)
        if first != scn.jabox:
            outcomes[looking].append("positive" if second == scn.jabox else "ignore")
        else:
            outcomes[looking].append("reverse" if second != scn.jabox else "reinforce")

    def rate(looking: bool, what: str, base: str) -> float:
        o = outcomes[looking]
        return o.count(what) / max(1, o.count(what) + o.count(base))

    assert rate(True, "positive", "ignore") > rate(False, "positive", "ignore") + 0.2
    assert rate(False, "reverse", "reinforce") > rate(True, "reverse", "reinforce") + 0.2


def test_an_external_cue_moves_the_robot_and_is_logged() -> None:
    sim = Simulation(SimConfig("box-choice", seconds=40, seed=1, condition="Control"))
    for _ in range(60):
        sim.step()
    msgs = sim.cue("ja_left")
    assert [type(m).__name__ for m in msgs] == ["CueCommand", "CueEvent"] and msgs[1].phase == "started"
    assert sim.cue("ja_right")[1].phase == "suppressed"  # one cue at a time
    pans = []
    done = []
    for _ in range(90):
        st = sim.step()
        pans.append(sim.scenario.robot.pan_rad)
        done += [m for m in st.messages if getattr(m, "phase", "") == "completed"]
    assert max(pans) > np.radians(20) and len(done) == 1 and abs(pans[-1]) < 1e-6


def test_at_least_two_people_in_view_at_once() -> None:
    sim = Simulation(SimConfig("box-choice", seconds=10, seed=2, people=3))
    most = 0
    for _ in range(10 * 30):
        st = sim.step()
        most = max(most, sum(1 for m in st.messages if isinstance(m, PersonTruth) and m.in_view))
    assert most >= 2


def test_every_scenario_runs_and_keeps_its_people_in_the_room() -> None:
    for name in SCENARIOS:
        sim = Simulation(SimConfig(name, seconds=3, seed=0))
        assert sim.world.materials[: len(MATERIALS)] == MATERIALS
        steps = list(sim.frames())
        assert len(steps) == 90
        truths = [m for s in steps for m in s.messages if isinstance(m, PersonTruth)]
        assert truths, name
        assert all(abs(t.pitch_rad) < np.radians(61) and 0 < t.head_z_m + 1.25 < 2.2 for t in truths)
        assert all(circular_error_rad(t.beta_rad, 0) <= np.radians(80.01) for t in truths)


def test_live_source_runs_in_real_time() -> None:
    sim = Simulation(SimConfig("hye-training", seconds=5, seed=0))
    live = sim.live()
    t0 = time.monotonic()
    for _ in range(15):
        next(live)
    assert time.monotonic() - t0 >= 14 / 30


def test_sim_record_writes_a_normal_session(tmp_path: Path) -> None:
    out = tmp_path / "s.mcap"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "gazewoz",
            "sim",
            "record",
            "hye-eval-walk",
            "--out",
            str(out),
            "--seconds",
            "2",
            "--seed",
            "4",
            "--population",
            "val",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    with Session.open(out) as s:
        assert s.cameras() == ["sensor1", "sensor2", "sensor3"]
        assert s.metadata.source == "sim:hye-eval-walk" and s.metadata.seed == 4
        assert s.config["sim"]["population"] == "val"
        assert len(s.static_transforms()) == 3
        truths = list(s.messages(["/gazewoz/sim/truth"]))
        assert {t.camera for t in truths} == {"sensor1", "sensor2", "sensor3"}
        assert all(t.split == "val" for t in truths)
        offsets = {t.camera: np.mean([u.y_m for u in truths if u.camera == t.camera]) for t in truths}
        assert offsets["sensor2"] - offsets["sensor1"] == pytest.approx(0.5, abs=0.01)
        frame = s.depth("sensor1")[10]
        assert frame.frame_id == "sensor1_depth_optical_frame" and (frame.depth_mm > 0).mean() > 0.2
    info = subprocess.run(
        [sys.executable, "-m", "gazewoz", "session", "info", str(out)], cwd=ROOT, capture_output=True, text=True
    )
    assert info.returncode == 0 and "/gazewoz/sim/truth" in info.stdout and "session id  " in info.stdout


def test_sim_record_bad_arguments(tmp_path: Path) -> None:
    for args in (["nope"], ["box-choice", "--condition", "XX"], ["box-choice", "--seconds", "-1"]):
        r = subprocess.run(
            [sys.executable, "-m", "gazewoz", "sim", "record", *args, "--out", str(tmp_path / "x.mcap")],
            cwd=ROOT,
            capture_output=True,
            text=True,
        )
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert not list(tmp_path.iterdir())


def test_person_geometry_is_plausible() -> None:
    for b in population():
        an = anatomy(b, PersonPose(2.0, 0.0, np.pi))
        assert b.height_m - 0.2 < an.head_center_m[2] < b.height_m
        seated = anatomy(b, PersonPose(2.0, 0.0, np.pi, posture="seated"))
        assert 1.0 < seated.head_center_m[2] < an.head_center_m[2] - 0.25


def test_recorded_sessions_are_identical_for_the_same_seed(tmp_path: Path) -> None:
    from pipelines.sim.run import record

    paths = []
    for name, seed in (("a", 3), ("b", 3), ("c", 4)):
        paths.append(tmp_path / f"{name}.mcap")
        record(SimConfig("ja-drinks", seconds=1.0, seed=seed), paths[-1])

    def content(p: Path) -> list:
        with Session.open(p) as s:
            return [
                (type(m).__name__, m.t_ns, m.depth_mm.tobytes() if isinstance(m, DepthFrame) else repr(m))
                for m in s.messages()
                if hasattr(m, "t_ns") and not isinstance(m, ColorFrame)
            ]

    a, b, c = (content(p) for p in paths)
    assert a == b and a != c


@pytest.mark.parametrize("scenario", ["box-choice", "pi-corridor"])
def test_a_recording_holds_its_landmarks_and_older_ones_are_rebuilt_from_their_config(
    tmp_path: Path, scenario: str
) -> None:
    from dataclasses import replace

    from pipelines.session import SessionWriter
    from pipelines.session.metadata import SceneLayout
    from pipelines.sim.layout import session_layout
    from pipelines.sim.run import record

    cfg = SimConfig(scenario, seconds=0.2, seed=5)
    record(cfg, tmp_path / "new.mcap")
    with Session.open(tmp_path / "new.mcap") as s:
        meta, config = s.metadata, s.config
        assert meta.landmarks == Simulation(cfg).scenario.layout()
        assert (meta.landmarks.objects != {}) == (scenario == "box-choice")
        assert (meta.landmarks.device_m is None) == (scenario == "box-choice")
        assert session_layout(s) == (meta.landmarks, meta.condition)
    # read from the session, not rebuilt: landmarks other than the scenario's are what the viewer shows
    moved = SceneLayout({"left_object": (1.0, 2.0, 0.5)}, (0.1, 0.0, 1.3), False, (3.0, 0.0, 1.0))
    with SessionWriter(tmp_path / "moved.mcap", replace(meta, landmarks=moved), config=config):
        pass
    with Session.open(tmp_path / "moved.mcap") as s:
        assert session_layout(s) == (moved, meta.condition)
    # a file recorded before sessions held their landmarks: rebuilt from its configuration
    with SessionWriter(tmp_path / "old.mcap", replace(meta, landmarks=None), config=config):
        pass
    with Session.open(tmp_path / "old.mcap") as s:
        assert s.metadata.landmarks is None and "landmarks" not in s.metadata.extra
        assert session_layout(s) == (meta.landmarks, meta.condition)
