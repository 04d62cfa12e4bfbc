"""How the console lays out a cue library's buttons: the library's optional ``[grid]`` (see
``pipelines.study.cues`` for the file's format)."""

from __future__ import annotations

from dataclasses import dataclass

from pipelines._toml import Table

MAX_GRID_COLUMNS = 6  # buttons to a row the console's side panel holds


@dataclass(frozen=True)
class CueGrid:
    """How the console lays out the cue buttons: ``rows`` of cue names first, then every other cue
    in the library's order, ``columns`` to a row (no grid given: one cue a row, the library's order)."""

    rows: tuple[tuple[str, ...], ...] = ()
    columns: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "rows", tuple(tuple(r) for r in self.rows))
        if not 1 <= self.columns <= MAX_GRID_COLUMNS:
            raise ValueError(f"grid: columns must be 1-{MAX_GRID_COLUMNS}, got {self.columns}")
        placed = [n for r in self.rows for n in r]
        if any(not r for r in self.rows):
            raise ValueError("grid: a row is empty")
        if any(len(r) > MAX_GRID_COLUMNS for r in self.rows):
            raise ValueError(f"grid: a row has more than {MAX_GRID_COLUMNS} cues")
        dup = next((n for n in placed if placed.count(n) > 1), None)
        if dup is not None:
            raise ValueError(f"grid: cue '{dup}' is placed twice")

    def layout(self, names: tuple[str, ...]) -> tuple[tuple[str, ...], ...]:
        """The rows of buttons for the cues ``names`` (in the library's order): the given rows (with
        only those of ``names``), then the others ``columns`` to a row."""
        wanted = set(names)
        rows = [kept for r in self.rows if (kept := tuple(n for n in r if n in wanted))]
        placed = {n for r in self.rows for n in r}
        rest = [n for n in names if n not in placed]
        rows += [tuple(rest[i : i + self.columns]) for i in range(0, len(rest), self.columns)]
        return tuple(rows)


def grid_from(t: Table | None) -> CueGrid:
    """A library's grid from its `[grid]` table (None: the default); ValueError naming the place."""
    if t is None:
        return CueGrid()
    columns = t.integer("columns", 1)
    rows = t.raw("rows")
    t.done()
    if rows is None:
        rows = []
    if not isinstance(rows, list) or not all(isinstance(r, list) and all(isinstance(n, str) for n in r) for r in rows):
        t.fail("'rows' must be a list of lists of cue names")
    try:
        return CueGrid(tuple(tuple(r) for r in rows), 1 if columns is None else columns)
    except ValueError as e:
        t.fail(str(e).removeprefix("grid: "))
