"""Recovery of unfinished or damaged session files into new, finished and indexed ones."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ._mcap import salvage, write_salvage
from .errors import SessionError
from .metadata import software_version


@dataclass(frozen=True)
class RecoveryReport:
    out: Path
    messages: int
    first_ns: int
    last_ns: int
    lost_bytes: int
    skipped_chunks: int

    @property
    def duration_s(self) -> float:
        return (self.last_ns - self.first_ns) / 1e9


def recover_session(src: str | Path, out: str | Path) -> RecoveryReport:
    """Write every intact message of ``src`` to a new session ``out``; ``src`` is left as it is."""
    src, out = Path(src), Path(out)
    if not src.is_file():
        raise SessionError(f"{src}: no such file")
    if out.exists():
        raise SessionError(f"{out}: already exists; choose another --out")
    if out.resolve() == src.resolve():
        raise SessionError(f"{src}: recovery never overwrites the original; choose another --out")
    try:
        s = salvage(src)
    except OSError as e:
        raise SessionError(f"{src}: cannot read ({e.strerror})") from None
    if not s.channels:
        raise SessionError(f"{src}: nothing to recover (no complete channel or message records)")
    times = [m[2] for m in s.messages]
    written = write_salvage(
        s,
        out,
        library=f"gazewoz {software_version()}",
        extra_metadata={
            "source": str(src),
            "source_bytes": str(s.total_bytes),
            "lost_bytes": str(s.total_bytes - s.good_bytes),
            "skipped_chunks": str(s.skipped_chunks),
            "recovered_messages": str(len(s.messages)),
        },
    )
    return RecoveryReport(
        out, written, min(times, default=0), max(times, default=0), s.total_bytes - s.good_bytes, s.skipped_chunks
    )
