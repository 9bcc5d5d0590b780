"""Files a user names: atomic writes, and the checks made before reading or writing one.

Outputs, decided once for every writer (gem-match, gem-bench, the viewer, the eigen cache):
- A symlinked output is written through: the file it points to is replaced (atomically,
  in that file's folder) and the link stays, as a shell's `>` would.
- An existing output keeps its permission bits; a new one gets 0666 less the umask.
  Permissions are never widened.
- Refused before any work: an output that is a folder, a FIFO or a device (also through a
  link), a read-only file (no write bit: the user protected it), a folder that cannot be
  written, and an output that is one of the run's inputs (after resolving links and
  relative paths; hard links included).
A write that fails half-way (disk full, an I/O error) raises OutputFileError naming the
file; the previous file is left intact and no temporary file stays behind. A run's outputs
written inside `all_or_none()` replace their files together, or none does.
"""

from __future__ import annotations

import os
import stat
import tempfile
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path
from typing import IO, Iterable, Iterator

from .errors import OutputFileError

_UMASK = os.umask(0o022)
os.umask(_UMASK)
# Inside all_or_none(): the finished temporary files, each with the file it replaces and its name as given.
_PENDING: ContextVar[list[tuple[str, Path, str | os.PathLike]] | None] = ContextVar("pending_replacements",
                                                                                   default=None)


def input_problem(path: str | os.PathLike) -> str | None:
    """Why `path` cannot be read as an input file, or None. Never opens it, so a FIFO or a
    device is reported, not waited on or read without end."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return "file not found"
    except OSError as error:
        return f"cannot read: {error.strerror}"
    if stat.S_ISDIR(mode):
        return "is a directory, not a file"
    if not stat.S_ISREG(mode):
        return f"is not a regular file (a {_kind(mode)})"
    return None


def resolved_output(path: str | os.PathLike) -> Path:
    """The file a write to `path` replaces: `path` itself, or the end of its symlinks."""
    return Path(os.path.realpath(path))


def check_output(path: str | os.PathLike, inputs: Iterable[str | os.PathLike | None] = ()) -> None:
    """Raise OutputFileError if writing `path` would fail or destroy something (see the module notes)."""
    target = resolved_output(path)
    try:
        exists = target.exists()
    except OSError as error:  # a name too long for the file system, say
        raise OutputFileError(path, f"cannot be written: {error.strerror}") from error
    if exists:
        mode = target.stat().st_mode
        if stat.S_ISDIR(mode):
            raise OutputFileError(path, "is a directory")
        if not stat.S_ISREG(mode):
            raise OutputFileError(path, f"is a {_kind(mode)}, not a regular file: refusing to replace it")
        if not mode & 0o222 or not os.access(target, os.W_OK):
            raise OutputFileError(path, "is read-only: make it writable or choose another name")
    for source in inputs:
        if source is not None and _same_file(target, Path(source)):
            raise OutputFileError(path, f"is also an input ({source}): writing it would destroy that input")
    folder = target.parent
    if not folder.is_dir():
        raise OutputFileError(path, f"folder {folder} does not exist")
    try:  # a real probe: permissions, read-only mounts and quotas all show here
        handle, probe = tempfile.mkstemp(dir=folder, prefix=f".{target.name}.", suffix=".part")
        os.close(handle)
        os.unlink(probe)
    except OSError as error:
        raise OutputFileError(path, f"folder {folder} is not writable ({error.strerror})") from error


def check_distinct_outputs(outputs: Iterable[str | os.PathLike | None]) -> None:
    """Two outputs of one run that are the same file: the second would replace the first."""
    seen: list[Path] = []
    for output in outputs:
        if output is None:
            continue
        target = resolved_output(output)
        if target in seen:
            raise OutputFileError(output, "is given as two different outputs of this run")
        seen.append(target)


def _same_file(target: Path, source: Path) -> bool:
    if resolved_output(source) == target:
        return True
    try:
        return target.exists() and source.exists() and os.path.samefile(target, source)
    except OSError:
        return False


def _kind(mode: int) -> str:
    if stat.S_ISFIFO(mode):
        return "FIFO"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "device"
    if stat.S_ISSOCK(mode):
        return "socket"
    return "special file"


@contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", *, follow_links: bool = True, **kwargs) -> Iterator[IO]:
    """Open a temporary file beside the output; on success it replaces the output in one step.

    Refuses (OutputFileError) what `check_output` refuses, except inputs, which only the caller knows.
    `follow_links` False (a folder of the program's own files): a symlink at `path` is itself
    replaced by the new file, and nothing is checked or written through it.
    """
    if follow_links:
        check_output(path)
    target = resolved_output(path) if follow_links else Path(path)
    try:
        handle, temporary = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".part")
    except OSError as error:
        raise OutputFileError(path, f"cannot write: {error.strerror}") from error
    try:
        with os.fdopen(handle, mode, **kwargs) as stream:
            kept = target.exists() and (follow_links or not target.is_symlink())
            os.fchmod(stream.fileno(), target.stat().st_mode & 0o777 if kept else 0o666 & ~_UMASK)
            yield stream
            stream.flush()
            os.fsync(stream.fileno())
        pending = _PENDING.get()
        if pending is None:
            os.replace(temporary, target)
        else:
            pending.append((temporary, target, path))
    except BaseException as error:
        _discard([(temporary, target, path)])
        if isinstance(error, OSError) and not isinstance(error, OutputFileError):
            raise OutputFileError(path, f"cannot write: {error.strerror or error}") from error
        raise



@contextmanager
def all_or_none() -> Iterator[None]:
    """The files atomic_open writes inside replace their outputs only when the block ends
    without an error, one after the other; otherwise none does (a failed report leaves the
    earlier map, not a new map beside no report)."""
    pending: list[tuple[str, Path, str | os.PathLike]] = []
    token = _PENDING.set(pending)
    try:
        yield
    except BaseException:
        _discard(pending)
        raise
    finally:
        _PENDING.reset(token)
    for index, (temporary, target, path) in enumerate(pending):
        try:
            os.replace(temporary, target)
        except OSError as error:
            _discard(pending[index:])
            raise OutputFileError(path, f"cannot write: {error.strerror or error}") from error


def _discard(pending: list[tuple[str, Path, str | os.PathLike]]) -> None:
    for temporary, _, _ in pending:
        try:
            os.unlink(temporary)
        except FileNotFoundError:
            pass
