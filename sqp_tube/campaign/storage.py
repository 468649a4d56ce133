"""A campaign's directory: its spec, the rows of finished runs, and the results table.

Layout of ``DIR``:

``campaign.json``
    the :class:`~sqp_tube.campaign.spec.CampaignSpec` (written once; a later
    campaign in the same directory must have the same spec, ``runs`` aside);
``runs.jsonl``
    one JSON line per finished run, appended and flushed to disk as each run
    completes — what makes a campaign resumable: an interrupted campaign loses
    at most the runs in flight, and a line cut short by a crash is dropped on
    the next open;
``sessions.jsonl``
    one line per invocation (executor, runs computed and skipped, wall time,
    load average): the throughput record;
``results.parquet`` (or ``results.csv`` without pyarrow)
    the table of all stored runs of the spec, one row per run, sorted by run id.

JSON keeps floats exactly (shortest round-trip repr), so a row read back equals
the row computed.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import os
from collections.abc import Iterable
from pathlib import Path as FilePath
from typing import Any

from sqp_tube.campaign.spec import CampaignSpec

__all__ = [
    "CAMPAIGN_FILE",
    "ROWS_FILE",
    "SESSIONS_FILE",
    "SpecMismatchError",
    "CampaignStore",
    "read_sessions",
    "write_table",
    "read_table",
    "load",
]

CAMPAIGN_FILE = "campaign.json"
ROWS_FILE = "runs.jsonl"
SESSIONS_FILE = "sessions.jsonl"
#: Fields of the spec that may change between sessions (more draws extend a campaign:
#: a draw's seed does not depend on their number).
RESUMABLE_CHANGES = ("runs",)


class SpecMismatchError(ValueError):
    """The directory holds a campaign with another spec."""


def _diff(stored: dict, current: dict) -> list[str]:
    keys = sorted((set(stored) | set(current)) - set(RESUMABLE_CHANGES))
    return [f"{k}: stored {stored.get(k)!r}, now {current.get(k)!r}" for k in keys if stored.get(k) != current.get(k)]


def _truncate_partial_line(path: FilePath) -> int:
    """Cut a trailing line without its newline (a write interrupted by a crash);
    returns the number of bytes removed."""
    if not path.exists():
        return 0
    with open(path, "rb+") as fh:
        fh.seek(0, os.SEEK_END)
        size = fh.tell()
        if size == 0:
            return 0
        fh.seek(max(size - 1, 0))
        if fh.read(1) == b"\n":
            return 0
        fh.seek(0)
        data = fh.read()
        keep = data.rfind(b"\n") + 1
        fh.truncate(keep)
        return size - keep


class CampaignStore:
    """The files of one campaign directory.

    Parameters
    ----------
    directory : path
        Created if needed.
    spec : CampaignSpec
        The campaign to run or resume. If ``directory`` already holds a
        ``campaign.json`` with another spec (``runs`` may differ),
        :class:`SpecMismatchError` is raised, naming the differing fields.
    """

    def __init__(self, directory: str | FilePath, spec: CampaignSpec) -> None:
        if not isinstance(spec, CampaignSpec):
            raise TypeError(f"spec must be a CampaignSpec, got {type(spec).__name__}")
        self.directory = FilePath(directory)
        self.spec = spec
        self.directory.mkdir(parents=True, exist_ok=True)
        spec_path = self.directory / CAMPAIGN_FILE
        current = spec.to_dict()
        if spec_path.exists():
            stored = json.loads(spec_path.read_text(encoding="utf-8"))
            diffs = _diff(stored, current)
            if diffs:
                raise SpecMismatchError(
                    f"{self.directory} holds a campaign with another spec ({'; '.join(diffs)}); "
                    "use another --out directory, or the stored parameters to resume"
                )
        spec_path.write_text(json.dumps(current, indent=2) + "\n", encoding="utf-8")
        self.dropped_bytes = _truncate_partial_line(self.rows_path)

    @property
    def rows_path(self) -> FilePath:
        """``DIR/runs.jsonl``."""
        return self.directory / ROWS_FILE

    def rows(self) -> list[dict[str, Any]]:
        """All stored rows (the last one of a run id wins), in file order."""
        if not self.rows_path.exists():
            return []
        by_id: dict[int, dict] = {}
        with open(self.rows_path, encoding="utf-8") as fh:
            for line in fh:
                line = line.strip()
                if line:
                    row = json.loads(line)
                    by_id[int(row["run_id"])] = row
        return list(by_id.values())

    def done_ids(self) -> set[int]:
        """Run ids already stored."""
        return {int(r["run_id"]) for r in self.rows()}

    def append(self, row: dict[str, Any]) -> None:
        """Store one finished run (one line, flushed and synced to disk).

        Parameters
        ----------
        row : dict
            The run's row (JSON-serialisable, finite floats).
        """
        line = json.dumps(row, allow_nan=False, separators=(",", ":"))
        with open(self.rows_path, "a", encoding="utf-8") as fh:
            fh.write(line + "\n")
            fh.flush()
            os.fsync(fh.fileno())

    def log_session(self, info: dict[str, Any]) -> None:
        """Append one session record to ``sessions.jsonl``.

        Parameters
        ----------
        info : dict
            What the session did (JSON-serialisable).
        """
        with open(self.directory / SESSIONS_FILE, "a", encoding="utf-8") as fh:
            fh.write(json.dumps(info) + "\n")

    def sessions(self) -> list[dict[str, Any]]:
        """The session records, oldest first."""
        return read_sessions(self.directory)


def read_sessions(directory: str | FilePath) -> list[dict[str, Any]]:
    """The session records of a campaign directory (``sessions.jsonl``), oldest first."""
    path = FilePath(directory) / SESSIONS_FILE
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]


def _columns(rows: Iterable[dict]) -> list[str]:
    cols: dict[str, None] = {}
    for r in rows:
        cols.update(dict.fromkeys(r))
    return list(cols)


def write_table(rows: list[dict[str, Any]], directory: str | FilePath, fmt: str = "auto") -> FilePath:
    """Write ``rows`` (sorted by ``run_id``) as ``results.parquet`` (pyarrow) or
    ``results.csv``; ``fmt`` is ``"parquet"``, ``"csv"`` or ``"auto"`` (Parquet if
    pyarrow is installed). Missing values are nulls / empty cells.

    Parameters
    ----------
    rows : list of dict
        The rows of the runs.
    directory : path
        Where to write the table.
    fmt : {"auto", "parquet", "csv"}, optional
        File format.
    """
    if fmt not in ("auto", "parquet", "csv"):
        raise ValueError(f"fmt must be 'auto', 'parquet' or 'csv', got {fmt!r}")
    if fmt == "auto":
        fmt = "parquet" if importlib.util.find_spec("pyarrow") is not None else "csv"
    rows = sorted(rows, key=lambda r: int(r["run_id"]))
    cols = _columns(rows)
    d = FilePath(directory)
    if fmt == "parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.table({c: [r.get(c) for r in rows] for c in cols})
        path = d / "results.parquet"
        pq.write_table(table, path)
        return path
    path = d / "results.csv"
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=cols, restval="")
        writer.writeheader()
        for r in rows:
            writer.writerow({k: "" if v is None else v for k, v in r.items()})
    return path


def read_table(path: str | FilePath) -> list[dict[str, Any]]:
    """Rows of a ``results.parquet`` (values as written) or ``results.csv`` (strings).

    Parameters
    ----------
    path : path
        A ``results.parquet`` or ``results.csv``.
    """
    path = FilePath(path)
    if path.suffix == ".parquet":
        import pyarrow.parquet as pq

        return pq.read_table(path).to_pylist()
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def load(directory: str | FilePath):
    """The results table of a campaign directory as a ``pandas.DataFrame``.

    Reads ``DIR/results.parquet`` (or ``results.csv``), one row per run sorted
    by ``run_id``, with the columns the campaign wrote (run settings, the
    draw's perturbations and initial error ``x_e0`` …, and the metrics of
    :meth:`sqp_tube.simulation.SimResult.metrics`). Without a table (a campaign
    interrupted before it wrote one) the rows are read from ``runs.jsonl``.

    Parameters
    ----------
    directory : path
        A directory written by ``sqp-tube campaign`` or
        :func:`~sqp_tube.campaign.run_campaign`.

    Returns
    -------
    pandas.DataFrame

    Raises
    ------
    FileNotFoundError
        If ``directory`` holds neither a results table nor ``runs.jsonl``.
    ImportError
        If pandas is not installed.
    """
    from sqp_tube.records import require_pandas

    pd = require_pandas()
    d = FilePath(directory)
    parquet, table_csv, rows = d / "results.parquet", d / "results.csv", d / ROWS_FILE
    if parquet.exists():
        return pd.read_parquet(parquet)
    if table_csv.exists():
        return pd.read_csv(table_csv)
    if rows.exists():
        by_id: dict[int, dict] = {}
        for line in rows.read_text(encoding="utf-8").splitlines():
            if line.strip():
                row = json.loads(line)
                by_id[int(row["run_id"])] = row
        return pd.DataFrame([by_id[k] for k in sorted(by_id)])
    raise FileNotFoundError(f"{d} holds no campaign results (results.parquet, results.csv or {ROWS_FILE})")
