"""Reading configuration TOML (protocols, cue libraries) strictly: typed fields, unknown keys refused.

``tomllib`` only builds plain data (no code runs), so a file from anyone is safe to parse. Every
problem raises ``ValueError`` with one line that names the file and the place in it.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any, NoReturn

NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")
"""Ids of stages and conditions, choice values: no spaces, so they read well in CSV and events."""
IDENT_RE = re.compile(r"^[a-z][a-z0-9_]*$")
"""Cue, choice and event names: lower-case identifiers."""
SLUG_RE = re.compile(r"^[a-z0-9][a-z0-9_-]*$")
"""Names of protocols and cue libraries (``ch4-gaze``)."""


def read_toml(path: Path) -> dict[str, Any]:
    """The file's top-level table; a missing, unreadable or malformed file is a one-line ValueError."""
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise ValueError(f"{path}: cannot read: {e.strerror or e}") from None
    try:
        return tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{path}: not valid TOML: {e}") from None


def builtin_files(folder: str) -> dict[str, Path]:
    """The package's built-in ``pipelines/<folder>/*.toml`` files by name (the file's stem)."""
    d = resources.files("pipelines").joinpath(*folder.split("/"))
    files = sorted((p for p in d.iterdir() if p.name.endswith(".toml")), key=lambda p: p.name.removesuffix(".toml"))
    return {p.name.removesuffix(".toml"): Path(str(p)) for p in files}


def resolve(name_or_path: str | Path, builtins: Mapping[str, Path], what: str) -> Path:
    """A built-in's file by name, or the path given (anything that looks like a file is taken as one)."""
    s = str(name_or_path)
    if isinstance(name_or_path, Path) or s.endswith(".toml") or "/" in s or Path(s).exists():
        return Path(s)
    if s in builtins:
        return builtins[s]
    raise ValueError(f"no built-in {what} '{s}' (built in: {', '.join(builtins) or 'none'}; or give a .toml file)")


def _type_name(value: Any) -> str:
    return {
        bool: "a boolean",
        int: "an integer",
        float: "a number",
        str: "a string",
        list: "a list",
        dict: "a table",
    }.get(type(value), type(value).__name__)


class Table:
    """A TOML table being read. Each getter marks its key as known; ``done`` refuses the rest."""

    def __init__(self, data: Any, where: str) -> None:
        self.where = where
        if not isinstance(data, Mapping):
            self.fail(f"expected a table, got {_type_name(data)}")
        self.data: Mapping[str, Any] = data
        self._known: list[str] = []

    def fail(self, message: str) -> NoReturn:
        raise ValueError(f"{self.where}: {message}" if self.where else message)

    def _get(self, key: str, required: bool) -> Any:
        self._known.append(key)
        if key not in self.data and required:
            self.fail(f"missing required key '{key}'")
        return self.data.get(key)

    def text(self, key: str, default: str | None = None, pattern: re.Pattern[str] | None = None) -> str:
        v = self._get(key, default is None)
        if v is None:
            return default  # type: ignore[return-value]
        if not isinstance(v, str):
            self.fail(f"'{key}' must be a string, got {_type_name(v)}")
        if pattern is not None and not pattern.match(v):
            self.fail(f"'{key}' = {v!r} is not a valid name (letters, digits, _ . + -)")
        return v

    def number(self, key: str, default: float | None = None, required: bool = False) -> float | None:
        v = self._get(key, required)
        if v is None:
            return default
        if isinstance(v, bool) or not isinstance(v, int | float):
            self.fail(f"'{key}' must be a number, got {_type_name(v)}")
        return float(v)

    def integer(self, key: str, default: int | None = None) -> int | None:
        v = self._get(key, False)
        if v is None:
            return default
        if isinstance(v, bool) or not isinstance(v, int):
            self.fail(f"'{key}' must be an integer, got {_type_name(v)}")
        return v

    def strings(self, key: str, required: bool = False, pattern: re.Pattern[str] | None = None) -> tuple[str, ...]:
        v = self._get(key, required)
        if v is None:
            return ()
        if isinstance(v, str):  # `cues = "stop"` for one: accept, as a list of one
            v = [v]
        if not isinstance(v, list) or not all(isinstance(s, str) for s in v):
            self.fail(f"'{key}' must be a list of strings")
        for s in v:
            if pattern is not None and not pattern.match(s):
                self.fail(f"'{key}': {s!r} is not a valid name")
        return tuple(v)

    def table(self, key: str) -> Table | None:
        v = self._get(key, False)
        return None if v is None else Table(v, self._sub(key))

    def tables(self, key: str, required: bool = False) -> list[Table]:
        """An array of tables (``[[key]]``)."""
        v = self._get(key, required)
        if v is None:
            return []
        if not isinstance(v, list) or not all(isinstance(t, Mapping) for t in v):
            self.fail(f"'{key}' must be an array of tables ([[{key}]])")
        return [Table(t, self._sub(f"{key}[{i}]")) for i, t in enumerate(v)]

    def raw(self, key: str) -> Any:
        return self._get(key, False)

    def _sub(self, key: str) -> str:
        return f"{self.where}: {key}" if self.where else key

    def done(self) -> None:
        unknown = [k for k in self.data if k not in self._known]
        if unknown:
            allowed = ", ".join(dict.fromkeys(self._known))
            self.fail(f"unknown key '{unknown[0]}' (allowed: {allowed})")
