"""The side-by-side helpers: results in order, cancel, and one BLAS limit for all threads."""

import threading

import numpy as np
import pytest
from threadpoolctl import threadpool_info

from gem_viewer.engine import workers
from gem_viewer.engine.errors import Cancelled


def _blas_threads() -> list[int]:
    return [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]


def test_ordered_map_gives_results_in_order_from_several_threads():
    names = set()

    def square(x):
        names.add(threading.current_thread().name)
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


def test_blas_limit_is_held_until_the_last_thread_leaves():
    original = _blas_threads()
    if max(original, default=1) < 2:
        pytest.skip("BLAS already runs on one thread here: no limit to observe")
    inside, release = threading.Event(), threading.Event()

    def hold():
        with workers.one_blas_thread():
            inside.set()
            release.wait(60)

    other = threading.Thread(target=hold)
    other.start()
    assert inside.wait(60)
    with workers.one_blas_thread():
        assert set(_blas_threads()) <= {1}
    assert set(_blas_threads()) <= {1}  # this thread left, the other is still inside
    release.set()
    other.join()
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
