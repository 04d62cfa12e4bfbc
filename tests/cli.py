"""Running the `gazewoz` command as a user would, for the tests of its subcommands."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from .conftest import ROOT


def gazewoz(*args: str | Path) -> subprocess.CompletedProcess[str]:
    """``gazewoz ARGS...`` in a fresh interpreter from the repository root: exit code, stdout, stderr."""
    return subprocess.run([sys.executable, "-m", "gazewoz", *map(str, args)], cwd=ROOT, capture_output=True, text=True)


def assert_refused(
    main: Callable[[list[str]], int], cases: Sequence[tuple[list[str], str]], folder: Path, capsys: Any
) -> None:
    """Each ``(argv, message)``: exit 2, one line on stderr that holds ``message`` (no traceback), and
    nothing new in ``folder``."""
    for argv, message in cases:
        before = sorted(p.name for p in folder.iterdir())
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and message in err and "Traceback" not in err, (argv, err)
        assert sorted(p.name for p in folder.iterdir()) == before  # nothing written
