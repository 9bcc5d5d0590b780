"""Background work: a generator driven in a QThread, and the geodesic errors in a thread of their own.

`GeneratorWorker` follows superqt's `create_worker`: a job is a generator function
taking a `cancel()` callable; each yielded item goes to the GUI thread through the
`yielded` signal (queued, so the GUI thread alone handles it), the generator's
return value through `returned`. `quit()` sets a flag that the job polls (the
engine polls it inside long steps and raises `Cancelled`).

`MeasureThread` has the geodesic errors (for the accuracy curve and the heat map) and the
distortions of maps computed by a child process, whose Dijkstra searches would otherwise
hold the GIL. It keeps only the newest request of each slot while busy, so that a fast
engine is not followed by a growing queue.
"""

from __future__ import annotations

import threading
from types import SimpleNamespace
from typing import Any, Callable, Generator

from PyQt5 import QtCore

from ..engine.errors import Cancelled
from .engine_host import MEASURES_NICENESS, ProcessEngine
from .jobs import drive

Job = Callable[[Callable[[], bool]], Generator[Any, None, Any]]
SIGNALS = ("yielded", "returned", "errored", "aborted", "finished")  # jobs.drive's handlers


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
        signals = SimpleNamespace(**{name: getattr(self, name).emit for name in SIGNALS})
        drive(self._job, self._abort.is_set, signals)


def start_worker(job: Job, handlers) -> GeneratorWorker:
    """Start `job` in a GeneratorWorker whose signals call `handlers`' methods of the same names
    (a controller.Controller's), queued to the thread that called this: the GUI thread."""
    worker = GeneratorWorker(job)
    for name in SIGNALS:
        getattr(worker, name).connect(getattr(handlers, name))
    worker.start()
    return worker


class MeasureThread(QtCore.QThread):
    """Geodesic errors and distortions of requested maps, newest request per slot (see module docstring)."""

    evaluated = QtCore.pyqtSignal(str, object, object)  # kind ("errors", "distortion"), key, values (n_source,)

    def __init__(self, parent: QtCore.QObject | None = None):
        super().__init__(parent)
        self._condition = threading.Condition()
        self._requests: dict[Any, tuple] = {}  # slot -> (kind, key, arguments)
        self._stopping = False
        self._service = ProcessEngine(MEASURES_NICENESS)

    def request(self, slot: Any, kind: str, key: Any, *arguments) -> None:
        """Compute `kind` (a method of the engine host) of `arguments`; replaces a pending request of `slot`."""
        with self._condition:
            self._requests[slot] = (kind, key, arguments)
            self._condition.notify()
        if not self.isRunning():
            self.start()

    def discard_pending(self) -> None:
        with self._condition:
            self._requests.clear()

    def stop(self) -> None:
        with self._condition:
            self._stopping = True
            self._requests.clear()
            self._condition.notify()
        self.wait()
        self._service.close()

    def run(self) -> None:
        while True:
            with self._condition:
                while not self._requests and not self._stopping:
                    self._condition.wait()
                if self._stopping:
                    return
                kind, key, arguments = self._requests.pop(next(iter(self._requests)))
            try:
                values = next(iter(getattr(self._service, kind)(*arguments, lambda: self._stopping)))
            except Cancelled:
                return
            except Exception as error:  # a failed measure leaves its display grey, and says why
                values = error
            self.evaluated.emit(kind, key, values)
