"""Condition assignment: blocks of conditions (between subjects) or balanced Latin squares (within)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pipelines.study.protocol import Protocol


@dataclass(frozen=True)
class Assignment:
    """Participant ``participant`` (from 1) in block ``block`` (from 1) runs ``order``.

    Between subjects ``order`` holds one condition; within subjects, every condition in its order."""

    participant: int
    block: int
    order: tuple[str, ...]

    @property
    def condition(self) -> str:
        return self.order[0]


def balanced_latin_square(n: int) -> list[list[int]]:
    """Williams' balanced Latin square: each condition once per position per row set, and each
    ordered pair of conditions adjacent equally often. n rows for even n, 2n for odd n."""
    if n < 1:
        raise ValueError("balanced_latin_square: n must be >= 1")
    first, lo, hi = [0], 1, n - 1
    while len(first) < n:  # 0, 1, n-1, 2, n-2, ...
        first.append(lo)
        lo += 1
        if len(first) < n:
            first.append(hi)
            hi -= 1
    rows = [[(c + r) % n for c in first] for r in range(n)]
    return rows if n % 2 == 0 else rows + [row[::-1] for row in rows]


def assign_conditions(
    conditions: Sequence[str],
    n_participants: int,
    seed: int,
    block_size: int | None = None,
    latin_square: bool = False,
) -> list[Assignment]:
    """Seeded block randomisation: the same arguments give the same table.

    Between subjects (default): every block of ``block_size`` participants (default: one per
    condition; must be a multiple of the number of conditions) holds each condition equally often,
    shuffled. With ``latin_square``: every participant runs every condition, the orders being the
    rows of a balanced Latin square (``block_size`` a multiple of its row count), shuffled within
    each block. A last, incomplete block is the start of a full shuffled one.
    """
    conds = list(conditions)
    if not conds or len(set(conds)) != len(conds):
        raise ValueError("assign_conditions: conditions must be distinct and at least one")
    if n_participants < 0:
        raise ValueError("assign_conditions: n_participants must be >= 0")
    if seed < 0:
        raise ValueError("assign_conditions: seed must be >= 0")
    units: list[tuple[str, ...]] = (
        [tuple(conds[i] for i in row) for row in balanced_latin_square(len(conds))]
        if latin_square
        else [(c,) for c in conds]
    )
    size = len(units) if block_size is None else block_size
    if size < 1 or size % len(units):
        what = "rows of the Latin square" if latin_square else "conditions"
        raise ValueError(f"block size {size} is not a multiple of the {len(units)} {what}")
    rng = np.random.default_rng(seed)
    out: list[Assignment] = []
    block = 0
    while len(out) < n_participants:
        block += 1
        pool = units * (size // len(units))
        for i in rng.permutation(len(pool)):
            if len(out) == n_participants:
                break
            out.append(Assignment(len(out) + 1, block, pool[int(i)]))
    return out


def assign(protocol: Protocol, n_participants: int, seed: int, block_size: int | None = None) -> list[Assignment]:
    """``assign_conditions`` with the protocol's conditions and counterbalancing scheme."""
    return assign_conditions(
        protocol.conditions,
        n_participants,
        seed,
        block_size if block_size is not None else protocol.counterbalance.block_size,
        protocol.counterbalance.scheme == "latin_square",
    )
