"""Progress of long runs (simulations, campaigns) through ``tqdm``.

On a terminal the bar is redrawn in place; elsewhere (a log file, a pipe, CI)
it is written as plain lines — the first, one at most every ``log_interval``
seconds, and the last — without carriage returns or block characters.

>>> import io
>>> log = io.StringIO()
>>> with progress_bar(4, "demo", stream=log) as bar:
...     for _ in range(4):
...         bar.update()
>>> log.getvalue().splitlines()[-1].startswith("demo: 100%")
True
"""

from __future__ import annotations

import os
import sys
from typing import TextIO

from tqdm import tqdm

__all__ = ["progress_bar"]


class _Lines:
    """A stream for ``tqdm`` that turns each redraw into one plain line."""

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream

    def write(self, text: str) -> int:
        line = text.replace("\r", "").strip()
        if line:
            self.stream.write(line + "\n")
        return len(text)

    def flush(self) -> None:
        self.stream.flush()


def _columns(stream: TextIO) -> int:
    try:
        return os.get_terminal_size(stream.fileno()).columns
    except (AttributeError, OSError, ValueError):
        return 0


def progress_bar(
    total: int, label: str = "", *, stream: TextIO | None = None, enabled: bool = True, log_interval: float = 10.0
) -> tqdm:
    """A ``tqdm`` bar of ``total`` steps on ``stream`` (stderr by default).

    Parameters
    ----------
    total : int
        Number of steps.
    label : str, optional
        Shown before the bar.
    stream : text stream, optional
        Where to write; a terminal gets a bar redrawn in place, anything else
        plain lines.
    enabled : bool, optional
        ``False`` writes nothing (``--quiet``).
    log_interval : float, optional
        Seconds between lines when ``stream`` is not a terminal.

    Returns
    -------
    tqdm.tqdm
        Call ``update(n)`` per step and ``close()`` (or use it as a context manager).
    """
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    terminal = bool(isatty()) if callable(isatty) else False
    if terminal:
        # a terminal that reports no size (a bare pseudo-terminal) would hide the bar
        size = {} if _columns(stream) else {"ncols": 80, "nrows": 24}
        return tqdm(total=total, desc=label, file=stream, disable=not enabled, leave=True, **size)
    return tqdm(
        total=total,
        desc=label,
        file=_Lines(stream),
        disable=not enabled,
        ascii=True,
        ncols=80,
        mininterval=log_interval,
        maxinterval=max(log_interval, 10.0),
        leave=True,
    )
