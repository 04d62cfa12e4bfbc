"""Session metadata: who, which protocol and condition, which seed, which software, when, and the
scene's landmarks (the study's objects and the robot) where they are known."""

from __future__ import annotations

import json
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from functools import cache
from importlib.metadata import PackageNotFoundError, version


@cache
def software_version() -> str:
    try:
        return version("gazewoz")
    except PackageNotFoundError:
        return "0+unknown"


Point = tuple[float, float, float]


@dataclass(frozen=True)
class SceneLayout:
    """The fixed part of a recording's scene, in the robot's base frame (REP-103, floor at z = 0)."""

    objects: dict[str, Point] = field(default_factory=dict)
    """The objects of the study (``left_object``, ``right_object``), base frame."""
    robot_head_m: Point = (0.0, 0.0, 1.25)
    robot_body: bool = True
    """Draw the robot's body (False for a sensor on a pole, as in ch.7)."""
    device_m: Point | None = None
    """Where the passenger-information arrows are (None: on the robot)."""

    def to_json(self) -> str:
        return json.dumps(
            {
                "objects": {k: list(v) for k, v in self.objects.items()},
                "robot_head_m": list(self.robot_head_m),
                "robot_body": self.robot_body,
                "device_m": None if self.device_m is None else list(self.device_m),
            },
            sort_keys=True,
        )

    @classmethod
    def from_json(cls, text: str) -> SceneLayout:
        """The layout ``to_json`` wrote; ValueError if ``text`` is not one."""
        try:
            d = json.loads(text)
            device = d.get("device_m")
            return cls(
                {str(k): _point(v) for k, v in d.get("objects", {}).items()},
                _point(d.get("robot_head_m", cls.robot_head_m)),
                bool(d.get("robot_body", True)),
                None if device is None else _point(device),
            )
        except (AttributeError, TypeError, ValueError) as e:
            raise ValueError(f"not a scene layout: {e}") from None


def _point(v: object) -> Point:
    x, y, z = (float(c) for c in v)  # type: ignore[attr-defined]
    return (x, y, z)


@dataclass(frozen=True)
class SessionMetadata:
    """The ``session`` metadata record of a session file (MCAP metadata values are strings)."""

    session_id: str = ""
    """Unique to one recording (a UUID), given by the writer when the session is recorded or
    imported; empty in files recorded before gazewoz gave one (``Session.session_id`` then names
    the file by its content). Sidecars and exports carry it, so codes never cross sessions."""
    participant_id: str = ""
    protocol: str = ""
    condition: str = ""
    seed: int | None = None
    source: str = "live"
    """Where the data comes from: ``live``, ``sim:<scenario>``, ``import:<file>``."""
    start_time_ns: int = field(default_factory=time.time_ns)
    software_version: str = field(default_factory=software_version)
    notes: str = ""
    landmarks: SceneLayout | None = None
    """The scene's objects and robot, written at record time (stored as JSON); None where they are
    not known (a recording of an unknown room, or a file recorded before sessions held them)."""
    extra: Mapping[str, str] = field(default_factory=dict)
    """Further study-specific key/value pairs, kept as given."""

    def to_record(self) -> dict[str, str]:
        rec = {f.name: "" if getattr(self, f.name) is None else str(getattr(self, f.name)) for f in fields(self)}
        del rec["extra"]
        if self.landmarks is None:
            del rec["landmarks"]  # unknown: the record stays as files without landmarks have it
        else:
            rec["landmarks"] = self.landmarks.to_json()
        clash = set(self.extra) & set(rec)
        if clash:
            raise ValueError(f"extra metadata keys clash with standard ones: {sorted(clash)}")
        rec.update({str(k): str(v) for k, v in self.extra.items()})
        return rec

    @classmethod
    def from_record(cls, rec: Mapping[str, str]) -> SessionMetadata:
        names = {f.name for f in fields(cls)} - {"extra"}
        kw: dict[str, object] = {k: v for k, v in rec.items() if k in names}
        try:
            kw["seed"] = int(rec["seed"]) if rec.get("seed") else None
            kw["start_time_ns"] = int(rec.get("start_time_ns") or 0)
        except ValueError:
            kw["seed"], kw["start_time_ns"] = None, 0
        try:
            kw["landmarks"] = SceneLayout.from_json(rec["landmarks"]) if rec.get("landmarks") else None
        except ValueError:
            kw["landmarks"] = None  # unreadable: as if not recorded (the viewer then falls back)
        return cls(**kw, extra={k: v for k, v in rec.items() if k not in names})  # type: ignore[arg-type]
