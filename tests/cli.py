"""Running the `gazewoz` command as a user would, for the tests of its subcommands."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from .conftest import ROOT


def gazewoz(*args: str | Path) -> subprocess.CompletedProcess[str]:
    """``gazewoz ARGS...`` in a fresh interpreter from the repository root: exit code, stdout, stderr."""
    return subprocess.run([sys.executable, "-m", "gazewoz", *map(str, args)], cwd=ROOT, capture_output=True, text=True)
