"""Markdown for reports and benchmarks: one table writer and one number formatter.

>>> print(markdown_table(["run", "median (ms)"], [["tube", fmt(1.23456, ".2f")], ["mpc1", fmt(None)]]))
| run | median (ms) |
|---|---|
| tube | 1.23 |
| mpc1 | n/a |
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

__all__ = ["fmt", "markdown_table"]


def fmt(v: Any, spec: str = ".3f") -> str:
    """A number for a table: ``format(v, spec)``; ``"n/a"`` for None or a non-finite float,
    booleans and integers as they are."""
    if v is None:
        return "n/a"
    if isinstance(v, float) and not math.isfinite(v):
        return "n/a"
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, int | np.integer):
        return str(int(v))
    return format(v, spec)


def markdown_table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """A Markdown table of ``rows`` (cells converted with ``str``) under ``header``."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)
