"""The edges of a run of codes: the arithmetic behind the timeline's edge handles (no UI here).

A run is a stretch of frames with one code, or a stretch of uncoded frames. Moving its edges gives
the frames it gains its own code and the frames it gives up the code beyond its old edge on that
side (none at the session's ends): what dragging an annotation's boundary does in ELAN, for codes
that hold from frame to frame.
"""

from __future__ import annotations

import numpy as np

from pipelines.annotation.codes import UNCODED, Track


def run_at(code: np.ndarray, frame: int) -> tuple[int, int]:
    """The first and last frame of the run that holds ``frame``."""
    k = code[frame]
    before = np.flatnonzero(code[:frame] != k)
    after = np.flatnonzero(code[frame + 1 :] != k)
    first = int(before[-1]) + 1 if len(before) else 0
    last = frame + int(after[0]) if len(after) else len(code) - 1
    return first, last


def with_edges(track: Track, run: tuple[int, int], first: int, last: int, source: int) -> Track:
    """``track`` with ``run`` (first, last: frames of one code, as ``run_at`` gives) spanning
    ``first``..``last`` instead (either order; clipped to the session). Frames whose code changes
    get ``source``."""
    code, src = track.code.copy(), track.source.copy()
    n = len(code)
    f0, l0 = run
    first, last = (int(np.clip(f, 0, n - 1)) for f in sorted((first, last)))
    k = code[f0]
    left = code[f0 - 1] if f0 > 0 else UNCODED
    right = code[l0 + 1] if l0 + 1 < n else UNCODED
    new = code.copy()
    new[f0 : min(first, l0 + 1)] = left  # given up on the left
    new[max(last + 1, f0) : l0 + 1] = right  # given up on the right
    new[first : last + 1] = k
    changed = new != code
    code[changed], src[changed] = new[changed], source
    return Track(code, src)
