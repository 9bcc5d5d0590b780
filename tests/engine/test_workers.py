"""The side-by-side helpers: results in order, cancel, and one BLAS limit for all threads."""

import threading

import numpy as np
import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from gem_viewer.engine import workers
from gem_viewer.engine.errors import Cancelled


def _blas_threads() -> list[int]:
    return [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]


def test_ordered_map_gives_results_in_order_from_several_threads():
    names = set()
    together = threading.Barrier(workers.WORKERS, timeout=60)  # the first items wait for each other

    def square(x):
        names.add(threading.current_thread().name)
        if x < workers.WORKERS:
            together.wait()
        return np.full(1000, x) @ np.full(1000, x)

    assert list(workers.ordered_map(square, range(20))) == [1000 * x * x for x in range(20)]
    assert len(names) == workers.WORKERS


def test_ordered_map_stops_on_cancel_and_leaves_no_thread():
    started = []

    def work(x):
        started.append(x)
        return x

    results = []
    with pytest.raises(Cancelled):
        for value in workers.ordered_map(work, range(100), cancel=lambda: len(results) >= 3):
            results.append(value)
    assert results == [0, 1, 2] and len(started) < 10  # the items not started were dropped
    assert not [t for t in threading.enumerate() if t.name.startswith("gem-")]


@pytest.fixture
def two_blas_threads():
    """BLAS on two threads, set by this (the main) thread as any caller's own limit would be:
    from then on OpenBLAS ignores changes made by other threads."""
    limit = threadpool_limits(limits=2, user_api="blas")
    try:
        counts = _blas_threads()
        if min(counts, default=1) < 2:
            pytest.skip("BLAS cannot run two threads here: no limit to observe")
        yield counts
    finally:
        limit.restore_original_limits()


def test_workers_run_with_one_blas_thread_and_the_limit_is_restored_after_them(two_blas_threads):
    original = two_blas_threads
    with workers.SideBySide(lambda: False) as side:
        # A worker's own ordered map (the geodesic balls' batches) nests inside the limit.
        seen = side.result(side.submit(lambda cancel: [_blas_threads()] + list(
            workers.ordered_map(lambda _: _blas_threads(), range(4)))))
    assert all(set(threads) <= {1} for threads in seen)
    assert _blas_threads() == original
    assert all(set(threads) <= {1} for threads in workers.ordered_map(lambda _: _blas_threads(), range(4)))
    assert _blas_threads() == original


def test_the_blas_limit_is_held_until_the_last_user_leaves(two_blas_threads):
    original = two_blas_threads
    inside, release = threading.Event(), threading.Event()
    seen = []

    def nested():  # a worker's block inside the starting thread's one
        with workers.one_blas_thread():
            seen.append(_blas_threads())
            inside.set()
            release.wait(60)

    with workers.one_blas_thread():
        other = threading.Thread(target=nested)
        other.start()
        assert inside.wait(60)
        release.set()
        other.join()
        assert set(_blas_threads()) <= {1}  # the worker left, this thread is still inside
    assert set(seen[0]) <= {1}
    assert _blas_threads() == original


def test_side_by_side_raises_a_task_error_and_cancels_the_others():
    seen_cancel = threading.Event()

    def fails(cancel):
        raise ValueError("broken mesh")

    def waits(cancel):
        while not cancel():
            pass
        seen_cancel.set()

    with pytest.raises(ValueError, match="broken mesh"):
        with workers.SideBySide(lambda: False) as pool:
            slow = pool.submit(waits)
            broken = pool.submit(fails)
            pool.result(slow)
    assert seen_cancel.is_set() and broken.done()
