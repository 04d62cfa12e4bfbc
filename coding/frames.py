"""What the coding page shows of a recorded frame, read from the session (no UI here): the picture as
recorded (``jpeg``) or as RGB (``image``; a depth-only session's depth false-coloured), the 3D view
(``scene_frame``) and the pages of a JA window's sheet (``window_sheet``).

``FrameReader`` is a base of ``coding.workstation.Workstation``, which sets the attributes it reads.
"""

from __future__ import annotations

from functools import cached_property

import cv2
import numpy as np

from pipelines.messages import ColorFrame, DepthFrame
from pipelines.session import Session
from pipelines.session.poses import CameraPoses
from pipelines.session.timeline import CueMark, Timeline, robot_look
from viewer.frame import PersonView, SceneFrame


class FrameReader:
    """The frames of one session as the coding page shows them, at ``cursor`` unless told."""

    session: Session
    timeline: Timeline
    cursor: int
    blind: bool
    """A blind coder's 3D view has no robot gaze and no estimator's people."""
    people: dict[int, tuple[PersonView, ...]]
    """Who the pipeline saw in each depth frame (by t_ns; with a prefill), for the 3D view."""

    def jpeg(self, frame: int | None = None) -> tuple[bytes, tuple[int, int, int]] | None:
        """The frame's JPEG as recorded and its (height, width, 3), or None where it is not one."""
        f = self.cursor if frame is None else frame
        msg = self.session.stream(self.timeline.ref.frame_topic)[f]
        if isinstance(msg, ColorFrame) and isinstance(msg.image, bytes) and msg.image[:2] == b"\xff\xd8":
            return msg.image, (msg.intrinsics.height, msg.intrinsics.width, 3)
        return None

    def image(self, frame: int | None = None) -> np.ndarray:
        """The frame as an RGB array (a depth-only session's depth, false-coloured)."""
        f = self.cursor if frame is None else frame
        msg = self.session.stream(self.timeline.ref.frame_topic)[f]
        if isinstance(msg, ColorFrame):
            return np.asarray(msg.rgb)
        assert isinstance(msg, DepthFrame)
        d = np.clip(msg.depth_mm.astype(np.float32) / 5000.0 * 255.0, 0, 255).astype(np.uint8)
        rgb = cv2.applyColorMap(d, cv2.COLORMAP_TURBO)[:, :, ::-1]
        rgb[msg.depth_mm == 0] = 0
        return np.ascontiguousarray(rgb)

    def scene_frame(self, frame: int | None = None, stride: int = 4) -> SceneFrame | None:
        """The 3D view of a frame: its depth as points in the robot's base frame, the people the
        pipeline saw (with a prefill), and the robot's head as recorded (level for a blind coder)."""
        from viewer.frame import view_cloud

        f = self.cursor if frame is None else frame
        t = int(self.timeline.t_ns[f])
        depth = self.session.depth(self.timeline.camera).sample(t, "nearest", tolerance_ns=100_000_000)
        if not isinstance(depth, DepthFrame):
            return None
        pose = self._pose(depth)
        pts = view_cloud(depth, pose, stride)
        look = None if self.blind else robot_look(self.session, t)
        pan, tilt = look if look else (0.0, 0.0)
        people = () if self.blind else self.people.get(depth.t_ns, ())  # the estimator's view
        return SceneFrame(t, f, pts, people, float(pan), float(tilt))

    @cached_property
    def _camera_poses(self) -> CameraPoses:
        return CameraPoses.of(self.session)  # read once, for the first 3D view

    def _pose(self, depth: DepthFrame) -> np.ndarray | None:
        """T_base_optical at the frame: from /tf where the camera moves (a robot's head), else /tf_static."""
        pose = self._camera_poses.at(depth.frame_id, depth.t_ns)
        return None if pose is None else pose.T_parent_child

    def window_sheet(
        self, cue: CueMark, page: int = 0, columns: int = 3, rows: int = 3, width: int = 320
    ) -> np.ndarray:
        """One page of the window before a cue: ``columns`` x ``rows`` of its frames, in order, each
        ``width`` pixels wide and stamped with its frame number and its time before the cue."""
        first, last = self.timeline.window(cue)
        per_page = columns * rows
        frames = range(first + page * per_page, min(last, first + (page + 1) * per_page - 1) + 1)
        tiles = []
        for f in frames:
            img = self.image(f)
            h = round(img.shape[0] * width / img.shape[1])
            tile = np.ascontiguousarray(cv2.resize(img, (width, h), interpolation=cv2.INTER_AREA))
            before_s = (cue.t_ns - int(self.timeline.t_ns[f])) / 1e9
            text = f"{f + 1}  -{before_s:.2f} s"
            cv2.putText(tile, text, (6, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 3, cv2.LINE_AA)
            cv2.putText(tile, text, (6, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA)
            tiles.append(tile)
        blank = np.zeros_like(tiles[0])
        grid = [tiles[i : i + columns] for i in range(0, len(tiles), columns)]
        return np.vstack([np.hstack(r + [blank] * (columns - len(r))) for r in grid])

    def window_pages(self, cue: CueMark, per_page: int) -> int:
        """How many pages of ``per_page`` frames the window before a cue fills."""
        first, last = self.timeline.window(cue)
        return -(-(last - first + 1) // per_page)
