"""The cue library's grid (how the console lays out the cue buttons) and the protocol's event
markers: their defaults, their layout, and a bad file refused in one line naming the place (exit 2
from the command line)."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import pytest

from pipelines.study.cue_grid import CueGrid
from pipelines.study.cues import FREE_LINE, builtin_cue_libraries, load_cues, parse_cues
from pipelines.study.protocol import DEFAULT_MARKERS, Marker, builtin_protocols, load_protocol, parse_protocol

from .cli import gazewoz


def _library(**grid: Any) -> dict[str, Any]:
    data = tomllib.loads(builtin_cue_libraries()["default"].read_text())
    if grid:
        data["grid"] = grid
    return data


def test_no_grid_lays_the_cues_out_one_a_row_in_the_librarys_order() -> None:
    lib = load_cues("default")
    assert lib.grid == CueGrid()
    assert lib.grid.layout(lib.names) == tuple((n,) for n in lib.names)


def test_a_grid_places_its_rows_first_then_the_rest_columns_to_a_row() -> None:
    lib = parse_cues(_library(columns=2, rows=[["ja_right", "ja_left"], ["pi_static"]]), "g.toml")
    names = ("mutual_gaze", "ja_left", "ja_right", "ch4_is", "ch4_ac", "pi_static", "pi_dynamic")
    assert lib.grid.layout(names) == (
        ("ja_right", "ja_left"),
        ("pi_static",),
        ("mutual_gaze", "ch4_is"),
        ("ch4_ac", "pi_dynamic"),
    )
    # a row keeps only the cues asked for (the console leaves out STOP and the neutral pose); an empty one goes
    assert lib.grid.layout(("ja_left", "ch4_is")) == (("ja_left",), ("ch4_is",))


@pytest.mark.parametrize(
    ("grid", "message"),
    [
        ({"rows": [["ja_left", "nope"]]}, "g.toml: grid: no cue 'nope' in this library"),
        ({"rows": [["ja_left"], ["ja_left"]]}, "g.toml: grid: cue 'ja_left' is placed twice"),
        ({"rows": [[]]}, "g.toml: grid: a row is empty"),
        ({"rows": "ja_left"}, "g.toml: grid: 'rows' must be a list of lists of cue names"),
        ({"columns": 0}, "g.toml: grid: columns must be 1-6, got 0"),
        ({"columns": "2"}, "g.toml: grid: 'columns' must be an integer, got a string"),
        ({"cols": 2}, "g.toml: grid: unknown key 'cols' (allowed: columns, rows)"),
    ],
)
def test_a_bad_grid_is_refused_in_one_line_naming_its_place(grid: dict[str, Any], message: str) -> None:
    with pytest.raises(ValueError) as e:
        parse_cues(_library(**grid), "g.toml")
    assert str(e.value) == message


def test_a_library_cue_needs_a_key_and_may_not_take_the_typed_lines_name() -> None:
    data = _library()
    data["cues"][0]["hotkey"] = ""
    with pytest.raises(ValueError, match=r"^g.toml: cue 'mutual_gaze': hotkey is empty"):
        parse_cues(data, "g.toml")
    data = _library()
    data["cues"][0]["name"] = FREE_LINE
    with pytest.raises(ValueError, match="is kept for the line a wizard types"):
        parse_cues(data, "g.toml")


def _protocol(markers: Any) -> dict[str, Any]:
    data = tomllib.loads(builtin_protocols()["ch6-box-choice"].read_text())
    data["markers"] = markers
    return data


def test_markers_default_to_nine_on_shift_digits_and_free_digits_fill_in() -> None:
    assert load_protocol("ch6-box-choice").markers == DEFAULT_MARKERS
    assert [(m.label, m.key) for m in DEFAULT_MARKERS] == [(f"marker {k}", str(k)) for k in range(1, 10)]
    p = parse_protocol(_protocol([{"label": "smiles"}, {"label": "looks away", "key": "1"}, {"label": "x"}]), "p.toml")
    assert p.markers == (Marker("smiles", "2"), Marker("looks away", "1"), Marker("x", "3"))


@pytest.mark.parametrize(
    ("markers", "message"),
    [
        ([{"label": "a", "key": "x"}], "p.toml: markers[0]: marker 'a': key 'x' must be one digit, 0-9"),
        ([{"label": "a"}, {"label": "a"}], "p.toml: markers: label 'a' is used twice"),
        ([{"label": "a", "key": "1"}, {"label": "b", "key": "1"}], "p.toml: markers: key '1' is used twice"),
        ([{"label": ""}], "p.toml: markers[0]: marker label '' must be 1-40 characters"),
        ([{"key": "1"}], "p.toml: markers[0]: missing required key 'label'"),
        ([{"label": "a", "colour": "red"}], "p.toml: markers[0]: unknown key 'colour' (allowed: label, key)"),
        ([{"label": str(k)} for k in range(11)], "p.toml: markers[0]: at most 10 markers"),
        ("smiles", "p.toml: 'markers' must be an array of tables ([[markers]])"),
    ],
)
def test_bad_markers_are_refused_in_one_line_naming_their_place(markers: Any, message: str) -> None:
    with pytest.raises(ValueError) as e:
        parse_protocol(_protocol(markers), "p.toml")
    assert str(e.value).startswith(message), str(e.value)


def test_the_console_refuses_a_bad_cue_library_or_protocol_file_in_one_line(tmp_path: Path) -> None:
    cues = tmp_path / "cues.toml"
    cues.write_text(builtin_cue_libraries()["default"].read_text() + '\n[grid]\nrows = [["ja_left", "nope"]]\n')
    protocol = tmp_path / "p.toml"
    protocol.write_text(builtin_protocols()["ch6-box-choice"].read_text() + '\n[[markers]]\nlabel = "a"\nkey = "q"\n')
    for args, message in (
        (["--cues", cues], f"{cues}: grid: no cue 'nope' in this library"),
        (["--protocol", protocol], f"{protocol}: markers[0]: marker 'a': key 'q' must be one digit"),
    ):
        r = gazewoz("woz", "--record-dir", tmp_path / "rec", "--port", "0", *args)
        assert r.returncode == 2, r.stderr
        assert message in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "rec").exists()
