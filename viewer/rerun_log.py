"""The one module that talks to Rerun: visual debugging of the Read pipeline on a recording.

Entity paths follow the data flow: ``world/scene`` (the frame's points), ``world/person/<id>``
(the person cloud), ``.../head`` (the head cloud), ``.../pca_plane`` and ``.../pca_normal`` (the
face plane FPYE reads), ``.../fpye``, ``.../fpye_prime``, ``.../fine`` (where it operates),
``.../fused`` and ``.../truth`` (yaw arrows from the head, horizontal), and time series under
``signals/person<id>/``: θ, θ ± std, FPYE, FPYE', θ_fine, and the ground truth when the session has it.
Everything is in the sensor frame (x ahead, y left, z up). The ``.rrd`` written here is a view,
never the archive: it can always be made again from the session.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from pipelines.messages import DepthFrame, PersonTruth
from pipelines.pipeline import Estimate
from pipelines.s3_head import face_plane

PALETTE = np.array([(230, 25, 75), (60, 180, 75), (0, 130, 200), (245, 130, 48), (145, 30, 180), (70, 240, 240)])
ARROW_M = 0.5


def _arrow(
    rec: rr.RecordingStream,
    path: str,
    head: np.ndarray,
    yaw_rad: float | None,
    colour: tuple[int, int, int],
    label: str,
) -> None:
    """A horizontal arrow from the head: direction = (head -> sensor) turned by θ."""
    if yaw_rad is None:
        rec.log(path, rr.Clear(recursive=False))
        return
    a = np.arctan2(-head[1], -head[0]) + yaw_rad
    rec.log(
        path,
        rr.Arrows3D(
            origins=[head], vectors=[[ARROW_M * np.cos(a), ARROW_M * np.sin(a), 0.0]], colors=[colour], labels=[label]
        ),
    )


def log_debug(
    out: Path, frames: Iterable[tuple[DepthFrame, np.ndarray, list[Estimate], list[PersonTruth]]], recording_id: str
) -> int:
    """Log each frame's scene cloud, people, heads, yaw arrows and signals to ``out`` (.rrd)."""
    rec = rr.RecordingStream("gazewoz_hye_debug", recording_id=recording_id)
    rec.save(
        str(out),
        default_blueprint=rrb.Blueprint(
            rrb.Horizontal(
                rrb.Spatial3DView(name="sensor frame", origin="/world"),
                rrb.Vertical(
                    rrb.TimeSeriesView(name="head yaw (deg)", origin="/signals"),
                    rrb.Spatial2DView(name="depth", origin="/camera"),
                ),
                column_shares=[3, 2],
            ),
            collapse_panels=True,
        ),
    )
    rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    n = 0
    for depth, scene, estimates, truths in frames:
        rec.set_time("frame", sequence=n)
        rec.set_time("time", timestamp=np.datetime64(depth.t_ns, "ns"))
        rec.log("/camera/depth", rr.DepthImage(depth.depth_mm, meter=1000.0))
        rec.log("/world/scene", rr.Points3D(scene[::4], colors=[(150, 150, 150)], radii=0.006))
        for e in estimates:
            base = f"/world/person/{e.person}"
            colour = tuple(int(c) for c in PALETTE[e.person % len(PALETTE)])
            if e.person_cloud is not None:
                rec.log(base, rr.Points3D(e.person_cloud[::2], colors=[colour], radii=0.008))
            if e.head_cloud is not None and e.head_m is not None:
                head = np.array(e.head_m)
                rec.log(f"{base}/head", rr.Points3D(e.head_cloud, colors=[(255, 220, 0)], radii=0.006))
                c, axes = face_plane(e.head_cloud)
                orange = [(255, 160, 0)]
                corners = [c + a * axes[0] * 0.09 + b * axes[1] * 0.11 for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
                rec.log(f"{base}/pca_plane", rr.LineStrips3D([[*corners, corners[0]]], colors=orange))
                rec.log(f"{base}/pca_normal", rr.Arrows3D(origins=[c], vectors=[axes[2] * 0.25], colors=orange))
                _arrow(rec, f"{base}/fpye", head, e.fpye_rad, (0, 90, 255), "FPYE")
                if e.fine_rad is not None:
                    _arrow(rec, f"{base}/fine", head, e.fine_rad, (255, 0, 200), "fine")
                _arrow(rec, f"{base}/fpye_prime", head, e.fpye_prime_rad, (0, 220, 255), "FPYE'")
                _arrow(rec, f"{base}/fused", head, e.yaw_rad, (0, 200, 0), "fused")
            sig = f"/signals/person{e.person}"
            for name, v in (
                ("theta", e.yaw_rad),
                ("fpye", e.fpye_rad),
                ("fpye_prime", e.fpye_prime_rad),
                ("fine", e.fine_rad),
            ):
                if v is not None:
                    rec.log(f"{sig}/{name}", rr.Scalars(np.degrees(v)))
            if e.yaw_rad is not None and e.yaw_std_rad is not None:
                rec.log(f"{sig}/theta_plus_std", rr.Scalars(np.degrees(e.yaw_rad + e.yaw_std_rad)))
                rec.log(f"{sig}/theta_minus_std", rr.Scalars(np.degrees(e.yaw_rad - e.yaw_std_rad)))
            near = [t for t in truths if t.in_view]
            if near and e.head_m is not None:
                t = min(near, key=lambda t: np.hypot(t.x_m - e.x_m, t.y_m - e.y_m))
                if np.hypot(t.x_m - e.x_m, t.y_m - e.y_m) < 0.35:
                    rec.log(f"{sig}/truth", rr.Scalars(np.degrees(t.yaw_rad)))
                    _arrow(rec, f"{base}/truth", np.array(e.head_m), t.yaw_rad, (255, 255, 255), "truth")
        n += 1
    rec.flush()
    rec.disconnect()
    return n
