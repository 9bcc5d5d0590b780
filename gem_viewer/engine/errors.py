"""Exceptions of the engine: each one's text is a single line a user can act on."""

from __future__ import annotations

import errno
import os


class GemError(Exception):
    """Base class: anything the engine refuses with a message for the user."""


class MeshError(GemError, ValueError):
    """A mesh file or array that cannot be used; names the file and the problem."""

    def __init__(self, source: str | os.PathLike, problem: str):
        self.source = str(source)
        self.problem = problem
        super().__init__(f"{self.source}: {problem}")

    def __reduce__(self):  # picklable, so that errors cross process boundaries whole
        return type(self), (self.source, self.problem)


class ParameterError(GemError, ValueError):
    """A parameter outside its valid range, or a combination that cannot run."""


class CorrespondenceFileError(GemError, ValueError):
    """A correspondence (map or ground-truth) file that cannot be read or written."""

    def __init__(self, path: str | os.PathLike, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")

    def __reduce__(self):
        return type(self), (self.path, self.problem)


class OutputFileError(GemError, OSError):
    """An output file that cannot or must not be written (see engine.atomic); an OSError too,
    with the problem as its strerror, for callers that catch write failures as OSError."""

    def __init__(self, path: str | os.PathLike, problem: str):
        super().__init__(errno.EIO, problem)
        self.path = str(path)
        self.problem = problem

    def __str__(self) -> str:
        return f"{self.path}: {self.problem}"

    def __reduce__(self):
        return type(self), (self.path, self.problem)


class MemoryLimitError(GemError, MemoryError):
    """A step would need more memory than the machine has available."""


class Cancelled(GemError):
    """The caller asked the running computation to stop."""


def describe_error(error: BaseException) -> tuple[str, int]:
    """One line for the user and an exit status: 2 for bad input (a GemError, or memory the
    input needs), 1 for a bug. The CLI, the app and the benchmark worker all report this way."""
    if isinstance(error, GemError):
        return str(error), 2
    if isinstance(error, MemoryError):
        return "out of memory (try a smaller k, or smaller meshes)", 2
    return f"internal error ({type(error).__name__}: {error}); please report it", 1
