"""Numbers as the report shows them to people (the CSV tables keep 6 significant digits: they are raw data).

Percentages to 1 decimal, p values to 3 significant digits or ``< 0.001``, test statistics and other
quantities to 2 decimals; an undefined number (NaN, None) is a dash, never ``nan``.
"""

from __future__ import annotations

import math

DASH = "–"


def _undefined(x: float | None) -> bool:
    return x is None or not math.isfinite(x)


def fmt_p(p: float | None) -> str:
    """``p < 0.001``, else ``p=0.0362`` (3 significant digits, trailing zeros kept: ``p=1.00``)."""
    if _undefined(p):
        return f"p={DASH}"
    assert p is not None
    return "p < 0.001" if p < 0.001 else f"p={p:#.3g}"


def fmt_stat(x: float | None, decimals: int = 2, sign: bool = False) -> str:
    """A statistic or quantity to ``decimals`` decimals (``+`` shown with ``sign``)."""
    if _undefined(x):
        return DASH
    assert x is not None
    return f"{x:+.{decimals}f}" if sign else f"{x:.{decimals}f}"


def fmt_pct(x: float | None, sign: bool = False) -> str:
    """A percentage to 1 decimal, without the % sign (the column says it)."""
    return fmt_stat(x, 1, sign)
