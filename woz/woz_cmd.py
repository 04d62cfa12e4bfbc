"""``gazewoz demo`` and ``gazewoz woz``: the Wizard-of-Oz console in the browser."""

from __future__ import annotations

import argparse
import signal
import socket
import sys
import time
from pathlib import Path
from types import FrameType
from typing import Any

from pipelines.cli import UserError, add_command

DEFAULT_PORT = 8080
PROTOCOL_FOR_SCENARIO = {
    "box-choice": "ch6-box-choice",
    "ja-drinks": "ch4-gaze",
    "elevator-foyer": "ch5-observation",
    "pi-corridor": "ch7-passenger-info",
}
"""The thesis protocol each simulated scenario re-enacts (others get ch5's plain observation)."""


def register(sub: argparse._SubParsersAction) -> None:
    p = add_command(sub, "demo", demo)
    p.add_argument(
        "--scenario", default="box-choice", help="simulated scenario (default box-choice; see: gazewoz sim list)"
    )
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"port on 127.0.0.1 (default {DEFAULT_PORT})")
    _common(p)
    p = add_command(sub, "woz", woz)
    p.add_argument("--robot", default="sim", metavar="sim|rosbridge://HOST:PORT", help="the robot (default sim)")
    p.add_argument(
        "--sensor",
        default="sim:box-choice",
        metavar="sim[:SCENARIO]|FILE|rosbridge[://HOST:PORT]|realsense",
        help="the sensor: the synthetic world running a scenario (default sim:box-choice), a recorded "
        "session FILE (.mcap) replayed as if live, a ROS camera through rosbridge (without an address: "
        "the --robot's bridge), or a RealSense camera (the realsense extra)",
    )
    p.add_argument(
        "--ros-config",
        type=Path,
        default=None,
        metavar="FILE.toml",
        help="rosbridge topics and timings: [robot] and [sensor] tables (see docs/console.md)",
    )
    p.add_argument("--protocol", default=None, metavar="NAME|FILE", help="protocol (default: the scenario's, else ch5)")
    p.add_argument("--cues", default=None, metavar="NAME|FILE", help="cue library (default: the protocol's)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1; others need a token)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"port (default {DEFAULT_PORT})")
    p.add_argument("--token", default=None, help="access token (default: generated and printed when one is needed)")
    p.add_argument("--observer-token", default=None, help="an extra token for read-only observers")
    p.add_argument("--replay-speed", type=float, default=1.0, help="a replayed FILE's speed (default 1)")
    p.add_argument("--loop", action="store_true", help="replay FILE over and over")
    p.add_argument(
        "--autostart",
        action="store_true",
        help="start the protocol (and its session file) at once, without waiting for a wizard to press Start",
    )
    _common(p)


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--record-dir", type=Path, default=Path("sessions"), help="where sessions go (default ./sessions)")
    p.add_argument("--seconds", type=float, default=None, help="stop by itself after this long (default: at Ctrl-C)")
    p.add_argument("--participant", type=int, default=1, help="participant number, for the assignment (default 1)")
    p.add_argument(
        "--seed", type=int, default=0, help="seed of the condition assignment and the simulation (default 0)"
    )
    p.add_argument("--condition", default=None, help="the condition (default: assigned by block randomisation)")
    p.add_argument(
        "--looking",
        choices=("pipeline", "truth"),
        default="pipeline",
        help="Looking from the Read pipeline (default) or from the simulator's ground truth",
    )
    p.add_argument(
        "--model", type=Path, default=None, help="head-yaw model, e.g. one from `hye adapt` (default: the shipped one)"
    )
    p.add_argument("--gate-ja", action="store_true", help="hold the protocol's JA cues until the participant looks")
    p.add_argument("--sensor-hz", type=float, default=15.0, help="simulated sensor rate (default 15)")
    p.add_argument("--pipeline-hz", type=float, default=8.0, help="most Read pipeline runs per second (default 8)")
    p.add_argument(
        "--view-hz",
        type=float,
        default=15.0,
        help="live view frames per second, at most (10%% more, so a camera at this rate loses none; default 15)",
    )
    p.add_argument(
        "--cloud-stride",
        type=int,
        default=4,
        help="live view: every n-th depth pixel above the floor (default 4: at most ~19k points)",
    )
    p.add_argument("--mute", action="store_true", help="show the robot's words only (no espeak-ng)")


def demo(args: argparse.Namespace) -> int:
    """Start the console with the simulated robot in the synthetic world (box-choice), on 127.0.0.1.

    Open the printed URL in a browser. The participant of the scenario enters, the protocol of
    the thesis study it re-enacts runs stage by stage (box-choice: ch6-box-choice), started at
    once (the demo runs unattended; `gazewoz woz` waits for a wizard to press Start), and the
    console records everything into one session in --record-dir. Ctrl-C (or --seconds) stops it
    and finishes the session file. Keys: the cue library's hotkeys, 0 or Esc STOP, PageDown next
    stage, PageUp back one stage, End pause, Home resume. See docs/console.md.
    """
    args.robot, args.sensor, args.host = "sim", f"sim:{args.scenario}", "127.0.0.1"
    args.protocol = args.cues = args.token = args.observer_token = None
    args.replay_speed, args.loop, args.ros_config = 1.0, False, None
    args.autostart = True
    return woz(args)


def woz(args: argparse.Namespace) -> int:
    """Run a study from the browser: protocol, cues, live 3D view, closed-loop cues, recording.

    --sensor sim:SCENARIO runs the synthetic world with the simulated robot; --sensor FILE
    replays a recorded session as if live. --robot rosbridge://HOST:PORT drives a ROS robot
    through rosbridge, and --sensor rosbridge[://HOST:PORT] reads a ROS camera (topics in
    --ros-config; needs the ros extra). The condition is drawn by seeded block randomisation
    (--seed, --participant; see: gazewoz protocol assign) unless --condition is given, and is
    stored in the session. The protocol starts when a wizard presses Start in the page (or at once
    with --autostart); the page pauses and resumes it, goes back a stage or restarts one, and Next
    participant then starts a new session (participant N+1, its condition by the same assignment).
    Binding another --host than 127.0.0.1 requires an access token (--token, else one is generated
    and printed); --observer-token adds read-only observers.
    Ctrl-C (or --seconds) stops cleanly, leaving a complete session file in --record-dir.
    """
    from viewer.access import Access

    from .live import LiveConfig, LiveLoop, participant_id

    _check_numbers(args)
    if args.model is not None:
        from pipelines.read.model import load

        load(args.model)  # a missing or unusable model: one line and exit 2, before anything starts
    robot_url, sensor_url, ros_robot, ros_sensor = _ros_urls(args)
    live_camera = sensor_url is not None or args.sensor == "realsense"
    scenario = _scenario(args.sensor, live_camera)
    protocol, cues = _protocol(args, scenario)
    condition_of = _assignment(args, protocol)
    try:
        condition, assignment = condition_of(args.participant)
    except ValueError as e:
        raise UserError(str(e)) from None
    try:
        access = Access(args.host, args.token, args.observer_token)
    except ValueError as e:
        raise UserError(str(e)) from None

    if args.looking == "truth" and live_camera:
        raise UserError(f"--looking truth: {args.sensor} has no ground truth (only a simulation or its recording has)")
    for url in dict.fromkeys(u for u in (robot_url, sensor_url) if u is not None):
        _reachable(url)  # before anything starts: one line, not a console without its robot

    source, robot = _source_and_robot(args, scenario, condition, robot_url, sensor_url, ros_robot, ros_sensor)
    perception = _truth(args, scenario, source, robot) if args.looking == "truth" else None
    cfg = LiveConfig(
        protocol,
        cues,
        condition,
        args.record_dir,
        participant=participant_id(args.participant),
        seed=args.seed,
        assignment=assignment,
        participant_no=args.participant,
        assign=condition_of,
        autostart=args.autostart,
        pipeline_hz=args.pipeline_hz,
        gate_entry_cues=args.gate_ja,
        cloud_stride=args.cloud_stride,
        model=args.model,
        extra_config={"looking": args.looking, "view_hz": args.view_hz, "host": args.host},
    )
    return _serve(args, LiveLoop(cfg, source, robot, perception), access)


def _check_numbers(args: argparse.Namespace) -> None:
    for name in ("sensor_hz", "pipeline_hz", "view_hz", "replay_speed"):
        if not getattr(args, name) > 0:
            raise UserError(f"--{name.replace('_', '-')} must be > 0")
    if args.seconds is not None and not args.seconds > 0:
        raise UserError("--seconds must be > 0")
    if args.cloud_stride < 1:
        raise UserError("--cloud-stride must be at least 1")
    if args.participant < 1:
        raise UserError("--participant must be at least 1")


def _ros_urls(args: argparse.Namespace) -> tuple[Any, Any, Any, Any]:
    """The rosbridge addresses of --robot and --sensor (None: not through rosbridge), and the
    --ros-config's robot and sensor tables."""
    from .rosbridge import load_ros_config, parse_url

    robot_url = sensor_url = None
    if args.robot != "sim":
        if not args.robot.startswith("rosbridge:"):
            raise UserError(f"--robot {args.robot!r}: one of sim, rosbridge://HOST:PORT")
        try:
            robot_url = parse_url(args.robot)
        except ValueError as e:
            raise UserError(f"--robot: {e}") from None
    sensor = args.sensor
    if sensor == "rosbridge":
        if robot_url is None:
            raise UserError("--sensor rosbridge: give rosbridge://HOST:PORT, or drive the robot through rosbridge too")
        sensor_url = robot_url
    elif sensor.startswith("rosbridge:"):
        try:
            sensor_url = parse_url(sensor)
        except ValueError as e:
            raise UserError(f"--sensor: {e}") from None
    try:
        ros_robot, ros_sensor = load_ros_config(args.ros_config)
    except ValueError as e:
        raise UserError(str(e)) from None
    return robot_url, sensor_url, ros_robot, ros_sensor


def _scenario(sensor: str, live_camera: bool) -> str | None:
    """The simulated scenario of --sensor sim[:SCENARIO] (None: a camera, or a FILE that exists)."""
    if not live_camera and (sensor == "sim" or sensor.startswith("sim:")):
        from pipelines.sim.scenarios import SCENARIOS

        scenario = sensor.partition(":")[2] or "box-choice"
        if scenario not in SCENARIOS:
            raise UserError(f"unknown scenario {scenario!r}; one of: {', '.join(SCENARIOS)}")
        return scenario
    if not live_camera and not Path(sensor).is_file():
        raise UserError(f"--sensor {sensor}: no such file (or one of sim[:SCENARIO], rosbridge, realsense)")
    return None


def _protocol(args: argparse.Namespace, scenario: str | None) -> tuple[Any, Any]:
    """The protocol (--protocol, else the scenario's) and its cue library (--cues, else the protocol's)."""
    from pipelines.study.cues import load_cues
    from pipelines.study.protocol import load_protocol, protocol_cues

    protocol_name = args.protocol or PROTOCOL_FOR_SCENARIO.get(scenario or "", "ch5-observation")
    try:
        cues = load_cues(args.cues) if args.cues else None
        protocol = load_protocol(protocol_name, cues)
        cues = cues or protocol_cues(protocol)
    except ValueError as e:
        raise UserError(str(e)) from None
    if args.condition is not None and args.condition not in protocol.conditions:
        raise UserError(
            f"--condition {args.condition!r}: protocol {protocol.name} has {', '.join(protocol.conditions)}"
        )
    return protocol, cues


def _assignment(args: argparse.Namespace, protocol: Any) -> Any:
    """Participant number -> (condition, how it was given): --condition, else seeded block randomisation."""
    from pipelines.study.assignment import assign

    def condition_of(n: int) -> tuple[str, str]:
        """Participant n's condition, and how it was given (also for each next participant)."""
        if args.condition is not None:
            return args.condition, "condition given with --condition"
        row = assign(protocol, n, args.seed)[n - 1]
        scheme = protocol.counterbalance.scheme
        return row.condition, f"assigned: seed={args.seed} participant={n} block={row.block} scheme={scheme}"

    return condition_of


def _source_and_robot(
    args: argparse.Namespace,
    scenario: str | None,
    condition: str,
    robot_url: Any,
    sensor_url: Any,
    ros_robot: Any,
    ros_sensor: Any,
) -> tuple[Any, Any]:
    """The sensor and the robot, connected (both closed again if either fails)."""
    from pipelines.session import SessionError

    from .robot import SimulatedRobot
    from .rosbridge import RosbridgeRobot, RosbridgeSource
    from .sources import ReplaySource, SimSource

    source: Any = None
    robot: Any = None
    try:
        if robot_url is not None:
            robot = _rosbridge(lambda: RosbridgeRobot(robot_url, ros_robot), "--robot")
        if scenario is not None:
            source = SimSource(scenario, seed=args.seed, condition=condition, rate_hz=args.sensor_hz, mute=args.mute)
            robot = robot or source.robot
        elif sensor_url is not None:
            source = _rosbridge(lambda: RosbridgeSource(sensor_url, ros_sensor, rate_hz=args.sensor_hz), "--sensor")
        elif args.sensor == "realsense":
            source = _realsense(args.sensor_hz)
        else:
            source = ReplaySource(Path(args.sensor), speed=args.replay_speed, loop=args.loop)
        robot = robot or SimulatedRobot(mute=args.mute)
    except (SessionError, UserError) as e:
        for part in (source, robot):
            if part is not None:
                part.close()
        raise UserError(str(e)) from None
    return source, robot


def _truth(args: argparse.Namespace, scenario: str | None, source: Any, robot: Any) -> Any:
    """--looking truth: the simulator's ground truth (a simulation, or a recording that holds it)."""
    from .perception import TruthPerception

    if scenario is None and "/gazewoz/sim/truth" not in source.session.topics:
        source.close()
        robot.close()
        raise UserError(f"--looking truth: {args.sensor} has no ground truth (/gazewoz/sim/truth)")
    return TruthPerception()


def _reachable(url: Any) -> None:
    from .rosbridge import RosbridgeError, check_reachable

    try:
        check_reachable(url)
    except RosbridgeError as e:
        raise UserError(str(e)) from None


def _realsense(rate_hz: float) -> Any:
    from .realsense import RealsenseError, RealsenseSource

    try:
        return RealsenseSource(rate_hz=rate_hz)
    except RealsenseError as e:
        raise UserError(str(e)) from None


def _rosbridge(make: Any, option: str) -> Any:
    """A rosbridge robot or sensor, once its websocket is up (else one line: roslibpy missing, or
    something that is not rosbridge listens there)."""
    from .rosbridge import RosbridgeError

    try:
        part = make()
    except RosbridgeError as e:
        raise UserError(f"{option}: {e}") from None
    if not part.wait_connected():
        part.close()
        timeout = part.cfg.connect_timeout_s
        raise UserError(f"{option} {part.url}: no rosbridge websocket answered at {part.url.ws} within {timeout:g} s")
    return part


def _serve(args: argparse.Namespace, loop: Any, access: Any) -> int:
    from pipelines.session import SessionError
    from viewer.scene import NO_GPU_DPR, console_url, start_server, stop_server

    from .console import Console

    try:
        server = start_server(args.host, args.port)
    except OSError as e:
        loop.source.close()
        loop.robot.close()
        raise UserError(f"cannot serve on {args.host}:{args.port}: {e.strerror or e}") from None
    console = Console(server, loop, access, view_hz=args.view_hz)
    # Ctrl-C and `kill` both stop cleanly. SIGINT is set explicitly: a process started in the
    # background by a non-interactive shell (a CI job, a script's `&`) inherits it *ignored*.
    previous = {sig: signal.signal(sig, _interrupt) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            loop.start()
        except SessionError as e:
            raise UserError(str(e)) from None
        console.start()
        port = server.get_port()
        if args.port and port != args.port:  # (port 0 asks for any free one)
            print(f"gazewoz: port {args.port} is taken; serving on {port}", file=sys.stderr)
        cfg = loop.cfg
        print(f"gazewoz console: {console_url(args.host, port, access.token)}")
        low = console_url(args.host, port, access.token, fixed_dpr=NO_GPU_DPR)
        print(f"  browser without a GPU: {low} (the 3D view at half resolution, faster)")
        if args.host in ("0.0.0.0", "::", ""):  # every interface: others use this machine's name
            print(f"  from other machines: {console_url(socket.gethostname(), port, access.token)}")
        if access.required:
            print(f"  access token: {access.token}")
        if access.observer_token:
            print(f"  observers (read only): {console_url(args.host, port, access.observer_token)}")
        print(f"  {cfg.protocol.name}, condition {cfg.condition} ({cfg.assignment})")
        print(f"  sensor {loop.source.label}, robot {loop.robot.name}, Looking from {loop.perception.status}")
        if loop.session_path:
            print(f"  recording: {loop.session_path}")
        elif cfg.record_dir is not None:
            print(f"  {cfg.participant}: the protocol and its recording ({cfg.record_dir}) wait for a wizard's Start")
        else:
            print("  not recording")
        print("  Ctrl-C stops" + (f" (or after {args.seconds:g} s)" if args.seconds else ""), flush=True)
        t_end = None if args.seconds is None else time.monotonic() + args.seconds
        while t_end is None or time.monotonic() < t_end:
            time.sleep(0.2 if t_end is None else max(0.0, min(0.2, t_end - time.monotonic())))
    except KeyboardInterrupt:
        print("gazewoz: stopping", file=sys.stderr)
    finally:
        for sig in previous:  # a second Ctrl-C must not cut the session file short
            signal.signal(sig, signal.SIG_IGN)
        try:
            console.stop()
            loop.stop()
        finally:
            stop_server(server)
            for sig, handler in previous.items():
                signal.signal(sig, handler)
    for path, st, cues in loop.sessions:
        if st is None:
            continue
        dropped = f", {st.dropped_total} dropped ({st.dropped})" if st.dropped_total else ", nothing dropped"
        print(f"session: {path} ({sum(st.written.values())} messages{dropped}; {cues} cues)")
    if not loop.sessions and loop.cfg.record_dir is not None:
        print("no session recorded: the protocol was never started")
    return 0


def _interrupt(_signum: int, _frame: FrameType | None) -> None:
    raise KeyboardInterrupt
