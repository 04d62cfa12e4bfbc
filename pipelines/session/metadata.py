"""Session metadata: who, which protocol and condition, which seed, which software, when."""

from __future__ import annotations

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
    extra: Mapping[str, str] = field(default_factory=dict)
    """Further study-specific key/value pairs, kept as given."""

    def to_record(self) -> dict[str, str]:
        rec = {f.name: "" if getattr(self, f.name) is None else str(getattr(self, f.name)) for f in fields(self)}
        del rec["extra"]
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
        return cls(**kw, extra={k: v for k, v in rec.items() if k not in names})  # type: ignore[arg-type]
