"""The one sweep engine: many independent runs in, their results out, in the items' order.

`run_sweep(items, fn, executor, progress, describe)` calls `fn(item)` for every item through an
executor and returns the results in the order of `items`, whatever order they finish in, with
a progress line per finished item. `offboard paper` and `offboard tune` both run their
simulations through it; only the executor differs:

- `InProcess()`: one after the other in this process (debugging, one core);
- `ProcessPool(jobs)`: a local process pool, kept open across calls until `close()`;
- `DaskCluster(address)`: the workers of a Dask `distributed` scheduler, e.g.
  ``tcp://host:8786`` (the package is imported only when this executor is made).

`fn` and the items must be picklable (module-level functions, plain data) for the pool and
the cluster. An executor is a context manager; `executor_for(jobs, cluster)` picks one.
"""

from __future__ import annotations

import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, Callable, Iterable, Iterator, Optional, Protocol, Sequence


class Executor(Protocol):
    def map_unordered(self, fn: Callable, items: Sequence) -> Iterator[tuple[int, Any]]:
        """Yield (index into items, fn(item)) as each finishes."""

    def close(self) -> None:
        """Release workers (idempotent)."""


class _Closing:
    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        pass


class InProcess(_Closing):
    """Run every item here, in order."""

    workers = 1

    def map_unordered(self, fn, items):
        for k, item in enumerate(items):
            yield k, fn(item)


def _ignore_sigint() -> None:
    """Pool workers leave Ctrl-C to the parent: a terminal's SIGINT goes to the whole process
    group, and a worker killed by it while idle can leave the pool's shutdown waiting for
    ever; the parent cancels what has not started and waits for the runs in flight."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


class ProcessPool(_Closing):
    """A local process pool of `jobs` workers, started on first use and reused until close()."""

    def __init__(self, jobs: int):
        if jobs < 1:
            raise ValueError(f"jobs must be >= 1, got {jobs}")
        self.workers = int(jobs)
        self._pool: Optional[ProcessPoolExecutor] = None

    def map_unordered(self, fn, items):
        if self._pool is None:
            self._pool = ProcessPoolExecutor(max_workers=self.workers,
                                             initializer=_ignore_sigint)
        futures = {self._pool.submit(fn, item): k for k, item in enumerate(items)}
        try:
            for fut in as_completed(futures):
                yield futures[fut], fut.result()
        finally:
            for fut in futures:  # stopped early (Ctrl-C, an error): drop what has not started
                fut.cancel()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class DaskCluster(_Closing):
    """The workers of a running Dask scheduler (`distributed`), e.g. ``tcp://127.0.0.1:8786``."""

    def __init__(self, address: str, timeout_s: float = 10.0):
        try:
            from distributed import Client
        except ImportError as exc:  # pragma: no cover - a dependency of the project
            raise RuntimeError(f"--cluster needs the `distributed` package ({exc})") from None
        self.address = address
        self.client = Client(address, timeout=timeout_s, set_as_default=False)
        # capacity: the workers' threads (a worker may run several tasks at once)
        workers = self.client.scheduler_info().get("workers", {})
        self.workers = max(1, sum(int(w.get("nthreads", 1)) for w in workers.values()))

    def map_unordered(self, fn, items):
        from distributed import as_completed as dask_completed

        futures = self.client.map(fn, list(items), pure=False)
        index = {f.key: k for k, f in enumerate(futures)}
        try:
            # this client's loop: not being the default client, as_completed cannot find it
            for fut in dask_completed(futures, loop=self.client.loop):
                yield index[fut.key], fut.result()
        finally:
            for fut in futures:
                fut.cancel()

    def close(self) -> None:
        client, self.client = getattr(self, "client", None), None
        if client is not None:
            client.close()


def executor_for(jobs: int = 1, cluster: Optional[str] = None) -> Executor:
    """A Dask cluster if an address is given, else a process pool (jobs > 1) or this process."""
    if cluster:
        return DaskCluster(cluster)
    return ProcessPool(jobs) if jobs > 1 else InProcess()


def run_sweep(items: Iterable, fn: Callable, executor: Optional[Executor] = None,
              progress: Optional[Callable[[str], None]] = None,
              describe: Optional[Callable[[Any, Any], str]] = None) -> list:
    """fn(item) for every item through `executor` (default: in this process); results in the
    items' order. progress gets one line per finished item: ``[done/total] describe(item,
    result) (elapsed N s)``."""
    items = list(items)
    results: list = [None] * len(items)
    ex = executor if executor is not None else InProcess()
    t0 = time.perf_counter()
    for done, (k, result) in enumerate(ex.map_unordered(fn, items), 1):
        results[k] = result
        if progress is not None:
            text = describe(items[k], result) if describe is not None else f"item {k}"
            progress(f"[{done:3d}/{len(items)}] {text} (elapsed {time.perf_counter() - t0:.1f} s)")
    return results
