"""Background work: a generator driven in a QThread, and the geodesic errors in a thread of their own.

`GeneratorWorker` follows superqt's `create_worker`: a job is a generator function
taking a `cancel()` callable; each yielded item goes to the GUI thread through the
`yielded` signal (queued, so the GUI thread alone handles it), the generator's
return value through `returned`. `quit()` sets a flag that the job polls (the
engine polls it inside long steps and raises `Cancelled`).

`ErrorThread` has the geodesic errors of maps computed (for the accuracy curve and the
heat map) by a child process, whose Dijkstra searches would otherwise hold the GIL. It
keeps only the newest request while busy, so that a fast engine is not followed by a
growing queue.
"""

from __future__ import annotations

import threading
from typing import Any, Callable, Generator

import numpy as np
from PyQt5 import QtCore

from ..engine.errors import Cancelled
from ..engine.evaluate import GroundTruth
from ..engine.mesh import Mesh
from .engine_host import ProcessEngine

Job = Callable[[Callable[[], bool]], Generator[Any, None, Any]]


class GeneratorWorker(QtCore.QObject):
    """Runs `job(cancel)` in its own QThread (see module docstring); start with `start()`."""

    yielded = QtCore.pyqtSignal(object)
    returned = QtCore.pyqtSignal(object)
    errored = QtCore.pyqtSignal(object)
    aborted = QtCore.pyqtSignal()
    finished = QtCore.pyqtSignal()

    def __init__(self, job: Job):
        super().__init__()
        self._job = job
        self._abort = threading.Event()
        self._thread = QtCore.QThread()
        self.moveToThread(self._thread)
        self._thread.started.connect(self._work)
        self.finished.connect(self._thread.quit)

    def start(self) -> None:
        self._thread.start()

    def quit(self) -> None:
        """Ask the job to stop; `aborted` then `finished` follow once it has."""
        self._abort.set()

    def wait(self, milliseconds: int) -> bool:
        return self._thread.wait(milliseconds)

    @QtCore.pyqtSlot()
    def _work(self) -> None:
        generator = None
        try:
            generator = self._job(self._abort.is_set)
            while True:
                if self._abort.is_set():
                    raise Cancelled("cancelled")
                try:
                    item = next(generator)
                except StopIteration as stop:
                    self.returned.emit(stop.value)
                    break
                self.yielded.emit(item)
        except Cancelled:
            self.aborted.emit()
        except BaseException as error:  # reported to the GUI thread, which shows it
            self.errored.emit(error)
        finally:
            if generator is not None:
                generator.close()
            self.finished.emit()


class ErrorThread(QtCore.QThread):
    """Geodesic errors of requested maps, newest request first (see module docstring)."""

    evaluated = QtCore.pyqtSignal(object, object)  # key, errors (n_source,)

    def __init__(self, parent: QtCore.QObject | None = None):
        super().__init__(parent)
        self._condition = threading.Condition()
        self._request: tuple[Any, Mesh, np.ndarray, GroundTruth] | None = None
        self._stopping = False
        self._service = ProcessEngine()

    def request(self, key: Any, target: Mesh, correspondence: np.ndarray, truth: GroundTruth) -> None:
        with self._condition:
            self._request = (key, target, correspondence, truth)
            self._condition.notify()
        if not self.isRunning():
            self.start()

    def discard_pending(self) -> None:
        with self._condition:
            self._request = None

    def stop(self) -> None:
        with self._condition:
            self._stopping = True
            self._request = None
            self._condition.notify()
        self.wait()
        self._service.close()

    def run(self) -> None:
        while True:
            with self._condition:
                while self._request is None and not self._stopping:
                    self._condition.wait()
                if self._stopping:
                    return
                key, target, correspondence, truth = self._request
                self._request = None
            try:
                errors = next(iter(self._service.errors(target, correspondence, truth, lambda: self._stopping)))
            except Cancelled:
                return
            self.evaluated.emit(key, errors)
