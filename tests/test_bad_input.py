"""Damaged, truncated, foreign and mislabelled inputs: one clear error, exit 2, nothing left behind."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pipelines.session import Session, SessionError
from pipelines.session.recover import recover_session

from .conftest import ROOT
from .synthetic import make_session


def read_everything(path: Path) -> int:
    """Touch every part of a session the way the tools do; returns the number of messages."""
    with Session.open(path) as s:
        _ = s.metadata, s.config, s.attachments
        n = sum(1 for _ in s.messages())
        for topic, info in s.streams.items():
            if info.decodable and info.count:
                stream = s.stream(topic)
                stream.sample(int(stream.t_ns[len(stream) // 2]))
                stream[-1]
        return n


@pytest.fixture(scope="module")
def valid(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    p = make_session(tmp_path_factory.mktemp("v") / "v.mcap", n_frames=8, jpeg_quality=80)
    assert read_everything(p) > 0
    return p.read_bytes()


def mutations(data: bytes, n_each: int, seed: int = 7) -> list[tuple[str, bytes]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_each):
        out.append(("truncate", data[: int(rng.integers(0, len(data)))]))
        b = bytearray(data)
        for pos in rng.integers(0, len(b), size=int(rng.integers(1, 9))):
            b[pos] ^= 1 << int(rng.integers(0, 8))
        out.append(("flip", bytes(b)))
        b = bytearray(data)
        start = int(rng.integers(0, len(b)))
        length = int(rng.integers(1, 4096))
        b[start : start + length] = bytes(len(b[start : start + length]))
        out.append(("zero", bytes(b)))
    return out


def test_fuzzed_sessions_read_or_fail_cleanly(valid: bytes, tmp_path: Path) -> None:
    outcomes = {"read": 0, "error": 0}
    cases = mutations(valid, n_each=200)
    assert len(cases) >= 500
    p = tmp_path / "m.mcap"
    for kind, data in cases:
        p.write_bytes(data)
        try:
            read_everything(p)
            outcomes["read"] += 1
        except SessionError as e:
            assert str(p) in str(e) and "\n" not in str(e), f"{kind}: unclear error {e!r}"
            outcomes["error"] += 1
        # any other exception fails the test with the mutation kind in the traceback
    assert outcomes["error"] > 100 and outcomes["read"] > 10, outcomes


def test_recovery_of_fuzzed_sessions_is_clean(tmp_path: Path) -> None:
    many_chunks = make_session(tmp_path / "v.mcap", n_frames=30, chunk_duration_s=0.1).read_bytes()
    recovered = 0
    for i, (_kind, data) in enumerate(mutations(many_chunks, n_each=40, seed=3)):
        src, out = tmp_path / f"m{i}.mcap", tmp_path / f"r{i}.mcap"
        src.write_bytes(data)
        try:
            recover_session(src, out)
        except SessionError:
            assert not out.exists()
            continue
        read_everything(out)  # whatever recovery writes must be a valid session
        recovered += 1
    assert recovered > 80  # damage to one chunk of many leaves the rest
    assert not list(tmp_path.glob(".*partial"))


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "gazewoz", *args], cwd=ROOT, capture_output=True, text=True)


def assert_one_line_error(r: subprocess.CompletedProcess[str], *needles: str) -> None:
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    for n in needles:
        assert n in lines[0], lines[0]


def test_cli_bad_session_files(valid: bytes, tmp_path: Path) -> None:
    cases = {
        "empty.mcap": (b"", "empty file"),
        "text.mcap": (b"hello, not a session\n" * 20, "not an MCAP file"),
        "cut.mcap": (valid[: len(valid) // 2], "incomplete MCAP"),
        "tail.mcap": (valid[:-40], "incomplete MCAP"),
    }
    for name, (data, msg) in cases.items():
        (tmp_path / name).write_bytes(data)
        assert_one_line_error(run_cli("session", "info", str(tmp_path / name)), name, msg)
    assert_one_line_error(run_cli("session", "info", str(tmp_path / "nope.mcap")), "no such file")
    assert_one_line_error(run_cli("session", "info", str(tmp_path)), "is a directory")
    assert_one_line_error(run_cli("session", "recover", str(tmp_path / "text.mcap")), "not an MCAP file")
    assert_one_line_error(run_cli("session", "import", str(tmp_path / "text.mcap"), "--out", str(tmp_path / "o.mcap")))
    assert not (tmp_path / "o.mcap").exists()
    assert_one_line_error(run_cli("session", "info"), "required")  # usage errors are one line too


def _session_with(tmp_path: Path, name: str, channel_args: dict, payload: bytes) -> Path:
    """A finished MCAP with one hand-made channel (a foreign or mislabelled stream)."""
    from mcap.writer import Writer

    from pipelines.session import codec

    p = tmp_path / name
    with open(p, "wb") as f:
        w = Writer(f)
        w.start("ros2", "test")
        sid = 0
        if "schema" in channel_args:
            s = codec.ros_schema(channel_args["schema"])
            sid = w.register_schema(s.name, s.encoding, s.data)
        cid = w.register_channel(channel_args["topic"], channel_args["encoding"], sid, channel_args.get("meta", {}))
        w.add_message(cid, 10, payload, 10)
        w.finish()
    return p


def test_wrong_schema_and_encoding(tmp_path: Path) -> None:
    from pipelines.session import codec
    from pipelines.session.codec import T

    # a gazewoz JSON channel whose payload breaks its schema
    bad_json = _session_with(
        tmp_path,
        "json.mcap",
        {"topic": "/gazewoz/protocol", "encoding": "json", "meta": {"schema_name": "gazewoz.ProtocolEvent"}},
        b'{"t_ns": "soon", "kind": "stage", "value": "x"}',
    )
    # a depth topic carrying a colour encoding
    img = T[codec.IMAGE](
        header=codec._header(10, "f"),
        height=1,
        width=1,
        encoding="bgr8",
        is_bigendian=0,
        step=3,
        data=np.zeros(3, np.uint8),
    )
    info = codec.encode_camera_info(
        __import__("pipelines.messages").messages.CameraIntrinsics(1, 1, 1.0, 1.0, 0, 0), 10, "f"
    )
    p = tmp_path / "enc.mcap"
    from mcap.writer import Writer

    with open(p, "wb") as f:
        w = Writer(f)
        w.start("ros2", "test")
        for topic, msgtype, data in (
            ("/camera/depth/camera_info", codec.CAMERA_INFO, info),
            ("/camera/depth/image_raw", codec.IMAGE, codec._cdr(img, codec.IMAGE)),
        ):
            s = codec.ros_schema(msgtype)
            cid = w.register_channel(topic, "cdr", w.register_schema(s.name, s.encoding, s.data))
            w.add_message(cid, 10, data, 10)
        w.finish()
    # a protobuf channel on a gazewoz topic
    foreign = _session_with(tmp_path, "pb.mcap", {"topic": "/gazewoz/head_yaw", "encoding": "protobuf"}, b"\x08\x01")

    assert_one_line_error(run_cli("session", "info", "--verify", str(bad_json)), "bad gazewoz.ProtocolEvent")
    assert_one_line_error(run_cli("session", "info", "--verify", str(p)), "'bgr8' is not 16UC1")
    r = run_cli("session", "info", str(foreign))  # listed, not read
    assert r.returncode == 0 and "(not read)" in r.stdout
    with Session.open(foreign) as s, pytest.raises(SessionError, match="not a type gazewoz reads"):
        s.stream("/gazewoz/head_yaw")[0]
