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
    p = add_command(s, "code", code)
    p.add_argument("session", metavar="SESSION", type=Path, help="a simulated session (.mcap, from gazewoz sim record)")
    p.add_argument("--coder", required=True, help="the simulated coder's name (their sidecar's name)")
    p.add_argument(
        "--flip", type=float, default=0.03, help="share of frames near a look boundary coded as the other look"
    )
    p.add_argument("--jitter", type=int, default=2, help="each boundary moves by up to this many frames (default 2)")
    p.add_argument("--seed", type=int, default=0, help="the coder's noise: another seed is another coder (default 0)")
    p.add_argument("--scheme", default="thesis", help="coding scheme: a built-in name or a .toml file (default thesis)")
    p.add_argument("--force", action="store_true", help="replace that coder's existing codes")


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


def code(args: argparse.Namespace) -> int:
    """Code a simulated session from its ground truth, as a careful human coder would.

    Writes the coder's codes next to the session (SESSION.codes.CODER.json, as the coding page
    does): per frame, where the participant's eyes are directed (robot, left_object, right_object,
    other) in the scheme's gaze group; the other groups stay uncoded. Like a person, the simulated
    coder is not frame-exact: each change of look is coded up to --jitter frames early or late,
    and a share --flip of the frames near it as the look on the other side. Two coders with
    different --seed code independently, so their agreement is that of two careful people.
    """
    from pipelines.annotation.codes import load_scheme
    from pipelines.session import Session
    from pipelines.session.sidecar import check_coder, sidecar_path
    from pipelines.session.timeline import open_timeline
    from pipelines.sim.coders import code_from_truth, truth_codes

    if not 0 <= args.flip <= 1 or args.jitter < 0:
        raise UserError("--flip is a share (0 to 1) and --jitter a number of frames (0 or more)")
    try:
        out = sidecar_path(args.session, check_coder(args.coder))
        scheme = load_scheme(args.scheme)
    except ValueError as e:
        raise UserError(str(e)) from None
    if scheme.looking_group is None:
        raise UserError(f"scheme '{scheme.name}' has no group that says which codes mean Looking: nothing to code")
    if out.exists() and not args.force:
        raise UserError(f"{out}: {args.coder} has coded this session already (--force replaces those codes)")
    codes = code_from_truth(args.session, args.coder, args.scheme, args.flip, args.jitter, args.seed)
    with Session.open(args.session) as s:
        truth = truth_codes(s, open_timeline(s), scheme)
    coded = truth >= 0
    differ = int((codes.tracks[scheme.looking_group.name].code[coded] != truth[coded]).sum())
    print(
        f"{args.coder}: coded {int(coded.sum())} of {len(truth)} frames -> {out}; "
        f"{differ} ({100 * differ / max(1, int(coded.sum())):.1f} %) differ from the truth"
    )
    return 0
