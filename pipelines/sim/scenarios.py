"""Named behaviour scripts that re-enact the thesis' studies in the synthetic world.

Each scenario builds its room, places its cameras, and schedules people (who they are, where
they walk, what they look at) and protocol events. Scenarios with a robot react to it: a JA
cue, issued by the script or by the WoZ console, has its modelled effect on the person, which
depends on whether they were Looking when it was issued.

Geometry is in the robot's base frame (REP-103: x ahead, y left, z up); "left_object" is the
object on the robot's left (+y). Numbers the thesis does not give are marked "assumed".
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from pipelines.messages import GazeTarget
from pipelines.robot_model import HEAD_POSITION_M
from pipelines.session.metadata import SceneLayout
from pipelines.sim.behaviour import Agent, Place, Target, alternate, schedule, stay, walk
from pipelines.sim.geometry import Primitive
from pipelines.sim.people import BodyShape, Posture
from pipelines.sim.robot import SimRobot
from pipelines.sim.world import CameraRig, Material, box

MATERIALS = [
    Material("floor", (112, 104, 96)),
    Material("wall", (205, 203, 195)),
    Material("table", (150, 112, 72)),
    Material("left_object", (210, 40, 40)),
    Material("right_object", (40, 90, 210)),
    Material("sign", (240, 220, 40)),
    Material("device", (60, 170, 90)),
    Material("occluder", (90, 120, 80)),
    Material("chair", (40, 40, 45)),
]
_M = {m.name: i for i, m in enumerate(MATERIALS)}
ROBOT_HEAD_M = HEAD_POSITION_M


@dataclass
class Event:
    t_s: float
    kind: str  # ProtocolEvent kind: trial, stage, condition, choice, note
    value: str
    detail: str = ""


@dataclass
class Cue:
    """A cue the scenario wants the robot to perform (the recorder logs command and outcome)."""

    t_s: float
    name: str


class Scenario:
    """Base: a room, cameras, a robot, agents and events. Subclasses fill ``build``."""

    name: ClassVar[str]
    summary: ClassVar[str]
    default_people: ClassVar[int] = 1
    conditions: ClassVar[tuple[str, ...]] = ("default",)

    def __init__(
        self,
        bodies: list[BodyShape],
        seed: int,
        seconds: float,
        people: int | None = None,
        condition: str | None = None,
    ) -> None:
        if condition is not None and condition not in self.conditions:
            raise ValueError(f"{self.name}: condition must be one of {', '.join(self.conditions)}")
        self.rng = np.random.default_rng([seed, sum(map(ord, self.name))])
        self.seconds = seconds
        self.people = self.default_people if people is None else people
        self.condition = condition or str(self.rng.choice(self.conditions))
        self._bodies = bodies
        self._order = [int(i) for i in self.rng.permutation(len(bodies))]
        self._next_body = 0
        self.robot = SimRobot()
        self.rigs: list[CameraRig] = [CameraRig()]
        self.static: list[Primitive] = [box(_M, "floor", (4.0, 0.0, -0.05), (8.0, 8.0, 0.05))]
        self.targets: dict[str, Target] = {"robot": Target(ROBOT_HEAD_M, "robot")}
        self.agents: list[Agent] = []
        self.events: list[Event] = [Event(0.0, "condition", self.condition)]
        self.cues: list[Cue] = []
        self.robot_mounted = True  # rigs[0] moves with the robot's head
        self.autonomous_robot = True
        """The scenario moves the robot's head itself (False: an operator does, as in the WoZ console)."""
        self.build()
        self._add_passers_by(self.people - self._participants_at_once())
        self.events.sort(key=lambda e: e.t_s)
        self.cues.sort(key=lambda c: c.t_s)

    # -- to be filled by scenarios ------------------------------------------------------------

    def build(self) -> None:
        raise NotImplementedError

    def _participants_at_once(self) -> int:
        return 1

    def on_cue(self, t_s: float, cue: str, looking: dict[int, bool]) -> None:
        """React to a cue issued at t_s; ``looking`` says who was Looking at the robot then."""

    def tick(self, t_s: float) -> list[Event]:
        """Scenario logic that runs every frame (robot moves, outcomes); returns new events."""
        return []

    # -- helpers ------------------------------------------------------------------------------

    def body(self) -> tuple[int, BodyShape]:
        """The next identity of the population (cycling through a seeded order)."""
        i = self._order[self._next_body % len(self._order)]
        self._next_body += 1
        return i, self._bodies[i]

    def add_agent(
        self,
        place: Callable[[float], Place],
        gaze: Callable[[float], str],
        enter_s: float = 0.0,
        exit_s: float = float("inf"),
        role: str = "participant",
        head_share: float | None = None,
    ) -> Agent:
        i, body = self.body()
        a = Agent(len(self.agents) + 1, body, i, place, gaze, enter_s, exit_s, role, head_share)
        self.agents.append(a)
        return a

    def layout(self) -> SceneLayout:
        """The objects and robot of this scene, as a session records them (``SessionMetadata.landmarks``)."""
        sides = [k for k in ("left_object", "right_object") if k in self.targets]
        objects = {k: tuple(map(float, self.targets[k].position_m)) for k in sides}
        device = None if self.robot_mounted else tuple(map(float, self.targets["robot"].position_m))
        return SceneLayout(objects, ROBOT_HEAD_M, self.robot_mounted, device)  # type: ignore[arg-type]

    def target(self, name: str, xyz: tuple[float, float, float], category: GazeTarget = "other") -> str:
        self.targets[name] = Target(xyz, category)
        return name

    def room(self, depth_m: float = 4.5, half_width_m: float = 3.0) -> None:
        """Walls behind the participant and to both sides (a meeting room, an office)."""
        self.static.append(box(_M, "wall", (depth_m + 0.05, 0.0, 1.4), (0.05, half_width_m, 1.4)))
        for side in (1, -1):
            self.static.append(
                box(_M, "wall", (depth_m / 2, side * (half_width_m + 0.05), 1.4), (depth_m / 2 + 0.5, 0.05, 1.4))
            )

    def face(self, x_m: float, y_m: float = 0.0, head_z_m: float = 1.6) -> tuple[float, float]:
        """Robot head (pan, tilt) that looks a person at (x, y) in the eyes."""
        hx, hy, hz = ROBOT_HEAD_M
        return float(np.arctan2(y_m - hy, x_m - hx)), float(np.arctan2(hz - head_z_m, np.hypot(x_m - hx, y_m - hy)))

    def table_with_objects(self, x: float, spacing: float, height: float = 0.74, size: float = 0.08) -> None:
        """A table in front of the robot with one object left (+y) and one right (-y)."""
        self.static.append(box(_M, "table", (x, 0.0, height - 0.02), (0.3, spacing / 2 + 0.25, 0.02)))
        for side, name in ((1, "left_object"), (-1, "right_object")):
            c = (x, side * spacing / 2, height + size / 2)
            self.static.append(box(_M, name, c, (size / 2, size / 2, size / 2)))
            self.target(name, c, name)  # type: ignore[arg-type]

    def _add_passers_by(self, n: int) -> None:
        """Other people crossing the scene behind the participant (several in view at once)."""
        for k in range(max(0, n)):
            t = float(self.rng.uniform(0, 4)) + 2.5 * k
            while t < self.seconds:
                x = float(self.rng.uniform(2.6, 4.5))
                y0 = float(self.rng.choice([-3.2, 3.2]))
                speed = float(self.rng.uniform(0.9, 1.4))
                place, arrive = walk(
                    [(x, y0), (x + self.rng.uniform(-0.4, 0.4), -y0)], t, speed, 0.05, int(self.rng.integers(1 << 30))
                )
                look_at_robot = float(self.rng.uniform(0.2, 0.8)) * (arrive - t) + t
                ahead = self.target(f"ahead{len(self.agents) + 1}", (x, -2 * y0, 1.6))  # where they are going
                gaze = schedule([(t, ahead), (look_at_robot, "robot"), (look_at_robot + 0.8, ahead)], ahead)
                self.add_agent(place, gaze, t, arrive, "passer_by")
                t = arrive + float(self.rng.uniform(0.5, 3.0))


# --------------------------------------------------------------------------------------------


class HyeTraining(Scenario):
    name = "hye-training"
    summary = (
        "Thesis §5.2.2 training acquisition: roller chair at lateral offsets 0/0.5/1 m, head turned to "
        "one of 15 wall signs (β = -35:5:35° seen from 1 m), rolling back from 1 m to 3 m in 4-6 s."
    )
    BETAS_DEG = tuple(range(-35, 40, 5))
    WALL_X = -5.0  # signs "behind the Kinect", 6 m from a subject 1 m in front of it
    posture: Posture = "seated"

    def build(self) -> None:
        for b in self.BETAS_DEG:
            # seen from (1, 0): the sign lies at azimuth 180° + β from the subject (they face the sensor)
            y = -(1.0 - self.WALL_X) * np.tan(np.radians(b))
            self.target(f"sign{b:+d}", (self.WALL_X, float(y), 1.8))
        t, trial = 0.5, 0
        while t < self.seconds:
            offset = float(self.rng.choice([0.0, 0.5, 1.0])) * float(self.rng.choice([-1, 1]))
            beta = int(self.rng.choice(self.BETAS_DEG))
            dur = float(self.rng.uniform(4.0, 6.0))

            def place(tt: float, t0: float = t, dur: float = dur, offset: float = offset) -> Place:
                f = float(np.clip((tt - t0 - 1.0) / dur, 0, 1))  # sit 1 s, then roll back from 1 m to 3 m
                return Place(1.0 + 2.0 * f, offset, np.pi, self.posture)

            self.add_agent(place, schedule([], f"sign{beta:+d}"), t, t + dur + 1.5, head_share=1.0)
            self.events.append(Event(t, "trial", f"{trial}", f"offset_m={offset:+.1f} sign_beta_deg={beta:+d}"))
            t += dur + 2.0
            trial += 1


class HyeTrainingStanding(HyeTraining):
    name = "hye-training-standing"
    summary = (
        "hye-training with the subject standing and stepping back instead of seated on a roller chair: "
        "the camera sees a standing head from below, as in the walk and the WoZ studies."
    )
    posture: Posture = "standing"


class HyeEvalWalk(Scenario):
    name = "hye-eval-walk"
    summary = (
        "Thesis §5.2.3 evaluation walk: three sensors 0.5 m apart in a 1.7 m walkway; the participant walks "
        "from 3 m to 1 m in 3-5 s with the head held on one of 7 signs (β = -30:10:30°)."
    )
    BETAS_DEG = (-30, -20, -10, 0, 10, 20, 30)
    WALL_X = -5.0

    def build(self) -> None:
        self.robot_mounted = False  # a disembodied rig of three sensors
        self.rigs = [CameraRig(f"sensor{i + 1}", y_m=-0.5 * i) for i in range(3)]
        self.targets["robot"] = Target((0.0, 0.0, 1.25), "robot")
        for y in (0.35, -1.35):  # walkway walls, Sensor 1's line 0.35 m from one of them (assumed)
            self.static.append(box(_M, "wall", (2.0, y + (0.05 if y > 0 else -0.05), 1.2), (3.0, 0.05, 1.2)))
        for b in self.BETAS_DEG:
            y = -(1.0 - self.WALL_X) * np.tan(np.radians(b))
            self.target(f"sign{b:+d}", (self.WALL_X, float(y), 1.8))
        t, trial = 0.5, 0
        while t < self.seconds:
            beta = int(self.rng.choice(self.BETAS_DEG))
            speed = 2.0 / float(self.rng.uniform(3.0, 5.0))
            y = float(self.rng.normal(0.0, 0.05))
            place, arrive = walk(
                [(3.0, y), (1.0, y)], t + 0.8, speed, 0.06, int(self.rng.integers(1 << 30)), end_yaw=np.pi
            )
            self.add_agent(place, schedule([], f"sign{beta:+d}"), t, arrive + 0.8, head_share=1.0)
            self.events.append(Event(t, "trial", f"{trial}", f"sign_beta_deg={beta:+d}"))
            t = arrive + 1.5
            trial += 1


class JaDrinks(Scenario):
    name = "ja-drinks"
    summary = (
        "Thesis ch.4: participant at a table with two drinks; stages IS, IW (2 s), GL (JA cue), PG (2 s), AC; "
        "gaze moves between the objects, the robot and elsewhere, with a bias to the chosen drink."
    )
    conditions = ("C", "JAL", "JAR")

    def build(self) -> None:
        self.room()
        self.static.append(box(_M, "occluder", (2.6, 1.3, 0.9), (0.2, 0.2, 0.9)))  # a coat stand
        self.table_with_objects(x=0.55, spacing=0.5)
        self.robot.look_at(*self.face(1.15))
        self.target("elsewhere", (1.0, 2.5, 1.2))
        self.target("floor", (1.6, 0.0, 0.0))
        t = 0.5
        while t + 14 < self.seconds or t == 0.5:
            t = self._trial(t) + 2.0

    def _trial(self, t: float) -> float:
        rng = self.rng
        jac = self.condition != "C"
        stages = [("IS", 5.0), ("IW", 2.0)] + ([("GL", 1.8), ("PG", 2.0)] if jac else []) + [("AC", 4.0)]
        cue_obj = {"JAL": "left_object", "JAR": "right_object"}.get(self.condition)
        chosen = cue_obj if (jac and rng.random() < 0.6) else str(rng.choice(["left_object", "right_object"]))
        other = "right_object" if chosen == "left_object" else "left_object"
        seg: list[tuple[float, str]] = []
        s = t
        for stage, dur in stages:
            self.events.append(Event(s, "stage", stage))
            if stage == "IS":
                seg += alternate(rng, s, s + dur, {"robot": 0.6, chosen: 0.15, other: 0.15, "elsewhere": 0.1}, 1.0)
            elif stage in ("IW", "PG"):  # decision making: the gaze bias to the choice grows
                w = {chosen: 0.5, other: 0.3, "robot": 0.15, "elsewhere": 0.05}
                if stage == "PG" and cue_obj:
                    w[cue_obj] = w.get(cue_obj, 0) + 0.25
                seg += alternate(rng, s, s + dur, w, 0.6)
            elif stage == "GL":
                seg += [(s, "robot"), (s + 0.5, cue_obj or "robot")]  # follow the robot's glance
                self.cues.append(Cue(s, "ja_left" if cue_obj == "left_object" else "ja_right"))
            else:
                seg += [(s, "robot"), (s + 1.0, chosen)]
                self.events.append(Event(s + 2.5, "choice", chosen))
            s += dur
        self.add_agent(stay(1.15, float(rng.normal(0, 0.05)), np.pi), schedule(seg, "robot"), t - 0.5, s + 0.5)
        return s


class ElevatorFoyer(Scenario):
    name = "elevator-foyer"
    summary = (
        "Thesis §5.1: passers-by wait 5-90 s near a stationary robot by the elevators and look at it "
        "(looks per person mean 3.5, sd 2.4; look length mean 2.1 s; time looking mean 24 %)."
    )
    default_people = 2

    def _participants_at_once(self) -> int:
        return self.people  # everybody here is a passer-by who waits

    def build(self) -> None:
        self.static.append(box(_M, "wall", (4.6, 0.0, 1.5), (0.05, 4.0, 1.5)))  # the foyer's far wall
        self.static.append(box(_M, "occluder", (3.4, -1.1, 1.3), (0.25, 0.25, 1.3)))  # a pillar people pass behind
        self.static.append(box(_M, "occluder", (1.7, 0.95, 0.45), (0.25, 0.25, 0.45)))  # a planter
        self.target("elevator", (0.3, 1.4, 1.7))  # doors beside the robot, which stands by their buttons
        self.target("phone", (1.0, 0.0, 0.9))  # looking down, at a phone
        self.target("hallway", (1.5, -4.0, 1.6))
        for k in range(self.people):  # each of them a stream of people who come, wait and leave
            t = 0.5 + 3.0 * k
            while t < self.seconds:
                t = self._visit(t) + float(self.rng.uniform(0.5, 4.0))

    def _visit(self, t: float) -> float:
        rng = self.rng
        wait = float(np.clip(rng.lognormal(np.log(24.0), 0.75), 5.0, 90.0))  # x̄ 31 s, σ 29 s (thesis 31.3, 28.7)
        side = float(rng.choice([-1, 1]))
        spot = (float(rng.uniform(2.0, 3.8)), float(rng.uniform(-1.4, 1.4)))
        place_in, t_in = walk([(spot[0] - 0.5, side * 4.0), spot], t, 1.2, 0.04, int(rng.integers(1 << 30)))
        t_out0 = t_in + wait
        place_out, t_out = walk([spot, (spot[0] - 0.5, -side * 4.0)], t_out0, 1.2, 0.04, int(rng.integers(1 << 30)))
        face = float(np.pi + np.arctan2(spot[1] - 1.0, spot[0]) * 0.5 + rng.uniform(-0.4, 0.4))  # towards the doors

        def place(tt: float) -> Place:
            if tt < t_in:
                return place_in(tt)
            if tt < t_out0:
                return Place(spot[0], spot[1], face, "standing")
            return place_out(tt)

        # Looks at the robot (thesis: only people who looked at least once): count ~ negative binomial
        # (truncated mean 3.5, sd 2.3), lengths ~ lognormal (mean 2.1 s, sd ~3.4 s, capped at 30 s),
        # laid out without overlap over the visit, the time between them split at random.
        n = 0
        while n < 1:
            n = int(rng.negative_binomial(4.0, 4.0 / 7.2))
        sig = 1.285
        lengths = np.minimum(rng.lognormal(np.log(2.1) - sig**2 / 2, sig, n), 30.0)
        span = t_out - t - 1.0
        if lengths.sum() > 0.8 * span:
            lengths *= 0.8 * span / lengths.sum()
        gaps = rng.dirichlet(np.ones(n + 1)) * (span - lengths.sum())
        seg: list[tuple[float, str]] = [(t, "hallway")]
        s = t + 0.5
        for gap, length in zip(gaps[:-1], lengths, strict=True):
            s += float(gap)
            seg.append((s, "robot"))
            seg.append((s + float(length), str(rng.choice(["elevator", "phone", "hallway"], p=[0.5, 0.3, 0.2]))))
            s += float(length)
        self.add_agent(place, schedule(seg, "hallway"), t, t_out, "participant")
        return t_out


class BoxChoice(Scenario):
    name = "box-choice"
    summary = (
        "Thesis ch.6: person on a circle 1.2 m in front of the robot, boxes ~35° left and right; Stage 1 "
        "directed looks; Choice 1; JA cue (or Control); Choice 2. The cue's influence depends on whether the "
        "person was Looking when it was issued (Positive when Looking, Reverse when not, by default)."
    )
    conditions = ("JA", "Control")
    # P(switch to the JA box | Choice 1 = !JA) and P(switch away | Choice 1 = JA), by Looking at cue time.
    # Defaults point the way of the thesis' findings (§6.2.7; its counts are not in the text: assumed).
    P_POSITIVE: ClassVar[dict[bool, float]] = {True: 0.45, False: 0.08}
    P_REVERSE: ClassVar[dict[bool, float]] = {True: 0.10, False: 0.45}
    P_SWITCH_CONTROL = 0.12
    P_FIRST_JA = 0.6  # "~60% of Control participants ... selected the JA Box as their Choice 1"

    def build(self) -> None:
        self.room()
        d, ang = 1.2, np.radians(35)
        for side, name in ((1, "left_object"), (-1, "right_object")):
            # boxes on tables ~35° either side of the person-robot line, seen from the person
            bx, by = d - 0.9 * np.cos(ang), side * 0.9 * np.sin(ang)
            self.static.append(box(_M, "table", (bx, by, 0.72), (0.35, 0.25, 0.02)))
            self.static.append(box(_M, name, (bx, by, 0.78), (0.04, 0.04, 0.04)))
            self.target(name, (float(bx), float(by), 0.78), name)  # type: ignore[arg-type]
        self.target("elsewhere", (2.5, -2.0, 1.3))
        self.jabox = "left_object"  # Box 2, on the robot's left, is always the JA box (§6.2.3)
        self.robot.pan_rad, self.robot.tilt_rad = np.radians(30), np.radians(10)  # starts looking away
        self.robot.look_at(np.radians(30), np.radians(10))
        self._script: list[tuple[float, str, Agent]] = []
        t = 0.5
        while t + 28 < self.seconds or t == 0.5:
            t = self._trial(t) + 3.0
        self._script.sort(key=lambda x: x[0])

    def _trial(self, t: float) -> float:
        rng = self.rng
        first = self.jabox if rng.random() < self.P_FIRST_JA else "right_object"
        times = {
            "enter": t,
            "robot_turns": t + 2.0,
            "s1_left": t + 3.5,
            "s1_right": t + 9.5,
            "s2_choose": t + 15.5,
            "cue": t + 24.5,
            "s2_second": t + 26.5,
            "close": t + 34.5,
            "leave": t + 37.0,
        }
        seg: list[tuple[float, str]] = [(t, "robot")]
        seg += [(times["s1_left"], "robot"), (times["s1_left"] + 2.0, "left_object"), (times["s1_left"] + 4.0, "robot")]
        seg += [
            (times["s1_right"], "robot"),
            (times["s1_right"] + 2.0, "right_object"),
            (times["s1_right"] + 4.0, "robot"),
        ]
        other = "right_object" if first == self.jabox else self.jabox
        seg += [(times["s2_choose"], "robot")]
        seg += alternate(rng, times["s2_choose"] + 5.0, times["cue"] - 0.5, {first: 0.5, other: 0.3, "robot": 0.2}, 0.7)
        # around the cue: some watch the robot, some still look at the boxes (this decides L / !L)
        seg += [(times["cue"] - 0.5, "robot" if rng.random() < 0.55 else str(rng.choice([first, other])))]
        seg += alternate(rng, times["s2_second"] + 3.0, times["close"], {first: 0.4, other: 0.4, "robot": 0.2}, 0.7)
        seg += [(times["close"], "robot")]
        a = self.add_agent(stay(1.2, float(rng.normal(0, 0.04)), np.pi), schedule(seg, "robot"), t, times["leave"])
        a.memo.update(first=first, second=first, trial_start=t, cue_at=times["cue"], looked=None)
        self.events += [
            Event(t, "trial", f"{len(self.agents)}"),
            Event(times["s1_left"], "stage", "stage1_left"),
            Event(times["s1_right"], "stage", "stage1_right"),
            Event(times["s2_choose"], "stage", "choice1"),
            Event(times["cue"] - 0.01, "choice", f"choice1={first}"),
            Event(times["s2_second"], "stage", "choice2"),
            Event(times["close"], "stage", "close"),
        ]
        self._script += [
            (times["robot_turns"], "face", a),
            (times["close"] - 0.02, "choice2", a),
            (times["leave"], "away", a),
        ]
        if self.condition == "JA":
            self.cues.append(Cue(times["cue"], "ja_left"))
        return times["leave"]

    def tick(self, t_s: float) -> list[Event]:
        out = []
        while self._script and self._script[0][0] <= t_s:
            _, what, a = self._script.pop(0)
            if what in ("face", "away"):  # the person was Read (or has left): the robot turns (to them)
                if self.autonomous_robot:
                    self.robot.look_at(*(self.face(1.2) if what == "face" else (np.radians(30), np.radians(10))))
            else:
                looked = a.memo.get("looked")
                out.append(
                    Event(
                        t_s,
                        "choice",
                        f"choice2={self.final_choice(a)}",
                        "" if looked is None else f"looking_at_cue={looked}",
                    )
                )
        return out

    def on_cue(self, t_s: float, cue: str, looking: dict[int, bool]) -> None:
        for a in self.agents:
            if a.role == "participant" and a.active(t_s) and "first" in a.memo and a.memo["looked"] is None:
                was = looking.get(a.track_id, False)
                a.memo["looked"] = was
                first = a.memo["first"]
                p = self.P_POSITIVE[was] if first != self.jabox else self.P_REVERSE[was]
                if self.rng.random() < p:
                    a.memo["second"] = self.jabox if first != self.jabox else "right_object"

    def final_choice(self, a: Agent) -> str:
        """Choice 2, decided by the cue (if any) or, in Control, by repeated questioning alone."""
        if a.memo.get("looked") is None and self.rng.random() < self.P_SWITCH_CONTROL:
            a.memo["second"] = "right_object" if a.memo["first"] == self.jabox else self.jabox
            a.memo["looked"] = False
        return str(a.memo["second"])


class PiCorridor(Scenario):
    name = "pi-corridor"
    summary = (
        "Thesis ch.7: passers-by walking a corridor past a passenger-information device (Static / Dynamic / "
        "Responsive), shifting laterally at the Entry, Pass and Final points in response to it."
    )
    conditions = ("Static", "Dynamic", "Responsive")
    default_people = 2
    # mean lateral shift (m, toward the device's arrows: +y) reached by the Pass point; differences follow the
    # thesis (Static-Dynamic 0.63 m, Static-Responsive 1.18 m); absolute values are not given (assumed)
    SHIFT_M: ClassVar[dict[str, float]] = {"Static": 0.1, "Dynamic": 0.7, "Responsive": 1.25}

    def build(self) -> None:
        self.robot_mounted = False
        # the sensor (Boxxie) on a ~2 m pole, 8 m from the device, facing it down the corridor
        self.rigs = [CameraRig("camera", x_m=0.0, y_m=0.0, height_m=2.0, tilt_rad=np.radians(12))]
        self.static.append(box(_M, "wall", (5.0, 1.6, 1.5), (6.0, 0.05, 1.5)))
        self.static.append(box(_M, "wall", (5.0, -1.6, 1.5), (6.0, 0.05, 1.5)))
        self.static.append(box(_M, "device", (8.0, -1.5, 1.4), (0.2, 0.05, 0.4)))
        self.targets["robot"] = Target((8.0, -1.5, 1.4), "robot")  # the device is what is "looked at"
        self.target("end", (-3.0, 0.0, 1.6))  # walking towards (and past) the sensor
        for k in range(self.people):
            t = 0.3 + 2.0 * k
            while t < self.seconds:
                t = self._pass(t) + float(self.rng.uniform(0.5, 3.0))

    def _participants_at_once(self) -> int:
        return self.people

    def _pass(self, t: float) -> float:
        rng = self.rng
        y0 = float(rng.uniform(-1.1, 0.3))
        shift = float(np.clip(rng.normal(self.SHIFT_M[self.condition], 0.25), -0.3, 1.4))
        y_p = float(np.clip(y0 + shift, -1.3, 1.3))
        # walking towards the sensor from beyond the device: Entry 6 m, Pass at the device, Final 2 m past it
        pts = [(11.0, y0), (9.5, y0), (8.0, y_p), (5.0, y_p), (1.5, y_p)]
        speed = float(rng.uniform(1.0, 1.5))
        place, arrive = walk(pts, t, speed, 0.04, int(rng.integers(1 << 30)))
        t_dev = t + 3.0 / speed
        gaze = schedule([(t, "end"), (t_dev - 1.2, "robot"), (t_dev - 0.2, "end")], "end")
        a = self.add_agent(place, gaze, t, arrive, "participant")
        self.events += [
            Event(t + 1.5 / speed, "note", f"person{a.track_id} entry_y_m={y0:+.2f}"),
            Event(t_dev, "note", f"person{a.track_id} pass_y_m={y_p:+.2f}"),
            Event(t + 6.0 / speed, "note", f"person{a.track_id} final_y_m={y_p:+.2f}"),
        ]
        return arrive


SCENARIOS: dict[str, type[Scenario]] = {
    s.name: s for s in (HyeTraining, HyeTrainingStanding, HyeEvalWalk, JaDrinks, ElevatorFoyer, BoxChoice, PiCorridor)
}
