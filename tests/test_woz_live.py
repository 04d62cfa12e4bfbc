"""The live loop without a browser: the simulated box-choice world, a JA-left cue and its motion and
timing read back from the session, the closed-loop gate fed scripted Looking sequences, the protocol
driving entry cues, a replayed session, and the pure parts (presence events, the base frame)."""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from pipelines.messages import (
    CueCommand,
    CueEvent,
    CueGate,
    DepthFrame,
    PersonTruth,
    ProtocolEvent,
    RobotState,
)
from pipelines.robot_model import aim
from pipelines.session import Session
from pipelines.session.metadata import SceneLayout
from pipelines.study.cues import GateConfig
from viewer.frame import PersonView, SceneFrame
from woz.perception import Perceived, Presence, ReadPipeline, TruthPerception, perceive
from woz.sources import ReplaySource, SensorFrame

from .woz_helpers import check_ja_motion, cue_record, free_protocol, live_loop, read, wait_until


def _tracked(loop) -> bool:
    return any(p.participant for p in loop.status().people)


def _done(loop, cue_id: str) -> bool:
    return any(t.cue_id == cue_id and t.outcome != "running" for t in loop.status().timings)


def test_ja_left_moves_the_head_as_the_thesis_prescribes_and_is_recorded_with_its_timing(tmp_path: Path) -> None:
    with live_loop(tmp_path, free_protocol(tmp_path)) as loop:
        wait_until(lambda: _tracked(loop), 10, "the participant to be tracked")
        cid = loop.trigger("ja_left")
        wait_until(lambda: _done(loop, cid), 20, "the cue to complete")
        timing = next(t for t in loop.status().timings if t.cue_id == cid)
        after = loop.scene_frame().frame  # type: ignore[union-attr]
        # two frames more, so the session goes on past the cue's end (a loaded machine renders slowly)
        wait_until(lambda: loop.scene_frame().frame >= after + 2, 20, "frames after the cue")  # type: ignore[union-attr]
        path = loop.session_path
    assert timing.outcome == "completed"
    assert 0 <= timing.sent_ms <= timing.ack_ms <= timing.start_ms < timing.end_ms  # type: ignore[operator]
    assert timing.start_ms < 1000  # motion starts at the robot's next cycle (one rendered frame; more when busy)
    msgs = read(path)
    cmd, events = cue_record(msgs, cid)
    assert (cmd.cue, cmd.source, cmd.gate, cmd.target) == ("ja_left", "operator", "none", "left_object")
    assert events[0].t_ns >= cmd.t_ns and events[-1].latency_ns == events[-1].t_ns - cmd.t_ns
    obj = loop.layout.objects["left_object"]
    obj_pan = aim(loop.robot.head_position_m, obj)[0]
    gaze_pan, _gaze_tilt, _lowered = check_ja_motion(msgs, cid, obj_pan)
    truth = [m for m in msgs if isinstance(m, PersonTruth) and m.t_ns <= cmd.t_ns][-1]
    pan_then = [m for m in msgs if isinstance(m, RobotState) and m.t_ns <= truth.t_ns][-1].position_rad("head_pan")
    participant_pan = math.atan2(truth.y_m, truth.x_m) + pan_then  # truth is in the (panned) camera's frame
    assert abs(gaze_pan - participant_pan) < math.radians(3)  # it looked at the participant first
    assert obj_pan > math.radians(30)  # the left object is well to the robot's left
    with Session.open(path) as s:  # a complete, indexed session
        assert s.metadata.condition == "JA" and s.metadata.participant_id == "P01"
        assert s.metadata_records["recorder"]["dropped_total"] == "0"
        depth = s.depth("camera")  # frames recorded all along (how many depends on the machine's load)
        assert depth.t_ns[0] < cmd.t_ns < events[-1].t_ns < depth.t_ns[-1] and "/joint_states" in s.topics


class ScriptedLooking(TruthPerception):
    """The simulator's people, but the participant's P(Looking) and zone come from ``script``
    (seconds since ``start()`` -> (p, zone)): the gate's input made to order."""

    def __init__(self, script: Callable[[float], tuple[float | None, str | None]]) -> None:
        self.script = script
        self.t0: int | None = None

    def start(self) -> None:
        self.t0 = time.time_ns()

    def __call__(self, f: SensorFrame) -> tuple[Perceived, list] | None:
        out = super().__call__(f)
        if out is None or self.t0 is None:
            return out
        p, records = out
        value, zone = self.script((f.t_ns - self.t0) / 1e9)
        people = tuple(
            dataclasses.replace(q, p_looking=value, looking=None if value is None else value >= 0.5, zone=zone)
            if q.participant
            else q
            for q in p.people
        )
        return dataclasses.replace(p, people=people), records


def _gated(tmp_path: Path, script, cue: str, gate: GateConfig, timeout_s: float = 20.0):
    looking = ScriptedLooking(script)
    with live_loop(tmp_path, free_protocol(tmp_path), perception=looking) as loop:
        wait_until(lambda: _tracked(loop), 10, "the participant to be tracked")
        looking.start()
        cid = loop.trigger(cue, gated=True, gate=gate)
        wait_until(lambda: _done(loop, cid), timeout_s, "the gated cue to be decided and done")
        wait_until(lambda: all(t.outcome != "running" for t in loop.status().timings), 10, "a fallback to be done")
        path = loop.session_path
        layout, head = loop.layout, loop.robot.head_position_m
    msgs = read(path)
    return cid, msgs, [m for m in msgs if isinstance(m, CueGate) and m.cue_id == cid], layout, head


def test_gate_fires_once_looking_has_held_and_records_what_it_saw(tmp_path: Path) -> None:
    gate = GateConfig("looking", 0.8, 300.0, 6.0, "cancel")
    cid, msgs, gates, layout, head = _gated(tmp_path, lambda s: (0.3 if s < 1.0 else 0.95, "near"), "ja_left", gate)
    assert [g.status for g in gates] == ["armed", "fire"]
    fire = gates[1]
    assert 1.25 <= fire.waited_s <= 2.5 and fire.held_ms >= 300
    assert fire.p_looking == 0.95 and fire.looking is True and fire.issued == "ja_left" and fire.person_id == 1
    assert (fire.condition, fire.p_threshold, fire.hold_ms, fire.timeout_s) == ("looking", 0.8, 300.0, 6.0)
    assert fire.yaw_rad is not None and fire.sigma_rad is not None  # the estimate at that moment
    cmd, events = cue_record(msgs, cid)
    assert cmd.gate == "when_looking"
    assert [e.phase for e in events] == ["queued", "sent", "acknowledged", "started", "completed"]
    sent = events[1]
    assert sent.looking is True and "gate=fire" in sent.detail and "p_looking=0.950" in sent.detail
    assert sent.latency_ns >= 1.25e9  # the wait is part of the latency from the key press
    check_ja_motion(msgs, cid, aim(head, layout.objects["left_object"])[0])


def test_gate_never_fires_on_glances_shorter_than_the_hold_and_falls_back(tmp_path: Path) -> None:
    def flicker(s: float) -> tuple[float, str | None]:  # 200 ms looking, 150 ms away, over and over
        return (0.95 if s % 0.35 < 0.2 else 0.1), None

    gate = GateConfig("looking", 0.8, 450.0, 2.0, "mutual_gaze")
    cid, msgs, gates, _layout, _head = _gated(tmp_path, flicker, "ja_left", gate)
    assert [g.status for g in gates] == ["armed", "timeout"]
    assert gates[1].waited_s >= 2.0 and gates[1].held_ms < 450 and gates[1].issued == "mutual_gaze"
    _cmd, events = cue_record(msgs, cid)
    assert [e.phase for e in events] == ["queued", "suppressed"] and "fallback mutual_gaze" in events[1].detail
    fallback = [m for m in msgs if isinstance(m, CueCommand) and m.source == "gate"]
    assert [m.cue for m in fallback] == ["mutual_gaze"]
    _c, fb_events = cue_record(msgs, fallback[0].cue_id)
    assert fb_events[-1].phase == "completed"
    assert not any(isinstance(m, CueEvent) and m.cue_id == cid and m.phase == "sent" for m in msgs)  # JA never sent


def test_gate_on_interaction_zone_entry_flashes_the_arrows(tmp_path: Path) -> None:
    gate = GateConfig("in_zone", 0.8, 300.0, 6.0, "cancel")
    cid, msgs, gates, _layout, _head = _gated(
        tmp_path, lambda s: (None, "far" if s >= 0.8 else None), "pi_responsive", gate, timeout_s=25
    )
    assert [g.status for g in gates] == ["armed", "fire"]
    assert gates[1].in_zone and 1.0 <= gates[1].waited_s <= 2.5 and gates[1].p_looking is None
    cmd, events = cue_record(msgs, cid)
    assert cmd.gate == "in_zone" and events[-1].phase == "completed"
    started, completed = next(e for e in events if e.phase == "started"), events[-1]
    assert (completed.t_ns - started.t_ns) / 1e9 == pytest.approx(8 / 4.0, abs=0.6)  # 8 flashes at 4 Hz (+ a cycle)


def test_protocol_runs_its_stages_and_entry_cues_and_refuses_cues_of_other_stages(tmp_path: Path) -> None:
    with live_loop(tmp_path, "ch6-box-choice", assignment="assigned: seed=0 participant=1 block=1") as loop:
        early = loop.trigger("ja_left")  # not a cue of the first stage
        wait_until(lambda: loop.status().stage_id == "stage1_left", 25, "the protocol to reach stage 1")
        path = loop.session_path
    msgs = read(path)
    _cmd, events = cue_record(msgs, early)
    assert [(e.phase, e.detail) for e in events] == [("suppressed", "not allowed in stage wait_entry")]
    proto = [m for m in read(path, ["/gazewoz/protocol"]) if m.kind in ("condition", "stage")]
    assert proto[0].kind == "condition" and proto[0].value == "JA" and "seed=0 participant=1" in proto[0].detail
    stages = [(m.value, m.detail) for m in proto[1:]]
    assert stages[:4] == [
        ("wait_entry", "start"),
        ("settle", "from wait_entry by event entered"),
        ("face", "from settle by timer"),
        ("stage1_left", "from face by event cue_done"),
    ]
    script = [m.cue for m in msgs if isinstance(m, CueCommand) and m.source == "script"]
    assert script[:3] == ["neutral", "mutual_gaze", "ch6_stage1_left"]
    settle = next(m for m in proto if m.value == "settle")
    face = next(m for m in proto if m.value == "face")
    assert (face.t_ns - settle.t_ns) / 1e9 == pytest.approx(3.0, abs=1e-6)  # the timer ends at its deadline


def test_a_recorded_session_replays_as_if_live(tmp_path: Path) -> None:
    from pipelines.sim.run import SimConfig, record
    from pipelines.study.protocol import load_protocol, protocol_cues
    from woz.live import LiveConfig, LiveLoop
    from woz.robot import SimulatedRobot
    from woz.sources import ReplaySource

    rec = tmp_path / "rec.mcap"
    n = record(SimConfig("box-choice", seconds=2.0, seed=3, rate_hz=10.0, condition="JA"), rec)
    p = load_protocol(free_protocol(tmp_path))
    src = ReplaySource(rec)
    assert src.layout.objects  # the scenario's objects, from the recorded configuration
    loop = LiveLoop(
        LiveConfig(p, protocol_cues(p), "JA", tmp_path / "out"), src, SimulatedRobot(mute=True), TruthPerception()
    )
    t0 = time.time_ns()
    loop.start()
    try:
        wait_until(lambda: loop.status().source_finished, 15, "the replay to end")
        time.sleep(0.3)
    finally:
        loop.stop()
    with Session.open(loop.session_path) as s:
        depth = s.depth("camera")
        assert len(depth) == n
        span_s = (depth.t_ns[-1] - depth.t_ns[0]) / 1e9
        assert depth.t_ns[0] >= t0 and 1.6 <= span_s < 4.0  # paced as recorded (1.9 s): never faster
        assert s.metadata.source == f"replay:{rec.name}"
        assert "/gazewoz/sim/truth" in s.topics and "/joint_states" in s.topics


class Lockstep:
    """Frames handed over one at a time: the replay gives the next only once the pipeline has run on
    the last (the console on a machine fast enough for every frame, so live and offline see the same)."""

    def __init__(self) -> None:
        self.ran: list[int] = []
        self._cv = threading.Condition()

    def done(self, index: int) -> None:
        with self._cv:
            self.ran.append(index)
            self._cv.notify_all()

    def wait(self, index: int, stop: threading.Event) -> None:
        with self._cv:
            self._cv.wait_for(lambda: index in self.ran or stop.is_set(), 60)


class LockstepPipeline(ReadPipeline):
    """The console's own Read pipeline (the shipped model), saying when it has run on a frame."""

    def __init__(self, layout: SceneLayout, turns: Lockstep) -> None:
        super().__init__(layout)
        self.turns = turns

    def __call__(self, f: SensorFrame) -> tuple[Perceived, list] | None:
        out = super().__call__(f)
        self.turns.done(f.index)
        return out


class LockstepReplay(ReplaySource):
    def __init__(self, path: Path, turns: Lockstep) -> None:
        super().__init__(path)
        self.turns = turns

    def frames(self, stop: threading.Event) -> Iterator[SensorFrame]:
        for f in super().frames(stop):
            yield f
            self.turns.wait(f.index, stop)


def test_the_console_live_estimates_equal_hye_estimate_on_the_session_it_recorded(tmp_path: Path) -> None:
    """What the console computes live on a sensor stream, and records of it (``/gazewoz/head_yaw``,
    method ``live``), equals frame for frame what ``gazewoz hye estimate`` computes offline on the
    session the console recorded: the same people, θ, σ and Looking in every frame."""
    from gazewoz import main
    from pipelines.messages import HeadYawEstimate
    from pipelines.read.estimates import read_estimates
    from pipelines.sim.run import SimConfig, record
    from pipelines.study.protocol import load_protocol, protocol_cues
    from woz.live import LiveConfig, LiveLoop
    from woz.robot import SimulatedRobot

    rec = tmp_path / "walk.mcap"  # one walker in front of a fixed sensor, head in view throughout
    n = record(SimConfig("hye-eval-walk", seconds=3.0, seed=11, rate_hz=10.0), rec)
    turns = Lockstep()
    src = LockstepReplay(rec, turns)
    p = load_protocol(free_protocol(tmp_path))
    cfg = LiveConfig(p, protocol_cues(p), "JA", tmp_path / "out")
    loop = LiveLoop(cfg, src, SimulatedRobot(mute=True), LockstepPipeline(src.layout, turns))
    loop.start()
    try:
        wait_until(lambda: loop.status().source_finished and turns.ran[-1:] == [n - 1], 120, "the replay to end")
    finally:
        loop.stop()
    assert turns.ran == list(range(n))  # the console's pipeline ran on every frame, in order
    session = loop.session_path
    with Session.open(session) as s:
        depth_t = s.depth("sensor1").t_ns
        assert len(depth_t) == n
    # a frame's estimates are recorded once the pipeline has returned: those of every frame before
    # the last surely are by the time it ran on the last (which the console may still be writing)
    live = [m for m in read(session, ["/gazewoz/head_yaw"]) if isinstance(m, HeadYawEstimate) and m.t_ns < depth_t[-1]]
    assert all(m.method == "live" for m in live) and len(live) > n / 2

    out = tmp_path / "offline.csv"
    assert main(["hye", "estimate", str(session), "--out", str(out)]) == 0
    offline = [r for r in read_estimates(out) if r.yaw_deg is not None and r.t_ns < depth_t[-1]]

    def deg(rad: float) -> float:  # as the CSV writes it
        return float(format(np.degrees(rad), ".2f"))

    got = [(m.t_ns, m.person_id, deg(m.yaw_rad), deg(m.sigma_rad), m.looking) for m in live]
    want = [(r.t_ns, r.person, r.yaw_deg, r.yaw_std_deg, r.looking) for r in offline]
    assert got == want


def test_presence_turns_tracks_into_entered_in_zone_and_left() -> None:
    pr = Presence()
    s = int(1e9)
    out = []
    for t10 in range(0, 80):  # 8 s at 10 Hz
        t = t10 * s // 10
        anyone = 5 <= t10 < 40
        out += [(t10, e) for e in pr.update(t, anyone, 15 <= t10 < 30)]
    assert out == [(10, "entered"), (18, "in_zone"), (60, "left")]


def test_people_are_placed_and_faced_in_the_base_frame() -> None:
    from woz.perception import Seen

    # a camera at 1.25 m panned 90° to the left: the sensor's x axis is the base's y axis
    T = np.eye(4)
    T[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]  # optical in base, looking along +x
    Rz = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    T[:3, :3] = Rz @ T[:3, :3]
    T[:3, 3] = (0, 0, 1.25)
    seen = [Seen(4, 2.0, 0.0, (2.0, 0.0, 0.4), 0.0, 0.1, 0.9, True)]  # 2 m ahead of the sensor, facing it
    p = perceive(seen, T, 0, 0)
    (v,) = p.people
    assert (v.x_m, v.y_m) == pytest.approx((0.0, 2.0)) and v.head_m == pytest.approx((0.0, 2.0, 1.65))
    assert math.remainder(v.facing_rad - (-math.pi / 2), math.tau) == pytest.approx(0.0, abs=1e-9)  # facing -y
    assert v.participant and v.zone is None  # 2 m to the left is outside the interaction zone
    assert aim((0, 0, 1.25), (1.0, 1.0, 1.25)) == pytest.approx((math.pi / 4, 0.0))
    assert aim((0, 0, 1.25), (1.0, 0.0, 0.25))[1] == pytest.approx(math.pi / 4)  # below: tilt + (down)


def test_stopping_finishes_the_session_even_mid_cue(tmp_path: Path) -> None:
    with live_loop(tmp_path, free_protocol(tmp_path)) as loop:
        wait_until(lambda: _tracked(loop), 10, "the participant to be tracked")
        cid = loop.trigger("ja_left")
        loop.note("mid-cue stop")
        loop.record_choice("choice1", "box2")
        wait_until(lambda: any(t.cue_id == cid and t.start_ms is not None for t in loop.status().timings), 10, "motion")
        path = loop.session_path
    msgs = read(path)
    _cmd, events = cue_record(msgs, cid)
    assert events[-1].phase == "suppressed" and events[-1].detail == "session ended"
    notes = [(m.kind, m.value) for m in msgs if isinstance(m, ProtocolEvent)]
    assert ("note", "mid-cue stop") in notes and ("choice", "choice1=box2") in notes
    assert notes[-1] == ("note", "session ended")
    assert any(isinstance(m, DepthFrame) for m in msgs) and any(isinstance(m, RobotState) for m in msgs)


def test_concurrent_commands_are_applied_one_at_a_time_in_order(tmp_path: Path) -> None:
    """viser runs sync callbacks on a thread pool: ten simultaneous STOPs are ten ordered commands."""
    import threading

    with live_loop(tmp_path, free_protocol(tmp_path), rate_hz=5.0) as loop:
        ids: list[str] = []
        lock = threading.Lock()

        def press() -> None:
            cid = loop.stop_robot()
            with lock:
                ids.append(cid)

        threads = [threading.Thread(target=press) for _ in range(10)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        loop.sync()
        wait_until(lambda: all(t.outcome != "running" for t in loop.status().timings), 10, "the stops")
        path = loop.session_path
    assert len(set(ids)) == 10
    cmds = [m for m in read(path, ["/gazewoz/cue/command"])]
    assert len(cmds) == 10 and [m.t_ns for m in cmds] == sorted(m.t_ns for m in cmds)


def test_the_simulation_hands_its_robot_to_the_operator_and_keeps_its_own_cues_working() -> None:
    from pipelines.messages import ColorFrame
    from pipelines.sim.robot import Move
    from pipelines.sim.run import SimConfig, Simulation

    cfg = SimConfig("box-choice", seconds=40, seed=1, condition="JA", rate_hz=15.0)
    scripted, operated = Simulation(cfg), Simulation(cfg, operator=True)
    cue_at = scripted.scenario.cues[0].t_s
    for sim in (scripted, operated):
        sim.frame = math.ceil(cue_at * 15)
        sim.step(render=False)
    assert scripted.scenario.robot.cue == "ja_left" and operated.scenario.robot.cue is None  # only the script's
    st = operated.step(render=False)
    assert not any(isinstance(m, DepthFrame | ColorFrame | PersonTruth) for m in st.messages)
    assert any(isinstance(m, RobotState) for m in st.messages)
    seen = []
    operated.after_robot = lambda: seen.append(operated.scenario.robot.pan_rad)
    assert operated.perform("look", [Move(0.5, 0.1, 0.0, 1.0)])
    assert not operated.perform("other", [Move(0.0, 0.0)])  # one cue at a time
    assert operated.perform("stop", [Move(0.0, 0.0)], cancel=True)  # a stop cancels
    operated.step()
    assert seen and math.radians(19) < seen[0] < math.radians(29)  # seen after one 10° step of the stop
    # the scenario's own path (Simulation.cue) still works in a simulation of its own
    legacy = Simulation(SimConfig("box-choice", seconds=40, seed=1, condition="Control"))
    for _ in range(30):
        legacy.step()
    msgs = legacy.cue("ja_left")
    assert [type(m).__name__ for m in msgs] == ["CueCommand", "CueEvent"] and msgs[1].phase == "started"


GATED_PROTOCOL = """
name = "gated"
conditions = ["JA"]
always_cues = ["stop"]

[[stages]]
id = "ready"
advance = "manual"

[[stages]]
id = "ja"
advance = "event"
event = "cue_done"
on_enter = ["ja_left"]

[[stages]]
id = "after"
advance = "manual"
"""


def test_the_protocols_ja_cue_waits_for_looking_when_gated_and_then_ends_its_stage(tmp_path: Path) -> None:
    path = tmp_path / "gated.toml"
    path.write_text(GATED_PROTOCOL)
    looking = ScriptedLooking(lambda s: (0.2 if s < 1.0 else 0.9, None))
    with live_loop(tmp_path, path, perception=looking, gate_entry_cues=True) as loop:
        wait_until(lambda: _tracked(loop), 10, "the participant to be tracked")
        looking.start()
        loop.advance_stage()
        wait_until(lambda: loop.status().stage_id == "after", 25, "the JA stage to end by its cue")
        session = loop.session_path
    msgs = read(session)
    (cmd,) = [m for m in msgs if isinstance(m, CueCommand) and m.cue == "ja_left"]
    assert (cmd.source, cmd.gate) == ("script", "when_looking")
    gates = [m for m in msgs if isinstance(m, CueGate) and m.cue_id == cmd.cue_id]
    assert [g.status for g in gates] == ["armed", "fire"] and gates[1].waited_s >= 1.0
    stages = [m.value for m in read(session, ["/gazewoz/protocol"]) if m.kind == "stage"]
    assert stages == ["ready", "ja", "after"]


def test_the_view_pacer_passes_a_jittery_camera_at_its_rate_and_caps_a_faster_one() -> None:
    """The live view sends each new frame as it arrives, at most view_hz on average: a 15 Hz camera
    with ±20 ms of jitter loses no frame (a 15 Hz timer polling it would), a 60 Hz one gives 15 Hz."""
    from woz.console import Pacer

    rng = np.random.default_rng(0)
    arrivals = np.sort(np.arange(300) / 15.0 + rng.uniform(-0.02, 0.02, 300))
    pacer = Pacer(15.0)
    assert all(pacer.wait_s(float(t)) == 0.0 for t in arrivals)
    pacer = Pacer(15.0)
    waits = [pacer.wait_s(float(t)) for t in np.arange(600) / 60.0]  # 10 s
    assert 149 <= sum(w == 0.0 for w in waits) <= 153
    assert all(0.0 < w <= 1 / 15.0 for w in waits if w)


class _Camera:
    """The live loop's frames, from a camera at ``rate_hz`` whose frames come up to ``late_s`` late."""

    def __init__(self, n: int, rate_hz: float, late_s: float, seed: int = 0) -> None:
        self.n, self.rate_hz, self.frame, self.cv = n, rate_hz, -1, threading.Condition()
        self.late_s = np.random.default_rng(seed).uniform(0.0, late_s, n)
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        t0 = time.monotonic()
        for k in range(self.n):
            time.sleep(max(0.0, t0 + k / self.rate_hz + self.late_s[k] - time.monotonic()))
            with self.cv:
                self.frame = k
                self.cv.notify_all()

    def wait_frame(self, newer_than: int | None, timeout_s: float) -> None:
        with self.cv:
            self.cv.wait_for(lambda: self.frame not in (-1, newer_than), timeout_s)

    robot_seq = 0  # (a robot that never moves)

    def wait_update(self, newer_than: int | None, robot_seq: int, timeout_s: float) -> None:
        self.wait_frame(newer_than, timeout_s)

    def scene_frame(self) -> SceneFrame | None:
        return None if self.frame < 0 else SceneFrame(0, self.frame, np.zeros((1, 3), np.float32))

    def status(self) -> None:
        return None


def _sent_by_console(camera: _Camera, view_hz: float) -> list[int]:
    """The frames the console's update loop sends, one after another, from ``camera``."""
    from woz.console import Console

    class Server:
        def on_client_connect(self, fn: Callable) -> None: ...
        def on_client_disconnect(self, fn: Callable) -> None: ...

    sent: list[int] = []

    class Counting(Console):
        def _push(self, frame, status, hz, text_due, cloud=True) -> None:
            if frame is not None and (not sent or sent[-1] != frame.frame):
                sent.append(frame.frame)

    console = Counting(Server(), camera, access=None, view_hz=view_hz)  # type: ignore[arg-type]
    console.start()
    camera.thread.start()
    camera.thread.join()
    time.sleep(0.3)
    console.stop()
    return sent


def test_the_view_sends_every_frame_of_a_camera_whose_frames_come_late() -> None:
    """Frames up to 60 ms late (within a 15 Hz period) are all sent: the refresh the console makes
    when no frame came within a period must not take the token the late frame needs, and a bucket
    filling at exactly the camera's rate would run dry on late frames."""
    assert _sent_by_console(_Camera(60, 15.0, late_s=0.06), view_hz=15.0) == list(range(60))


def test_the_view_holds_a_faster_camera_to_about_view_hz() -> None:
    from woz.console import VIEW_SLACK

    sent = _sent_by_console(_Camera(180, 60.0, late_s=0.0), view_hz=15.0)  # 3 s, and 0.3 s after
    rate_hz = 15.0 * (1 + VIEW_SLACK)
    assert 0.8 * 3.0 * rate_hz <= len(sent) <= 3.3 * rate_hz + 2  # the bucket's rate, and its burst
    assert sent == sorted(sent)


def test_the_timing_table_always_shows_the_newest_cue_past_its_length(tmp_path: Path) -> None:
    from woz.live import TIMINGS_SHOWN

    with live_loop(tmp_path, free_protocol(tmp_path), rate_hz=5.0) as loop:
        for k in range(TIMINGS_SHOWN + 3):
            cid = loop.stop_robot()
            wait_until(
                lambda cid=cid: loop.status().timings[:1] and loop.status().timings[0].cue_id == cid,
                10,
                f"cue {k + 1} at the top of the table",
            )
        wait_until(lambda: all(t.outcome != "running" for t in loop.status().timings), 10, "the stops to end")
        timings = loop.status().timings
    assert len(timings) == TIMINGS_SHOWN
    assert {t.cue_id for t in timings} == {f"cue-{k}" for k in range(4, TIMINGS_SHOWN + 4)}  # the newest 12


def _short_gate_protocol(tmp_path: Path, timeout_s: float = 1.5) -> Path:
    """GATED_PROTOCOL with the default cues, but a gate that gives up after ``timeout_s``."""
    from pipelines.study.cues import builtin_cue_libraries

    cues = builtin_cue_libraries()["default"].read_text().replace("timeout_s = 10", f"timeout_s = {timeout_s}")
    (tmp_path / "cues.toml").write_text(cues)
    path = tmp_path / "gated.toml"
    path.write_text(GATED_PROTOCOL.replace('conditions = ["JA"]', 'conditions = ["JA"]\ncue_library = "cues.toml"'))
    return path


def test_a_gated_stage_cue_that_times_out_waits_for_the_wizard_and_only_its_own_cue_ends_the_stage(
    tmp_path: Path,
) -> None:
    """ch.6's JA stage waits for its JA cue: when the gate times out the wizard is asked (retry,
    fire now, skip); a Neutral made meanwhile must not end the stage as if the JA had been made."""
    looking = ScriptedLooking(lambda s: (0.1, None))  # never looking: every gate times out
    with live_loop(tmp_path, _short_gate_protocol(tmp_path), perception=looking, gate_entry_cues=True) as loop:
        wait_until(lambda: _tracked(loop), 10, "the participant to be tracked")
        looking.start()
        loop.advance_stage()
        wait_until(lambda: loop.status().gate_timeout, 15, "the JA gate to time out")
        assert "JA left" in loop.status().gate_timeout and "the stage waits for it" in loop.status().gate_timeout
        neutral = loop.trigger("neutral")
        wait_until(lambda: _done(loop, neutral), 15, "the neutral pose")
        time.sleep(0.3)
        assert loop.status().stage_id == "ja"  # a Neutral is not the stage's JA cue
        assert loop.status().gate_timeout  # still asking
        loop.resolve_timeout("retry")
        wait_until(lambda: loop.status().armed_cue == "ja_left", 5, "the JA cue armed again")
        wait_until(lambda: loop.status().gate_timeout, 15, "the retried gate to time out")
        loop.resolve_timeout("fire")
        wait_until(lambda: loop.status().stage_id == "after", 20, "the fired JA cue to end its stage")
        assert loop.status().gate_timeout == ""
        session = loop.session_path
    msgs = read(session)
    ja = [m for m in msgs if isinstance(m, CueCommand) and m.cue == "ja_left"]
    assert [(m.source, m.gate) for m in ja] == [
        ("script", "when_looking"),
        ("operator", "when_looking"),
        ("operator", "none"),
    ]
    for m in ja[:2]:
        gates = [g.status for g in msgs if isinstance(g, CueGate) and g.cue_id == m.cue_id]
        assert gates == ["armed", "timeout"]
        assert [e.phase for e in cue_record(msgs, m.cue_id)[1]] == ["queued", "suppressed"]
    fired = cue_record(msgs, ja[2].cue_id)[1]
    assert [e.phase for e in fired] == ["sent", "acknowledged", "started", "completed"]
    proto = read(session, ["/gazewoz/protocol"])  # (the simulated participant's own are on /gazewoz/sim/events)
    decisions = [m.value for m in proto if m.value.startswith("gate timeout")]
    assert decisions == ["gate timeout: retry", "gate timeout: fire"]
    stages = [(m.value, m.detail) for m in proto if m.kind == "stage"]
    assert stages == [("ready", "start"), ("ja", "from ready by operator"), ("after", "from ja by event cue_done")]
    end = next(m for m in proto if m.kind == "stage" and m.value == "after")
    assert end.t_ns == fired[-1].t_ns  # ended by the fired JA's completion, not the Neutral's


def test_skipping_a_timed_out_stage_cue_moves_on_and_says_so(tmp_path: Path) -> None:
    looking = ScriptedLooking(lambda s: (0.1, None))
    with live_loop(tmp_path, _short_gate_protocol(tmp_path, 1.0), perception=looking, gate_entry_cues=True) as loop:
        wait_until(lambda: _tracked(loop), 10, "the participant to be tracked")
        looking.start()
        loop.advance_stage()
        wait_until(lambda: loop.status().gate_timeout, 15, "the JA gate to time out")
        loop.resolve_timeout("skip")
        wait_until(lambda: loop.status().stage_id == "after", 5, "the stage to be skipped")
        session = loop.session_path
    msgs = read(session)
    proto = read(session, ["/gazewoz/protocol"])
    assert [(m.value, m.detail) for m in proto if m.kind == "stage"][-1] == (
        "after",
        "from ja by skip (ja_left timed out)",
    )
    assert any(m.value == "gate timeout: skip" and "cue=ja_left" in m.detail for m in proto)
    assert not any(isinstance(m, CueEvent) and m.cue == "ja_left" and m.phase == "sent" for m in msgs)  # never made


TIMED_PROTOCOL = """
name = "timed"
conditions = ["A", "B"]
always_cues = ["stop"]

[[stages]]
id = "ready"
advance = "manual"

[[stages]]
id = "hold"
advance = "timer"
duration_s = 2.0

[[stages]]
id = "greet"
advance = "event"
event = "cue_done"
on_enter = ["mutual_gaze"]

[[stages]]
id = "after"
advance = "manual"
"""


def test_the_protocol_waits_for_start_pauses_and_the_next_participant_gets_a_new_session(tmp_path: Path) -> None:
    path = tmp_path / "timed.toml"
    path.write_text(TIMED_PROTOCOL)
    rec = tmp_path / "sessions"
    assigned = lambda n: ("B", f"assigned: test participant={n}")  # noqa: E731
    with live_loop(tmp_path, path, condition="A", autostart=False, assign=assigned) as loop:
        wait_until(lambda: _tracked(loop), 10, "the participant to be tracked")
        early = loop.trigger("mutual_gaze")  # before Start: refused, and nothing is recorded
        wait_until(lambda: _done(loop, early), 5, "the early cue to be refused")
        s = loop.status()
        assert not s.started and s.stage_id is None and s.recording_path == "" and loop.session_path is None
        assert next(t for t in s.timings if t.cue_id == early).outcome.startswith("suppressed: the protocol has not")
        assert not rec.exists() or not any(rec.iterdir())
        loop.start_protocol()
        wait_until(lambda: loop.status().stage_id == "ready", 5, "the protocol to start")
        first = loop.session_path
        loop.advance_stage()
        wait_until(lambda: loop.status().stage_id == "hold", 5, "the timer stage")
        loop.pause_protocol()
        wait_until(lambda: loop.status().paused, 5, "the pause")
        time.sleep(2.5)  # longer than the stage's timer
        s = loop.status()
        assert s.stage_id == "hold" and s.remaining_s is not None and s.remaining_s > 1.0  # held
        loop.advance_stage()  # refused while paused
        loop.sync()
        t_resume = time.time_ns()
        loop.resume_protocol()
        wait_until(lambda: loop.status().stage_id == "after", 20, "the timer, then the greeting, to end")
        loop.next_participant()  # refused: the protocol is running
        loop.sync()
        assert loop.status().started and loop.session_path == first
        loop.pause_protocol()
        loop.next_participant()
        wait_until(lambda: not loop.status().started, 5, "the first session to end")
        s = loop.status()
        assert (s.participant, s.condition, s.sessions) == ("P02", "B", (str(first),))
        loop.start_protocol()
        wait_until(lambda: loop.status().stage_id == "ready", 5, "the second participant's protocol")
        second = loop.session_path
    assert first != second and sorted(rec.glob("*.mcap")) == sorted([first, second])
    with Session.open(first) as a, Session.open(second) as b:
        assert (a.metadata.participant_id, a.metadata.condition) == ("P01", "A")
        assert (b.metadata.participant_id, b.metadata.condition) == ("P02", "B")
        assert b.metadata.extra["assignment"] == "assigned: test participant=2"
    proto = read(first, ["/gazewoz/protocol"])
    notes = [(m.kind, m.value) for m in proto if m.kind in ("note", "stage")]
    assert notes[0] == ("note", "protocol started") and notes[-1] == ("note", "session ended")
    assert proto[-1].detail == "next participant"
    stages = [m for m in proto if m.kind == "stage"]
    assert [m.value for m in stages] == ["ready", "hold", "greet", "after"]  # the Next stage while paused: refused
    paused = next(m for m in proto if m.value == "paused")
    resumed = next(m for m in proto if m.value == "resumed")
    hold, greet = stages[1], stages[2]
    # the timer ran 2 s in all, paused in between
    assert (paused.t_ns - hold.t_ns) + (greet.t_ns - resumed.t_ns) == pytest.approx(2e9, abs=1e6)
    assert resumed.t_ns >= t_resume and greet.t_ns - resumed.t_ns > 1e9
    cues = [m for m in read(first) if isinstance(m, CueCommand)]
    assert [m.cue for m in cues] == ["mutual_gaze"] and cues[0].source == "script"  # not the one before Start
    assert cues[0].t_ns >= greet.t_ns
    assert [m.value for m in read(second, ["/gazewoz/protocol"]) if m.kind == "condition"] == ["B"]


def test_every_refusal_is_in_the_status_for_its_wizard_in_the_log_and_in_the_session(tmp_path: Path) -> None:
    w1, w2 = "wizard W1 (browser #1)", "wizard W2 (browser #2)"
    with live_loop(tmp_path, free_protocol(tmp_path), autostart=False, rate_hz=5.0) as loop:
        loop.note("too early", origin=w1)  # no session yet: refused (and nowhere to record it)
        loop.start_protocol(origin=w1)
        loop.start_protocol(origin=w2)
        loop.record_choice("choice1", "box9", origin=w1)
        loop.resume_protocol(origin=w1)
        loop.cancel_armed(origin=w2)
        loop.refuse("JA left", "not in control (W1 is)", origin=w2)  # as the console says it
        loop.sync()
        time.sleep(0.2)  # the next status
        s = loop.status()
        log = [text for _t, level, text in s.log if level == "warn"]
        path = loop.session_path
    said = [(origin, text) for _seq, origin, text in reversed(s.refusals)]
    assert said == [
        (w1, "note 'too early': no session to record it in (the protocol has not started)"),
        (w2, "start: it is running"),
        (w1, "choice choice1=box9: choice 'choice1': 'box9' is not one of box1, box2"),
        (w1, "resume: the protocol is not paused"),
        (w2, "cancel armed cue: no cue is armed"),
        (w2, "JA left: not in control (W1 is)"),
    ]
    assert [s for s, _o, _t in s.refusals] == sorted((s for s, _o, _t in s.refusals), reverse=True)
    assert sum(text.startswith("refused: ") for text in log) == 6
    notes = [(m.value, m.detail) for m in read(path, ["/gazewoz/protocol"]) if m.value.startswith("refused")]
    assert notes == [
        ("refused: start", f"it is running; {w2}"),
        ("refused: choice choice1=box9", f"choice 'choice1': 'box9' is not one of box1, box2; {w1}"),
        ("refused: resume", f"the protocol is not paused; {w1}"),
        ("refused: cancel armed cue", f"no cue is armed; {w2}"),
        ("refused: JA left", f"not in control (W1 is); {w2}"),
    ]


def pipeline_view(pan_deg: float) -> PersonView:
    """The participant as the Read pipeline (shipped model) reports them, facing the robot (Looking),
    with the robot's head turned ``pan_deg`` away: at -28° their head is cut by the image's left edge
    (the estimator made that a confident !L, p 0.00, θ off by 28°)."""
    from pipelines.read.model import load_models
    from pipelines.read.pipeline import Models, State, step

    from .synthetic import person_in_view

    fusion, fine, _status = load_models()
    depth, T = person_in_view(2.0, pan_deg, 0)
    _, est = step(Models(fusion=fusion, fine=fine), State(), depth, T)
    (view,) = perceive(est, T, depth.t_ns, 0).people
    return view


@pytest.fixture(scope="module")
def pipeline_views() -> dict[str, PersonView]:
    """``pipeline_view``: "whole" with all of the participant in view, "cut" with their head cut."""
    return {"whole": pipeline_view(0.0), "cut": pipeline_view(-28.0)}


class PipelineParticipant(ScriptedLooking):
    """The simulator's people, with the participant's Looking as the pipeline saw ``script(s)`` (a view)."""

    def __init__(self, script: Callable[[float], PersonView]) -> None:
        super().__init__(lambda s: (None, None))
        self.view = script

    def __call__(self, f: SensorFrame) -> tuple[Perceived, list] | None:
        out = TruthPerception.__call__(self, f)
        if out is None or self.t0 is None:
            return out
        p, records = out
        v = self.view((f.t_ns - self.t0) / 1e9)
        where = {"person_id", "x_m", "y_m", "head_m", "zone", "participant"}
        people = tuple(
            dataclasses.replace(v, **{k: getattr(q, k) for k in where}) if q.participant else q for q in p.people
        )
        return dataclasses.replace(p, people=people), records


def _gated_on(tmp_path: Path, perception: PipelineParticipant, gate: GateConfig) -> tuple[list, list, str]:
    """A gated JA left with the participant as ``perception`` has them; (messages, the cue's gate records,
    what the console said of the gate and of the people while it waited, at 0.5 s)."""
    from woz.console_text import people_markdown

    with live_loop(tmp_path, free_protocol(tmp_path), perception=perception) as loop:
        wait_until(lambda: _tracked(loop), 10, "the participant to be tracked")
        perception.start()
        cid = loop.trigger("ja_left", gated=True, gate=gate)
        wait_until(lambda: loop.status().armed and time.time_ns() - perception.t0 > 0.5e9, 10, "the gate to wait")
        status = loop.status()
        waiting = f"{status.armed}\n{people_markdown(status)}"
        wait_until(lambda: _done(loop, cid), 20, "the gated cue to be decided")
        path = loop.session_path
    msgs = read(path)
    return msgs, [m for m in msgs if isinstance(m, CueGate) and m.cue_id == cid], waiting


def test_a_gate_waits_while_the_head_is_not_in_view_and_fires_once_it_is(tmp_path: Path, pipeline_views) -> None:
    cut, whole = pipeline_views["cut"], pipeline_views["whole"]
    assert cut.looking is None and whole.looking is True  # unknown, not Not Looking
    perception = PipelineParticipant(lambda s: cut if s < 1.5 else whole)
    gate = GateConfig("looking", 0.8, 300.0, 8.0, "cancel")
    _msgs, gates, waiting = _gated_on(tmp_path, perception, gate)
    assert "Looking unknown: head cut by the image's left edge" in waiting, waiting  # the gate's line
    assert "Looking ? (head cut by the image's left edge)" in waiting and "not looking" not in waiting  # people
    assert [g.status for g in gates] == ["armed", "fire"]
    assert 1.5 <= gates[1].waited_s and gates[1].looking is True and gates[1].p_looking > 0.8


def test_a_gate_that_times_out_on_a_head_not_in_view_records_looking_as_unknown(tmp_path: Path, pipeline_views) -> None:
    perception = PipelineParticipant(lambda s: pipeline_views["cut"])
    msgs, gates, waiting = _gated_on(tmp_path, perception, GateConfig("looking", 0.8, 300.0, 2.0, "cancel"))
    assert "Looking unknown" in waiting and "P(Looking) 0" not in waiting
    assert [g.status for g in gates] == ["armed", "timeout"]
    assert gates[1].looking is None and gates[1].p_looking is None and gates[1].waited_s >= 2.0  # not !L
    suppressed = [
        m for m in msgs if isinstance(m, CueEvent) and m.cue_id == gates[1].cue_id and m.phase == "suppressed"
    ]
    assert len(suppressed) == 1 and suppressed[0].looking is None
    assert "Looking unknown: head cut by the image's left edge" in suppressed[0].detail
