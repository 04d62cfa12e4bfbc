"""A real recording process for the kill test: 640x480 depth + colour at 30 Hz until killed.

Prints the index of every frame handed to the writer, so the test knows what was produced.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from pipelines.messages import CameraIntrinsics, ColorFrame, DepthFrame, ProtocolEvent
from pipelines.session import SessionMetadata, SessionWriter

T0_NS = 1_765_000_000_000_000_000
PERIOD_NS = 33_333_333


def depth(i: int) -> np.ndarray:
    d = np.full((480, 640), 1000 + i, np.uint16)
    d[:, : i % 640] = 0
    return d


def main(path: str) -> None:
    k = CameraIntrinsics.kinect_v1()
    rgb = np.zeros((480, 640, 3), np.uint8)
    w = SessionWriter(Path(path), SessionMetadata(participant_id="KILL", start_time_ns=T0_NS), config={"kill": True})
    w.write(ProtocolEvent(T0_NS, "trial", "start"))
    start = time.monotonic()
    i = 0
    while True:
        t = T0_NS + i * PERIOD_NS
        w.write(DepthFrame(t, depth(i), k))
        w.write(ColorFrame(t, rgb, k))
        print(i, flush=True)
        i += 1
        time.sleep(max(0.0, start + i * PERIOD_NS / 1e9 - time.monotonic()))


if __name__ == "__main__":
    main(sys.argv[1])
