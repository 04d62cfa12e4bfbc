"""The one module that talks to Rerun: visual debugging of the Read pipeline on a recording, and
the coding workstation's replay (``CodingReplay``, at the end).

Entity paths follow the data flow: ``world/scene`` (the frame's points), ``world/person/<id>``
(the person cloud), ``.../head`` (the head cloud), ``.../pca_plane`` and ``.../pca_normal`` (the
face plane FPYE reads), ``.../fpye``, ``.../fpye_prime``, ``.../fine`` (where it operates),
``.../fused`` and ``.../truth`` (yaw arrows from the head, horizontal), and time series under
``signals/person<id>/``: θ, θ ± std, FPYE, FPYE', θ_fine, and the ground truth when the session has it.
Everything is in the sensor frame (x ahead, y left, z up). The ``.rrd`` written here is a view,
never the archive: it can always be made again from the session.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from pipelines.messages import ColorFrame, DepthFrame, PersonTruth
from pipelines.read.pipeline import Estimate
from pipelines.read.s3_head import face_plane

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


# --------------------------------------------------------------------------------------------
# The coding workstation's Rerun side: a replay of the session being coded, with the codes

LOOPBACK = "127.0.0.1"


def _spawn_viewer(port: int, headless: bool) -> Any:
    """The native viewer, listening on 127.0.0.1:``port`` only, and a ``ViewerClient`` on it.

    ``ViewerClient.spawn`` cannot pass ``--bind`` (the viewer's default is 0.0.0.0), so this is
    what it does, with that flag: ``rerun_bindings.spawn`` waits until the viewer answers.
    """
    import rerun_bindings
    from rerun.experimental import ViewerClient

    from viewer.rerun_web import rerun_binary

    exe = rerun_binary()  # the binary itself, not the PATH's Python wrapper: the pid killed on exit is the viewer
    pid = rerun_bindings.spawn(
        port=port,
        hide_welcome_screen=True,
        detach_process=not headless,
        executable_path=exe,
        extra_args=["--bind", LOOPBACK],
        extra_env=[("RERUN_APP_ONLY", "true")],
        headless=headless,
    )
    return ViewerClient(f"rerun+http://{LOOPBACK}:{port}/proxy", _pid=pid, _kill_on_exit=headless)


class CodingReplay:
    """The session a coder is coding, in Rerun, on the timelines ``frame`` (the frame index
    coded) and ``time``; the coder's codes as tracks ``/codes/<coder>/<group>`` (the code's index
    in its group, NaN where not coded; every change is appended, so the last row at a frame is
    its code) and ``/codes/<coder>/looking`` (1 L, 0 !L).

    Up front: robot head pan and tilt, choices and cues (not for a blind coder), the protocol's
    stages (by number for a blind coder), the prefill's θ and P(Looking). The images (colour, and
    depth drawn as a cloud under the camera's pinhole) are logged around the coder's cursor as it
    moves, so an hour-long session never has to fit in the viewer. ``viewer`` chooses the sink:

    - ``native``: spawns the native Rerun viewer and drives its time cursor to the frame being
      coded (``rerun.experimental.ViewerClient.set_time``) — the viewer follows the coder;
    - ``headless``: the same without a window (tests, screenshots);
    - ``web``: a gRPC server for the recording, and Rerun's web viewer in a page of ours
      (``viewer.rerun_web``) that moves the viewer's time cursor to the frame being coded;
    - ``none``: only ``rrd`` (when given): everything sent is also written to that ``.rrd`` file.

    Everything it starts listens on 127.0.0.1 only (gRPC on ``port``, the web page on ``port`` + 1):
    Rerun has no access control of its own. The one exception is the web page given a ``token``
    (the coding page's, off loopback): it listens on ``host`` behind that token, and is the only
    way to the gRPC server from there (``viewer.rerun_web``, docs/coding.md).
    """

    AHEAD, BEHIND = 45, 15  # frames logged around the cursor

    def __init__(
        self,
        ws: Any,
        viewer: str = "native",
        rrd: Path | None = None,
        port: int = 9876,
        host: str = LOOPBACK,
        token: str | None = None,
    ) -> None:
        self.ws = ws
        tl = ws.timeline
        self.rec = rr.RecordingStream("gazewoz_coding", recording_id=f"{tl.ref.session_id}:{ws.coder}")
        self.client: Any = None
        self.page: Any = None
        self.url = ""
        self.ports: list[int] = []  # what it listens on
        sinks: list[Any] = [rr.FileSink(str(rrd))] if rrd is not None else []
        if viewer in ("native", "headless"):
            self.client = _spawn_viewer(port, headless=viewer == "headless")
            sinks.append(rr.GrpcSink(f"rerun+http://{LOOPBACK}:{port}/proxy"))
            self.url = f"native viewer (gRPC port {port})"
            self.ports = [port]
        elif viewer == "web":
            from viewer.rerun_web import WebViewerPage

            grpc = rr.GrpcServerSink(bind_ip=LOOPBACK, port=port)  # rr.serve_grpc would listen on 0.0.0.0
            sinks.append(grpc)
            # with a token, the page alone listens on ``host``, and the viewer reaches gRPC through it
            self.page = WebViewerPage(grpc.uri, port + 1, host=host, token=token)
            self.url = self.page.url
            self.ports = [port, self.page.port]
        elif viewer != "none":
            raise ValueError(f"viewer must be native, headless, web or none, not {viewer!r}")
        if sinks:
            self.rec.set_sinks(*sinks, default_blueprint=self._blueprint())
        self._logged: set[int] = set()
        self._sent = {g: np.full(tl.n_frames, -2, np.int16) for g in ws.tracks}
        self._queue: queue.Queue[str] = queue.Queue()
        self._thread = threading.Thread(target=self._run, name="coding-rerun", daemon=True)
        self._flushed: threading.Event | None = None

    def _blueprint(self) -> rrb.Blueprint:
        return rrb.Blueprint(
            rrb.Horizontal(
                rrb.Vertical(
                    rrb.Spatial2DView(name="colour", origin="/camera/color"),
                    rrb.Spatial3DView(name="depth (3D)", origin="/world"),
                ),
                rrb.Vertical(
                    rrb.TimeSeriesView(name="codes", origin="/codes"),
                    rrb.TimeSeriesView(name="estimate", origin="/signals"),
                    rrb.TextLogView(name="events", origin="/events"),
                ),
                column_shares=[3, 2],
            ),
            rrb.TimePanel(state="expanded", timeline="frame", play_state="paused"),  # not following the newest data
            collapse_panels=False,
        )

    def start(self) -> None:
        self._log_static()
        self.ws.listeners.append(self._queue.put)
        self._queue.put("cursor")
        self._queue.put("codes")
        self._thread.start()

    def close(self) -> None:
        self._queue.put("stop")
        self._thread.join(timeout=10.0)
        self.rec.flush()
        self.rec.disconnect()
        if self.page is not None:
            self.page.close()
        if self.client is not None:
            with contextlib.suppress(Exception):
                self.client.quit()

    def flush(self) -> None:
        """Wait until everything asked of the logger so far has been sent."""
        self._flushed = done = threading.Event()
        self._queue.put("flush")
        done.wait(10.0)
        self.rec.flush()

    def _frames(self, idx: np.ndarray) -> list[rr.TimeColumn]:
        t = self.ws.timeline.t_ns[idx]
        return [rr.TimeColumn("frame", sequence=idx), rr.TimeColumn("time", timestamp=t.astype("datetime64[ns]"))]

    def _log_static(self) -> None:
        ws, tl, rec = self.ws, self.ws.timeline, self.rec
        rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for g in ws.scheme.frame_groups:
            names = " · ".join(f"{i}={c.name}" for i, c in enumerate(g.codes))
            rec.log(f"/codes/{ws.coder}/{g.name}", rr.SeriesLines(names=[f"{g.name} ({names})"]), static=True)
        if ws.others and not ws.blind:  # the other coders, and where anyone differs, as they were at the start
            from pipelines.annotation.agreement import consensus_codes, disagreement_track

            for o in [*ws.others, consensus_codes([ws.snapshot(), *ws.others])]:  # and the majority vote
                for g, t in o.tracks.items():
                    done = np.flatnonzero(t.coded)
                    v = rr.Scalars.columns(scalars=t.code[done].astype(np.float64))
                    rec.send_columns(f"/codes/{o.coder}/{g}", indexes=self._frames(done), columns=v)
            differ = rr.Scalars.columns(scalars=disagreement_track([ws.snapshot(), *ws.others]).astype(np.float64))
            rec.send_columns("/codes/disagreement", indexes=self._frames(np.arange(tl.n_frames)), columns=differ)
        s = ws.session
        if not ws.blind and "/joint_states" in s.topics:
            js = [m for m in s.messages(["/joint_states"]) if hasattr(m, "position_rad")]
            if js:
                t = np.array([m.t_ns for m in js], np.int64)
                idx = np.clip(np.searchsorted(tl.t_ns, t), 0, tl.n_frames - 1)
                for joint in ("head_pan", "head_tilt"):
                    with contextlib.suppress(ValueError):
                        v = np.degrees([m.position_rad(joint) for m in js])
                        rec.send_columns(
                            f"/signals/robot/{joint}_deg",
                            indexes=self._frames(idx),
                            columns=rr.Scalars.columns(scalars=v),
                        )
        if ws.prefill is not None:
            ok = np.flatnonzero(ws.prefill.code >= 0)
            if len(ok):
                rec.send_columns(
                    "/signals/prefill/yaw_deg",
                    indexes=self._frames(ok),
                    columns=rr.Scalars.columns(scalars=ws.prefill.yaw_deg[ok]),
                )
        for f in np.flatnonzero(np.diff(tl.stage_of_frame, prepend=-2) != 0):
            if tl.stage_of_frame[f] >= 0:
                rec.set_time("frame", sequence=int(f))
                rec.log("/events", rr.TextLog(f"stage {ws.stage_name(int(f))}", level="INFO"))
        if not ws.blind:  # choices are outcomes, cues tell the condition
            for f, v in tl.choices:
                rec.set_time("frame", sequence=int(f))
                rec.log("/events", rr.TextLog(f"choice {v}", level="INFO"))
            for c in tl.cues:
                rec.set_time("frame", sequence=c.frame)
                rec.log("/events", rr.TextLog(f"cue {c.cue}", level="WARN"))

    def _run(self) -> None:
        while True:  # until "stop", after everything queued before it (the last codes included)
            what = self._queue.get()
            pending = {what}
            while not self._queue.empty():  # coalesce: only the newest cursor matters
                pending.add(self._queue.get_nowait())
            try:
                if "codes" in pending:
                    self._log_codes()
                if "cursor" in pending:
                    self._log_around(self.ws.cursor)
            except Exception as e:  # the viewer went away: coding goes on without it
                logging.getLogger("gazewoz.coding").warning("rerun: %s", e)
            if "flush" in pending and self._flushed is not None:
                self._flushed.set()
            if "stop" in pending:
                return

    def _log_codes(self) -> None:
        ws = self.ws
        with ws.lock:
            tracks = {g: t.code.copy() for g, t in ws.tracks.items()}
            looking = ws.snapshot().looking() if ws.scheme.looking_group is not None else None
        for g, code in tracks.items():
            changed = np.flatnonzero(code != self._sent[g])
            if len(changed) == 0:
                continue
            v = np.where(code[changed] < 0, np.nan, code[changed]).astype(np.float64)
            self.rec.send_columns(
                f"/codes/{ws.coder}/{g}", indexes=self._frames(changed), columns=rr.Scalars.columns(scalars=v)
            )
            if looking is not None and g == ws.scheme.looking_group.name:
                lv = np.where(looking[changed] < 0, np.nan, looking[changed]).astype(np.float64)
                self.rec.send_columns(
                    f"/codes/{ws.coder}/looking", indexes=self._frames(changed), columns=rr.Scalars.columns(scalars=lv)
                )
            self._sent[g] = code

    def _log_around(self, cursor: int) -> None:
        ws, tl, rec = self.ws, self.ws.timeline, self.rec
        if self.client is not None:
            self.client.set_time("frame", sequence=int(cursor), play_state="paused")
        if self.page is not None:
            self.page.set_frame(int(cursor))
        lo, hi = max(0, cursor - self.BEHIND), min(tl.n_frames, cursor + self.AHEAD)
        s = ws.session
        depth = s.depth(tl.camera)
        for f in sorted(range(lo, hi), key=lambda f: abs(f - cursor)):  # the cursor's frame first
            if f in self._logged:
                continue
            self._logged.add(f)
            t = int(tl.t_ns[f])
            rec.set_time("frame", sequence=f)
            rec.set_time("time", timestamp=np.datetime64(t, "ns"))
            msg = s.stream(tl.ref.frame_topic)[f]
            if isinstance(msg, ColorFrame):
                if isinstance(msg.image, bytes):
                    rec.log("/camera/color", rr.EncodedImage(contents=msg.image, media_type="image/jpeg"))
                else:
                    rec.log("/camera/color", rr.Image(msg.image))
            d = msg if isinstance(msg, DepthFrame) else depth.sample(t, "nearest", tolerance_ns=50_000_000)
            if isinstance(d, DepthFrame):
                k = d.intrinsics
                rec.log(
                    "/world/camera",
                    rr.Pinhole(
                        focal_length=[k.fx, k.fy],
                        principal_point=[k.cx, k.cy],
                        width=k.width,
                        height=k.height,
                        camera_xyz=rr.ViewCoordinates.RDF,
                    ),
                )
                rec.log("/world/camera/depth", rr.DepthImage(d.depth_mm, meter=1000.0))
            if f != cursor and self._queue.qsize():
                return  # the coder moved on: serve the new cursor first
