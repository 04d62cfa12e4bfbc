"""``gazewoz sim ...``: the synthetic world (simulated robot, depth camera and participants)."""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from pipelines.cli import UserError, add_command, add_group, add_population


def register(sub: argparse._SubParsersAction) -> None:
    s = add_group(
        sub,
        "sim",
        "the synthetic world: simulated robot, Kinect-like camera and participants",
        "Record thesis scenarios in the synthetic world as normal session files, with ground truth.",
    )
    add_command(s, "list", list_)
    p = add_command(s, "record", record)
    p.add_argument("scenario", metavar="SCENARIO", help="scenario name (see: gazewoz sim list)")
    p.add_argument("--out", required=True, type=Path, help="session file to create (.mcap)")
    p.add_argument("--seconds", type=float, default=30.0, help="length of the session (default 30)")
    p.add_argument("--seed", type=int, default=0, help="random seed: the same seed gives the same session")
    add_population(p, "test", "which identities appear (default test: people no estimator was trained on)")
    p.add_argument("--people", type=int, default=None, help="people in the scene at once (default: the scenario's)")
    p.add_argument("--condition", default=None, help="the scenario's condition (default: drawn from the seed)")
    p.add_argument("--participant", default="", help="participant id for the metadata")


def list_(args: argparse.Namespace) -> int:
    """List the scenarios, with their conditions and default number of people."""
    from pipelines.sim.scenarios import SCENARIOS

    for name, cls in SCENARIOS.items():
        conds = "" if cls.conditions == ("default",) else f"  conditions: {', '.join(cls.conditions)}"
        print(f"{name:16} {cls.summary}")
        print(f"{'':16} people: {cls.default_people}{conds}\n")
    return 0


def record(args: argparse.Namespace) -> int:
    """Simulate a scenario and write it as a session file (depth, colour, robot, ground truth).

    Every frame's ground truth goes on /gazewoz/sim/truth (per person and camera: position,
    head yaw θ to that camera, β, pitch, roll, gaze target, Looking); the scenario's stages,
    conditions and choices on /gazewoz/protocol; cues on /gazewoz/cue/*. The same seed gives
    the same session. The file appears only when the whole session is written.
    """
    from tqdm import tqdm

    from pipelines.sim.run import SimConfig, SimStep
    from pipelines.sim.run import record as run_record
    from pipelines.sim.scenarios import SCENARIOS

    if args.scenario not in SCENARIOS:
        raise UserError(f"unknown scenario {args.scenario!r}; one of: {', '.join(SCENARIOS)}")
    try:
        cfg = SimConfig(args.scenario, args.seconds, args.seed, args.population, args.people, args.condition)
    except ValueError as e:
        raise UserError(str(e)) from None

    def bar(it: Iterator[SimStep], total: int) -> Iterator[Any]:
        return tqdm(it, total=total, unit="frame", desc=args.scenario, leave=False, disable=None)

    try:
        n = run_record(cfg, args.out, progress=bar, participant_id=args.participant)
    except ValueError as e:  # a condition the scenario does not have, and the like
        raise UserError(str(e)) from None
    print(f"recorded {n} frames ({args.seconds:g} s) of {args.scenario} -> {args.out}")
    return 0
