"""Writing a file so that it is whole or not there: a temp file in the same folder, fsync, rename.

A crash, a power cut or a failing writer leaves the old file or the new one, never half of one
(sidecars, exports, batch outputs and their manifests, analysis tables and figures).
"""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO

from pipelines.session.errors import SessionError


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temp path in ``path``'s folder to write, by any means (a library that writes files by name);
    on leaving the block it is fsynced and renamed onto ``path``; on an exception it is removed.

    The temp file is created empty with mode 0o666 (less the umask), so the result has the usual
    permissions.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.partial")
    try:
        os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
    except OSError as e:
        raise SessionError(f"{path}: cannot write ({e.strerror})") from None
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    try:  # the rename itself survives a power cut only once the folder is synced
        dfd = os.open(path.parent, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dfd)
    except OSError:
        pass
    finally:
        os.close(dfd)


def atomic_write(path: str | Path, write: Callable[[IO[bytes]], None]) -> None:
    """Write ``path`` through ``write(binary_file)``: temp file in the same folder, fsync, os.replace
    (``atomic_path``); the temp file is removed if ``write`` fails."""
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        write(f)
