"""The estimates CSV: every person in every depth frame, one row each (``hye estimate``, ``batch estimate``).

Columns (``CSV_COLUMNS``): t_ns, frame, person, x_m, y_m (sensor frame), yaw_deg, yaw_std_deg,
looking (1/0), p_looking, target, fine_deg, fpye_deg, fpye_prime_deg, head_status. An empty cell
is "not available": a head the camera does not see whole has no yaw, looking, p_looking or
target (``head_status`` says why); fine_deg is empty where the fine estimator did not operate;
target is empty without landmarks. A frame with nobody in it gives no row.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from pipelines.errors import UserError
from pipelines.messages import DepthFrame
from pipelines.read.perception import Landmarks, read
from pipelines.read.pipeline import Estimate, Models

CSV_COLUMNS = [
    "t_ns",
    "frame",
    "person",
    "x_m",
    "y_m",
    "yaw_deg",
    "yaw_std_deg",
    "looking",
    "p_looking",
    "target",
    "fine_deg",
    "fpye_deg",
    "fpye_prime_deg",
    "head_status",
]


def _cell(v: Any, fmt: str) -> str:
    return "" if v is None else format(v, fmt)


def _deg(rad: float | None) -> str:
    return _cell(None if rad is None else np.degrees(rad), ".2f")


def row(e: Estimate) -> list[Any]:
    """One estimate as its CSV row (``CSV_COLUMNS``)."""
    return [
        e.t_ns,
        e.frame,
        e.person,
        f"{e.x_m:.3f}",
        f"{e.y_m:.3f}",
        _deg(e.yaw_rad),
        _deg(e.yaw_std_rad),
        "" if e.looking is None else int(e.looking),
        _cell(e.p_looking, ".3f"),
        e.target,
        _deg(e.fine_rad),
        _deg(e.fpye_rad),
        _deg(e.fpye_prime_rad),
        e.head_status,
    ]


def write_estimates(f: IO[str], frames: Iterable[tuple[DepthFrame, Any]], models: Models) -> int:
    """The estimates CSV of a stream of (depth, pose) into the text file ``f``; the rows written.

    The one writer of the format, so that ``hye estimate`` and ``batch estimate`` cannot differ."""
    w = csv.writer(f)
    w.writerow(CSV_COLUMNS)
    rows = 0
    for r in read(frames, models):
        for e in r.estimates:
            w.writerow(row(e))
            rows += 1
    return rows


@dataclass(frozen=True)
class EstimateRow:
    """One row of an estimates CSV, typed (None where the cell is empty)."""

    t_ns: int
    frame: int
    person: int
    x_m: float
    y_m: float
    yaw_deg: float | None
    yaw_std_deg: float | None
    looking: bool | None
    p_looking: float | None
    target: str
    fine_deg: float | None
    fpye_deg: float | None
    fpye_prime_deg: float | None
    head_status: str


def read_estimates(path: Path) -> list[EstimateRow]:
    """The rows of an estimates CSV; a file of other columns raises ``UserError``."""

    def num(v: str) -> float | None:
        return None if v == "" else float(v)

    with open(path, newline="") as f:
        r = csv.reader(f)
        if next(r, None) != CSV_COLUMNS:
            raise UserError(f"{path}: not an estimates CSV (the columns must be {','.join(CSV_COLUMNS)})")
        out = []
        for n, c in enumerate(r, start=2):
            try:
                out.append(
                    EstimateRow(
                        int(c[0]),
                        int(c[1]),
                        int(c[2]),
                        float(c[3]),
                        float(c[4]),
                        num(c[5]),
                        num(c[6]),
                        None if c[7] == "" else c[7] == "1",
                        num(c[8]),
                        c[9],
                        num(c[10]),
                        num(c[11]),
                        num(c[12]),
                        c[13],
                    )
                )
            except (ValueError, IndexError) as e:
                raise UserError(f"{path}:{n}: not an estimates row ({e})") from None
        return out


def read_landmarks(path: Path | None) -> Landmarks:
    """A landmarks JSON file ({"robot": [x, y, z], ...}, sensor frame) as a dict; {} for None."""
    if path is None:
        return {}
    try:
        return {str(k): tuple(float(x) for x in v) for k, v in json.loads(path.read_text()).items()}  # type: ignore[misc]
    except (OSError, ValueError, TypeError, AttributeError) as e:
        raise UserError(f"{path}: not a landmarks JSON file ({e})") from None
