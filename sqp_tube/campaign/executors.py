"""Where runs are computed: in this process, a local process pool, or a Dask cluster.

Each executor maps a picklable module-level function over items and yields
``(item, result)`` pairs as they complete (any order), keeping at most
``window`` items in flight so that stopping early wastes at most a window of
work and a scheduler never holds thousands of tasks. Closing the generator
(``break`` in the caller, or an exception) cancels what has not started and
waits for the rest.

* :class:`SerialExecutor` — in this process, in order (debugging, tests);
* :class:`ProcessPoolExecutor` — the default: ``concurrent.futures`` with the
  *spawn* start method (no state inherited from the parent; the same on Linux,
  macOS and Windows), no server to start;
* :class:`DaskExecutor` — ``dask.distributed``: an existing scheduler
  (``"tcp://host:8786"``) or ``"local"`` for a :class:`~distributed.LocalCluster`
  of single-threaded worker processes. The workers must be able to import
  ``sqp_tube`` (installed in their environment).

Executors hold no state that reaches a run, so a run's result does not depend
on which one computed it.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator
from typing import Any

__all__ = ["Executor", "SerialExecutor", "ProcessPoolExecutor", "DaskExecutor", "make_executor", "default_workers"]


def default_workers() -> int:
    """Number of worker processes by default: the machine's logical cores."""
    return max(os.cpu_count() or 1, 1)


class Executor:
    """Base class: :meth:`imap_unordered` and a context manager that closes it."""

    #: Short label for reports (``"serial"``, ``"process-pool"``, ``"dask"``).
    kind = "executor"
    workers = 1

    def imap_unordered(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> Iterator[tuple[Any, Any]]:
        """Yield ``(item, fn(item))`` for every item, in completion order.

        Parameters
        ----------
        fn : callable
            Called with each item (must be picklable for a process pool or Dask).
        items : iterable
            The work items.
        """
        raise NotImplementedError

    def describe(self) -> str:
        """One line for reports."""
        return f"{self.kind}, {self.workers} worker(s)"

    def close(self) -> None:
        """Release workers and connections (idempotent)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SerialExecutor(Executor):
    """Runs every item in this process, in order."""

    kind = "serial"

    def imap_unordered(self, fn, items):
        for item in items:
            yield item, fn(item)


def _check_workers(workers: int) -> int:
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    return workers


class ProcessPoolExecutor(Executor):
    """A local pool of ``workers`` spawned processes (started on first use).

    Parameters
    ----------
    workers : int, optional
        Processes (default :func:`default_workers`).
    window : int, optional
        Items in flight (default ``2 × workers``).
    """

    kind = "process-pool"

    def __init__(self, workers: int | None = None, window: int | None = None) -> None:
        self.workers = _check_workers(default_workers() if workers is None else workers)
        self.window = 2 * self.workers if window is None else _check_workers(window)
        self._pool: cf.ProcessPoolExecutor | None = None

    def _get_pool(self) -> cf.ProcessPoolExecutor:
        if self._pool is None:
            self._pool = cf.ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"))
        return self._pool

    def imap_unordered(self, fn, items):
        pool = self._get_pool()
        todo = iter(items)
        pending: dict[cf.Future, Any] = {}
        try:
            for item in todo:
                pending[pool.submit(fn, item)] = item
                if len(pending) >= self.window:
                    break
            while pending:
                done, _ = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
                for fut in done:
                    item = pending.pop(fut)
                    yield item, fut.result()
                    nxt = next(todo, _END)
                    if nxt is not _END:
                        pending[pool.submit(fn, nxt)] = nxt
        finally:
            for fut in pending:
                fut.cancel()
            cf.wait(pending)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


_END = object()


class DaskExecutor(Executor):
    """Runs items on a ``dask.distributed`` cluster.

    Parameters
    ----------
    address : str
        Scheduler address (``"tcp://10.0.0.1:8786"``), or ``"local"`` to start a
        :class:`distributed.LocalCluster` of ``workers`` single-threaded processes
        (closed with the executor).
    workers : int, optional
        Workers of the local cluster (default :func:`default_workers`); for a
        remote scheduler only used to size the window (default: its worker
        threads).
    window : int, optional
        Items in flight (default ``2 × workers``).

    Raises
    ------
    ImportError
        If ``dask.distributed`` is not installed (with the install hint).
    """

    kind = "dask"

    def __init__(self, address: str, workers: int | None = None, window: int | None = None) -> None:
        try:
            from distributed import Client, LocalCluster
        except ImportError as exc:
            raise ImportError(
                "the Dask executor needs dask.distributed: pip install 'sqp_tube[campaign]' "
                "(or pip install 'dask[distributed]')"
            ) from exc
        if not isinstance(address, str) or not address:
            raise ValueError(f"address must be a scheduler address or 'local', got {address!r}")
        self.address = address
        self._cluster = None
        if address == "local":
            self.workers = _check_workers(default_workers() if workers is None else workers)
            self._cluster = LocalCluster(
                n_workers=self.workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
            )
            self._client = Client(self._cluster)
        else:
            self._client = Client(address)
            threads = sum(self._client.nthreads().values())
            self.workers = _check_workers(workers) if workers is not None else max(threads, 1)
        self.window = 2 * self.workers if window is None else _check_workers(window)

    def describe(self) -> str:
        where = "LocalCluster" if self._cluster is not None else self.address
        return f"dask ({where}), {self.workers} worker(s)"

    def imap_unordered(self, fn, items):
        from distributed import as_completed

        todo = iter(items)
        pending: dict[Any, Any] = {}
        for item in todo:
            pending[self._client.submit(fn, item, pure=False)] = item
            if len(pending) >= self.window:
                break
        stream = as_completed(list(pending))
        try:
            for fut in stream:
                item = pending.pop(fut)
                yield item, fut.result()
                nxt = next(todo, _END)
                if nxt is not _END:
                    new = self._client.submit(fn, nxt, pure=False)
                    pending[new] = nxt
                    stream.add(new)
        finally:
            if pending:
                self._client.cancel(list(pending))

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None


def make_executor(workers: int | None = None, dask: str | None = None) -> Executor:
    """The executor the command line asks for: Dask if ``dask`` is given (an
    address or ``"local"``), else a process pool of ``workers`` (``workers = 0``:
    serial, in this process).

    Parameters
    ----------
    workers : int, optional
        Processes (``0``: serial; default: one per core).
    dask : str, optional
        A Dask scheduler address, or ``"local"`` for a local cluster.
    """
    if dask is not None:
        return DaskExecutor(dask, workers=workers or None)
    if workers == 0:
        return SerialExecutor()
    return ProcessPoolExecutor(workers)
