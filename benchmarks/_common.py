"""What the benchmarks share: the row of the suite's table, pinning to one core, the machine, and
the code trees a side-by-side run compares."""

from __future__ import annotations

import contextlib
import os
import platform
import subprocess
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Row:
    """One figure of ``python -m benchmarks``, with what it was measured against in the same run."""

    bench: str
    measure: str
    value: float
    unit: str
    versus: str = ""
    """The figure it is compared with, measured side by side (e.g. "deprojection 1.2 ms")."""
    ratio: float | None = None
    """value / that figure (or as ``versus`` says)."""
    note: str = ""
    """A target, or how the figure was taken."""

    @property
    def value_text(self) -> str:
        return f"{fmt(self.value)} {self.unit}".strip()

    @property
    def ratio_text(self) -> str:
        return "" if self.ratio is None else f"{fmt(self.ratio)}×"


def fmt(x: float) -> str:
    """Three significant figures, without an exponent for everyday sizes."""
    if x != x:  # NaN
        return "–"
    a = abs(x)
    if a >= 100:
        return f"{x:,.0f}"
    if a >= 10:
        return f"{x:.1f}"
    if a >= 1:
        return f"{x:.2f}"
    if a >= 0.001 or a == 0:
        return f"{x:.3g}"
    return f"{x:.1e}"


@contextlib.contextmanager
def one_core() -> Iterator[None]:
    """Pin this process to its first CPU for a single-core figure, then give the others back
    (the suite runs multi-worker benchmarks in the same process afterwards)."""
    if not hasattr(os, "sched_setaffinity"):
        yield
        return
    before = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(before)})
    try:
        yield
    finally:
        os.sched_setaffinity(0, before)


def machine() -> dict[str, str]:
    """CPU model, cores, memory, Python and OS of this machine."""
    cpu = platform.processor() or platform.machine()
    mem = ""
    with contextlib.suppress(OSError):
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    with contextlib.suppress(OSError, ValueError, IndexError):
        for line in open("/proc/meminfo"):
            if line.startswith("MemTotal"):
                mem = f"{int(line.split()[1]) / 1024**2:.1f} GiB"
                break
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    os_name = platform.platform()
    with contextlib.suppress(OSError):
        release = dict(
            line.rstrip().split("=", 1) for line in open("/etc/os-release") if "=" in line and not line.startswith("#")
        )
        os_name = f"{release.get('PRETTY_NAME', '').strip(chr(34))}, Linux {platform.release()}"
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg()) if hasattr(os, "getloadavg") else "?"
    return {
        "CPU": cpu,
        "cores": f"{os.cpu_count()} ({usable} usable by this process)",
        "RAM": mem or "?",
        "Python": f"{platform.python_version()} ({platform.python_implementation()})",
        "OS": os_name,
        "load average at start (1, 5, 15 min)": load,
    }


@contextlib.contextmanager
def code_trees(baseline: str | None) -> Iterator[dict[str, Path]]:
    """{which: source tree} to measure side by side: this checkout, and with ``baseline`` (a git
    revision) that revision's code first, in a temporary worktree removed afterwards."""
    if baseline is None:
        yield {"this code": ROOT}
        return
    with tempfile.TemporaryDirectory() as d:
        tree = Path(d) / "baseline"
        cmd = ["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), baseline]
        subprocess.run(cmd, check=True, capture_output=True)
        try:
            yield {f"at {baseline}": tree, "this code": ROOT}
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], check=False)
