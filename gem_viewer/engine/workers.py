"""Independent work run side by side on the machine's cores: the two shapes' preprocessing,
the blocks of a greedy matching's first pass, the batches of geodesic balls.

Threads, not processes: the costly parts (SuperLU, BLAS, numpy's loops, the k-d tree)
release the GIL, and a thread fills the Shape's caches in place, with no copy of the
eigenvectors between processes. While workers run, BLAS is held to one thread, so that
two workers on two cores do not oversubscribe them.

The thread that starts the workers sets that limit and restores it, never a worker: OpenBLAS
ignores a change of its thread count made by another thread once the main thread has made one
(benchmarks/results/notes.md). The limit covers all the time workers exist: that costs a run
nothing measurable.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import Future, ThreadPoolExecutor, wait
from contextlib import contextmanager
from typing import Callable, Iterable, Iterator, TypeVar

from threadpoolctl import threadpool_limits

from .errors import Cancelled


def available_cpus() -> int:
    """The cores this process may run on (its affinity mask where the system has one)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


WORKERS = min(2, available_cpus())  # two shapes; and the greedy's matrix products are memory-bound beyond
POLL_SECONDS = 0.05  # how often a wait looks at the caller's cancel

T = TypeVar("T")
R = TypeVar("R")
_pin_lock = threading.Lock()
_pin_users = 0
_pin = None


@contextmanager
def one_blas_thread() -> Iterator[None]:
    """BLAS on one thread while anyone is inside this block.

    The limit is process-wide, so it is counted: set by the first to enter and restored by
    the last to leave, which must be the same thread (module docstring): the callers here
    enter it in the thread that starts the workers, before they start, and leave it after
    they have ended.
    """
    global _pin_users, _pin
    with _pin_lock:
        if _pin_users == 0:
            _pin = threadpool_limits(limits=1, user_api="blas")
        _pin_users += 1
    try:
        yield
    finally:
        with _pin_lock:
            _pin_users -= 1
            if _pin_users == 0:
                _pin.restore_original_limits()
                _pin = None


class SideBySide:
    """A pool for the tasks of one run; `submit` now, `result` when a stage needs it.

    Tasks get a `cancel()` of their own, which turns True once the caller's cancel
    does (polled by whoever waits here, so that the caller's callable is only ever
    called from its own thread) or the pool closes; leaving the `with` block stops
    the tasks still running and waits for them, so no work outlives the run.
    """

    def __init__(self, cancel: Callable[[], bool]):
        self._caller_cancel = cancel
        self._stop = threading.Event()
        self._pool = ThreadPoolExecutor(max_workers=WORKERS, thread_name_prefix="gem-preprocess")
        self._futures: list[Future] = []
        self._blas = one_blas_thread()

    def __enter__(self) -> "SideBySide":
        self._blas.__enter__()
        return self

    def __exit__(self, *exc_info) -> None:
        self._stop.set()
        self._pool.shutdown(wait=True, cancel_futures=True)
        self._blas.__exit__(None, None, None)

    def cancelled(self) -> bool:
        return self._stop.is_set()

    def submit(self, task: Callable[[Callable[[], bool]], object]) -> Future:
        """Run `task(cancel)` on a worker."""
        future = self._pool.submit(task, self.cancelled)
        self._futures.append(future)
        return future

    def result(self, future: Future):
        """The task's result, once done; raises Cancelled as soon as the caller cancels,
        and the first error of any task."""
        while True:
            failed = next((f for f in self._futures if f.done() and not f.cancelled() and f.exception()), None)
            if failed is not None:
                self._stop.set()
                raise failed.exception()
            if future.done():
                return future.result()
            if self._caller_cancel():
                self._stop.set()
                raise Cancelled("cancelled")
            wait([future], timeout=POLL_SECONDS)


def ordered_map(function: Callable[[T], R], items: Iterable[T],
                cancel: Callable[[], bool] | None = None) -> Iterator[R]:
    """function(item) for each item, computed WORKERS at a time, given back in order.

    `cancel` is polled between results; on Cancelled (or any error, or a consumer that
    stops early) the items not started are dropped and the running ones finished.
    """
    items = list(items)
    if WORKERS == 1 or len(items) < 2:
        for item in items:
            if cancel is not None and cancel():
                raise Cancelled("cancelled")
            yield function(item)
        return

    with one_blas_thread():
        pool = ThreadPoolExecutor(max_workers=WORKERS, thread_name_prefix="gem-blocks")
        try:
            ahead = WORKERS + 1  # in flight at once: keeps every worker busy, and memory to a few blocks
            futures = [pool.submit(function, item) for item in items[:ahead]]
            for index in range(len(items)):
                if cancel is not None and cancel():
                    raise Cancelled("cancelled")
                if index + ahead < len(items):
                    futures.append(pool.submit(function, items[index + ahead]))
                yield futures[index].result()
                futures[index] = None  # the consumer has it: do not keep it alive here
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
