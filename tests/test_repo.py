"""The project's own rules: layering, one importer per library, ruff clean, help everywhere."""

from __future__ import annotations

import ast
import subprocess
import sys

import pytest

from .conftest import ROOT

PACKAGES = ["pipelines", "woz", "viewer", "coding"]

# The layers, lowest first. A module may import only from its own unit or a lower layer; units that
# share a layer never import each other (woz/ and coding/ are two apps; sim/, read/ are peers).
# ``gazewoz.py`` (the composition root) is the only module above both apps.
LAYERS: list[set[str]] = [
    {"pipelines.messages", "pipelines.angles", "pipelines._toml", "pipelines.errors", "pipelines.robot_model"},
    {"pipelines.annotation"},  # schemes and codes: plain data that sessions' sidecars hold
    {"pipelines.session"},  # the only file I/O
    {"pipelines.sim", "pipelines.read"},  # the synthetic world; Read (depth -> L/!L)
    {"pipelines.study"},  # Elicit: protocols, cues, the gate on Read's output
    {"pipelines.analysis"},  # measures from sessions and codes
    {"pipelines.batch", "pipelines.cli"},  # tasks over sessions; the command-line conventions
    {"viewer"},  # the viser and Rerun adapters, figures
    {"woz", "coding"},  # the two apps
    {"gazewoz"},  # the composition root
]
LAYER = {unit: i for i, units in enumerate(LAYERS) for unit in units}
OURS = {"pipelines", "woz", "viewer", "coding", "gazewoz"}


def _module(path: str) -> list[str]:
    parts = path.removesuffix(".py").split("/")
    return parts[:-1] if parts[-1] == "__init__" else parts


def _imported_modules(path: str) -> set[str]:
    """Every module ``path`` imports (at top level, in functions, under TYPE_CHECKING), relative ones resolved."""
    package = _module(path) if path.endswith("__init__.py") else _module(path)[:-1]
    out = set()
    for node in ast.walk(ast.parse((ROOT / path).read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else []
            module = ".".join([*base, *([node.module] if node.module else [])])
            # `from pipelines import stats` imports pipelines.stats
            out |= {f"{module}.{a.name}" for a in node.names} if node.module in {"pipelines", None} else {module}
    return out


def _unit(module: str) -> str:
    parts = module.split(".")
    return ".".join(parts[:2]) if parts[0] == "pipelines" and len(parts) > 1 else parts[0]


def _imports(path: str) -> set[str]:
    return {m.split(".")[0] for m in _imported_modules(path)}


def _sources() -> list[str]:
    files = [str(p.relative_to(ROOT)) for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))]
    return [*files, "gazewoz.py"]


def _edges() -> list[tuple[str, str]]:
    edges = []
    for path in _sources():
        here = ".".join(_module(path))
        for module in _imported_modules(path):
            if module.split(".")[0] in OURS and _unit(module) != _unit(here):
                edges.append((here, module))
    return edges


def test_every_unit_has_a_layer() -> None:
    units = {_unit(".".join(_module(p))) for p in _sources()} - {"pipelines"}
    assert units <= set(LAYER), f"not in LAYERS: {sorted(units - set(LAYER))}"


def test_imports_follow_the_layers() -> None:
    """Every import points down the layers: the core never reaches up, the apps never into each other."""
    wrong = [
        f"{a} imports {b} ({_unit(a)} is layer {LAYER.get(_unit(a))}, {_unit(b)} is layer {LAYER.get(_unit(b))})"
        for a, b in _edges()
        if _unit(b) != "pipelines" and LAYER.get(_unit(b), 99) >= LAYER.get(_unit(a), -1)
    ]
    assert not wrong, "imports against the layers:\n" + "\n".join(sorted(wrong))


def test_the_layer_test_sees_a_wrong_edge(tmp_path) -> None:
    """The rule names an app importing the other app, and the core importing an app."""
    edges = [("coding.cli", "woz.robot"), ("pipelines.read.s1_points", "viewer.frame"), ("woz.cli", "pipelines.cli")]
    bad = [(a, b) for a, b in edges if LAYER[_unit(b)] >= LAYER[_unit(a)]]
    assert bad == edges[:2]


@pytest.mark.parametrize("library", ["mcap", "viser", "rerun"])
def test_one_module_imports_each_io_library(library: str) -> None:
    users = [p for p in _sources() if library in _imports(p)]
    assert len(users) <= 1, f"{library} is imported by {users}"
    if library == "mcap":
        assert users == ["pipelines/session/_mcap.py"]


def test_pipelines_is_a_pure_core() -> None:
    for path in _sources():
        if path.startswith("pipelines/"):
            assert not _imports(path) & {"viser", "rerun", "woz", "coding", "viewer", "gazewoz"}, path
    code = "import sys, pipelines.messages, pipelines.session; print(sorted({'viser','rerun'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_ruff_clean() -> None:
    r = subprocess.run([sys.executable, "-m", "ruff", "check", "."], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def _commands() -> list[list[str]]:
    sys.path.insert(0, str(ROOT))
    from gazewoz import build_parser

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
    r = subprocess.run([sys.executable, "-m", "gazewoz", *command, "--help"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0 and "usage: gazewoz" in r.stdout and len(r.stdout.splitlines()) >= 5, r.stderr
