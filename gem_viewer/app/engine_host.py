"""Where the engine runs: in a child process (the default) or in the worker thread itself.

Why a process: some of the engine's long C calls hold the GIL for up to seconds, and while
they do the GUI thread cannot run, whatever thread the engine is in. The worker's QThread
only relays: it sends the request and yields what comes back, so the window sees the same
generator of events either way. The geodesic errors have a child process of their own, so
that they are computed while a run goes on. Measurements: benchmarks/results/notes.md.

Both hosts keep the Shapes of the current pair between runs, so a run with another e
or other thresholds recomputes no operator, eigenvector, descriptor or geodesic.
Scripts that create the window need the usual `if __name__ == "__main__":` guard:
a spawned child imports the main module.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from ..engine.errors import Cancelled, GemError
from ..engine.evaluate import Evaluator, GroundTruth
from ..engine.distortion import map_distortion
from ..engine.memory import use_small_pages
from ..engine.mesh import Mesh
from ..engine.params import GemParameters
from ..engine.shape import Shape
from .jobs import compute_spectrum, run_pair

POLL_SECONDS = 0.05  # how often the relay passes a cancel on while it waits for the child
# The engine at gem-match's priority, or any other busy process takes the CPU from it; the window
# keeps its share, as it draws at most once a second during a run.
ENGINE_NICENESS = 0  # or the caller's nice value, when higher (see _lower_priority)
MEASURES_NICENESS = 19  # the geodesic errors' process yields to the engine


@dataclass(frozen=True)
class OperatorsReused:
    """First event of a run: whether each mesh's operators were already computed by an earlier run."""

    source: bool
    target: bool


class EngineProcessDied(GemError):
    """The engine's process ended without an answer (killed, out of memory, crashed)."""


class ThreadEngine:
    """The engine in the calling thread, keeping the current pair's Shapes (and target's Evaluator)."""

    def __init__(self):
        self._shapes: dict[str, Shape] = {}
        self._evaluators: dict[str, Evaluator] = {}

    def _shapes_for(self, source: Mesh, target: Mesh) -> tuple[Shape, Shape, OperatorsReused]:
        reused = OperatorsReused(source.content_hash in self._shapes, target.content_hash in self._shapes)
        kept = {mesh.content_hash: self._shapes.get(mesh.content_hash) or Shape(mesh) for mesh in (source, target)}
        self._shapes = kept  # Shapes of meshes no longer shown are released (eigenvectors are large)
        return kept[source.content_hash], kept[target.content_hash], reused

    def run(self, source: Mesh, target: Mesh, params: GemParameters, identity_ground_truth: bool,
            start_map: np.ndarray | None, cancel: Callable[[], bool]) -> Iterator:
        source_shape, target_shape, reused = self._shapes_for(source, target)
        yield reused
        yield from run_pair(source_shape, target_shape, params, identity_ground_truth, start_map, cancel)

    def spectrum(self, source: Mesh, target: Mesh, k: int, cancel: Callable[[], bool]) -> Iterator:
        source_shape, target_shape, _ = self._shapes_for(source, target)
        yield from compute_spectrum(source_shape, target_shape, k, cancel)

    def errors(self, target: Mesh, correspondence: np.ndarray, truth: GroundTruth, cap: float | None,
               cancel: Callable[[], bool]) -> Iterator[np.ndarray]:
        """Geodesic errors of a map per ground-truth point, searched as far as `cap` (None: all the way,
        for the mean error), as one item; unmapped vertices count as wrong (inf). The evaluator keeps
        its distances for the next map."""
        if target.content_hash not in self._evaluators:
            self._evaluators = {target.content_hash: Evaluator(target)}
        yield self._evaluators[target.content_hash].errors(correspondence, truth, cap=cap)

    def distortion(self, source: Mesh, target: Mesh, correspondence: np.ndarray, params: GemParameters,
                   cancel: Callable[[], bool]) -> Iterator[np.ndarray]:
        """The honest LMD of every source vertex's pair (one item): how much the map changes the
        geodesic distances to its `source_ball` neighbours, 0 for an isometry; nan where unmapped."""
        source_shape, target_shape, _ = self._shapes_for(source, target)
        yield map_distortion(source_shape, target_shape, correspondence, params.source_ball, params.target_ball,
                             cancel=cancel)

    def close(self) -> None:
        self._shapes.clear()
        self._evaluators.clear()


class ProcessEngine:
    """The engine in a child process (started at once, so that it is ready by the first run)."""

    def __init__(self, niceness: int = ENGINE_NICENESS):
        self._niceness = niceness
        self._context = multiprocessing.get_context("spawn")  # fork would copy Qt's threads and GL state
        self._cancel = self._context.Event()
        self._process = None
        self._connection = None
        self._start()

    def _start(self) -> None:
        parent_end, child_end = self._context.Pipe()
        self._process = self._context.Process(target=_serve, args=(child_end, self._cancel, self._niceness),
                                              daemon=True, name="gem-viewer engine")
        self._process.start()
        child_end.close()
        self._connection = parent_end

    def run(self, source: Mesh, target: Mesh, params: GemParameters, identity_ground_truth: bool,
            start_map: np.ndarray | None, cancel: Callable[[], bool]) -> Iterator:
        return self._request(("run", source, target, params, identity_ground_truth, start_map), cancel)

    def spectrum(self, source: Mesh, target: Mesh, k: int, cancel: Callable[[], bool]) -> Iterator:
        return self._request(("spectrum", source, target, k), cancel)

    def errors(self, target: Mesh, correspondence: np.ndarray, truth: GroundTruth, cap: float | None,
               cancel: Callable[[], bool]) -> Iterator[np.ndarray]:
        return self._request(("errors", target, correspondence, truth, cap), cancel)

    def distortion(self, source: Mesh, target: Mesh, correspondence: np.ndarray, params: GemParameters,
                   cancel: Callable[[], bool]) -> Iterator[np.ndarray]:
        return self._request(("distortion", source, target, correspondence, params), cancel)

    def _request(self, request: tuple, cancel: Callable[[], bool]) -> Iterator:
        if not self._process.is_alive():
            self._start()  # the previous one died; its Shapes are lost, the disk cache is not
        self._cancel.clear()
        self._connection.send(request)
        answered = False
        try:
            while True:
                kind, payload = self._receive(cancel)
                if kind == "event":
                    yield _read_only(payload)
                    continue
                answered = True
                if kind == "done":
                    return
                if kind == "cancelled":
                    raise Cancelled("cancelled")
                raise payload
        finally:
            if not answered:
                # Closed early (the worker was cancelled between two events): the child must have
                # stopped before the next request, or that one would read this one's events.
                self._cancel.set()
                self._drain()

    def _receive(self, cancel: Callable[[], bool] = lambda: False) -> tuple:
        while not self._connection.poll(POLL_SECONDS):
            if cancel():
                self._cancel.set()  # the child polls it inside long steps
            if not self._process.is_alive():
                raise EngineProcessDied(f"the engine process ended unexpectedly (exit code "
                                        f"{self._process.exitcode}); run again to restart it")
        return self._connection.recv()

    def _drain(self) -> None:
        try:
            while self._receive()[0] == "event":
                pass
        except EngineProcessDied:
            pass

    def close(self) -> None:
        self._cancel.set()
        try:
            self._connection.send(("quit",))
        except (OSError, ValueError):
            pass  # already gone
        self._process.join(2)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(2)
        self._connection.close()


def _serve(connection, cancel, niceness: int) -> None:
    """The child's loop: one request at a time, events sent back as they come."""
    _lower_priority(niceness)
    use_small_pages()
    engine = ThreadEngine()
    parent = os.getppid()

    def stop() -> bool:
        # Also when the window's process was killed: an orphan would compute on for minutes.
        return cancel.is_set() or os.getppid() != parent

    while True:
        try:
            request = connection.recv()
        except EOFError:
            return  # the window is gone
        kind, arguments = request[0], request[1:]
        if kind == "quit":
            return
        try:
            events = getattr(engine, kind)(*arguments, stop)  # run, spectrum, errors or distortion
            for event in events:
                connection.send(("event", event))
            connection.send(("done", None))
        except Cancelled:
            if os.getppid() != parent:
                return
            connection.send(("cancelled", None))
        except Exception as error:  # bad input or a bug: reported, and the process stays up for the next run
            connection.send(("error", _portable(error)))


def _lower_priority(niceness: int) -> None:
    """Give the child's process the nice value `niceness`, or the caller's when that is higher
    (`nice -n 19 gem-viewer`: the engine never gets more priority than the window's caller).
    On Linux a nice value is per thread, and BLAS started its threads when numpy was imported:
    each one is reniced."""
    if not hasattr(os, "setpriority"):
        return
    niceness = max(niceness, os.getpriority(os.PRIO_PROCESS, 0))  # inherited from the caller
    tasks = Path("/proc/self/task")
    threads = [int(task.name) for task in tasks.iterdir()] if tasks.is_dir() else [0]
    for thread in threads:
        try:
            os.setpriority(os.PRIO_PROCESS, thread, niceness)
        except OSError:
            pass  # a thread that just ended


def _portable(error: BaseException) -> BaseException:
    """The error itself when it survives pickling (its type and fields with it), else a
    RuntimeError with its type and text, so that the window still has one line to show."""
    try:
        pickle.loads(pickle.dumps(error))
        return error
    except Exception:
        return RuntimeError(f"{type(error).__name__}: {error}")


def _read_only(event):
    """Arrays of engine states are read-only snapshots; unpickling made them writable again."""
    for value in [event, *getattr(event, "__dict__", {}).values()]:
        if isinstance(value, np.ndarray):
            value.setflags(write=False)
    return event
