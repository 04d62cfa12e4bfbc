"""The project's own rules: layering, one importer per library, ruff clean, help everywhere."""

from __future__ import annotations

import ast
import subprocess
import sys

import pytest

from .conftest import ROOT

PACKAGES = ["pipelines", "woz", "viewer", "coding"]


def _imports(path: str) -> set[str]:
    tree = ast.parse((ROOT / path).read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def _sources() -> list[str]:
    return [str(p.relative_to(ROOT)) for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))]


@pytest.mark.parametrize("library", ["mcap", "viser", "rerun"])
def test_one_module_imports_each_io_library(library: str) -> None:
    users = [p for p in _sources() if library in _imports(p)]
    assert len(users) <= 1, f"{library} is imported by {users}"
    if library == "mcap":
        assert users == ["pipelines/session/_mcap.py"]


def test_pipelines_is_a_pure_core() -> None:
    for path in _sources():
        if path.startswith("pipelines/"):
            assert not _imports(path) & {"viser", "rerun", "woz", "coding", "viewer"}, path
    code = "import sys, pipelines.messages, pipelines.session; print(sorted({'viser','rerun'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_viewer_is_shared_by_the_console_and_the_workstation() -> None:
    """viewer/ is beneath both woz/ and coding/: it imports neither (the tree reads as the data flow)."""
    for path in _sources():
        if path.startswith("viewer/"):
            assert not _imports(path) & {"woz", "coding"}, path


def test_ruff_clean() -> None:
    r = subprocess.run([sys.executable, "-m", "ruff", "check", "."], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def _commands() -> list[list[str]]:
    sys.path.insert(0, str(ROOT))
    from woz.cli import build_parser

    out: list[list[str]] = []

    def walk(parser, prefix: list[str]) -> None:
        out.append(prefix)
        for action in parser._actions:
            if action.__class__.__name__ == "_SubParsersAction":
                for name, sub in action.choices.items():
                    walk(sub, [*prefix, name])

    walk(build_parser(), [])
    return out


@pytest.mark.parametrize("command", _commands(), ids=lambda c: " ".join(c) or "gazewoz")
def test_every_command_has_help(command: list[str]) -> None:
    r = subprocess.run([sys.executable, "-m", "woz.cli", *command, "--help"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0 and "usage: gazewoz" in r.stdout and len(r.stdout.splitlines()) >= 5, r.stderr
