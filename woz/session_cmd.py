"""``gazewoz session ...``: inspect, import and recover session files."""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from pipelines.cli import add_command, add_group


def register(sub: argparse._SubParsersAction) -> None:
    s = add_group(
        sub,
        "session",
        "inspect, import and recover session files (.mcap)",
        "Session files: one ROS 2 MCAP file per recorded, simulated or imported session.",
    )

    p = add_command(s, "info", info)
    p.add_argument("file", metavar="FILE", type=Path, help="session file (.mcap)")
    p.add_argument("--json", action="store_true", help="print machine-readable JSON instead of a table")
    p.add_argument("--verify", action="store_true", help="also decode every message (reads the whole file)")

    p = add_command(s, "import", import_)
    p.add_argument("input", metavar="INPUT", type=Path, help="ROS 1 .bag file or rosbag2 directory")
    p.add_argument("--out", required=True, type=Path, help="session file to create (.mcap)")
    p.add_argument("--depth-topic", help="depth image topic (default: detected by type and encoding)")
    p.add_argument("--depth-info-topic", help="CameraInfo of the depth camera (default: same frame_id)")
    p.add_argument("--color-topic", help="colour image topic (default: detected; none if absent)")
    p.add_argument("--color-info-topic", help="CameraInfo of the colour camera (default: same frame_id)")
    p.add_argument("--camera", default="camera", help="camera name in the session's topics (default: camera)")
    p.add_argument("--participant", default="", help="participant id to record in the metadata")
    p.add_argument("--protocol", default="", help="protocol name to record in the metadata")
    p.add_argument("--condition", default="", help="condition to record in the metadata")
    p.add_argument("--compression", choices=("lz4", "zstd", "none"), default="lz4", help="chunk compression")
    p.add_argument(
        "--jpeg-quality",
        type=int,
        default=0,
        help="store raw colour as JPEG of this quality (default 0: keep it lossless)",
    )

    p = add_command(s, "recover", recover)
    p.add_argument("file", metavar="FILE", type=Path, help="unfinished or damaged session file")
    p.add_argument("--out", type=Path, help="where to write the recovered session (default: FILE.recovered.mcap)")


def _time(t_ns: int) -> str:
    return datetime.fromtimestamp(t_ns / 1e9, UTC).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3] + " UTC"


def info(args: argparse.Namespace) -> int:
    """Show what a session file holds: topics, types, counts, rates, duration and metadata.

    Reads only the summary and the message indexes, so it is quick on long sessions; with
    --verify it also decodes every message and fails (exit 2) on the first bad one.
    """
    from pipelines.session import Session

    with Session.open(args.file) as s:
        streams = s.streams
        if args.verify:
            n = sum(1 for _ in s.messages())
        doc: dict[str, Any] = {
            "file": str(args.file),
            "size_bytes": args.file.stat().st_size,
            "library": s.library,
            "session_id": s.session_id,
            "start_ns": s.start_ns,
            "end_ns": s.end_ns,
            "duration_s": round(s.duration_s, 3),
            "metadata": s.metadata_records,
            "attachments": s.attachments,
            "topics": [
                {
                    "topic": i.topic,
                    "type": i.schema_name,
                    "encoding": i.message_encoding,
                    "count": i.count,
                    "rate_hz": round(i.rate_hz, 2),
                    "first_ns": i.first_ns,
                    "last_ns": i.last_ns,
                    "decoded_by_gazewoz": i.decodable,
                }
                for i in streams.values()
            ],
        }
        if args.verify:
            doc["verified_messages"] = n
    if args.json:
        print(json.dumps(doc, indent=2))
        return 0
    print(f"file        {doc['file']}  ({doc['size_bytes'] / 1e6:.1f} MB, written by {doc['library']})")
    print(f"session id  {doc['session_id']}")
    print(f"duration    {doc['duration_s']:.3f} s   {_time(s.start_ns)} -> {_time(s.end_ns)}")
    print(f"messages    {sum(t['count'] for t in doc['topics'])}")
    for name, rec in doc["metadata"].items():
        items = "  ".join(f"{k}={v}" for k, v in rec.items() if v != "")
        print(f"{'metadata' if name == next(iter(doc['metadata'])) else '':11} [{name}] {items}")
    if doc["attachments"]:
        print(f"attachments {', '.join(doc['attachments'])}")
    print()
    _table(
        ["topic", "type", "count", "rate Hz", "first", "duration s"],
        [
            [
                t["topic"],
                t["type"] + ("" if t["decoded_by_gazewoz"] else " (not read)"),
                str(t["count"]),
                f"{t['rate_hz']:.2f}",
                f"+{(t['first_ns'] - s.start_ns) / 1e9:.3f} s",
                f"{(t['last_ns'] - t['first_ns']) / 1e9:.3f}",
            ]
            for t in doc["topics"]
        ],
    )
    if args.verify:
        print(f"\nverified: all {doc['verified_messages']} messages decode")
    return 0


def _table(header: list[str], rows: Iterable[list[str]]) -> None:
    rows = [header, *rows]
    widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
    right = {2, 3, 5}
    for r in rows:
        cells = (c.rjust(w) if i in right else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True)))
        print("  ".join(cells).rstrip())


def import_(args: argparse.Namespace) -> int:
    """Convert a real recording (ROS 1 .bag or rosbag2 directory) into a session file.

    Depth (sensor_msgs/Image 16UC1 in mm, or 32FC1 in m with NaN = no return) and its
    CameraInfo are required; colour (Image or CompressedImage) and /tf_static are taken when
    present. Topics are detected by type, encoding and frame_id; the flags override them.
    Nothing is written unless the whole import succeeds.
    """
    from tqdm import tqdm

    from pipelines.session import SessionMetadata
    from pipelines.session.ros_import import ImportTopics, import_recording

    topics = ImportTopics(args.depth_topic, args.depth_info_topic, args.color_topic, args.color_info_topic)
    meta = SessionMetadata(
        participant_id=args.participant,
        protocol=args.protocol,
        condition=args.condition,
        source=f"import:{args.input.name}",
    )

    def bar(it: Iterable[Any], total: int) -> Iterable[Any]:
        return tqdm(it, total=total, unit="msg", desc="importing", leave=False, disable=None)

    rep = import_recording(
        args.input,
        args.out,
        topics=topics,
        camera=args.camera,
        metadata=meta,
        compression=args.compression,
        jpeg_quality=args.jpeg_quality,
        progress=bar,
    )
    print(
        f"imported {rep.depth_frames} depth and {rep.color_frames} colour frames"
        f"{f' and {rep.transforms} static transforms' if rep.transforms else ''} from {args.input} -> {rep.out}"
    )
    print(f"  depth {rep.topics.depth} (intrinsics {rep.topics.depth_info})")
    if rep.topics.color:
        print(f"  color {rep.topics.color} (intrinsics {rep.topics.color_info})")
    return 0


def recover(args: argparse.Namespace) -> int:
    """Salvage an unfinished (crashed, killed) or damaged session into a new, indexed file.

    The original is never changed. Every complete chunk is kept; a recorder killed mid-run
    loses only the chunk it had open (at most 1 s). Chunks that fail their checksum are
    skipped and counted.
    """
    from pipelines.session.recover import recover_session

    out = args.out or args.file.with_name(args.file.stem + ".recovered.mcap")
    rep = recover_session(args.file, out)
    span = f"{rep.duration_s:.3f} s" if rep.messages else "no messages"
    print(f"recovered {rep.messages} messages ({span}) from {args.file} -> {out}")
    if rep.lost_bytes or rep.skipped_chunks:
        print(
            f"  lost {rep.lost_bytes} bytes at the end (the unfinished chunk)"
            f"{f', skipped {rep.skipped_chunks} damaged chunks' if rep.skipped_chunks else ''}"
        )
    return 0
