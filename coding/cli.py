"""``gazewoz code``: frame-by-frame coding of recorded sessions, interchange and agreement."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from pathlib import Path
from types import FrameType
from typing import Any

from pipelines.cli import UserError, add_command, add_group
from pipelines.errors import SessionError

DEFAULT_PORT = 8081
COMMANDS = ("open", "import-csv", "import-eaf", "import-boris", "export", "agreement", "disagreements", "adjudicate")


def register(sub: argparse._SubParsersAction) -> None:
    """The coding workstation's commands: ``gazewoz code ...`` and ``gazewoz analyze``."""
    from coding import analyze_cmd

    _register_code(sub)
    analyze_cmd.register(sub)


def _register_code(sub: argparse._SubParsersAction) -> None:
    group = add_group(
        sub,
        "code",
        "Code recorded sessions frame by frame (browser + Rerun), exchange codes, and measure agreement.",
        "gazewoz code SESSION --coder NAME opens the coding workstation (the same as `gazewoz code open`).\n"
        "Codes go to one sidecar per coder next to the session (SESSION.codes.CODER.json); the session\n"
        "file is never written. See docs/coding.md.",
    )
    p = add_command(group, "open", open_)
    p.add_argument("session", type=Path, metavar="SESSION", help="recorded session (.mcap)")
    p.add_argument("--coder", default=None, help="your name (letters, digits, _ -): your codes go to your own sidecar")
    p.add_argument(
        "--adjudicate",
        action="store_true",
        help="instead of coding, walk the coders' disagreement episodes and decide them into "
        "SESSION.codes.consensus.json (with --by NAME; needs two coders' sidecars)",
    )
    p.add_argument("--by", default=None, metavar="NAME", help="with --adjudicate: who decides (the adjudicator)")
    p.add_argument("--scheme", default="thesis", metavar="NAME|FILE", help="coding scheme (default: the thesis')")
    p.add_argument("--prefill", action="store_true", help="propose codes from the head-yaw pipeline to confirm")
    p.add_argument(
        "--review", choices=("confidence", "transitions"), default="confidence", help="review order with --prefill"
    )
    p.add_argument("--model", type=Path, default=None, help="head-yaw model for --prefill (default: the shipped one)")
    p.add_argument(
        "--blind",
        action="store_true",
        help="hide the condition, stage names, cues, robot's gaze, choices and others' codes (not with --prefill)",
    )
    p.add_argument("--camera", default=None, help="camera whose frames are coded (default: the first)")
    p.add_argument(
        "--scene",
        action="store_true",
        help="also draw the frame in 3D behind the panel (depth, robot, with --prefill the head-yaw wedges); "
        "heavy for a browser without a GPU",
    )
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1; others need a token)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"port (default {DEFAULT_PORT})")
    p.add_argument("--token", default=None, help="access token (default: generated and printed when one is needed)")
    p.add_argument(
        "--rerun",
        choices=("native", "headless", "web", "none"),
        default=None,
        help="the Rerun viewer, following the frame being coded: native (default with a display), headless, "
        "web (a page on --rerun-port+1: on 127.0.0.1, or off loopback on --host behind the token), none",
    )
    p.add_argument("--rerun-port", type=int, default=9876, help="Rerun gRPC port, on 127.0.0.1 (default 9876)")
    p.add_argument("--rrd", type=Path, default=None, help="also write everything sent to Rerun to this .rrd file")
    p.add_argument("--seconds", type=float, default=None, help="stop by itself after this long (default: Ctrl-C)")
    for name, func in (("import-csv", import_csv), ("import-eaf", import_eaf), ("import-boris", import_boris)):
        p = add_command(group, name, func)
        p.add_argument("session", type=Path, metavar="SESSION")
        p.add_argument("file", type=Path, metavar="FILE")
        p.add_argument("--scheme", default="thesis", metavar="NAME|FILE", help="coding scheme (default: the thesis')")
        p.add_argument("--replace", action="store_true", help="replace coders' sidecars that exist already")
    p = add_command(group, "export", export)
    p.add_argument("session", type=Path, metavar="SESSION")
    p.add_argument(
        "--format",
        choices=("csv", "eaf", "boris"),
        required=True,
        help="boris: a BORIS project (--out NAME.boris), or its events table for --out NAME.csv",
    )
    p.add_argument("--out", type=Path, required=True, help="file to write")
    p.add_argument(
        "--video",
        action="store_true",
        help="also write the session's colour frames as NAME.colour.mp4 beside --out and link it (eaf, boris)",
    )
    p.add_argument("--coder", action="append", default=None, help="only this coder (repeat for several)")
    p.add_argument("--consensus", action="store_true", help="add the coders' majority vote as coder 'consensus'")
    from coding import agreement_cmd

    agreement_cmd.register(group)


def open_(args: argparse.Namespace) -> int:
    """Open the coding workstation on a session: a browser page to code in and a Rerun replay.

    The page (http://127.0.0.1:8081) shows the frame, what the recording says about it, and
    one button and hotkey per code; the Rerun viewer replays the same session (colour, depth in
    3D, θ, the robot's head, stages and cues on the timeline) with your codes as tracks, its time
    cursor on the frame you code. Every label is saved at once to SESSION.codes.CODER.json.
    Ctrl-C (or --seconds) stops.
    """
    from pipelines.annotation.codes import load_scheme
    from viewer.access import Access
    from viewer.scene import stop_server

    from .workstation import BLIND_PREFILL, Workstation

    if args.blind and args.prefill:
        raise UserError(BLIND_PREFILL)
    _check_mode(args)
    if not args.session.is_file():
        raise UserError(f"{args.session}: no such file")
    try:
        scheme = load_scheme(args.scheme)
        access = Access(args.host, args.token)
        if args.adjudicate:
            from .adjudicating import AdjudicatingWorkstation

            ws = AdjudicatingWorkstation(args.session, args.by, camera=args.camera)  # the coders' scheme
        else:
            ws = Workstation(args.session, args.coder, scheme, blind=args.blind, camera=args.camera)
    except ValueError as e:
        raise UserError(str(e)) from None
    replay = None
    server = None
    previous = {sig: signal.signal(sig, _interrupt) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        if args.prefill:
            _prefill(ws, scheme, args)
        replay = _start_replay(ws, access, args)
        server, app = _serve(ws, access, replay, args)
        _wait(args.seconds)
        app.stop()
    except KeyboardInterrupt:
        print("gazewoz: stopping", file=sys.stderr)
    except SessionError as e:
        raise UserError(str(e)) from None
    finally:
        for sig in previous:
            signal.signal(sig, signal.SIG_IGN)
        try:
            if replay is not None:
                replay.close()
            if server is not None:
                stop_server(server)
            ws.close()
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
    coded = {g: int((t.code >= 0).sum()) for g, t in ws.tracks.items()}
    if args.adjudicate:
        print(ws.summary_line())
    else:
        print(f"codes: {ws.sidecar} ({', '.join(f'{g} {n}' for g, n in coded.items())} frames coded)")
    return 0


def _check_mode(args: argparse.Namespace) -> None:
    """Coding (--coder NAME) or adjudicating (--adjudicate --by NAME), with the flags each takes."""
    from pipelines.session.sidecar import check_coder

    if not args.adjudicate:
        if args.by is not None:
            raise UserError("--by NAME is for --adjudicate (who decides the coders' disagreements)")
        if args.coder is None:
            raise UserError("--coder NAME is needed: your codes go to your own sidecar (or --adjudicate --by NAME)")
        return
    if args.by is None:
        raise UserError("--adjudicate needs --by NAME: who decides (it is recorded with every decision)")
    why = {
        "--coder": (args.coder, "the adjudicator is --by NAME and writes the consensus, not a coder's sidecar"),
        "--blind": (args.blind, "adjudicating shows every coder's codes"),
        "--prefill": (args.prefill, "the episodes are the coders' codes, not the estimator's proposals"),
    }
    for flag, (given, reason) in why.items():
        if given:
            raise UserError(f"--adjudicate with {flag}: {reason}")
    try:
        check_coder(args.by)
    except ValueError as e:
        raise UserError(f"--by: {e}") from None


def _prefill(ws: Any, scheme: Any, args: argparse.Namespace) -> None:
    """The Read pipeline's proposals, to confirm or correct, in the order ``--review`` asks."""
    from .adapting import Adapter
    from .prefill import compute_prefill

    kept: list[Any] = []
    try:
        keep = lambda rows, fusion: kept.append((rows, fusion))  # noqa: E731
        ws.prefill, ws.people = compute_prefill(ws.session, ws.timeline, scheme, args.model, keep)
    except ValueError as e:
        raise UserError(str(e)) from None
    rows, fusion = kept[0]
    ws.adapter = Adapter(rows, args.model, base=fusion)  # the page's "Adapt to my codes" refits on these rows
    ws.review_how = args.review


def _start_replay(ws: Any, access: Any, args: argparse.Namespace) -> Any:
    """The Rerun replay (``--rerun`` native, web or headless; ``--rrd``), or None without one."""
    mode = args.rerun or ("native" if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") else "none")
    if mode == "none" and args.rrd is None:
        return None
    from viewer.rerun_log import CodingReplay

    try:
        # the web page shares the coding page's token: with one, it is served on --host behind it
        token = access.token if access.required else None
        replay = CodingReplay(ws, mode, args.rrd, port=args.rerun_port, host=args.host, token=token)
    except Exception as e:  # no viewer binary, no graphics: say so, and code without Rerun
        raise UserError(f"cannot start the Rerun viewer ({mode}): {str(e).splitlines()[0]}") from None
    replay.start()
    return replay


def _serve(ws: Any, access: Any, replay: Any, args: argparse.Namespace) -> tuple[Any, Any]:
    """The coding page on ``--host``/``--port``, and where everything is, printed for the coder."""
    from viewer.scene import console_url, start_server, stop_server

    from .app import CodingApp

    try:
        server = start_server(args.host, args.port, label="gazewoz coding")
    except OSError as e:
        raise UserError(f"cannot serve on {args.host}:{args.port}: {e.strerror or e}") from None
    try:
        app = CodingApp(server, ws, access, replay.url if replay else "", scene=args.scene)
        app.start()
    except BaseException:
        stop_server(server)  # the caller has no server to stop yet
        raise
    port = server.get_port()
    print(f"gazewoz coding: {console_url(args.host, port, access.token)}")
    if access.required:
        print(f"  access token: {access.token}")
    tl = ws.timeline
    who = f"coder {ws.coder}"
    if args.adjudicate:
        who = f"adjudicator {ws.decided_by}, {len(ws.episodes)} disagreement episodes"
    print(f"  {args.session.name}: {tl.n_frames} frames of {tl.ref.frame_topic}, {who}")
    print(f"  codes: {ws.sidecar}")
    print(f"  Rerun: {replay.url if replay and replay.url else 'not started (--rerun native|web)'}")
    if args.rrd:
        print(f"  Rerun recording: {args.rrd}")
    print("  Ctrl-C stops" + (f" (or after {args.seconds:g} s)" if args.seconds else ""), flush=True)
    return server, app


def _wait(seconds: float | None) -> None:
    """Until Ctrl-C (a KeyboardInterrupt), or ``seconds`` when given."""
    t_end = None if seconds is None else time.monotonic() + seconds
    while t_end is None or time.monotonic() < t_end:
        time.sleep(0.2 if t_end is None else max(0.0, min(0.2, t_end - time.monotonic())))


def _interrupt(_signum: int, _frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def route(argv: list[str]) -> list[str]:
    """``gazewoz code SESSION ...`` is ``gazewoz code open SESSION ...``."""
    if len(argv) >= 2 and argv[0] == "code" and argv[1] not in COMMANDS and not argv[1].startswith("-"):
        return ["code", "open", *argv[1:]]
    return argv


def _timeline(path: Path) -> Any:
    from pipelines.session import Session
    from pipelines.session.timeline import open_timeline

    if not path.is_file():
        raise UserError(f"{path}: no such file")
    with Session.open(path) as s:
        return open_timeline(s)


def _import(args: argparse.Namespace, read: Any) -> int:
    from pipelines.annotation.codes import load_scheme
    from pipelines.session.sidecar import save_codes, sidecar_path

    tl = _timeline(args.session)
    if not args.file.is_file():
        raise UserError(f"{args.file}: no such file")
    try:
        scheme = load_scheme(args.scheme)
    except ValueError as e:
        raise UserError(str(e)) from None
    from pipelines.session.sidecar import RESERVED

    coders = read(args.file, scheme, tl.t_ns, tl.ref.session_id)
    for name in RESERVED:
        if coders.pop(name, None) is not None:
            print(f"{name}: skipped (a majority vote is recomputed from the coders, not imported)")
    if not coders:
        raise UserError(f"{args.file}: no codes in it")
    paths = {c: sidecar_path(args.session, c) for c in coders}
    taken = [str(p) for p in paths.values() if p.exists()]
    if taken and not args.replace:  # nothing is lost: refuse before writing any of them
        raise UserError(f"{taken[0]} exists; --replace replaces it (or rename the coder in the file)")
    for c, codes in coders.items():
        save_codes(paths[c], codes, tl.ref)
        print(f"{c}: {sum(int(t.coded.sum()) for t in codes.tracks.values())} frame codes -> {paths[c]}")
    return 0


def import_csv(args: argparse.Namespace) -> int:
    """Import codes from a tidy CSV (t_ns,frame,coder,group,code,source) into coders' sidecars.

    One row per frame per coder per code group; each row's t_ns must be its frame's time in this
    session (a table made for another session is refused, not misaligned). Every coder in the
    file gets their own sidecar next to the session; existing ones are kept unless --replace.
    """
    from pipelines.session.interchange import read_csv

    return _import(args, read_csv)


def import_eaf(args: argparse.Namespace) -> int:
    """Import codes from an ELAN .eaf file (tiers CODER/GROUP, as `code export --format eaf` writes).

    Annotation times are milliseconds from the session's first frame; each frame takes the
    annotation its time falls in. Files from another session are refused.
    """
    from pipelines.session.interchange import read_eaf

    return _import(args, read_eaf)


def import_boris(args: argparse.Namespace) -> int:
    """Import codes from a BORIS project (.boris, as `code export --format boris` writes).

    Each observation is one coder's codes (its independent variable `coder`, else the part of
    its id after the last /); each pair of state events marks the frames whose time falls in
    it. Projects made for another session are refused.
    """
    from pipelines.session.boris import read_boris_project

    return _import(args, read_boris_project)


def _coders(session: Path, only: list[str] | None) -> list[Any]:
    from pipelines.session.sidecar import find_sidecars, load_codes

    tl = _timeline(session)
    found = find_sidecars(session)
    if only:
        missing = [c for c in only if c not in found]
        if missing:
            raise UserError(f"{session}: no codes of coder {missing[0]!r} (coded by: {', '.join(found) or 'nobody'})")
        found = {c: found[c] for c in only}
    if not found:
        raise UserError(f"{session}: nobody has coded it yet (no {session.stem}.codes.*.json)")
    return [tl, [load_codes(p, tl.ref) for p in found.values()]]


def _estimator(path: Path, tl: Any, coders: list[Any], model: Path | None) -> Any:
    """The head-yaw estimator's codes of ``path`` in the coders' scheme, as coder ``estimator``."""
    from pipelines.read.prefill import ESTIMATOR, estimator_coder
    from pipelines.session import Session
    from pipelines.sim.layout import session_layout

    if any(c.coder == ESTIMATOR for c in coders):
        raise UserError(f"{path}: a coder is named {ESTIMATOR!r}, the name the estimator's codes go by")
    with Session.open(path) as s:
        try:
            return estimator_coder(s, tl, coders[0].scheme, session_layout(s)[0], model)
        except ValueError as e:
            raise UserError(f"{path}: {e}") from None


def export(args: argparse.Namespace) -> int:
    """Export coders' codes: tidy CSV, ELAN .eaf (one tier per code group per coder), or BORIS.

    CSV columns: t_ns,frame,coder,group,code,source, one row per coded frame per coder per
    group. BORIS: a project (.boris: the scheme as ethogram, one observation per coder, each run
    of a code a pair of state events), or for --out NAME.csv its tabular events export.
    --video writes the session's colour frames as NAME.colour.mp4 beside --out (video time 0 =
    the export's time 0) and links it, so ELAN and BORIS play it. --consensus adds the majority
    vote of the coders as coder "consensus".
    """
    from pipelines.annotation.agreement import consensus_codes
    from pipelines.session.boris import BorisMedia, write_boris_project
    from pipelines.session.interchange import write_boris, write_csv, write_eaf

    tl, coders = _coders(args.session, args.coder)
    if args.consensus:
        if len(coders) < 2:
            raise UserError("--consensus needs the codes of at least two coders")
        coders.append(consensus_codes(coders))
    if args.video and args.format == "csv":
        raise UserError("--video is for --format eaf or boris (a CSV table links no media)")
    video = _export_video(args.session, tl, args.out) if args.video else None
    sid = tl.ref.session_id
    if args.format == "csv":
        write_csv(args.out, coders, tl.t_ns, session_id=sid)
    elif args.format == "eaf":
        if video is None:
            write_eaf(args.out, coders, tl.t_ns, session_id=sid)
        else:  # ELAN looks for the relative URL first, so the pair can move together
            url, rel = video.path.resolve().as_uri(), f"./{video.path.name}"
            write_eaf(args.out, coders, tl.t_ns, media=url, relative_media=rel, session_id=sid)
    elif args.out.suffix.lower() == ".csv":
        write_boris(
            args.out,
            coders,
            tl.t_ns,
            observation_id=args.session.stem,
            media_file=args.session.name if video is None else video.path.name,
            description=f"gazewoz session {sid}",
        )
    else:
        media = None if video is None else BorisMedia(video.path.name, video.duration_s, video.fps)
        write_boris_project(args.out, coders, tl.t_ns, observation_id=args.session.stem, session_id=sid, media=media)
    print(f"{len(coders)} coders ({', '.join(c.coder for c in coders)}) -> {args.out}")
    return 0


def _export_video(session: Path, tl: Any, out: Path) -> Any:
    """The session's colour frames as an MP4 beside ``out``, on the timeline's clock."""
    from pipelines.session import Session
    from pipelines.session.video import colour_topic, video_path_for, write_colour_video

    path = video_path_for(out)
    with Session.open(session) as s:
        colour_topic(s, tl.ref.frame_topic)  # no colour: one line before anything is written
        start = time.perf_counter()
        info = write_colour_video(s, tl.ref.frame_topic, tl.t_ns, path)
    took = time.perf_counter() - start
    print(
        f"video: {info.n_frames} frames at {info.fps:g} fps ({info.duration_s:.1f} s; {info.repeated} repeat the"
        f" frame before, {info.skipped} recorded frames not shown) -> {path} in {took:.1f} s"
    )
    return info
