"""Memory: refuse a step that would not fit, instead of being killed half-way; and the page
size numpy asks Linux for."""

from __future__ import annotations

import os
import re
from contextlib import contextmanager
from typing import Callable, Iterator

from .errors import MemoryLimitError, ParameterError


def use_small_pages() -> bool:
    """Turn numpy's transparent-huge-page advice off for this process, unless the user set
    NUMPY_MADVISE_HUGEPAGE (numpy's own switch, read at its import). Returns whether it is off.
    The programs (gem-match, gem-bench, gem-batch, the viewer and the engine's processes) call
    it; the library leaves its host's setting alone except inside `small_pages`.

    numpy asks Linux for 2 MB pages for every array of 4 MB or more; on a virtual machine whose
    host has taken the guest's free memory back, the first touch of each costs milliseconds
    (benchmarks/results/notes.md). The maps are the same either way.
    """
    switch = _advice_switch()
    if switch is None:
        return False
    switch(False)
    return True


@contextmanager
def small_pages() -> Iterator[None]:
    """numpy's huge-page advice off while the block runs, then as it was: how a library call
    (gem_viewer.match) gets small pages without changing its host's setting."""
    switch = _advice_switch()
    if switch is None:
        yield
        return
    previous = switch(False)
    try:
        yield
    finally:
        switch(previous)


def _advice_switch() -> Callable[[bool], bool] | None:
    """numpy's setter of the advice (it returns the previous value), or None where the user
    chose with NUMPY_MADVISE_HUGEPAGE or the numpy has no such switch."""
    if "NUMPY_MADVISE_HUGEPAGE" in os.environ:
        return None
    try:
        from numpy._core.multiarray import _set_madvise_hugepage
    except ImportError:  # numpy < 2
        try:
            from numpy.core.multiarray import _set_madvise_hugepage
        except ImportError:
            return None
    return _set_madvise_hugepage


def available_bytes() -> int | None:
    """MemAvailable from /proc/meminfo (Linux), else None (no guard)."""
    try:
        with open("/proc/meminfo") as stream:
            for line in stream:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def require(n_bytes: float, what: str) -> None:
    """Raise MemoryLimitError when `what` needs more than the memory available now.

    GEM_VIEWER_MEMORY_LIMIT (bytes) overrides the measured amount, for tests and for
    users who want to keep headroom.
    """
    limit = os.environ.get("GEM_VIEWER_MEMORY_LIMIT")
    available = memory_limit(limit) if limit else available_bytes()
    if available is not None and n_bytes > available:
        raise MemoryLimitError(f"{what} needs about {_readable(n_bytes)}, only {_readable(available)} is available")


_UNITS = {"": 1, "K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}


def memory_limit(text: str) -> int:
    """GEM_VIEWER_MEMORY_LIMIT in bytes: a number, optionally with K, M, G or T (binary, a B or iB after it allowed)."""
    match = re.fullmatch(r"\s*([0-9]+(?:\.[0-9]*)?)\s*([KMGT]?)(?:i?B)?\s*", text, flags=re.IGNORECASE)
    if match is None:
        raise ParameterError(f"GEM_VIEWER_MEMORY_LIMIT={text!r} is not an amount of memory "
                             "(bytes, or with a unit: 4GB, 512M)")
    return int(float(match.group(1)) * _UNITS[match.group(2).upper()])


def _readable(n_bytes: float) -> str:
    return f"{n_bytes / 2**30:.1f} GB" if n_bytes >= 2**30 else f"{n_bytes / 2**20:.0f} MB"
