"""The one module that talks to viser: the console's web server and the live 3D scene.

``start_server`` makes the server; ``LiveScene`` draws, into one browser's scene, the downsampled
depth point cloud, every tracked person (id, a head-yaw arrow with a ±2σ uncertainty wedge, a
Looking indicator), the proxemic zones and the near and far interaction zones on the floor
(``pipelines.study.zones``), the study's objects, and the robot with its head's current pan and tilt
(and the passenger-information arrows, lit or not). Everything is in the robot's base frame,
from ``viewer.frame.SceneFrame`` data.

Scenes are per browser (``client.scene``), not shared (``server.scene``): a browser that has
not been let in (see ``woz.console``) is sent nothing at all.
"""

from __future__ import annotations

import contextlib
import functools
import io
import itertools
import math
import urllib.parse
from collections.abc import Mapping
from typing import Any

import numpy as np
import viser
import viser.transforms as vtf

from pipelines.session.metadata import SceneLayout
from pipelines.study.zones import INTERACTION_ZONES, PROXEMIC_ZONES
from viewer.frame import PersonView, SceneFrame

Server = viser.ViserServer
Client = viser.ClientHandle

MAX_PEOPLE = 6  # drawn at once (slots are made once and shown/hidden: no scene churn at 15 Hz)
ARROW_M = 0.6
WEDGE_M = 0.45
LOOKING_RGB = {True: (40, 200, 60), False: (220, 50, 40), None: (150, 150, 150)}
LIGHT_RGB = {
    "off": (70, 70, 80),
    "white": (235, 235, 235),
    "green": (40, 200, 60),
    "red": (230, 40, 40),
    "blue": (50, 90, 230),
}
ZONE_RGB = {"near": (255, 170, 0), "far": (0, 170, 255)}
GRID_RGB = (205, 205, 210)
CLOUD_RGB = (110, 125, 150)
OBJECT_RGB = {"left_object": (210, 40, 40), "right_object": (40, 90, 210)}
LABEL_SCALE = 1.5
"""The scene's labels, × viser's 12 CSS px: at the no-GPU URL's half resolution (``NO_GPU_DPR``) a
label is drawn at 9 device px, the least that reads (at 0.7 it was 4 px: a smudge)."""
CLOUD_BLOCK = 512
"""The point cloud's length grows in steps of this many points (``LiveScene._padded``)."""
PERSON_LABEL_SCALE = 1.8
"""A person's label (id, Looking, P, zone): what the wizard reads first."""


def start_server(host: str, port: int, label: str = "gazewoz console") -> Server:
    """A viser server on ``host:port`` (port 0: any free one; read ``server.get_port()``, since
    viser moves on to the next port when the one asked for is taken)."""
    with contextlib.redirect_stdout(io.StringIO()):  # viser prints a URL panel; the console prints its own URL
        server = viser.ViserServer(host=host, port=port, label=label, verbose=False)
    server.gui.configure_theme(show_share_button=False, show_logo=False)  # (each browser's, too: viewer.access)
    server.scene.set_up_direction("+z")
    return server


def stop_server(server: Server) -> None:
    with contextlib.redirect_stdout(io.StringIO()):
        server.stop()


def client_url_token(server: Server, client: Client) -> str | None:
    """The ``token`` a browser passed in its websocket URL, if any.

    The console's URL is ``http://HOST:PORT/?websocket=ws%3A%2F%2FHOST%3APORT%2F%3Ftoken%3DT``: viser's
    client connects to the websocket URL it is given, so the token arrives with the websocket's
    request. viser has no public API for that request: this reads its connection table (viser is
    pinned to 1.1.*), and without it gives None, so the browser asks for the token instead."""
    conns = getattr(getattr(server, "_websock_server", None), "_live_connections", None)
    conn = conns.get(client.client_id) if isinstance(conns, dict) else None
    path = getattr(getattr(conn, "request", None), "path", "") or ""
    values = urllib.parse.parse_qs(urllib.parse.urlsplit(path).query).get("token")
    return values[0] if values else None


NO_GPU_DPR = 0.5
"""The 3D view's ``fixed_dpr`` in the URL the console prints for a browser without a GPU."""


def console_url(host: str, port: int, token: str | None = None, fixed_dpr: float | None = None) -> str:
    """The URL to open; with a token, one that hands it over (see ``client_url_token``).

    ``fixed_dpr``: the viser client's ``fixedDpr`` option, pixels drawn per CSS pixel of the 3D
    view (it otherwise adapts between 0.75 and 1): 0.5 draws a quarter of the pixels, which a
    browser without a GPU (software WebGL) renders faster (docs/console.md, Performance)."""
    shown = "127.0.0.1" if host in ("", "0.0.0.0", "::") else host
    base = f"http://{_netloc(shown, port)}/"
    query = []
    if token:
        ws = f"ws://{_netloc(shown, port)}/?token={urllib.parse.quote(token)}"
        query.append(f"websocket={urllib.parse.quote(ws, safe='')}")
    if fixed_dpr is not None:
        query.append(f"fixedDpr={fixed_dpr:g}")
    return base + ("?" + "&".join(query) if query else "")


def _netloc(host: str, port: int) -> str:
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


def _rot_z(a: float) -> np.ndarray:
    return vtf.SO3.from_z_radians(a).wxyz


def _head_wxyz(pan: float, tilt: float) -> np.ndarray:
    # pan + turns left (about z), tilt + looks down (about the head's y)
    return (vtf.SO3.from_z_radians(pan) @ vtf.SO3.from_y_radians(tilt)).wxyz


def _yaw_wxyz(a: float) -> tuple[float, float, float, float]:
    return (math.cos(a / 2), 0.0, 0.0, math.sin(a / 2))


def _flat_lines(segments: list[tuple[tuple[float, float], tuple[float, float]]], width: float, z: float):
    """Floor line segments as one flat mesh of quads (vertices, faces): one draw call for them all."""
    verts, faces = [], []
    for (x0, y0), (x1, y1) in segments:
        d = np.array([x1 - x0, y1 - y0])
        n = np.array([-d[1], d[0]]) / max(float(np.hypot(*d)), 1e-9) * width / 2
        k = len(verts)
        verts += [
            (x0 - n[0], y0 - n[1], z),
            (x1 - n[0], y1 - n[1], z),
            (x1 + n[0], y1 + n[1], z),
            (x0 + n[0], y0 + n[1], z),
        ]
        faces += [(k, k + 1, k + 2), (k, k + 2, k + 3)]
    return np.array(verts, np.float32), np.array(faces, np.uint32)


class _CheapShading:
    """The scene API with shadows off and toon materials: a live view needs neither shadows nor
    physically based shading, and both cost a browser that renders in software dearly (three.js'
    standard material lights each pixel from the environment map; a toon material from the
    default lights only, and without the map the standard one would render black)."""

    def __init__(self, scene: Any) -> None:
        self._scene = scene

    def __getattr__(self, name: str) -> Any:
        fn = getattr(self._scene, name)
        if name in ("add_box", "add_cylinder", "add_icosphere", "add_mesh_simple"):
            return functools.partial(fn, cast_shadow=False, receive_shadow=False, material="toon3")
        return fn


class _PersonSlot:
    """One tracked person: a disc on the floor, and at the head a yaw arrow, the ±2σ wedge's
    edges, a Looking ball (green L, red !L, grey unknown) and a label."""

    def __init__(self, scene: Any, k: int) -> None:
        p = f"/people/slot{k}"
        self.base = scene.add_cylinder(f"{p}/base", radius=0.22, height=0.02, color=(120, 120, 130), visible=False)
        self.head = scene.add_frame(f"{p}/head", show_axes=False, visible=False)
        self.yaw = scene.add_frame(f"{p}/head/yaw", show_axes=False)
        scene.add_box(
            f"{p}/head/yaw/shaft",
            color=(255, 140, 0),
            dimensions=(ARROW_M, 0.025, 0.025),
            position=(ARROW_M / 2, 0.0, 0.0),
        )
        scene.add_box(f"{p}/head/yaw/tip", color=(255, 90, 0), dimensions=(0.06, 0.07, 0.07), position=(ARROW_M, 0, 0))
        self.edges = []
        for side in ("left", "right"):
            f = scene.add_frame(f"{p}/head/yaw/wedge_{side}", show_axes=False)
            scene.add_box(
                f"{p}/head/yaw/wedge_{side}/bar",
                color=(255, 210, 90),
                dimensions=(WEDGE_M, 0.012, 0.012),
                position=(WEDGE_M / 2, 0.0, 0.0),
            )
            self.edges.append(f)
        self.look = scene.add_icosphere(
            f"{p}/head/looking", radius=0.055, color=LOOKING_RGB[None], position=(0.0, 0.0, 0.22)
        )
        self.label = scene.add_label(
            f"{p}/head/label",
            "",
            position=(0.0, 0.0, 0.32),
            anchor="bottom-center",
            font_screen_scale=PERSON_LABEL_SCALE,
        )
        self._shown = False
        self._sigma = -1.0
        self._text = ""
        self._looking: Any = "unset"

    def show(self, v: PersonView) -> None:
        head = v.head_m or (v.x_m, v.y_m, 1.55)
        self.base.position = (v.x_m, v.y_m, 0.01)
        self.head.position = head
        has_yaw = v.facing_rad is not None
        if has_yaw:
            self.yaw.wxyz = _yaw_wxyz(float(v.facing_rad))  # type: ignore[arg-type]
        self.yaw.visible = has_yaw
        sigma = float(v.sigma_rad or 0.0)
        if abs(sigma - self._sigma) > math.radians(0.5):
            s2 = min(2.0 * sigma, math.pi * 0.95)
            for f, sign in zip(self.edges, (1.0, -1.0), strict=True):
                f.wxyz = _yaw_wxyz(sign * s2)
                f.visible = sigma > 0
            self._sigma = sigma
        if v.looking != self._looking:
            self.look.color = LOOKING_RGB[v.looking]
            self._looking = v.looking
        text = f"P{v.person_id}" + (" (participant)" if v.participant else "")
        if v.p_looking is not None:
            text += f"  {'L' if v.looking else '!L'} {v.p_looking:.2f}"
        elif v.head_status:
            text += "  L? head not in view"  # unknown (grey ball), never !L
        if v.zone:
            text += f"  {v.zone} zone"
        if text != self._text:
            self.label.text = text
            self._text = text
        if not self._shown:
            for h in (self.base, self.head, self.look, self.label):
                h.visible = True
            self._shown = True

    def hide(self) -> None:
        if self._shown:
            self.base.visible = self.head.visible = False
            self._shown = False


def _draw_floor_and_zones(scene: Any) -> None:
    """The floor grid, Hall's proxemic zones in front of the robot and the interaction zones."""

    # Few, opaque draw calls: the browser redraws the whole scene for every update (viser renders
    # on demand, for 250 ms after each change), and a browser rendering in software pays per
    # draw call and per transparent layer. So the floor's lines are merged meshes of flat quads.
    def lines(name: str, segs: list[Any], rgb: Any, width: float, z: float) -> None:
        v, f = _flat_lines(segs, width, z)
        scene.add_mesh_simple(name, v, f, color=rgb, side="double", flat_shading=True)

    grid = [((-1.0, float(k)), (7.0, float(k))) for k in range(-4, 5)]
    grid += [((float(k), -4.0), (float(k), 4.0)) for k in range(-1, 8)]
    lines("/floor/grid", grid, GRID_RGB, 0.008, 0.001)
    rings = []
    for name, lo, hi in PROXEMIC_ZONES[:3]:  # Hall's zones in front of the robot
        a = np.radians(np.linspace(-100, 100, 41))
        pts = [(hi * math.cos(t), hi * math.sin(t)) for t in a]
        rings += list(itertools.pairwise(pts))
        scene.add_label(
            f"/zones/proxemic/{name}",
            f"{name} ({lo:g}-{hi:g} m)",
            position=(*pts[0], 0.02),
            anchor="bottom-center",
            font_screen_scale=LABEL_SCALE,
        )
    lines("/zones/proxemic/rings", rings, (140, 140, 150), 0.012, 0.004)
    for z in INTERACTION_ZONES:
        rgb = ZONE_RGB.get(z.name, (200, 200, 0))
        tint = tuple(int(255 - 0.25 * (255 - c)) for c in rgb)
        cx, w = (z.x_min_m + z.x_max_m) / 2, z.x_max_m - z.x_min_m
        scene.add_box(
            f"/zones/{z.name}/fill",
            color=tint,
            dimensions=(w, 2 * z.half_width_m, 0.002),
            position=(cx, 0.0, 0.002),
        )
        c = [(z.x_min_m, -z.half_width_m), (z.x_max_m, -z.half_width_m), (z.x_max_m, z.half_width_m)]
        c.append((z.x_min_m, z.half_width_m))
        lines(f"/zones/{z.name}/edge", [(c[i], c[(i + 1) % 4]) for i in range(4)], rgb, 0.025, 0.008)
        scene.add_label(
            f"/zones/{z.name}/label",
            f"{z.name} interaction zone",
            position=(cx, z.half_width_m, 0.02),
            anchor="bottom-center",
            font_screen_scale=LABEL_SCALE,
        )


def _draw_objects(scene: Any, objects: Mapping[str, Any]) -> None:
    """The JA objects (or any landmark), a small box and its name each."""
    for name, xyz in objects.items():
        scene.add_box(
            f"/objects/{name}", color=OBJECT_RGB.get(name, (200, 200, 200)), dimensions=(0.08,) * 3, position=xyz
        )
        scene.add_label(
            f"/objects/{name}/label",
            name.replace("_", " "),
            position=(0.0, 0.0, 0.08),
            anchor="bottom-center",
            font_screen_scale=LABEL_SCALE,
        )


def _draw_robot(scene: Any, layout: SceneLayout) -> tuple[Any, Any, Any, Any]:
    """The robot: body (when it has one), head frame with shell and gaze, and the arrows display."""
    hx, hy, hz = layout.robot_head_m
    if layout.robot_body:
        scene.add_cylinder(
            "/robot/body", radius=0.22, height=hz - 0.15, color=(190, 190, 200), position=(hx, hy, (hz - 0.15) / 2)
        )
    head = scene.add_frame("/robot/head", show_axes=False, position=(hx, hy, hz))
    head_box = scene.add_box(
        "/robot/head/shell", color=LIGHT_RGB["off"], dimensions=(0.18, 0.24, 0.16), position=(-0.05, 0.0, 0.0)
    )
    scene.add_box("/robot/head/gaze", color=(60, 60, 255), dimensions=(0.7, 0.02, 0.02), position=(0.4, 0.0, 0.0))
    scene.add_box("/robot/head/gaze_tip", color=(30, 30, 200), dimensions=(0.05, 0.06, 0.06), position=(0.75, 0, 0))
    dev = layout.device_m or (hx, hy - 0.32, hz - 0.25)
    arrows = scene.add_box("/robot/arrows", color=(60, 60, 60), dimensions=(0.04, 0.3, 0.2), position=dev)
    arrows_label = scene.add_label(
        "/robot/arrows/label",
        "arrows: off",
        position=(0.0, 0.0, 0.14),
        anchor="bottom-center",
        font_screen_scale=LABEL_SCALE,
    )
    return head, head_box, arrows, arrows_label


class LiveScene:
    """The live 3D view in one browser's scene (``client.scene``), updated with ``update``."""

    def __init__(self, scene: Any, layout: SceneLayout, point_size_m: float = 0.012) -> None:
        scene = _CheapShading(scene)
        self.scene = scene
        self.layout = layout
        scene.set_up_direction("+z")

        _draw_floor_and_zones(scene)
        _draw_objects(scene, layout.objects)
        self.head, self.head_box, self.arrows, self.arrows_label = _draw_robot(scene, layout)
        # One colour for the whole cloud, set once: viser's browser client builds a new point material,
        # and compiles its shader again, whenever a cloud's colours change, i.e. at every frame of a
        # camera-coloured cloud (the colour image is beside the view). Lights cast no shadows: with
        # no shadow casters the shadow passes draw nothing, at the cost of a pass per frame. No
        # environment map: the toon materials do not use it.
        scene.configure_default_lights(enabled=True, cast_shadow=False)
        scene.configure_environment_map(hdri=None)
        empty = np.zeros((1, 3), np.float32)
        self.cloud = scene.add_point_cloud(
            "/sensor/cloud", empty, CLOUD_RGB, point_size=point_size_m, point_shape="square"
        )
        self.slots = [_PersonSlot(scene, k) for k in range(MAX_PEOPLE)]
        self._display: tuple[str, bool] | None = None
        self._lights = ""
        self._head: tuple[float, float] | None = None
        self._capacity = 0
        self.frames = 0

    def _padded(self, pts: np.ndarray) -> np.ndarray:
        """``pts`` at a length that only grows (the rest: copies of its first point, drawn where it is).
        viser's client reallocates a cloud's buffers whenever its length changes, and a depth frame's
        valid pixels differ from frame to frame: a browser without a GPU then spends most of its time
        on the cloud (measured: ~30 % of its main thread in long tasks)."""
        n = len(pts)
        if n > self._capacity:
            self._capacity = -(-n // CLOUD_BLOCK) * CLOUD_BLOCK
        if n == 0 or n == self._capacity:
            return pts if n else np.zeros((self._capacity or 1, 3), np.float32)
        out = np.empty((self._capacity, 3), np.float32)
        out[:n] = pts
        out[n:] = pts[0]
        return out

    def update(self, f: SceneFrame, cloud: bool = True) -> None:
        """Show one frame (call inside ``client.atomic()`` so the browser applies it at once);
        ``cloud`` False: all of it but its point cloud (the last one stays)."""
        if cloud:
            self.cloud.points = self._padded(f.points_m)
        self.update_robot(f)
        people = sorted(f.people, key=lambda p: (not p.participant, p.person_id))[:MAX_PEOPLE]
        for slot, person in zip(self.slots, people, strict=False):
            slot.show(person)
        for slot in self.slots[len(people) :]:
            slot.hide()
        self.frames += 1

    def update_robot(self, f: SceneFrame) -> None:
        """Show the robot as it is in ``f`` (its head pose, lights and arrows) and nothing else."""
        head = (f.head_pan_rad, f.head_tilt_rad)
        if head != self._head:  # unchanged, it would only make the browser draw again
            self.head.wxyz = _head_wxyz(*head)
            self._head = head
        if f.lights != self._lights:
            self.head_box.color = LIGHT_RGB.get(f.lights, LIGHT_RGB["off"])
            self._lights = f.lights
        if (f.display_mode, f.display_lit) != self._display:
            self.arrows.color = (40, 220, 70) if f.display_lit else (60, 60, 60)
            self.arrows_label.text = f"arrows: {f.display_mode}"
            self._display = (f.display_mode, f.display_lit)
