"""A tiny ROS robot behind a real rosbridge v2 websocket server, for the tests.

``FakeRosbridge`` serves the rosbridge v2 JSON protocol over a real websocket (the ``websockets``
package, asyncio in a thread) for the operations roslibpy uses: ``advertise``, ``unadvertise``,
``publish``, ``subscribe`` (with ``throttle_rate``) and ``unsubscribe``; anything else gets a
``status`` error, as rosbridge answers it. roslibpy sends nothing else on connecting.

Behind it is a 2-DOF head, as a ``joint_trajectory_controller`` drives one: a
``trajectory_msgs/JointTrajectory`` on the head topic replaces whatever trajectory runs, and the
head follows its points from where it is, interpolating linearly between them (positions only,
so at the speed the points' times imply). It does not clamp anything: what the console sends is
what the head does. It publishes ``sensor_msgs/JointState`` at ~30 Hz. Messages are checked as
rosbridge converts them: an unknown field, a ROS 1 duration on a ROS 2 robot (or the other way
round), or a joint the controller does not have is an error (kept in ``errors``, and answered
with ``status``), and the message is dropped.

``SimCamera`` renders a few frames of the synthetic world (``pipelines.sim``) and publishes them
as a ROS camera does: depth (``16UC1`` mm or ``32FC1`` m), colour (``rgb8`` or a JPEG
``CompressedImage``) and their ``CameraInfo``.

``drop(down_s)`` closes every connection and stops listening for ``down_s``, as a bridge that
went away and came back.
"""

from __future__ import annotations

import asyncio
import base64
import itertools
import json
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.exceptions import ConnectionClosed

_TRAJECTORY_FIELDS = {"header", "joint_names", "points"}
_POINT_FIELDS = {"positions", "velocities", "accelerations", "effort", "time_from_start"}
_DURATION_FIELDS = {1: {"secs", "nsecs"}, 2: {"sec", "nanosec"}}


def _stamp(t_s: float, ros_version: int) -> dict[str, int]:
    secs, nsecs = divmod(round(t_s * 1e9), 1_000_000_000)
    return {"sec": secs, "nanosec": nsecs} if ros_version == 2 else {"secs": secs, "nsecs": nsecs}


def _header(frame_id: str, ros_version: int, seq: int = 0) -> dict[str, Any]:
    h: dict[str, Any] = {"stamp": _stamp(time.time(), ros_version), "frame_id": frame_id}
    if ros_version == 1:
        h["seq"] = seq
    return h


def camera_info(k: Any, frame_id: str, ros_version: int) -> dict[str, Any]:
    """sensor_msgs/CameraInfo of pipelines.messages.CameraIntrinsics (ROS 1: K/D/R/P, ROS 2: k/d/r/p)."""
    K = [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0]
    P = [k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    R = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    D = list(k.distortion) or [0.0] * 5
    keys = ("K", "D", "R", "P") if ros_version == 1 else ("k", "d", "r", "p")
    msg: dict[str, Any] = {"header": _header(frame_id, ros_version), "height": k.height, "width": k.width}
    msg["distortion_model"] = k.distortion_model
    msg.update(dict(zip(keys, (K, D, R, P), strict=True)))
    return msg


def image(array: np.ndarray, encoding: str, frame_id: str, ros_version: int) -> dict[str, Any]:
    """sensor_msgs/Image as rosbridge sends it: ``data`` base64-encoded."""
    a = np.ascontiguousarray(array)
    h, w = a.shape[:2]
    return {
        "header": _header(frame_id, ros_version),
        "height": h,
        "width": w,
        "encoding": encoding,
        "is_bigendian": 0,
        "step": a.strides[0],
        "data": base64.b64encode(a.tobytes()).decode("ascii"),
    }


@dataclass
class SimCamera:
    """A few rendered frames of a simulated scenario, published in a loop as a ROS camera would."""

    scenario: str = "box-choice"
    frames: int = 3
    depth_encoding: str = "16UC1"  # or 32FC1
    color: str = "rgb8"  # or "jpeg" (a CompressedImage)
    rate_hz: float = 10.0
    depth_topic: str = "/camera/depth/image_raw"
    depth_info_topic: str = "/camera/depth/camera_info"
    color_topic: str = "/camera/rgb/image_color"
    color_info_topic: str = "/camera/rgb/camera_info"
    depth: list[Any] = field(default_factory=list)
    """The rendered DepthFrames (what a client should get back)."""
    colors: list[Any] = field(default_factory=list)
    jpegs: list[bytes] = field(default_factory=list)

    def render(self) -> None:
        import cv2

        from pipelines.messages import ColorFrame, DepthFrame
        from pipelines.sim.run import SimConfig, Simulation

        sim = Simulation(SimConfig(self.scenario, 5.0, 1, "test", None, None, 15.0))
        for _ in range(40):  # let the participant walk in
            sim.step(render=False)
        for _ in range(self.frames):
            st = sim.step()
            self.depth.append(next(m for m in st.messages if isinstance(m, DepthFrame)))
            self.colors.append(next(m for m in st.messages if isinstance(m, ColorFrame)))
            ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(self.colors[-1].rgb[:, :, ::-1]))
            assert ok
            self.jpegs.append(buf.tobytes())

    def messages(self, i: int, ros_version: int) -> list[tuple[str, str]]:
        """(topic, the publish op as JSON text) for frame i."""
        d, c = self.depth[i % len(self.depth)], self.colors[i % len(self.colors)]
        if self.depth_encoding == "32FC1":
            m = d.depth_mm.astype(np.float32) / np.float32(1000.0)
            m[d.depth_mm == 0] = np.nan
            dmsg = image(m, "32FC1", d.frame_id, ros_version)
        else:
            dmsg = image(d.depth_mm, "16UC1", d.frame_id, ros_version)
        out = [
            (self.depth_info_topic, camera_info(d.intrinsics, d.frame_id, ros_version)),
            (self.depth_topic, dmsg),
            (self.color_info_topic, camera_info(c.intrinsics, c.frame_id, ros_version)),
        ]
        if self.color == "jpeg":
            data = base64.b64encode(self.jpegs[i % len(self.jpegs)]).decode("ascii")
            cmsg = {"header": _header(c.frame_id, ros_version), "format": "jpeg", "data": data}
            out.append((self.color_topic, cmsg))
        else:
            out.append((self.color_topic, image(c.rgb, "rgb8", c.frame_id, ros_version)))
        return [(t, json.dumps({"op": "publish", "topic": t, "msg": m})) for t, m in out]


@dataclass
class _Sub:
    throttle_s: float
    last: float = 0.0


@dataclass(eq=False)
class _Client:
    ws: ServerConnection
    subs: dict[str, dict[str, _Sub]] = field(default_factory=dict)
    advertised: dict[str, str] = field(default_factory=dict)


class FakeRosbridge:
    """A rosbridge v2 server with a 2-DOF head (and optionally a camera) behind it (see the module docstring)."""

    def __init__(
        self,
        *,
        ros_version: int = 1,
        head_topic: str = "/head_controller/command",
        joint_states_topic: str = "/joint_states",
        joints: tuple[str, str] = ("head_pan", "head_tilt"),
        start_rad: tuple[float, float] = (0.0, 0.0),
        rate_hz: float = 30.0,
        camera: SimCamera | None = None,
    ) -> None:
        self.ros_version = ros_version
        self.head_topic, self.joint_states_topic = head_topic, joint_states_topic
        self.joints = joints
        self.rate_hz = rate_hz
        self.camera = camera
        self.port = 0
        self.lock = threading.Lock()
        self.pan, self.tilt = start_rad
        self.history: list[tuple[float, float, float]] = []
        """The head as it moved: (time.time_ns() / 1e9, pan, tilt), one per joint state published."""
        self.received: list[tuple[str, dict[str, Any]]] = []
        """Every message a client published: (topic, msg)."""
        self.errors: list[str] = []
        self.ops: list[str] = []
        self.connections = 0
        self.joint_states_sent = 0
        self._trajectory: tuple[float, tuple[float, float], list[tuple[float, float, float]]] | None = None
        self._clients: set[_Client] = set()
        self._server: Server | None = None
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, name="fake-rosbridge", daemon=True)
        self._tasks: list[asyncio.Task[None]] = []

    # -- life cycle (any thread) --------------------------------------------------------------

    @property
    def url(self) -> str:
        return f"rosbridge://127.0.0.1:{self.port}"

    def start(self) -> FakeRosbridge:
        if self.camera is not None and not self.camera.depth:
            self.camera.render()
        self._thread.start()
        self._call(self._listen())
        self._call(self._start_tasks())
        return self

    def stop(self) -> None:
        self._call(self._shutdown())
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout=5)

    def drop(self, down_s: float) -> None:
        """Close every connection and refuse new ones for ``down_s`` (returns at once)."""
        self._call(self._close_server())

        async def back() -> None:
            await asyncio.sleep(down_s)
            await self._listen()

        asyncio.run_coroutine_threadsafe(back(), self._loop)

    @property
    def clients(self) -> int:
        return len(self._clients)

    def _call(self, coro: Any, timeout: float = 10.0) -> Any:
        return asyncio.run_coroutine_threadsafe(coro, self._loop).result(timeout)

    # -- the server (its own loop) ------------------------------------------------------------

    async def _listen(self) -> None:
        # like rosbridge_server (tornado), no per-message compression
        self._server = await serve(self._handle, "127.0.0.1", self.port, compression=None, max_size=None)
        self.port = self._server.sockets[0].getsockname()[1]  # the same port when coming back

    async def _close_server(self) -> None:
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()
            self._server = None

    async def _start_tasks(self) -> None:
        self._tasks.append(asyncio.ensure_future(self._joint_state_loop()))
        if self.camera is not None:
            self._tasks.append(asyncio.ensure_future(self._camera_loop()))

    async def _shutdown(self) -> None:
        for t in self._tasks:
            t.cancel()
        await self._close_server()

    async def _handle(self, ws: ServerConnection) -> None:
        client = _Client(ws)
        self._clients.add(client)
        self.connections += 1
        try:
            async for raw in ws:
                await self._on_message(client, raw)
        except ConnectionClosed:
            pass
        finally:
            self._clients.discard(client)

    async def _status(self, client: _Client, text: str, msg_id: str | None) -> None:
        with self.lock:
            self.errors.append(text)
        try:
            await client.ws.send(json.dumps({"op": "status", "level": "error", "msg": text, "id": msg_id}))
        except ConnectionClosed:
            pass

    async def _on_message(self, client: _Client, raw: str | bytes) -> None:
        try:
            m = json.loads(raw)
            op = m["op"]
        except (ValueError, KeyError, TypeError):
            await self._status(client, f"not a rosbridge message: {raw[:80]!r}", None)
            return
        self.ops.append(op)
        topic = m.get("topic", "")
        if op == "advertise":
            client.advertised[topic] = m["type"]
        elif op == "unadvertise":
            client.advertised.pop(topic, None)
        elif op == "subscribe":
            throttle = float(m.get("throttle_rate") or 0) / 1000.0
            client.subs.setdefault(topic, {})[m.get("id") or ""] = _Sub(throttle)
        elif op == "unsubscribe":
            subs = client.subs.get(topic, {})
            if m.get("id"):
                subs.pop(m["id"], None)
            else:
                subs.clear()
            if not subs:
                client.subs.pop(topic, None)
        elif op == "publish":
            msg = m.get("msg")
            if not isinstance(msg, dict):
                await self._status(client, f"publish on {topic}: no msg", m.get("id"))
                return
            with self.lock:
                self.received.append((topic, msg))
            if topic == self.head_topic:
                err = self._command(msg)
                if err:
                    await self._status(client, f"{topic}: {err}", m.get("id"))
        else:
            await self._status(client, f"unsupported operation {op!r}", m.get("id"))

    def _command(self, msg: dict[str, Any]) -> str:
        """A JointTrajectory for the head: checked as rosbridge and the controller would, then run."""
        extra = set(msg) - _TRAJECTORY_FIELDS
        if extra:
            return f"JointTrajectory has no field {sorted(extra)[0]!r}"
        names = list(msg.get("joint_names") or [])
        if sorted(names) != sorted(self.joints):
            return f"joints {names} are not the controller's {list(self.joints)}"
        order = [names.index(j) for j in self.joints]
        points: list[tuple[float, float, float]] = []
        for p in msg.get("points") or []:
            extra = set(p) - _POINT_FIELDS
            if extra:
                return f"JointTrajectoryPoint has no field {sorted(extra)[0]!r}"
            d = p.get("time_from_start") or {}
            if set(d) != _DURATION_FIELDS[self.ros_version]:
                return f"time_from_start {d} is not a ROS {self.ros_version} duration"
            secs, nsecs = (d["secs"], d["nsecs"]) if self.ros_version == 1 else (d["sec"], d["nanosec"])
            t = secs + nsecs / 1e9
            pos = p.get("positions") or []
            if len(pos) != 2:
                return "a point without both positions"
            if points and t <= points[-1][0]:
                return "trajectory points not strictly later than the one before"
            points.append((t, float(pos[order[0]]), float(pos[order[1]])))
        if not points:
            return "an empty trajectory"
        with self.lock:
            self._trajectory = (time.monotonic(), (self.pan, self.tilt), points)
        return ""

    def _step_head(self) -> None:
        with self.lock:
            if self._trajectory is None:
                return
            t0, (p0, q0), points = self._trajectory
            e = time.monotonic() - t0
            t_prev = 0.0
            for t, p, q in points:
                if e < t:
                    a = (e - t_prev) / (t - t_prev)
                    self.pan, self.tilt = p0 + (p - p0) * a, q0 + (q - q0) * a
                    return
                t_prev, p0, q0 = t, p, q
            self.pan, self.tilt = points[-1][1], points[-1][2]
            self._trajectory = None

    async def _send(self, topic: str, text: str) -> None:
        now = time.monotonic()
        for client in list(self._clients):
            subs = client.subs.get(topic)
            if not subs:
                continue
            sub = next(iter(subs.values()))
            if now - sub.last < sub.throttle_s:
                continue
            sub.last = now
            try:
                await client.ws.send(text)
            except ConnectionClosed:
                pass

    async def _joint_state_loop(self) -> None:
        seq = 0
        period = 1.0 / self.rate_hz
        while True:
            self._step_head()
            with self.lock:
                pan, tilt = self.pan, self.tilt
                self.history.append((time.time_ns() / 1e9, pan, tilt))
            msg = {
                "header": _header("", self.ros_version, seq),
                "name": list(self.joints),
                "position": [pan, tilt],
                "velocity": [],
                "effort": [],
            }
            await self._send(
                self.joint_states_topic, json.dumps({"op": "publish", "topic": self.joint_states_topic, "msg": msg})
            )
            if any(self.joint_states_topic in c.subs for c in self._clients):
                self.joint_states_sent += 1
            seq += 1
            await asyncio.sleep(period)

    async def _camera_loop(self) -> None:
        assert self.camera is not None
        cam = self.camera
        encoded = [cam.messages(i, self.ros_version) for i in range(len(cam.depth))]
        i = 0
        while True:
            for topic, text in encoded[i % len(encoded)]:
                await self._send(topic, text)
            i += 1
            await asyncio.sleep(1.0 / cam.rate_hz)

    # -- for the tests ------------------------------------------------------------------------

    def head(self) -> tuple[float, float]:
        with self.lock:
            return self.pan, self.tilt

    def published(self, topic: str) -> list[dict[str, Any]]:
        with self.lock:
            return [m for t, m in self.received if t == topic]

    def max_speed_rad_s(self, since_s: float = 0.0) -> float:
        """The head's fastest speed between two joint states (pan and tilt together)."""
        with self.lock:
            h = [x for x in self.history if x[0] >= since_s]
        speeds = [math.hypot(b[1] - a[1], b[2] - a[2]) / (b[0] - a[0]) for a, b in itertools.pairwise(h) if b[0] > a[0]]
        return max(speeds, default=0.0)
