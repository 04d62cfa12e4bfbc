"""``gazewoz demo`` and ``gazewoz woz`` as commands: they serve, record and stop cleanly (on
--seconds, Ctrl-C or kill), print the URL and the token, and refuse what this build lacks in one line."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from pipelines.messages import CueCommand, DepthFrame, ProtocolEvent, RobotState
from pipelines.session import Session
from viewer.access import Access

from .conftest import ROOT
from .woz_helpers import banner, free_protocol, stop


def _gazewoz(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "gazewoz", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout
    )


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--robot", "rosbridge://robot.local:port"], "the port is not a number"),
        (["--robot", "nao"], "one of sim, rosbridge://HOST:PORT"),
        (["--sensor", "rosbridge"], "--sensor rosbridge: give rosbridge://HOST:PORT"),
        (["--sensor", "nowhere.mcap"], "no such file"),
        (["--sensor", "sim:no-such-scenario"], "unknown scenario"),
        (["--protocol", "no-such-protocol"], "protocol"),
        (["--condition", "Bogus"], "has JA, Control"),
        (["--token", ""], "token is empty"),
        (["--token", "abc"], "the access token is too short (3 characters): give at least 16"),
        (["--observer-token", "observer"], "the observer token is too short (8 characters)"),
        (["--seconds", "-1"], "--seconds must be > 0"),
    ],
)
def test_what_this_build_lacks_is_refused_in_one_line(args: list[str], message: str, tmp_path: Path) -> None:
    r = _gazewoz("woz", "--record-dir", str(tmp_path), "--port", "0", *args)
    assert r.returncode == 2, r.stderr
    assert message in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not any(tmp_path.iterdir())  # nothing recorded


def test_demo_serves_records_and_stops_by_itself(tmp_path: Path) -> None:
    r = _gazewoz("demo", "--port", "0", "--seconds", "6", "--looking", "truth", "--record-dir", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "gazewoz console: http://127.0.0.1:" in r.stdout and "ch6-box-choice, condition" in r.stdout
    (path,) = tmp_path.glob("*.mcap")
    assert f"session: {path}" in r.stdout
    with Session.open(path) as s:
        assert s.metadata.protocol == "ch6-box-choice" and s.metadata.source == "sim:box-choice"
        assert s.metadata.condition in ("JA", "Control") and "seed=0 participant=1" in s.metadata.extra["assignment"]
        assert s.config is not None and s.config["woz"]["looking"] == "truth"
        msgs = list(s.messages())
    assert sum(isinstance(m, DepthFrame) for m in msgs) > 10  # ~15 Hz for ~5 s, fewer on a busy machine
    assert any(isinstance(m, RobotState) for m in msgs)
    cond = [m for m in msgs if isinstance(m, ProtocolEvent) and m.kind == "condition"]
    assert cond[0].value == s.metadata.condition and "protocol=ch6-box-choice" in cond[0].detail
    assert [m.cue for m in msgs if isinstance(m, CueCommand)][:1] == ["neutral"]  # the first stage's entry cue


def _ignore_sigint() -> None:  # as a non-interactive shell starts a background job (CI): SIGINT ignored
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@pytest.mark.parametrize(
    ("sig", "inherited"),
    [(signal.SIGINT, None), (signal.SIGINT, _ignore_sigint), (signal.SIGTERM, None)],
    ids=["ctrl-c", "ctrl-c-in-a-background-job", "kill"],
)
def test_ctrl_c_or_kill_leaves_a_complete_session(sig: int, inherited: Any, tmp_path: Path) -> None:
    protocol = free_protocol(tmp_path)
    rec = tmp_path / "rec"
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "gazewoz",
            "woz",
            "--protocol",
            str(protocol),
            "--port",
            "0",
            "--record-dir",
            str(rec),
            "--looking",
            "truth",
            "--token",
            "s3cret-token-0123456",
            "--autostart",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=inherited,
    )
    try:
        lines = banner(p)
        time.sleep(2.0)
    finally:
        out, err = stop(p, sig)
    assert p.returncode == 0, err
    text = "".join(lines) + out
    assert "access token: s3cret-token-0123456" in text and "?websocket=ws%3A%2F%2F127.0.0.1%3A" in text
    assert "token%3Ds3cret-token-0123456" in text
    (path,) = rec.glob("*.mcap")
    with Session.open(path) as s:
        assert s.metadata_records["recorder"]["written_total"] != "0"
        last = list(s.messages(["/gazewoz/protocol"]))[-1]
        assert (last.kind, last.value) == ("note", "session ended")


def test_access_needs_a_token_off_the_loopback_address() -> None:
    open_ = Access("127.0.0.1")
    assert not open_.required and open_.role_for(None) == "wizard"
    lan = Access("0.0.0.0")
    assert lan.required and lan.token is not None and len(lan.token) >= 16  # generated
    assert lan.role_for(None) is None and lan.role_for("") is None and lan.role_for(lan.token + "x") is None
    assert lan.role_for(lan.token) == "wizard"
    both = Access("192.168.1.20", token="wizard-token-0123456", observer_token="observer-token-01234")
    assert both.role_for("observer-token-01234") == "observer" and both.role_for("wizard-token-0123456") == "wizard"
    assert Access("127.0.0.1", token="given-token-0123456").required  # a given token is always asked for
    assert Access("::1").required is False and Access("localhost").required is False
    with pytest.raises(ValueError, match="differ"):
        Access("0.0.0.0", token="same-token-0123456", observer_token="same-token-0123456")
    for weak in ("a", "abc", "x" * 15):  # a given token must be hard to guess
        with pytest.raises(ValueError, match="too short"):
            Access("0.0.0.0", token=weak)
    assert Access("0.0.0.0", token="x" * 16).token == "x" * 16


def test_woz_runs_nothing_until_a_wizard_starts_it(tmp_path: Path) -> None:
    """No browser, no Start: the console serves, and neither the protocol nor a recording begins."""
    r = _gazewoz("woz", "--port", "0", "--seconds", "4", "--looking", "truth", "--record-dir", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "wait for a wizard's Start" in r.stdout and "no session recorded" in r.stdout
    assert not any(tmp_path.iterdir())


def test_the_observer_url_is_printed(tmp_path: Path) -> None:
    r = _gazewoz(
        "woz", "--port", "0", "--seconds", "1", "--looking", "truth", "--record-dir", str(tmp_path),
        "--token", "wizard-token-0123456", "--observer-token", "observer-token-0123",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    (line,) = [x for x in r.stdout.splitlines() if x.startswith("  observers (read only): ")]
    assert line.split(": ", 1)[1].startswith("http://127.0.0.1:") and "token%3Dobserver-token-0123" in line
    assert "wizard-token" not in line
