"""Kill a real recording process with SIGKILL and check what survives."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pipelines.session import Session, SessionError
from pipelines.session.recover import recover_session

from .conftest import ROOT
from .helpers.record_forever import PERIOD_NS, T0_NS, depth


@pytest.mark.parametrize("seconds", [1.5, 3.0])
def test_sigkill_loses_at_most_the_open_chunk(tmp_path: Path, seconds: float) -> None:
    path = tmp_path / "live.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "tests.helpers.record_forever", str(path)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    assert proc.stdout is not None
    produced = -1
    deadline = time.monotonic() + 60
    first_at: float | None = None
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        produced = int(line)
        first_at = first_at or time.monotonic()
        if time.monotonic() - first_at >= seconds:
            break
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert produced > 20, "the recorder never got going"

    with pytest.raises(SessionError, match=r"incomplete MCAP.*recover"):
        Session.open(path)
    rep = recover_session(path, tmp_path / "recovered.mcap")
    with Session.open(rep.out) as s:
        assert s.metadata.participant_id == "KILL" and s.config == {"kill": True}
        frames = list(s.messages(["/camera/depth/image_raw"]))
        idx = [(f.t_ns - T0_NS) // PERIOD_NS for f in frames]
        assert idx == list(range(len(idx))), "recovered frames are not a gap-free prefix"
        for f, i in zip(frames[:: max(1, len(frames) // 5)], idx[:: max(1, len(frames) // 5)], strict=True):
            np.testing.assert_array_equal(f.depth_mm, depth(i))
        lost_s = (produced - idx[-1]) * PERIOD_NS / 1e9
        assert lost_s <= 1.0, f"lost {lost_s:.2f} s of frames (more than one chunk)"
        assert s.streams["/camera/color/image_raw/compressed"].count >= len(frames) - 1
    assert path.stat().st_size > rep.lost_bytes  # the original is untouched, still there
