"""The robot's cues as data (a TOML cue library), their motion plans, and the closed-loop cue gate.

Cue library format (``pipelines/study/cues/default.toml`` is the built-in one; ``docs/protocols.md`` has
a complete example)::

    name = "default"                 # required
    description = "..."              # optional, one line

    [gate]                           # optional: defaults for gated issuing (see GateConfig)
    condition = "looking"            # "looking" (default) or "in_zone"
    p_threshold = 0.8                # P(Looking) that counts as looking (default 0.8)
    hold_ms = 300                    # how long the condition must hold before firing (default 300)
    timeout_s = 10                   # give up after this long (default 10)
    fallback = "cancel"              # on timeout: "cancel" (default), "fire", or another cue's name

    [grid]                           # optional: how the console lays out the cue buttons
    columns = 3                      # buttons to a row for the cues `rows` does not place (default 1)
    rows = [["ja_left", "ja_right"]] # optional: rows of cue names, in order; every other cue
                                     #   follows in the library's order, `columns` to a row

    [[cues]]                         # one table per cue
    name = "ja_left"                 # required, lower-case identifier, unique
    label = "JA left"                # required: the button's text
    hotkey = "j"                     # required: one key, a-z or 0-9, unique in the library
    kind = "joint_attention"         # required: one of KINDS
    description = "..."              # optional
    [cues.params]                    # parameters of the kind (below); unknown ones are refused
    side = "left"
    [cues.gate]                      # optional: this cue's overrides of [gate]

Kinds and their parameters (defaults in brackets):

- ``mutual_gaze``: look at the tracked participant. ``speed_deg_s`` [150], ``hold_s`` [0].
- ``joint_attention``: thesis §2.2.2's three steps: look at the participant (``gaze_hold_s`` [0.5,
  assumed]), turn to the object on ``side`` ("left" / "right", required; the robot's left is +pan)
  lowering the head by ``lower_deg`` [25, must be 20-30] for ``hold_s`` [1.0], and back to the
  participant; at ``speed_deg_s`` [150] (slower reads as "individualising", §2.2.2).
- ``neutral``: §6.2.5's neutral gaze, looking away: ``pan_deg`` [30: to the side, the robot's left]
  and ``tilt_deg`` [10: down]; ``speed_deg_s`` [150].
- ``say``: speak ``text`` (required).
- ``passenger_info``: the ch.7 arrows device: ``mode`` ("static": unlit arrows, "dynamic": lit,
  "responsive": flash between the two at ``flash_hz`` [4, §7.2.1] for ``flashes`` [8: "several
  times", assumed] and stay lit); ``direction`` ["left"].
- ``stop``: cancel queued motion and return to the rest pose (the safe state).

Head angles are the RobotAssist head's joints: pan + to the robot's left, tilt + down. Every planned
goal is clamped to the head's range (thesis §4.3.3) and to its speed.

The gate (thesis ch.6: a JA cue issued while the person is not looking backfires) holds a cue back
until the person has been Looking (or in the interaction zone) long enough; see ``gate_step``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pipelines._toml import IDENT_RE, SLUG_RE, Table, builtin_files, read_toml, resolve
from pipelines.robot_model import MAX_HEAD_SPEED_RAD_S, clamp_pan_tilt
from pipelines.study.cue_grid import CueGrid, grid_from

KINDS = ("mutual_gaze", "joint_attention", "neutral", "say", "passenger_info", "stop")
HEAD_KINDS = ("mutual_gaze", "joint_attention", "neutral", "stop")
PI_MODES = ("static", "dynamic", "responsive")
SIDES = ("left", "right")
JA_LOWER_RANGE_DEG = (20.0, 30.0)  # thesis §2.2.2: "lowering the 'eyes' around 20°-30°"
_MAX_SPEED_DEG_S = math.degrees(MAX_HEAD_SPEED_RAD_S)
CUE_HOTKEYS = "abcdefghijklmnopqrstuvwxyz0123456789"  # space, enter and arrows stay with the console
FREE_LINE = "free_line"  # the cue name a typed line is recorded under (see free_line)

_REQUIRED = object()
# kind -> parameter -> (type, default); numbers are checked further in _check_params
_PARAMS: dict[str, dict[str, tuple[type, Any]]] = {
    "mutual_gaze": {"speed_deg_s": (float, _MAX_SPEED_DEG_S), "hold_s": (float, 0.0)},
    "joint_attention": {
        "side": (str, _REQUIRED),
        "lower_deg": (float, 25.0),
        "hold_s": (float, 1.0),
        "gaze_hold_s": (float, 0.5),
        "speed_deg_s": (float, _MAX_SPEED_DEG_S),
    },
    "neutral": {"pan_deg": (float, 30.0), "tilt_deg": (float, 10.0), "speed_deg_s": (float, _MAX_SPEED_DEG_S)},
    "say": {"text": (str, _REQUIRED)},
    "passenger_info": {
        "mode": (str, _REQUIRED),
        "direction": (str, "left"),
        "flash_hz": (float, 4.0),
        "flashes": (int, 8),
    },
    "stop": {},
}


class CueError(ValueError):
    """A cue cannot be planned now (nobody tracked, no object on that side)."""


# --------------------------------------------------------------------------------------------
# The gate


@dataclass(frozen=True)
class GateConfig:
    """When a gated cue may fire: ``condition`` held for ``hold_ms``; after ``timeout_s``, ``fallback``.

    ``condition = "looking"``: P(Looking) >= ``p_threshold`` (nobody seen counts as not looking);
    ``"in_zone"``: the participant is in the interaction zone. ``fallback``: ``"cancel"`` (drop the
    cue), ``"fire"`` (issue it anyway, ungated) or the name of another cue to issue instead.
    """

    condition: Literal["looking", "in_zone"] = "looking"
    p_threshold: float = 0.8
    hold_ms: float = 300.0
    timeout_s: float = 10.0
    fallback: str = "cancel"

    def __post_init__(self) -> None:
        if self.condition not in ("looking", "in_zone"):
            raise ValueError(f"gate condition must be 'looking' or 'in_zone', got {self.condition!r}")
        if not 0.0 < self.p_threshold <= 1.0:
            raise ValueError(f"gate p_threshold must be in (0, 1], got {self.p_threshold}")
        if not (self.hold_ms >= 0 and math.isfinite(self.hold_ms)):
            raise ValueError(f"gate hold_ms must be >= 0, got {self.hold_ms}")
        if not (self.timeout_s > 0 and math.isfinite(self.timeout_s)):
            raise ValueError(f"gate timeout_s must be > 0, got {self.timeout_s}")
        if not (self.fallback in ("cancel", "fire") or IDENT_RE.match(self.fallback)):
            raise ValueError(f"gate fallback must be 'cancel', 'fire' or a cue name, got {self.fallback!r}")


@dataclass(frozen=True)
class GateState:
    """A gated cue waiting to fire. ``since_ns``: when the condition last became true (None: not now)."""

    started_ns: int
    since_ns: int | None = None
    last_ns: int | None = None
    decided: bool = False


@dataclass(frozen=True)
class GateDecision:
    """One step's outcome, with what the gate saw at that moment (record it with the cue)."""

    status: Literal["waiting", "fire", "timeout"]
    waited_s: float
    """Since the cue was queued."""
    held_ms: float
    """How long the condition had held (0 when it does not hold now)."""
    p_looking: float | None
    """The estimator's P(Looking) at this step (None: nobody seen)."""
    looking: bool | None
    """The estimate: P(Looking) >= threshold (None: nobody seen)."""
    in_zone: bool
    fallback: str = ""
    """On timeout: the configured fallback."""

    def cue_to_issue(self, cue: str) -> str | None:
        """The cue to perform now for a gated ``cue``: itself, its fallback cue, or None (wait / cancelled)."""
        if self.status == "fire":
            return cue
        if self.status == "timeout" and self.fallback != "cancel":
            return cue if self.fallback == "fire" else self.fallback
        return None


def gate_start(t_ns: int) -> GateState:
    """A cue queued at ``t_ns`` behind the gate."""
    return GateState(started_ns=int(t_ns))


def gate_step(
    cfg: GateConfig, state: GateState, t_ns: int, p_looking: float | None, in_zone: bool
) -> tuple[GateState, GateDecision]:
    """Feed one perception sample; decide whether the cue fires now, waits, or has timed out.

    Fires once the condition has held from its first true sample for ``hold_ms``; any false sample
    starts the hold again. A timeout is declared only when the cue has not fired by then. A decided
    gate refuses further samples.
    """
    if state.decided:
        raise ValueError("gate_step: this gate has already decided")
    t_ns = int(t_ns)
    if t_ns < (state.started_ns if state.last_ns is None else state.last_ns):
        raise ValueError("gate_step: samples must come in time order")
    if p_looking is not None and math.isnan(p_looking):
        p_looking = None  # an estimator's "don't know" is nobody seen
    if p_looking is not None and not 0.0 <= p_looking <= 1.0:
        raise ValueError(f"gate_step: p_looking must be in [0, 1], got {p_looking}")
    looking = None if p_looking is None else p_looking >= cfg.p_threshold
    holds = bool(looking) if cfg.condition == "looking" else bool(in_zone)
    since = (t_ns if state.since_ns is None else state.since_ns) if holds else None
    held_ns = 0 if since is None else t_ns - since
    waited_ns = t_ns - state.started_ns
    if holds and held_ns >= cfg.hold_ms * 1e6:
        status: Literal["waiting", "fire", "timeout"] = "fire"
    elif waited_ns >= cfg.timeout_s * 1e9:
        status = "timeout"
    else:
        status = "waiting"
    new = GateState(state.started_ns, since, t_ns, status != "waiting")
    decision = GateDecision(
        status,
        waited_ns / 1e9,
        held_ns / 1e6,
        p_looking,
        looking,
        bool(in_zone),
        cfg.fallback if status == "timeout" else "",
    )
    return new, decision


# --------------------------------------------------------------------------------------------
# Cue library


@dataclass(frozen=True)
class Cue:
    """One cue: what the button says, its key, its kind and the kind's parameters (defaults filled in)."""

    name: str
    label: str
    hotkey: str
    kind: str
    params: tuple[tuple[str, Any], ...] = ()
    gate: GateConfig = GateConfig()
    """How to gate it when it is issued gated."""
    description: str = ""

    def __post_init__(self) -> None:
        if not IDENT_RE.match(self.name):
            raise ValueError(f"cue name {self.name!r} must be a lower-case identifier")
        if not self.label.strip():
            raise ValueError(f"cue '{self.name}': label is empty")
        # no key ("") only for a cue made in code (the console's free line); a library's cues all have one
        if self.hotkey and (len(self.hotkey) != 1 or self.hotkey.lower() not in CUE_HOTKEYS):
            raise ValueError(f"cue '{self.name}': hotkey {self.hotkey!r} must be one key, a-z or 0-9")
        object.__setattr__(self, "hotkey", self.hotkey.lower())
        if self.kind not in KINDS:
            raise ValueError(f"cue '{self.name}': unknown kind {self.kind!r} (one of {', '.join(KINDS)})")
        object.__setattr__(self, "params", _check_params(self.name, self.kind, dict(self.params)))

    def param(self, name: str) -> Any:
        return dict(self.params)[name]

    @property
    def moves_head(self) -> bool:
        return self.kind in HEAD_KINDS


def _check_params(cue: str, kind: str, given: dict[str, Any]) -> tuple[tuple[str, Any], ...]:
    spec = _PARAMS[kind]
    where = f"cue '{cue}' ({kind})"
    unknown = sorted(set(given) - set(spec))
    if unknown:
        allowed = ", ".join(spec) or "none"
        raise ValueError(f"{where}: unknown parameter '{unknown[0]}' (allowed: {allowed})")
    out: dict[str, Any] = {}
    for key, (typ, default) in spec.items():
        if key not in given:
            if default is _REQUIRED:
                raise ValueError(f"{where}: missing required parameter '{key}'")
            out[key] = default
            continue
        v = given[key]
        if typ is float and not isinstance(v, bool) and isinstance(v, int | float) and math.isfinite(v):
            v = float(v)
        elif typ is int and isinstance(v, int) and not isinstance(v, bool):
            pass
        elif typ is str and isinstance(v, str):
            pass
        else:
            want = {float: "a number", int: "an integer", str: "a string"}[typ]
            raise ValueError(f"{where}: parameter '{key}' must be {want}")
        out[key] = v
    for key in ("hold_s", "gaze_hold_s"):
        if out.get(key, 0.0) < 0:
            raise ValueError(f"{where}: {key} must be >= 0")
    if out.get("speed_deg_s", 1.0) <= 0:
        raise ValueError(f"{where}: speed_deg_s must be > 0")
    if kind == "joint_attention":
        lo, hi = JA_LOWER_RANGE_DEG
        if not lo <= out["lower_deg"] <= hi:
            raise ValueError(f"{where}: lower_deg {out['lower_deg']:g} outside {lo:g}-{hi:g}° (thesis §2.2.2)")
    if out.get("side", "left") not in SIDES or out.get("direction", "left") not in SIDES:
        raise ValueError(f"{where}: side / direction must be 'left' or 'right'")
    if kind == "say" and not out["text"].strip():
        raise ValueError(f"{where}: text is empty")
    if kind == "passenger_info":
        if out["mode"] not in PI_MODES:
            raise ValueError(f"{where}: mode must be one of {', '.join(PI_MODES)}, got {out['mode']!r}")
        if out["flash_hz"] <= 0 or out["flashes"] < 1:
            raise ValueError(f"{where}: flash_hz must be > 0 and flashes >= 1")
    return tuple(out.items())


@dataclass(frozen=True)
class CueLibrary:
    """The cues an operator (or a protocol) can use, looked up by name or hotkey."""

    name: str
    cues: tuple[Cue, ...]
    description: str = ""
    source: str = ""
    """The file it was read from ("" when built in code)."""
    gate: GateConfig = GateConfig()
    """The library's default gate (each cue's ``gate`` is this with the cue's overrides)."""
    grid: CueGrid = field(default_factory=CueGrid)
    """How the console lays out the cue buttons."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "cues", tuple(self.cues))
        seen: dict[str, str] = {}
        keys: dict[str, str] = {}
        for c in self.cues:
            if c.name in seen:
                raise ValueError(f"duplicate cue name '{c.name}'")
            if c.name == FREE_LINE:
                raise ValueError(f"cue name '{FREE_LINE}' is kept for the line a wizard types in the console")
            seen[c.name] = c.name
            if c.hotkey in keys:
                raise ValueError(f"cue '{c.name}': hotkey '{c.hotkey}' is already used by cue '{keys[c.hotkey]}'")
            keys[c.hotkey] = c.name
        for c in self.cues:
            fb = c.gate.fallback
            if fb not in ("cancel", "fire") and fb not in seen:
                raise ValueError(f"cue '{c.name}': gate fallback '{fb}' is not a cue of this library")
            if fb == c.name:
                raise ValueError(f"cue '{c.name}': gate fallback is the cue itself (use fallback = 'fire')")
        unknown = next((n for r in self.grid.rows for n in r if n not in seen), None)
        if unknown is not None:
            raise ValueError(f"grid: no cue '{unknown}' in this library")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.cues)

    def __contains__(self, name: object) -> bool:
        return name in self.names

    def get(self, name: str) -> Cue:
        for c in self.cues:
            if c.name == name:
                return c
        raise KeyError(f"no cue '{name}' in cue library '{self.name}'")

    def by_hotkey(self, key: str) -> Cue | None:
        return next((c for c in self.cues if c.hotkey == key.lower()), None)


def free_line(text: str) -> Cue:
    """The wizard's own line for the robot to say (typed in the console): a ``say`` cue of no library."""
    return Cue(FREE_LINE, "Say this", "", "say", (("text", text),), description="the wizard's own line")


def _gate_from(t: Table | None, base: GateConfig) -> GateConfig:
    if t is None:
        return base
    values = {
        "condition": t.text("condition", base.condition),
        "p_threshold": t.number("p_threshold", base.p_threshold),
        "hold_ms": t.number("hold_ms", base.hold_ms),
        "timeout_s": t.number("timeout_s", base.timeout_s),
        "fallback": t.text("fallback", base.fallback),
    }
    t.done()
    try:
        return GateConfig(**values)  # type: ignore[arg-type]
    except ValueError as e:
        t.fail(str(e))


def parse_cues(data: Mapping[str, Any], source: str) -> CueLibrary:
    """A cue library from parsed TOML; ValueError naming ``source`` and the place of a problem."""
    top = Table(data, source)
    name = top.text("name", pattern=SLUG_RE)
    description = top.text("description", "")
    default_gate = _gate_from(top.table("gate"), GateConfig())
    grid = grid_from(top.table("grid"))
    cues = []
    for t in top.tables("cues", required=True):
        cname = t.text("name", pattern=IDENT_RE)
        t.where = f"{source}: cue '{cname}'"
        label, hotkey, kind = t.text("label"), t.text("hotkey"), t.text("kind")
        if not hotkey:
            t.fail("hotkey is empty (one key, a-z or 0-9)")
        params_t = t.table("params")
        gate = _gate_from(t.table("gate"), default_gate)
        desc = t.text("description", "")
        t.done()
        try:
            cues.append(Cue(cname, label, hotkey, kind, tuple(params_t.data.items()) if params_t else (), gate, desc))
        except ValueError as e:
            raise ValueError(f"{source}: {e}") from None
    if not cues:
        top.fail("no cues ([[cues]] tables)")
    top.done()
    try:
        return CueLibrary(name, tuple(cues), description, source, default_gate, grid)
    except ValueError as e:
        raise ValueError(f"{source}: {e}") from None


def builtin_cue_libraries() -> dict[str, Path]:
    """Built-in cue libraries (``pipelines/study/cues/*.toml``) by name."""
    return builtin_files("study/cues")


def load_cues(name_or_path: str | Path) -> CueLibrary:
    """A built-in cue library by name (``"default"``) or a cue library file."""
    path = resolve(name_or_path, builtin_cue_libraries(), "cue library")
    return parse_cues(read_toml(path), str(path))


# --------------------------------------------------------------------------------------------
# Plans


@dataclass(frozen=True)
class HeadGoal:
    """Move the head to (pan, tilt) at ``speed_rad_s``, then hold ``hold_s``."""

    pan_rad: float
    tilt_rad: float
    speed_rad_s: float
    hold_s: float = 0.0


@dataclass(frozen=True)
class CuePlan:
    """What performing a cue means for the robot: head goals, words, or the arrows display."""

    cue: str
    kind: str
    goals: tuple[HeadGoal, ...] = ()
    cancel_queue: bool = False
    """``stop``: drop whatever motion is queued before these goals."""
    text: str = ""
    display_mode: str = ""
    direction: str = ""
    flash_hz: float = 0.0
    flashes: int = 0

    @property
    def duration_s(self) -> float:
        """Display time of a flash, or the goals' hold times (motion time depends on the start pose)."""
        if self.flashes:
            return self.flashes / self.flash_hz
        return sum(g.hold_s for g in self.goals)

    def arrows_lit(self, t_s: float) -> bool:
        """Whether the passenger-info arrows are lit ``t_s`` after the cue started.

        A flash goes unlit-then-lit once per period, then stays lit (Responsive returns to Dynamic)."""
        if self.display_mode == "static":
            return False
        if self.display_mode == "responsive" and 0.0 <= t_s < self.duration_s:
            return (t_s * self.flash_hz) % 1.0 >= 0.5
        return True


def _goal(pan: float, tilt: float, speed_rad_s: float, hold_s: float) -> HeadGoal:
    return HeadGoal(*clamp_pan_tilt(pan, tilt), float(min(speed_rad_s, MAX_HEAD_SPEED_RAD_S)), float(hold_s))


def plan_cue(
    cue: Cue,
    participant_pan_tilt_rad: tuple[float, float] | None,
    object_pan_tilt_rad_by_side: Mapping[str, tuple[float, float]],
    rest: tuple[float, float],
) -> CuePlan:
    """The motion (or words, or display) that performs ``cue`` now.

    ``participant_pan_tilt_rad``: head angles that look at the tracked participant (None: nobody
    tracked); ``object_pan_tilt_rad_by_side``: the objects' directions by side ("left", "right");
    ``rest``: the head's resting (pan, tilt). The JA glance takes the object's pan and lowers the
    head from the mutual-gaze tilt by ``lower_deg`` (thesis §2.2.2); the object's own tilt is not
    used. Raises CueError if the cue needs someone or something that is not there.
    """
    p = dict(cue.params)
    speed = math.radians(p.get("speed_deg_s", _MAX_SPEED_DEG_S))
    if cue.kind in ("mutual_gaze", "joint_attention") and participant_pan_tilt_rad is None:
        raise CueError(f"cue '{cue.name}': no participant tracked to look at")
    if cue.kind == "mutual_gaze":
        pan, tilt = participant_pan_tilt_rad  # type: ignore[misc]
        return CuePlan(cue.name, cue.kind, (_goal(pan, tilt, speed, p["hold_s"]),))
    if cue.kind == "joint_attention":
        pan, tilt = participant_pan_tilt_rad  # type: ignore[misc]
        side = p["side"]
        if side not in object_pan_tilt_rad_by_side:
            raise CueError(f"cue '{cue.name}': no object on the {side}")
        obj_pan, _obj_tilt = object_pan_tilt_rad_by_side[side]
        goals = (
            _goal(pan, tilt, speed, p["gaze_hold_s"]),  # 1: mutual gaze, the establishing step
            _goal(obj_pan, tilt + math.radians(p["lower_deg"]), speed, p["hold_s"]),  # 2: glance down at it
            _goal(pan, tilt, speed, 0.0),  # 3: back to the participant
        )
        return CuePlan(cue.name, cue.kind, goals)
    if cue.kind == "neutral":
        return CuePlan(
            cue.name, cue.kind, (_goal(math.radians(p["pan_deg"]), math.radians(p["tilt_deg"]), speed, 0.0),)
        )
    if cue.kind == "stop":
        return CuePlan(cue.name, cue.kind, (_goal(rest[0], rest[1], MAX_HEAD_SPEED_RAD_S, 0.0),), cancel_queue=True)
    if cue.kind == "say":
        return CuePlan(cue.name, cue.kind, text=p["text"])
    flashing = p["mode"] == "responsive"
    return CuePlan(
        cue.name,
        cue.kind,
        display_mode=p["mode"],
        direction=p["direction"],
        flash_hz=p["flash_hz"] if flashing else 0.0,
        flashes=p["flashes"] if flashing else 0,
    )
