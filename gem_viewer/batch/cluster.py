"""The Dask client of a batch: a LocalCluster of processes here, or a cluster the user started."""

from __future__ import annotations

import logging
import os
import warnings
from contextlib import contextmanager
from typing import Iterator

from ..engine.workers import available_cpus
from .pairs import BatchError


@contextmanager
def connect(workers: int | None = None, scheduler: str | None = None) -> Iterator["distributed.Client"]:
    """A client of the scheduler at `scheduler` (`tcp://host:8786`, started with `dask scheduler`),
    else of a new LocalCluster of `workers` processes (default: one per core) of one thread each,
    listening on 127.0.0.1 only. The cluster is closed on exit, even on Ctrl-C."""
    from distributed import Client, LocalCluster

    if scheduler and workers:
        raise BatchError("give either --workers (a local cluster) or --scheduler (yours), not both")
    if workers is not None and workers < 1:
        raise BatchError(f"--workers must be at least 1, got {workers}")
    if scheduler:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError, ValueError) as error:
            raise BatchError(f"cannot reach the Dask scheduler at {scheduler} ({error})") from error
        with client:
            yield client
        return
    # Failures reach the user through summary.csv, not the workers' logs.
    # One thread per process: the engine is single-threaded numpy/scipy (BLAS pinned to one
    # thread), so processes, not threads, use the cores. The nanny also sets OMP/MKL/OPENBLAS
    # threads to 1 in each worker (distributed's pre-spawn-environ default).
    with warnings.catch_warnings(), _stderr_silenced():  # "port 8787 is in use": another port is taken, and said below
        warnings.simplefilter("ignore", UserWarning)
        cluster = LocalCluster(n_workers=workers or available_cpus(), threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address="127.0.0.1:8787", silence_logs=logging.CRITICAL)
    try:
        with Client(cluster) as client:
            yield client
    finally:
        cluster.close()


@contextmanager
def _stderr_silenced() -> Iterator[None]:
    """File descriptor 2 on /dev/null: the worker processes started meanwhile inherit it, so that
    a Ctrl-C, which reaches them too, does not print their import tracebacks after the one line."""
    import sys

    sys.stderr.flush()
    saved = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


def silence_exit() -> None:
    """Send what the interpreter prints on its way out to /dev/null: after a Ctrl-C while the cluster
    started, distributed's exit hook closes the half-made cluster with tracebacks. A KeyboardInterrupt
    raised while it closes (the same Ctrl-C reached the processes it was starting) would end the
    process by SIGINT instead of exit status 130: further SIGINTs are ignored from here on."""
    import signal
    import sys

    sys.stderr.flush()
    os.dup2(os.open(os.devnull, os.O_WRONLY), 2)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def dashboard(client) -> str | None:
    """The dashboard's address, or None (it needs bokeh)."""
    try:
        import bokeh  # noqa: F401  (distributed serves the dashboard only with bokeh)
    except ImportError:
        return None
    return client.dashboard_link
