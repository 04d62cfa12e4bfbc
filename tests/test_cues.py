"""Cue libraries (TOML and its checks), cue plans within the head's limits, the closed-loop gate, the zones."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.robot_model import PAN_LIMITS_RAD, TILT_LIMITS_RAD
from pipelines.study.cues import (
    KINDS,
    MAX_HEAD_SPEED_RAD_S,
    Cue,
    CueError,
    GateConfig,
    builtin_cue_libraries,
    gate_start,
    gate_step,
    load_cues,
    plan_cue,
)
from pipelines.study.zones import (
    FAR_INTERACTION_ZONE,
    NEAR_INTERACTION_ZONE,
    in_interaction_zone,
    interaction_zone,
    proxemic_zone,
)

T0 = 1_700_000_000_000_000_000
MS = 1_000_000
OBJECTS = {"left": (math.radians(35), math.radians(20)), "right": (math.radians(-35), math.radians(20))}
REST = (0.0, 0.0)

GOOD = """
name = "mine"
[gate]
timeout_s = 5

[[cues]]
name = "look"
label = "Look"
hotkey = "l"
kind = "mutual_gaze"

[[cues]]
name = "glance"
label = "Glance"
hotkey = "g"
kind = "joint_attention"
[cues.params]
side = "left"
[cues.gate]
hold_ms = 500
fallback = "look"

[[cues]]
name = "hello"
label = "Hello"
hotkey = "h"
kind = "say"
[cues.params]
text = "Hello."
"""


def write(tmp_path: Path, text: str, name: str = "c.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# --------------------------------------------------------------------------------------------
# Libraries


def test_default_library() -> None:
    assert "default" in builtin_cue_libraries()
    lib = load_cues("default")
    assert {c.kind for c in lib.cues} == set(KINDS)
    assert len({c.hotkey for c in lib.cues}) == len(lib.cues)
    assert lib.get("ja_left").param("side") == "left" and lib.get("ja_right").param("side") == "right"
    assert 20 <= lib.get("ja_left").param("lower_deg") <= 30
    assert (lib.get("neutral").param("pan_deg"), lib.get("neutral").param("tilt_deg")) == (30, 10)  # §6.2.5
    assert lib.get("pi_responsive").param("flash_hz") == 4.0  # §7.2.1
    assert "how many dots" in lib.get("ch6_stage1_left").param("text")
    assert lib.by_hotkey("J") is lib.get("ja_left") and lib.by_hotkey("%") is None


def test_gate_defaults_and_overrides(tmp_path: Path) -> None:
    lib = load_cues(write(tmp_path, GOOD))
    assert lib.gate == GateConfig(timeout_s=5)
    assert lib.get("look").gate == GateConfig(timeout_s=5)
    assert lib.get("glance").gate == GateConfig(hold_ms=500, timeout_s=5, fallback="look")
    assert lib.get("glance").param("lower_deg") == 25.0 and lib.get("glance").param("hold_s") == 1.0  # defaults


BAD = [
    ('hotkey = "g"', 'hotkey = "l"', "cue 'glance': hotkey 'l' is already used by cue 'look'"),
    ('hotkey = "g"', 'hotkey = "L"', "hotkey 'l' is already used"),  # keys are case-blind
    ('hotkey = "g"', 'hotkey = "ctrl+g"', "cue 'glance': hotkey 'ctrl+g' must be one key"),
    ('hotkey = "g"', 'hotkey = " "', "must be one key"),
    ('label = "Look"', 'label = "Look"\ncolour = "red"', "cue 'look': unknown key 'colour'"),
    ('side = "left"', 'side = "left"\nspeed = 3', "cue 'glance' (joint_attention): unknown parameter 'speed'"),
    ('side = "left"', 'side = "up"', "side / direction must be 'left' or 'right'"),
    ('side = "left"', 'side = "left"\nlower_deg = 40', "lower_deg 40 outside 20-30°"),
    ('side = "left"', 'side = "left"\nlower_deg = "25"', "parameter 'lower_deg' must be a number"),
    ('side = "left"', 'side = "left"\nhold_s = -1', "hold_s must be >= 0"),
    ('side = "left"', "", "missing required parameter 'side'"),
    ('text = "Hello."', 'text = "  "', "text is empty"),
    ('kind = "mutual_gaze"', 'kind = "wave"', "cue 'look': unknown kind 'wave'"),
    ('name = "hello"', 'name = "look"', "duplicate cue name 'look'"),
    ('name = "hello"', 'name = "Hello There"', "'name' = 'Hello There' is not a valid name"),
    ('fallback = "look"', 'fallback = "nothing"', "cue 'glance': gate fallback 'nothing' is not a cue"),
    ('fallback = "look"', 'fallback = "glance"', "gate fallback is the cue itself"),
    ("hold_ms = 500", "hold_ms = -5", "cue 'glance': gate: gate hold_ms must be >= 0"),
    ("timeout_s = 5", "timeout_s = 0", "gate: gate timeout_s must be > 0"),
    ("timeout_s = 5", 'condition = "smiling"', "gate condition must be 'looking' or 'in_zone'"),
    ("timeout_s = 5", "p_threshold = 1.5", "p_threshold must be in (0, 1]"),
    ("timeout_s = 5", "timeout_s = 5\nwait = 3", "gate: unknown key 'wait'"),
    ('label = "Look"\n', "", "cue 'look': missing required key 'label'"),
    ('name = "mine"', 'name = "mine"\nversion = 2', "unknown key 'version'"),
]


@pytest.mark.parametrize(("old", "new", "message"), BAD, ids=[b[2][:40] for b in BAD])
def test_bad_cue_files_name_the_file_and_the_problem(tmp_path: Path, old: str, new: str, message: str) -> None:
    assert old in GOOD
    path = write(tmp_path, GOOD.replace(old, new, 1), "broken-cues.toml")
    with pytest.raises(ValueError) as err:
        load_cues(path)
    text = str(err.value)
    assert text.startswith(str(path)) and message in text and "\n" not in text, text


def test_a_library_needs_cues(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="missing required key 'cues'"):
        load_cues(write(tmp_path, 'name = "empty"\n'))
    with pytest.raises(ValueError, match="no built-in cue library 'fancy'"):
        load_cues("fancy")


# --------------------------------------------------------------------------------------------
# Plans


def _ja(**params: object) -> Cue:
    return Cue("ja", "JA", "j", "joint_attention", tuple({"side": "left", **params}.items()))


def test_joint_attention_is_three_steps_with_a_20_to_30_degree_lowering() -> None:
    participant = (math.radians(5), math.radians(-3))
    for lower in (20, 25, 30):
        plan = plan_cue(_ja(lower_deg=lower, hold_s=1.2), participant, OBJECTS, REST)
        look, glance, back = plan.goals
        assert (look.pan_rad, look.tilt_rad) == pytest.approx(participant)  # 1: mutual gaze
        assert glance.pan_rad == pytest.approx(OBJECTS["left"][0])  # 2: at the object ...
        assert math.degrees(glance.tilt_rad - look.tilt_rad) == pytest.approx(lower)  # ... lowered (tilt + = down)
        assert glance.hold_s == 1.2
        assert (back.pan_rad, back.tilt_rad) == pytest.approx(participant) and back.hold_s == 0  # 3: back
        assert all(g.speed_rad_s == pytest.approx(math.radians(150)) for g in plan.goals)
    right = plan_cue(_ja(side="right"), participant, OBJECTS, REST)
    assert right.goals[1].pan_rad == pytest.approx(OBJECTS["right"][0])


@settings(max_examples=200, deadline=None)
@given(
    pan=st.floats(-math.pi, math.pi),
    tilt=st.floats(-math.pi / 2, math.pi / 2),
    obj_pan=st.floats(-math.pi, math.pi),
    lower=st.floats(20, 30),
    speed=st.floats(1, 1000),
    kind=st.sampled_from(["mutual_gaze", "joint_attention", "neutral", "stop"]),
)
def test_every_head_goal_is_within_the_limits(
    pan: float, tilt: float, obj_pan: float, lower: float, speed: float, kind: str
) -> None:
    params: dict[str, float | str] = {
        "mutual_gaze": {"speed_deg_s": speed},
        "joint_attention": {"side": "right", "lower_deg": lower, "speed_deg_s": speed},
        "neutral": {"pan_deg": math.degrees(pan), "tilt_deg": math.degrees(tilt), "speed_deg_s": speed},
        "stop": {},
    }[kind]
    cue = Cue("c", "C", "c", kind, tuple(params.items()))
    plan = plan_cue(cue, (pan, tilt), {"right": (obj_pan, 0.0)}, (pan, tilt))
    assert plan.goals
    for g in plan.goals:
        assert PAN_LIMITS_RAD[0] <= g.pan_rad <= PAN_LIMITS_RAD[1]
        assert TILT_LIMITS_RAD[0] <= g.tilt_rad <= TILT_LIMITS_RAD[1]
        assert 0 < g.speed_rad_s <= MAX_HEAD_SPEED_RAD_S
    if kind == "joint_attention" and TILT_LIMITS_RAD[0] <= tilt and tilt + math.radians(lower) <= TILT_LIMITS_RAD[1]:
        assert math.degrees(plan.goals[1].tilt_rad - plan.goals[0].tilt_rad) == pytest.approx(lower)


def test_targets_beyond_the_limits_are_clamped() -> None:
    plan = plan_cue(load_cues("default").get("mutual_gaze"), (math.radians(100), math.radians(-60)), OBJECTS, REST)
    (g,) = plan.goals
    assert math.degrees(g.pan_rad) == pytest.approx(64) and math.degrees(g.tilt_rad) == pytest.approx(-45)
    assert g.pan_rad == PAN_LIMITS_RAD[1] and g.tilt_rad == TILT_LIMITS_RAD[0]  # the robot module's own numbers


def test_other_plans() -> None:
    lib = load_cues("default")
    (n,) = plan_cue(lib.get("neutral"), None, {}, REST).goals  # needs nobody
    assert (math.degrees(n.pan_rad), math.degrees(n.tilt_rad)) == pytest.approx((30, 10))
    stop = plan_cue(lib.get("stop"), None, {}, (0.1, 0.2))
    assert stop.cancel_queue and (stop.goals[0].pan_rad, stop.goals[0].tilt_rad) == (0.1, 0.2)
    say = plan_cue(lib.get("ch4_is"), None, {}, REST)
    assert say.goals == () and say.text.startswith("Thank you for coming. In a moment")
    with pytest.raises(CueError, match="no participant tracked"):
        plan_cue(lib.get("ja_left"), None, OBJECTS, REST)
    with pytest.raises(CueError, match="no participant tracked"):
        plan_cue(lib.get("mutual_gaze"), None, OBJECTS, REST)
    with pytest.raises(CueError, match="no object on the left"):
        plan_cue(lib.get("ja_left"), (0.0, 0.0), {"right": OBJECTS["right"]}, REST)


def test_passenger_info_flashes_at_4_hz_then_stays_lit() -> None:
    lib = load_cues("default")
    flash = plan_cue(lib.get("pi_responsive"), None, {}, REST)
    assert flash.display_mode == "responsive" and flash.flash_hz == 4.0
    t = np.arange(0, 4.0, 0.001)
    lit = np.array([flash.arrows_lit(float(x)) for x in t])
    onsets = t[1:][lit[1:] & ~lit[:-1]]  # unlit -> lit
    assert len(onsets) == flash.flashes == 8
    assert np.diff(onsets) == pytest.approx(0.25, abs=0.002)  # 4 Hz
    assert lit[t >= flash.duration_s].all() and flash.duration_s == 2.0
    static, dynamic = (plan_cue(lib.get(n), None, {}, REST) for n in ("pi_static", "pi_dynamic"))
    assert not any(static.arrows_lit(x) for x in (0, 0.1, 1, 5)) and all(dynamic.arrows_lit(x) for x in (0, 0.1, 5))
    assert static.flashes == 0 and dynamic.direction == "left"


# --------------------------------------------------------------------------------------------
# The gate


def run_gate(cfg: GateConfig, samples: list[tuple[int, float | None, bool]]):
    state = gate_start(T0)
    out = []
    for t_ms, p, zone in samples:
        state, d = gate_step(cfg, state, T0 + t_ms * MS, p, zone)
        out.append(d)
        if d.status != "waiting":
            break
    return out


def test_gate_fires_after_looking_is_held_for_hold_ms() -> None:
    cfg = GateConfig(p_threshold=0.8, hold_ms=300)
    ds = run_gate(cfg, [(t, 0.9, False) for t in range(1000, 3000, 50)])
    assert [d.status for d in ds] == ["waiting"] * 6 + ["fire"]
    fired = ds[-1]
    assert fired.held_ms == 300 and fired.waited_s == pytest.approx(1.3)
    assert fired.p_looking == 0.9 and fired.looking is True and fired.cue_to_issue("ja_left") == "ja_left"


def test_gate_resets_when_looking_breaks() -> None:
    cfg = GateConfig(p_threshold=0.8, hold_ms=300)
    samples = [(0, 0.9, False), (100, 0.95, False), (200, 0.9, False), (250, 0.79, False)]  # broken at 250 ms
    samples += [(t, 0.85, False) for t in range(300, 1000, 50)]
    ds = run_gate(cfg, samples)
    assert ds[3].held_ms == 0 and ds[3].looking is False
    assert ds[-1].status == "fire" and ds[-1].waited_s == pytest.approx(0.6)  # 300 ms after it came back
    # nobody seen breaks it too
    ds = run_gate(cfg, [(0, 0.9, True), (200, None, True), (300, 0.9, True), (500, 0.9, True), (600, 0.9, True)])
    assert ds[1].looking is None and ds[1].p_looking is None and ds[-1].status == "fire" and len(ds) == 5


@pytest.mark.parametrize(("fallback", "issued"), [("cancel", None), ("fire", "ja_left"), ("neutral", "neutral")])
def test_gate_times_out_with_its_fallback(fallback: str, issued: str | None) -> None:
    cfg = GateConfig(timeout_s=2, fallback=fallback)
    ds = run_gate(cfg, [(t, None if t % 400 else 0.95, True) for t in range(0, 5000, 100)])
    last = ds[-1]
    assert last.status == "timeout" and last.waited_s == pytest.approx(2.0) and last.fallback == fallback
    assert last.cue_to_issue("ja_left") == issued
    assert all(d.status == "waiting" and d.fallback == "" and d.cue_to_issue("ja_left") is None for d in ds[:-1])


def test_gate_on_the_interaction_zone_ignores_looking() -> None:
    cfg = GateConfig(condition="in_zone", hold_ms=0)
    ds = run_gate(cfg, [(0, 0.99, False), (100, 0.99, False), (200, 0.1, True)])
    assert [d.status for d in ds] == ["waiting", "waiting", "fire"] and ds[-1].looking is False


def test_gate_refuses_bad_samples() -> None:
    cfg = GateConfig()
    state = gate_start(T0)
    state, _ = gate_step(cfg, state, T0 + 10 * MS, 0.5, False)
    with pytest.raises(ValueError, match="time order"):
        gate_step(cfg, state, T0, 0.5, False)
    with pytest.raises(ValueError, match=r"p_looking must be in \[0, 1\]"):
        gate_step(cfg, state, T0 + 20 * MS, 1.5, False)
    _, d = gate_step(cfg, state, T0 + 20 * MS, float("nan"), False)
    assert d.p_looking is None and d.looking is None
    done, d = gate_step(GateConfig(hold_ms=0), state, T0 + 30 * MS, 0.9, False)
    assert d.status == "fire"
    with pytest.raises(ValueError, match="already decided"):
        gate_step(cfg, done, T0 + 40 * MS, 0.9, False)
    with pytest.raises(ValueError, match="p_threshold"):
        GateConfig(p_threshold=0)


@settings(max_examples=200, deadline=None)
@given(
    steps=st.lists(st.tuples(st.integers(1, 200), st.one_of(st.none(), st.floats(0, 1))), min_size=1, max_size=80),
    hold_ms=st.integers(0, 800),
    threshold=st.floats(0.05, 1.0),
)
def test_gate_fires_exactly_when_a_look_has_lasted(
    steps: list[tuple[int, float | None]], hold_ms: int, threshold: float
) -> None:
    cfg = GateConfig(p_threshold=threshold, hold_ms=hold_ms, timeout_s=1e6)
    t, samples = 0, []
    for dt, p in steps:
        t += dt
        samples.append((t, p, False))
    ds = run_gate(cfg, samples)
    run_start: int | None = None  # first sample of the current unbroken look
    for (t_ms, p, _), d in zip(samples, ds, strict=False):
        looking = p is not None and p >= threshold
        run_start = (t_ms if run_start is None else run_start) if looking else None
        lasted = run_start is not None and t_ms - run_start >= hold_ms
        assert (d.status == "fire") == lasted, (t_ms, p, d)
        assert d.held_ms == (0 if run_start is None else t_ms - run_start)
    assert len(ds) == len(samples) or ds[-1].status == "fire"


# --------------------------------------------------------------------------------------------
# Zones


@pytest.mark.parametrize(
    ("x", "y", "zone"),
    [
        (1.5, 0.0, "near"),
        (1.5, 0.5, "near"),
        (1.5, -0.6, None),
        (1.2, 0.0, "near"),
        (1.1, 0.0, None),
        (2.0, 0.0, "near"),
        (2.5, 0.9, "far"),
        (2.5, -1.1, None),
        (3.0, 1.0, "far"),
        (3.2, 0.0, None),
    ],
)
def test_interaction_zone(x: float, y: float, zone: str | None) -> None:
    assert interaction_zone(x, y) == zone and in_interaction_zone(x, y) == (zone is not None)


def test_zone_constants_and_proxemics() -> None:
    assert (NEAR_INTERACTION_ZONE.x_min_m, NEAR_INTERACTION_ZONE.x_max_m, NEAR_INTERACTION_ZONE.half_width_m) == (
        1.2,
        2.0,
        0.5,
    )
    assert (FAR_INTERACTION_ZONE.x_min_m, FAR_INTERACTION_ZONE.x_max_m, FAR_INTERACTION_ZONE.half_width_m) == (
        2.0,
        3.0,
        1.0,
    )
    got = [proxemic_zone(d, 0.0) for d in (0.2, 0.5, 1.0, 1.2, 2.9, 3.0, 10.0, math.inf)]
    assert got == ["intimate", "personal", "personal", "social", "social", "public", "public", "public"]
    assert proxemic_zone(0.3, 0.4) == "personal"  # by distance: 0.5 m
    with pytest.raises(ValueError, match="NaN"):
        proxemic_zone(math.nan, 0.0)
