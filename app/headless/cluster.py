"""A sweep's cases on a Dask distributed cluster (``tflex sweep --scheduler tcp://HOST:PORT``).

The cluster is the lab's own, started as usual (``dask scheduler``; ``dask worker
tcp://HOST:PORT`` on each machine, from an environment with this package installed: its
``cluster`` extra). Each Dask task is one chunk: a few of the local pool's tasks (cases that
share a plant, run on one plant by :func:`app.headless.sweep.run_chunk`), packed to at least
:data:`CHUNK_CASES` cases, so the scheduler's few milliseconds a task stay small beside the
cases' own cost (~0.1 s a lumped case, a minute a hexapod one). A worker that dies mid-chunk
loses nothing: the scheduler runs its chunks again elsewhere (``retries`` more times on an
exception), and the results are kept by case index, so a chunk finished twice counts once.

Dask is imported only here, when a scheduler is named: the station's runtime does not need it.
"""

from __future__ import annotations

import uuid
from collections.abc import Callable, Iterator
from typing import Any

CHUNK_CASES = 3
"""Fewest cases in a Dask task (tasks_for's tail pieces already have 3)."""

RETRIES = 3
"""Times a chunk that raised is submitted again (a worker's death is the scheduler's own
retry, ``distributed.scheduler.allowed-failures``)."""


class ClusterError(RuntimeError):
    """A Dask cluster that cannot run the sweep; the message names the scheduler."""


class DaskPool:
    """The cases' chunks on the Dask cluster at ``address`` (a context manager)."""

    pack_cases = CHUNK_CASES

    def __init__(self, address: str, timeout: float = 20.0, retries: int = RETRIES) -> None:
        self.address, self.timeout, self.retries = address, timeout, retries
        self.workers = 0
        self._client: Any = None

    def __enter__(self) -> DaskPool:
        try:
            from distributed import Client
        except ImportError:
            raise ClusterError(
                "--scheduler needs Dask distributed: install the package's 'cluster' extra"
            ) from None
        try:
            self._client = Client(self.address, timeout=self.timeout, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise ClusterError(
                f"cannot reach the Dask scheduler at {self.address}: {exc}"
            ) from None
        try:
            self._client.wait_for_workers(1, timeout=self.timeout)
        except TimeoutError:
            self._client.close()
            raise ClusterError(
                f"no Dask workers at {self.address} after {self.timeout:.0f} s"
            ) from None
        self.workers = sum(self._client.nthreads().values())
        return self

    def __exit__(self, *exc: object) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None

    @property
    def yardstick_workers(self) -> int:
        """Workers of the bare-rollout yardstick, measured on this machine (at most its
        cores: a lab's cluster has more threads than this machine has)."""
        import os

        return max(1, min(self.workers, os.cpu_count() or 1))

    def run(
        self, fn: Callable[..., list[Any]], base: Any, chunks: list[list[list[dict[str, Any]]]]
    ) -> Iterator[tuple[int, list[Any] | None, str]]:
        """``(k, rows, error)`` of each chunk as it finishes: ``fn(base, chunks[k])``'s rows,
        or None and why the chunk could not run (its retries used up)."""
        from distributed import as_completed

        token = uuid.uuid4().hex[:12]
        futures = {
            self._client.submit(
                fn, base, chunk, key=f"tflex-sweep-{token}-{k}", retries=self.retries, pure=False
            ): k
            for k, chunk in enumerate(chunks)
        }
        try:
            for fut in as_completed(futures, loop=self._client.loop):
                k = futures[fut]
                try:
                    yield k, fut.result(), ""
                except Exception as exc:  # retries used up, or the chunk killed its workers
                    yield k, None, f"{type(exc).__name__}: {exc}"
                fut.release()
        finally:
            self._client.cancel(list(futures))
