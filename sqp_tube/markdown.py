"""Markdown for reports and benchmarks: a table writer (whole, or row by row) and one number
formatter.

>>> print(markdown_table(["run", "median (ms)"], [["tube", fmt(1.23456, ".2f")], ["mpc1", fmt(None)]]))
| run | median (ms) |
|---|---|
| tube | 1.23 |
| mpc1 | n/a |
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["fmt", "markdown_table", "StreamedTable"]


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


def _row(cells: Iterable[Any]) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _head(header: Sequence[str]) -> list[str]:
    return [_row(header), "|" + "---|" * len(header)]


def markdown_table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """A Markdown table of ``rows`` (cells converted with ``str``) under ``header``."""
    return "\n".join([*_head(header), *(_row(row) for row in rows)])


class StreamedTable:
    """A Markdown table printed row by row as the rows come (a long benchmark shows each
    result at once) and kept, for :meth:`write` at the end; the same text as
    :func:`markdown_table`.

    Parameters
    ----------
    header : sequence of str
        Column titles (printed at construction).

    >>> table = StreamedTable(["run", "ms"])
    | run | ms |
    |---|---|
    >>> table.row(["tube", 1.5])
    | tube | 1.5 |
    >>> table.text() == markdown_table(["run", "ms"], [["tube", 1.5]])
    True
    """

    def __init__(self, header: Sequence[str]) -> None:
        self.lines = _head(header)
        print(*self.lines, sep="\n", flush=True)

    def row(self, cells: Sequence[Any]) -> None:
        """Add one row (cells converted with ``str``) and print it."""
        self.lines.append(_row(cells))
        print(self.lines[-1], flush=True)

    def text(self) -> str:
        """The table so far."""
        return "\n".join(self.lines)

    def write(self, path: str | Path) -> None:
        """Write the table (with a final newline) to ``path``."""
        Path(path).write_text(self.text() + "\n")
