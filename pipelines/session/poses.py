"""Where a camera was at a frame: the one lookup of a recording's camera poses.

A session holds a camera's pose as ``Transform`` messages: on ``/tf`` where the camera moves (it is
in a robot's head) and on ``/tf_static`` where it is mounted. A frame's pose is the latest ``/tf``
pose of its optical frame at or before the frame's time (the first one, for a frame older than every
pose), else the frame's mounting, else unknown (the Read pipeline then levels the cloud on the floor).
"""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Iterable
from typing import TYPE_CHECKING

from pipelines.messages import Transform

if TYPE_CHECKING:
    from pipelines.session.reader import Session

TF_TOPIC = "/tf"


class CameraPoses:
    """A recording's camera poses by optical frame; ``at(frame_id, t_ns)`` is the pose of a frame.

    Filled at once (``of``) or as a recording streams past (``add``, in time order)."""

    def __init__(self, static: Iterable[Transform] = (), moving: Iterable[Transform] = ()) -> None:
        self._static = {t.child_frame: t for t in static}
        self._times: dict[str, list[int]] = {}
        self._poses: dict[str, list[Transform]] = {}
        for t in moving:
            self.add(t)

    @classmethod
    def of(cls, session: Session) -> CameraPoses:
        """Every camera pose a session holds (``/tf`` and ``/tf_static``)."""
        moving = (
            [m for m in session.messages([TF_TOPIC]) if isinstance(m, Transform)] if TF_TOPIC in session.topics else []
        )
        return cls(session.static_transforms(), moving)

    def add(self, pose: Transform) -> None:
        """One more ``/tf`` pose (poses of one time keep the order they came in: the last one counts)."""
        times = self._times.setdefault(pose.child_frame, [])
        i = bisect_right(times, pose.t_ns)
        times.insert(i, pose.t_ns)
        self._poses.setdefault(pose.child_frame, []).insert(i, pose)

    def at(self, frame_id: str, t_ns: int) -> Transform | None:
        """The pose of optical frame ``frame_id`` at ``t_ns`` (see the module docstring); None: unknown."""
        poses = self._poses.get(frame_id)
        if poses:
            return poses[max(0, bisect_right(self._times[frame_id], t_ns) - 1)]
        return self._static.get(frame_id)
